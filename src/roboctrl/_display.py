"""What people read of an object: small HTML tables for notebooks, SymPy expressions
pretty-printed for a terminal, exact numbers with their decimal value and SymPy sets
written as inequalities.

Only the standard library at import time; SymPy is imported by the functions that need it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence
from typing import Any

__all__ = ["html_table", "pretty_equation", "with_decimal", "set_as_inequality", "number",
           "NOT_APPLICABLE"]

#: the cell of a value that does not apply (no reference, no contact, …)
NOT_APPLICABLE = "—"


def number(x: Any, digits: int = 4, unit: str = "") -> str:
    """``x`` to ``digits`` significant digits with its unit; "—" for None or NaN."""
    if x is None:
        return NOT_APPLICABLE
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return NOT_APPLICABLE
    return f"{v:.{digits}g}" + (f" {unit}" if unit else "")


def html_table(header: Sequence[str], rows: Iterable[Sequence[Any]], *, title: str = "",
               notes: Iterable[str] = ()) -> str:
    """An HTML table (every cell escaped) under an optional bold title, notes below it.

    The table sits in a ``<div>`` that scrolls sideways when the page is narrower.
    """
    esc = lambda v: html.escape(str(v))  # noqa: E731
    head = "".join(f"<th>{esc(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
    out = [f"<p><b>{esc(title)}</b></p>" if title else "",
           '<div style="overflow-x:auto"><table>',
           f"<thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>"]
    out += [f"<p>{esc(n)}</p>" for n in notes]
    return "".join(out)


def pretty_equation(lhs: str, rhs: Any, *, unicode: bool = True) -> str:
    """``lhs = rhs`` drawn by SymPy's pretty printer (matrices as bracketed blocks,
    fractions and powers on several lines), ``lhs`` on the baseline of ``rhs``.

    >>> import sympy as sp
    >>> print(pretty_equation("T", sp.Symbol("a") / 2))
        a
    T = ─
        2
    """
    from sympy.printing.pretty.pretty import PrettyPrinter
    from sympy.printing.pretty.pretty_symbology import pretty_use_unicode
    from sympy.printing.pretty.stringpict import prettyForm

    before = pretty_use_unicode(unicode)  # the symbology's switch, as sympy.pretty sets it
    try:
        form = PrettyPrinter({"use_unicode": unicode, "wrap_line": False})._print(rhs)
        form = prettyForm(*form.left(f"{lhs} = "))
        text = form.render(wrap_line=False)
    finally:
        pretty_use_unicode(before)
    return "\n".join(line.rstrip() for line in text.split("\n"))


def with_decimal(expr: Any, digits: int = 4) -> str:
    """An exact number followed by its decimal value: ``-166125/4418 + 525*sqrt(101209)/4418
    ≈ 0.2026``; integers, floats and expressions with symbols are printed alone.

    >>> import sympy as sp
    >>> with_decimal(sp.sqrt(2)), with_decimal(sp.Integer(50)), with_decimal(sp.Symbol("k"))
    ('sqrt(2) ≈ 1.414', '50', 'k')
    """
    import sympy as sp

    e = sp.sympify(expr)
    if e.free_symbols or e.is_Integer or e.is_Float or e in (sp.oo, -sp.oo, sp.zoo, sp.nan):
        return str(e)
    try:
        v = complex(e.evalf())
    except (TypeError, ValueError):
        return str(e)
    if v.imag:
        return str(e)
    return f"{e} ≈ {v.real:.{digits}g}"


def set_as_inequality(region: Any, symbol: Any, digits: int = 4, *, exact: bool = True) -> str:
    """A SymPy set of values of ``symbol`` written as (in)equalities with decimals:
    ``Interval.open(0, 50)`` → ``0 < K_I < 50``, a union joined by "or". An exact bound is
    written with its decimal value (:func:`with_decimal`); ``exact=False`` writes the
    decimal alone (:func:`number`: ``0 < K_I < 1.414``), as a table cell does.

    >>> import sympy as sp
    >>> set_as_inequality(sp.Interval.open(0, sp.sqrt(2)), "K_I")
    '0 < K_I < sqrt(2) ≈ 1.414'
    >>> set_as_inequality(sp.Union(sp.Interval(-1, 0), sp.Interval.Lopen(1, sp.oo)), "k")
    '-1 ≤ k ≤ 0 or k > 1'
    """
    import sympy as sp

    x = str(symbol)
    dec = (lambda v: with_decimal(v, digits)) if exact else (lambda v: number(v, digits))  # noqa: E731
    if region == sp.S.EmptySet:
        return f"no real value of {x}"
    if region == sp.S.Reals:
        return f"every real {x}"
    if isinstance(region, sp.Union):
        return " or ".join(set_as_inequality(a, x, digits, exact=exact) for a in region.args)
    if isinstance(region, sp.FiniteSet):
        return " or ".join(f"{x} = {dec(v)}" for v in region)
    if isinstance(region, sp.Interval):
        lo, hi = region.start, region.end
        left = "" if lo == -sp.oo else f"{dec(lo)} {'<' if region.left_open else '≤'} "
        right = "" if hi == sp.oo else f" {'<' if region.right_open else '≤'} {dec(hi)}"
        if left and not right:  # a lower bound alone reads from the symbol: k > 1
            return f"{x} {'>' if region.left_open else '≥'} {dec(lo)}"
        return f"{left}{x}{right}"
    if isinstance(region, sp.Complement) and isinstance(region.args[1], sp.FiniteSet):
        return (f"{set_as_inequality(region.args[0], x, digits, exact=exact)}, "
                + ", ".join(f"{x} ≠ {dec(v)}" for v in region.args[1]))
    return f"{x} ∈ {region}"


_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def plain_lhs(latex: str) -> str:
    """A term's LaTeX name as Unicode text: ``S(q, \\dot q)`` → ``S(q, q̇)``, ``c_{112}`` →
    ``c₁₁₂``."""
    import re

    s = latex.replace(r"\ddot q", "q̈").replace(r"\dot q", "q̇").replace(r"\dot J", "J̇")
    s = re.sub(r"_\{?([0-9]+)\}?", lambda m: m.group(1).translate(_SUB), s)
    return s.replace("{", "").replace("}", "")


def mathml(expr: Any, lhs: str = "") -> str:
    """``lhs = expr`` as a block of presentation MathML (SymPy's printer), typeset by the
    browser with no script; ``qdot_i``, ``qddot_i`` are drawn with their dots."""
    import re

    import sympy as sp

    body = sp.mathml(expr, printer="presentation")
    body = re.sub(r"<mi>q(d?)dot</mi>", lambda m: (
        f"<mover><mi>q</mi><mo>{'¨' if m.group(1) else '˙'}</mo></mover>"), body)
    head = f"<mtext>{html.escape(lhs)}</mtext><mo>=</mo>" if lhs else ""
    return f'<math display="block"><mrow>{head}{body}</mrow></math>'


def latex_mathml(tex: str, display: str = "block") -> str:
    """A LaTeX formula as MathML (latex2mathml), or as ``<code>`` when it cannot convert it."""
    try:
        from latex2mathml.converter import convert

        return convert(tex, display=display)
    except Exception:  # noqa: BLE001 - an unsupported command: show the source, never fail
        return f"<code>{html.escape(tex)}</code>"


def report_html(title: str, header: Sequence[str], rows: Iterable[Sequence[Any]], *,
                equation: str = "", notes: Iterable[str] = ()) -> str:
    """A titled table (:func:`html_table`) with an optional LaTeX equation typeset above it."""
    eq = latex_mathml(equation) if equation else ""
    table = html_table(header, rows, notes=notes)
    return f"<p><b>{html.escape(title)}</b></p>{eq}{table}"
