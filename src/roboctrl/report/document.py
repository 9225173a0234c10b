"""A small report model rendered to a self-contained HTML page and to Markdown.

A :class:`Report` is a list of :class:`Section` objects, each with paragraphs (Markdown, with
``$…$`` / ``$$…$$`` maths), equations (LaTeX source or SymPy expressions), tables and figures.
HTML is one file that opens anywhere, offline: equations are MathML (SymPy's presentation
MathML printer for SymPy objects, :mod:`latex2mathml` for LaTeX strings), Markdown is rendered
by Python-Markdown, figures are PNG at twice the screen resolution embedded as base64 data
URIs, and wide tables scroll sideways. Markdown writes the figures as PNG files beside it and
keeps the LaTeX between ``$$``.

A table header ``"name [unit]"`` carries its unit; :class:`Table`'s ``units`` names them
explicitly (``""``: the column has no unit). A cell that does not apply (``None``, NaN) shows
"—"; a SymPy set in a cell or through :func:`set_text` reads as inequalities with decimals
(``0 < K_I < 12.3``).
"""

from __future__ import annotations

import base64
import html
import io
import pathlib
import re
import threading
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .._display import NOT_APPLICABLE, number, set_as_inequality

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Report", "Section", "Rendered", "Table", "Formula", "figure_png", "latex_mathml", "set_text",
           "markdown_html", "split_unit", "FIGURE_DPI", "NOT_APPLICABLE"]

FIGURE_DPI = 192
"""Figures are rasterised at twice the 96 dpi of a CSS pixel (sharp on a 2× screen)."""


def figure_png(fig: Figure, dpi: int = FIGURE_DPI) -> bytes:
    """PNG bytes of a matplotlib figure (Agg canvas; no pyplot state), at ``dpi``.

    The canvas is drawn once at ``dpi`` (its layout engine runs in that draw) and its
    pixels written by Pillow with the dpi and the metadata matplotlib writes: the pixels of
    ``fig.savefig(buf, format="png", dpi=dpi)``, which draws the figure twice when it has a
    layout engine (a first pass without output, for the layout). An opaque figure is
    written as RGB (its alpha channel says nothing), with zlib's run-length strategy
    (:data:`_Z_RLE`)."""
    import matplotlib
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image, PngImagePlugin

    canvas = FigureCanvasAgg(fig)
    old = fig.dpi
    fig.dpi = dpi
    try:
        canvas.draw()
        pixels = np.asarray(canvas.buffer_rgba())  # (h, w, 4) uint8, C-contiguous
    finally:
        fig.dpi = old
    image = Image.frombuffer("RGBA", pixels.shape[1::-1], pixels, "raw", "RGBA", 0, 1)
    # opaque when every pixel's alpha byte, the high byte of its little-endian word, is 255
    if int(pixels.view("<u4").min()) >= 0xFF000000:
        image = image.convert("RGB")
    info = PngImagePlugin.PngInfo()  # what matplotlib.image.imsave writes
    info.add_text("Software", f"Matplotlib version{matplotlib.__version__}, "
                              f"https://matplotlib.org/")
    buf = io.BytesIO()
    image.save(buf, format="png", dpi=(dpi, dpi), pnginfo=info, compress_type=_Z_RLE)
    return buf.getvalue()


_Z_RLE = zlib.Z_RLE
"""zlib's run-length strategy: a plot's rows are long runs of one colour, which it encodes
in 60 % of the default strategy's time, to within 4 % of its size (the tour's 25 figures,
converted to RGB by Pillow: 0.62 s and 2.66 MB, against 1.26 s and 2.56 MB for RGBA at the
default strategy through ``imsave``)."""


# -- maths ----------------------------------------------------------------------------------
_MATHML_NS = "http://www.w3.org/1998/Math/MathML"


def latex_mathml(latex: str, display: bool = True) -> str:
    """MathML of a LaTeX formula (:func:`latex2mathml.converter.convert`), block or inline."""
    from latex2mathml.converter import convert

    out = convert(latex.strip(), display="block" if display else "inline")
    return out.replace(f' xmlns="{_MATHML_NS}"', "", 1)  # HTML needs no namespace on <math>


_DOTTED = re.compile(r"^([A-Za-z]+?)(ddot|dot)_?(\d*)$")


