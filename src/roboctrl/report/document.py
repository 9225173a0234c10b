"""A small report model rendered to a self-contained HTML page and to Markdown.

A :class:`Report` is a list of :class:`Section` objects, each with paragraphs, equations
(LaTeX source), tables and figures. HTML embeds every figure as a base64 data URI (so the
page opens anywhere, offline); Markdown writes the figures as PNG files beside it.
"""

from __future__ import annotations

import base64
import html
import io
import pathlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Report", "Section", "Table", "figure_png"]


def figure_png(fig: Figure, dpi: int = 96) -> bytes:
    """PNG bytes of a matplotlib figure (Agg canvas; no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


@dataclass
class Table:
    header: list[str]
    rows: list[list]
    caption: str = ""

    @staticmethod
    def _cell(x) -> str:
        if isinstance(x, bool):
            return "yes" if x else "no"
        if isinstance(x, float):
            return f"{x:.4g}"
        return str(x)

    def to_markdown(self) -> str:
        lines = ["| " + " | ".join(h.replace("|", "\\|") for h in self.header) + " |",
                 "|" + "---|" * len(self.header)]
        lines += ["| " + " | ".join(self._cell(c).replace("|", "\\|") for c in r) + " |"
                  for r in self.rows]
        if self.caption:
            lines.append(f"\n*{self.caption}*")
        return "\n".join(lines)

    def to_html(self) -> str:
        head = "".join(f"<th>{html.escape(h)}</th>" for h in self.header)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(self._cell(c))}</td>" for c in r) + "</tr>"
            for r in self.rows
        )
        cap = f"<caption>{html.escape(self.caption)}</caption>" if self.caption else ""
        return f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


@dataclass
class Section:
    title: str
    blocks: list = field(default_factory=list)  # ("text"|"equation"|"table"|"figure"|"gif", payload)

    def text(self, s: str) -> Section:
        self.blocks.append(("text", s))
        return self

    def equation(self, latex: str) -> Section:
        if latex:
            self.blocks.append(("equation", latex))
        return self

    def table(self, header: Iterable[str], rows: Iterable[Iterable[Any]],
              caption: str = "") -> Section:
        self.blocks.append(("table", Table(list(header), [list(r) for r in rows], caption)))
        return self

    def figure(self, fig: Figure, caption: str = "") -> Section:
        self.blocks.append(("figure", (figure_png(fig), caption)))
        return self

    def gif(self, data: bytes, caption: str = "") -> Section:
        self.blocks.append(("gif", (data, caption)))
        return self


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1000px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.45}
h1{border-bottom:2px solid #345}h2{margin-top:2em;border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:1em 0;font-size:90%}
td,th{border:1px solid #bbb;padding:3px 8px;text-align:left}th{background:#eef}
caption{caption-side:bottom;font-style:italic;padding-top:4px}
.eq{font-family:ui-monospace,Menlo,monospace;background:#f6f6fa;padding:6px 10px;
border-left:3px solid #88a;overflow-x:auto;white-space:pre-wrap}
figure{margin:1em 0}img{max-width:100%}figcaption{font-size:90%;color:#555}
"""


class Report:
    """An ordered collection of sections with a title and an optional preamble table."""

    def __init__(self, title: str):
        self.title = title
        self.sections: list[Section] = []

    def section(self, title: str) -> Section:
        s = Section(title)
        self.sections.append(s)
        return s

    # -- HTML ---------------------------------------------------------------------------
    def to_html(self) -> str:
        parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
                 f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>",
                 f"<h1>{html.escape(self.title)}</h1>"]
        toc = "".join(f"<li><a href='#s{i}'>{html.escape(s.title)}</a></li>"
                      for i, s in enumerate(self.sections))
        parts.append(f"<ol>{toc}</ol>")
        for i, s in enumerate(self.sections):
            parts.append(f"<h2 id='s{i}'>{html.escape(s.title)}</h2>")
            for kind, payload in s.blocks:
                if kind == "text":
                    parts.append(f"<p>{html.escape(payload)}</p>")
                elif kind == "equation":
                    parts.append(f"<div class='eq'>{html.escape(payload)}</div>")
                elif kind == "table":
                    parts.append(payload.to_html())
                else:
                    data, cap = payload
                    mime = "image/png" if kind == "figure" else "image/gif"
                    b64 = base64.b64encode(data).decode("ascii")
                    parts.append(f"<figure><img alt='{html.escape(cap)}' "
                                 f"src='data:{mime};base64,{b64}'>"
                                 f"<figcaption>{html.escape(cap)}</figcaption></figure>")
        parts.append("</body></html>")
        return "\n".join(parts)

    # -- Markdown -----------------------------------------------------------------------
    def to_markdown(self, figure_dir: pathlib.Path | None = None, prefix: str = "figures") -> str:
        """Markdown text; figures are written into ``figure_dir`` (if given) and linked."""
        lines = [f"# {self.title}", ""]
        k = 0
        for s in self.sections:
            lines += [f"## {s.title}", ""]
            for kind, payload in s.blocks:
                if kind == "text":
                    lines += [payload, ""]
                elif kind == "equation":
                    lines += ["$$", payload, "$$", ""]
                elif kind == "table":
                    lines += [payload.to_markdown(), ""]
                else:
                    data, cap = payload
                    ext = "png" if kind == "figure" else "gif"
                    name = f"fig{k:02d}.{ext}"
                    k += 1
                    if figure_dir is not None:
                        figure_dir.mkdir(parents=True, exist_ok=True)
                        (figure_dir / name).write_bytes(data)
                    lines += [f"![{cap}]({prefix}/{name})", ""]
        return "\n".join(lines)

    def write(self, out: str | pathlib.Path) -> dict[str, pathlib.Path]:
        """Write ``report.html`` and ``report.md`` (+ ``figures/``) into the folder ``out``."""
        out = pathlib.Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.html").write_text(self.to_html(), encoding="utf-8")
        (out / "report.md").write_text(self.to_markdown(out / "figures"), encoding="utf-8")
        return {"html": out / "report.html", "markdown": out / "report.md"}
