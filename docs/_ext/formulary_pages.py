"""Sphinx: one page per section of the formulary map (``formulary.md``), written before
reading, each with the section's table, its example code and its example plots.

The plots are the tour's own figures of that section (``docs/figures/``, made by
``python docs/_ext/formulary_figures.py``, i.e. ``make docs-figures``), so the build itself runs
no simulation and stays fast. A figure listed in ``docs/figures/figures.json`` but missing is
a build warning.
"""

from __future__ import annotations

import json
import pathlib
import re
from typing import Any

from api_pages import _write  # the sibling extension (docs/_ext is on sys.path)
from sphinx.util import logging

logger = logging.getLogger(__name__)

DOCS = pathlib.Path(__file__).resolve().parent.parent
FIGURES = DOCS / "figures"


def section_key(title: str) -> str:
    """``"§8 Regulation"`` → ``"s08"``; other titles → a slug of their first words."""
    m = re.match(r"§(\d+)", title)
    if m:
        return f"s{int(m.group(1)):02d}"
    words = re.findall(r"[a-z0-9]+", title.lower())[:3]
    return "-".join(words) or "section"


def sections(text: str) -> list[tuple[str, str]]:
    """(title, body) of each ``## `` section of the map, in order."""
    parts = re.split(r"^## ", text, flags=re.M)[1:]
    return [(p.partition("\n")[0].strip(), p.partition("\n")[2].strip()) for p in parts]


def page(title: str, body: str, figures: list[dict[str, str]], prefix: str) -> str:
    lines = [f"# {title}", "", body, ""]
    if figures:
        lines += ["## Example plots", "",
                  "From the tour (`roboctrl tour`), which runs this section's laws on the 2R.", ""]
    for fig in figures:
        lines += [f"```{{figure}} {prefix}{fig['file']}", f":alt: {fig['caption']}",
                  f":width: {_css_width(FIGURES / fig['file'])}px", "", fig["caption"], "```", ""]
    return "\n".join(lines)


def _css_width(png: pathlib.Path) -> int:
    """CSS width of a figure rasterised at 192 dpi: half its pixels (sharp on a 2× screen)."""
    return int.from_bytes(png.read_bytes()[16:20], "big") // 2


def write_pages(app: Any) -> None:
    out = pathlib.Path(app.srcdir) / "_generated" / "formulary"
    out.mkdir(parents=True, exist_ok=True)
    listing = FIGURES / "figures.json"
    known = json.loads(listing.read_text(encoding="utf-8")) if listing.exists() else {}
    prefix = "../../figures/"
    for i, (title, body) in enumerate(sections((DOCS / "formulary.md").read_text("utf-8"))):
        key = section_key(title)
        figures = []
        for fig in known.get(key, []):
            if (FIGURES / fig["file"]).exists():
                figures.append(fig)
            else:
                logger.warning("docs figure %s of %r is missing: run `make docs-figures`",
                               fig["file"], title)
        _write(out / f"{i + 1:02d}-{key}.md", page(title, body, figures, prefix))


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", write_pages)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