def _dotted_symbols(expr: Any) -> Any:
    """``qdot1`` → ``q̇1``, ``qddot2`` → ``q̈2``: SymPy's printers then show the dot (and
    the index as a subscript)."""
    import sympy as sp

    subs = {}
    for sym in getattr(expr, "free_symbols", ()):
        m = _DOTTED.match(sym.name)
        if m:
            mark = "\u0308" if m.group(2) == "ddot" else "\u0307"
            index = f"_{m.group(3)}" if m.group(3) else ""
            subs[sym] = sp.Symbol(m.group(1) + mark + index, **sym.assumptions0)
    return expr.xreplace(subs) if subs else expr


def _sympy_mathml(expr: Any, display: bool) -> str:
    from sympy.printing.mathml import mathml

    body = mathml(_dotted_symbols(expr), printer="presentation")
    mode = "block" if display else "inline"
    return f'<math display="{mode}">{body}</math>'


@dataclass
class Formula:
    """An equation ``lhs = expr`` from a SymPy expression: LaTeX for Markdown, SymPy's
    presentation MathML for HTML (``lhs`` is LaTeX, converted by :func:`latex_mathml`)."""

    expr: Any
    lhs: str = ""

    def to_latex(self) -> str:
        import sympy as sp

        rhs = sp.latex(self.expr)
        return f"{self.lhs} = {rhs}" if self.lhs else rhs

    def to_mathml(self, display: bool = True) -> str:
        rhs = _sympy_mathml(self.expr, display)
        if not self.lhs:
            return rhs
        lhs = latex_mathml(self.lhs + " =", display=display)
        # one <math>: the left side's row, then the SymPy row
        inner_l = lhs[lhs.index(">") + 1:lhs.rindex("</math>")]
        inner_r = rhs[rhs.index(">") + 1:rhs.rindex("</math>")]
        mode = "block" if display else "inline"
        return f'<math display="{mode}">{inner_l}{inner_r}</math>'


def set_text(s: Any, symbol: Any = None) -> str:
    """A SymPy set as inequalities with decimals: ``Interval.open(0, 12.34)`` with symbol
    ``K_I`` reads ``0 < K_I < 12.34``; a union joins its parts with "or", a finite set reads
    ``x = 0.3333``; the empty set is "no value", the reals "any value"
    (:func:`roboctrl._display.set_as_inequality` with decimal bounds)."""
    import sympy as sp

    if s is sp.S.EmptySet:
        return "no value"
    if s is sp.S.Reals:
        return "any value"
    return set_as_inequality(s, "x" if symbol is None else symbol, exact=False)


def _cell_text(x: Any) -> str:
    """A cell as plain text: decimals, "—" where nothing applies, sets as inequalities."""
    if x is None:
        return NOT_APPLICABLE
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return number(x)  # NaN: NOT_APPLICABLE
    if isinstance(x, str):
        return NOT_APPLICABLE if x.strip().lower() == "nan" else x
    if _is_sympy(x):
        import sympy as sp

        if isinstance(x, sp.Set):
            return set_text(x)
        if x.is_number and x.is_real:
            return number(x)
        return str(x)
    return str(x)


def _is_sympy(x: Any) -> bool:
    mod = type(x).__module__
    return mod.startswith("sympy.") and hasattr(x, "free_symbols")


# -- Markdown -------------------------------------------------------------------------------
_MATH = re.compile(r"\$\$(.+?)\$\$|(?<![\\$])\$(?!\s)([^$\n]+?)(?<!\s)\$(?!\d)", re.S)
_WIDE = ("<table>", "<div class='table-wrap'><table>"), ("</table>", "</table></div>")
_MARKDOWN = threading.local()  # the thread's Markdown converter (building one costs 2 ms)


def markdown_html(text: str) -> str:
    """HTML of a Markdown text (Python-Markdown with tables), ``$$…$$`` and ``$…$`` maths
    as MathML; tables wrapped so that they scroll sideways on a narrow screen."""
    import markdown

    maths: list[str] = []

    def stash(m: re.Match) -> str:
        block, inline = m.group(1), m.group(2)
        if block is not None:  # a display formula scrolls by itself when wider than the page
            maths.append(f"<span class='math-block'>{latex_mathml(block)}</span>")
        else:
            maths.append(latex_mathml(inline, display=False))
        return f"RCMATHX{len(maths) - 1}XRCMATH"

    converter = getattr(_MARKDOWN, "converter", None)
    if converter is None:  # one converter per thread, reset between texts
        converter = _MARKDOWN.converter = markdown.Markdown(extensions=["tables", "sane_lists"])
    body = converter.reset().convert(_MATH.sub(stash, text))
    body = re.sub(r"RCMATHX(\d+)XRCMATH", lambda m: maths[int(m.group(1))], body)
    for old, new in _WIDE:
        body = body.replace(old, new)
    return body


