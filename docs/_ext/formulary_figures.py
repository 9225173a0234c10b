"""Make the example plots of the formulary pages (``make docs-figures``).

Runs each section of the tour (:data:`roboctrl.report.tour.SECTIONS`) on the 2R and keeps
its first figures as ``docs/figures/sNN-K.png`` (palette PNG, 192 dpi), listed with their
captions in ``docs/figures/figures.json``. The docs build only reads these files, so it runs
no simulation.

    python docs/_ext/formulary_figures.py [--per-section 2]
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
import tempfile

from PIL import Image

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from formulary_pages import FIGURES, section_key  # noqa: E402


def compact_png(data: bytes) -> bytes:
    """The same figure as a 256-colour palette PNG (a plot's few colours survive)."""
    img = Image.open(io.BytesIO(data)).convert("RGB")
    buf = io.BytesIO()
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG",
                                                                   optimize=True)
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    from roboctrl.report.tour import SECTIONS, _run_section

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-section", type=int, default=2)
    args = parser.parse_args(argv)
    FIGURES.mkdir(parents=True, exist_ok=True)
    listing: dict[str, list[dict[str, str]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for index, (title, _) in enumerate(SECTIONS):
            if not title.startswith("§"):
                continue
            key = section_key(title)
            sec, _, failure = _run_section(index, "2r", pathlib.Path(tmp), False)
            if failure is not None:
                print(f"{title}: FAILED ({failure}); its figures are left as they were")
                continue
            figures = [p for kind, p in sec.blocks if kind == "figure"][:args.per_section]
            listing[key] = []
            for k, (data, caption) in enumerate(figures, 1):
                name = f"{key}-{k}.png"
                (FIGURES / name).write_bytes(compact_png(data))
                listing[key].append({"file": name, "caption": caption})
            print(f"{title}: {len(figures)} figure(s)")
    (FIGURES / "figures.json").write_text(json.dumps(listing, indent=1, ensure_ascii=False) + "\n",
                                          encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