# -- tables ---------------------------------------------------------------------------------
_UNIT = re.compile(r"^(.*?)\s*\[([^\[\]]*)\]\s*$")


def split_unit(label: str) -> tuple[str, str | None]:
    """``"tracking error [rad]"`` → ``("tracking error", "rad")``; no bracket → unit ``None``."""
    m = _UNIT.match(label)
    return (m.group(1), m.group(2)) if m else (label, None)


@dataclass
class Table:
    """A table: ``header`` labels (``"name [unit]"`` carries a unit), ``rows`` of cells (text,
    numbers, SymPy expressions or sets; ``None``/NaN show "—"), a caption, and optionally the
    ``units`` of the columns (``""``: no unit), which override the labels' brackets."""

    header: list[str]
    rows: list[list]
    caption: str = ""
    units: list[str] | None = None

    _cell = staticmethod(_cell_text)

    def columns(self) -> list[tuple[str, str | None]]:
        """(name, unit) of each column: unit ``""`` for none, ``None`` when not stated."""
        cols = [split_unit(h) for h in self.header]
        if self.units is not None:
            cols = [(name, u) for (name, _), u in zip(cols, self.units)]
        return cols

    def to_markdown(self) -> str:
        head = [name if not unit else f"{name} [{unit}]" for name, unit in self.columns()]
        lines = ["| " + " | ".join(h.replace("|", "\\|") for h in head) + " |",
                 "|" + "---|" * len(self.header)]
        lines += ["| " + " | ".join(self._markdown_cell(c).replace("|", "\\|") for c in r) + " |"
                  for r in self.rows]
        if self.caption:
            lines.append(f"\n*{self.caption}*")
        return "\n".join(lines)

    def to_text(self) -> str:
        """Fixed-width plain text (a terminal): ``name [unit]`` headers, "—" where nothing
        applies, expressions in SymPy's string form."""
        head = [name if not unit else f"{name} [{unit}]" for name, unit in self.columns()]
        cells = [[_cell_text(c) for c in r] for r in self.rows]
        widths = [max([len(h), *(len(c[i]) for c in cells)]) for i, h in enumerate(head)]
        fmt = lambda r: "  ".join(s.ljust(w) for s, w in zip(r, widths)).rstrip()
        return "\n".join([fmt(head), fmt(["-" * w for w in widths])] + [fmt(c) for c in cells])

    @staticmethod
    def _markdown_cell(x: Any) -> str:
        if _is_symbolic(x):
            import sympy as sp

            return f"${sp.latex(x)}$"
        return _cell_text(x)

    @staticmethod
    def _html_cell(x: Any) -> str:
        if _is_symbolic(x):
            return f"<td>{_sympy_mathml(x, display=False)}</td>"
        text = _cell_text(x)
        if text == NOT_APPLICABLE:
            return "<td class='na'>—</td>"
        number = (isinstance(x, int | float) and not isinstance(x, bool)
                  or _is_sympy(x) and getattr(x, "is_number", False))
        return f"<td class='num'>{html.escape(text)}</td>" if number else f"<td>{html.escape(text)}</td>"

    def to_html(self) -> str:
        heads = []
        for name, unit in self.columns():
            if unit is None:
                heads.append(f"<th>{html.escape(name)}</th>")
            else:
                shown = f"[{html.escape(unit)}]" if unit else "no unit"
                heads.append(f"<th data-unit='{html.escape(unit, quote=True)}'>{html.escape(name)}"
                             f"<br><span class='unit'>{shown}</span></th>")
        body = "".join("<tr>" + "".join(self._html_cell(c) for c in r) + "</tr>"
                       for r in self.rows)
        # the caption below the scrolling box, so that it wraps to the screen, not the table
        cap = f"<p class='caption'>{html.escape(self.caption)}</p>" if self.caption else ""
        return (f"<div class='table-wrap'><table><thead><tr>{''.join(heads)}</tr></thead>"
                f"<tbody>{body}</tbody></table></div>{cap}")


def _is_symbolic(x: Any) -> bool:
    """A SymPy expression with symbols (typeset as maths); numbers and sets print as text."""
    if not _is_sympy(x):
        return False
    import sympy as sp

    return not isinstance(x, sp.Set) and not x.is_number


# -- sections and the report ----------------------------------------------------------------
@dataclass(frozen=True)
class Rendered:
    """A text, equation or table block already rendered: its HTML and its Markdown
    (:meth:`Section.rendered`)."""

    html: str
    markdown: str


_TEXT_KINDS = ("text", "equation", "table", "rendered")
"""The blocks that are text in both outputs (figures, GIFs and pages are files in Markdown)."""


def _block_html(kind: str, payload: Any) -> str:
    """The HTML of a text block (:data:`_TEXT_KINDS`)."""
    if kind == "text":
        return markdown_html(payload)
    if kind == "equation":
        mathml = payload.to_mathml() if isinstance(payload, Formula) else latex_mathml(payload)
        return f"<div class='eq'>{mathml}</div>"
    if kind == "table":
        return payload.to_html()
    return payload.html


def _block_markdown(kind: str, payload: Any) -> str:
    """The Markdown of a text block (:data:`_TEXT_KINDS`)."""
    if kind == "text":
        return payload
    if kind == "equation":
        latex = payload.to_latex() if isinstance(payload, Formula) else payload
        return f"$$\n{latex}\n$$"
    if kind == "table":
        return payload.to_markdown()
    return payload.markdown


@dataclass
class Section:
    title: str
    blocks: list = field(default_factory=list)  # (kind, payload): text, equation, table,
    # figure, gif, page, or rendered (a text, equation or table as HTML and Markdown)

    def text(self, s: str) -> Section:
        """A paragraph of Markdown; ``$…$`` and ``$$…$$`` are maths (LaTeX)."""
        self.blocks.append(("text", s))
        return self

    def equation(self, latex: Any, lhs: str = "") -> Section:
        """A displayed equation: LaTeX source, or a SymPy expression (with an optional LaTeX
        left-hand side ``lhs``, e.g. ``sec.equation(sym.M, lhs="M(q)")``)."""
        if isinstance(latex, str):
            if latex:
                self.blocks.append(("equation", f"{lhs} = {latex}" if lhs else latex))
        elif latex is not None:
            self.blocks.append(("equation", Formula(latex, lhs)))
        return self

    def table(self, header: Iterable[str], rows: Iterable[Iterable[Any]],
              caption: str = "", units: Iterable[str] | None = None) -> Section:
        """A table; a header ``"name [unit]"`` carries its unit, or ``units`` names them
        (``""``: no unit)."""
        self.blocks.append(("table", Table(list(header), [list(r) for r in rows], caption,
                                           None if units is None else list(units))))
        return self

    def figure(self, fig: Figure, caption: str = "") -> Section:
        """A matplotlib figure, rasterised at :data:`FIGURE_DPI` (2× a screen pixel)."""
        self.blocks.append(("figure", (figure_png(fig), caption)))
        return self

    def gif(self, data: bytes, caption: str = "") -> Section:
        self.blocks.append(("gif", (data, caption)))
        return self

    def page(self, text: str, caption: str = "", height: int = 560) -> Section:
        """A self-contained HTML page (an interactive animation): embedded as an iframe's
        ``srcdoc`` in the HTML report (no request), written beside the Markdown and linked."""
        self.blocks.append(("page", (text, caption, int(height))))
        return self

    def rendered(self) -> Section:
        """The same section with its text, equations and tables rendered now to HTML and
        Markdown (:class:`Rendered`): the report writes the same pages from it, and it holds
        only text, numbers and bytes — a section made in a worker process crosses to the
        parent without SymPy objects (whose unpickling imports SymPy) and is rendered on the
        worker's core."""
        return Section(self.title, [
            ("rendered", Rendered(_block_html(kind, payload), _block_markdown(kind, payload)))
            if kind in _TEXT_KINDS else (kind, payload) for kind, payload in self.blocks])


_CSS = """
*{box-sizing:border-box}
body{font-family:system-ui,-apple-system,Segoe UI,sans-serif;max-width:1000px;margin:2em auto;
padding:0 1em;color:#222;line-height:1.5}
h1{border-bottom:2px solid #345;font-size:1.8em}h2{margin-top:2em;border-bottom:1px solid #ccc}
.table-wrap{overflow-x:auto;max-width:100%;margin:1em 0 .2em}
table{border-collapse:collapse;font-size:90%}
td,th{border:1px solid #bbb;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#eef}th .unit{font-weight:normal;color:#556;font-size:90%;white-space:nowrap}
td.na{color:#888;text-align:center}td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
p.caption{font-style:italic;margin-top:0;font-size:90%}
.eq{background:#f6f6fa;padding:6px 10px;border-left:3px solid #88a;overflow-x:auto;margin:1em 0}
.eq math{font-size:115%}
math[display=block]{margin:.3em 0}.math-block{display:block;overflow-x:auto;max-width:100%}
figure{margin:1em 0}img{max-width:100%;height:auto}figcaption{font-size:90%;color:#555}
"""


_OWN_FIGURE = re.compile(r"(fig\d{2,}\.(png|gif)|page\d{2,}\.html)")
"""The names :meth:`Report.to_markdown` gives the figures it writes (``fig00.png``, …)."""


def _clear_figures(folder: pathlib.Path) -> None:
    """Delete the figures an earlier report left in ``folder`` (only the names a report
    writes, :data:`_OWN_FIGURE`; any other file stays), so a shorter report leaves none of
    the longer one's behind."""
    if folder.is_dir():
        for path in folder.iterdir():
            if path.is_file() and _OWN_FIGURE.fullmatch(path.name):
                path.unlink()


def _png_width(data: bytes) -> int | None:
    """Pixel width of a PNG (its IHDR chunk), ``None`` for anything else."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        return int.from_bytes(data[16:20], "big")
    return None


def _image_html(kind: str, data: bytes, cap: str) -> str:
    mime = "image/png" if kind == "figure" else "image/gif"
    b64 = base64.b64encode(data).decode("ascii")
    width = _png_width(data) if kind == "figure" else None
    size = f" width='{round(width * 96 / FIGURE_DPI)}'" if width else ""
    return (f"<figure><img alt='{html.escape(cap, quote=True)}'{size} "
            f"src='data:{mime};base64,{b64}'>"
            f"<figcaption>{html.escape(cap)}</figcaption></figure>")


class Report:
    """An ordered collection of sections with a title."""

    def __init__(self, title: str):
        self.title = title
        self.sections: list[Section] = []

    def section(self, title: str) -> Section:
        s = Section(title)
        self.sections.append(s)
        return s

    # -- HTML ---------------------------------------------------------------------------
    def to_html(self) -> str:
        """One self-contained page: MathML maths, embedded figures, no external resource."""
        parts = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
                 "<meta name='viewport' content='width=device-width, initial-scale=1'>"
                 f"<title>{html.escape(self.title)}</title><style>{_CSS}</style></head><body>",
                 f"<h1>{html.escape(self.title)}</h1>"]
        toc = "".join(f"<li><a href='#s{i}'>{html.escape(s.title)}</a></li>"
                      for i, s in enumerate(self.sections))
        parts.append(f"<nav><ol>{toc}</ol></nav>")
        for i, s in enumerate(self.sections):
            parts.append(f"<section><h2 id='s{i}'>{html.escape(s.title)}</h2>")
            for kind, payload in s.blocks:
                if kind in _TEXT_KINDS:
                    parts.append(_block_html(kind, payload))
                elif kind == "page":
                    page, cap, height = payload
                    parts.append(f"<figure><iframe title='{html.escape(cap, quote=True)}' "
                                 f"style='width:100%;height:{height}px;border:1px solid #ccc' "
                                 f"srcdoc='{html.escape(page, quote=True)}'></iframe>"
                                 f"<figcaption>{html.escape(cap)}</figcaption></figure>")
                else:
                    parts.append(_image_html(kind, *payload))
            parts.append("</section>")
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
                if kind in _TEXT_KINDS:
                    lines += [_block_markdown(kind, payload), ""]
                elif kind == "page":
                    page, cap, _ = payload
                    name = f"page{k:02d}.html"
                    k += 1
                    if figure_dir is not None:
                        figure_dir.mkdir(parents=True, exist_ok=True)
                        (figure_dir / name).write_text(page, encoding="utf-8")
                    lines += [f"[{cap}]({prefix}/{name})", ""]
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
        _clear_figures(out / "figures")
        (out / "report.html").write_text(self.to_html(), encoding="utf-8")
        (out / "report.md").write_text(self.to_markdown(out / "figures"), encoding="utf-8")
        return {"html": out / "report.html", "markdown": out / "report.md"}
