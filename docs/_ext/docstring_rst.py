"""Sphinx: read the project's numpydoc-style docstrings as the plain text they are meant as.

Before napoleon turns the numpydoc sections into reStructuredText, a ``*`` in a shape such as
``(T, *batch, n)`` and a ``|x|`` outside maths or literals are escaped: docutils would
otherwise start an emphasis or a substitution there. Maths (``:math:``), literals and roles
are left as written.
"""

from __future__ import annotations

import re
from typing import Any

_SPANS = re.compile(r"(:[\w:.-]+:`[^`]*`|``[^`]*``|`[^`]*`_?)")
_BARS = re.compile(r"(?<![\\|])\|(?=\S)([^|\n]*?\S)\|(?![|_])")
_SHAPE_STAR = re.compile(r"(?<=[(,\[] )\*(?=\w+[,)\]])|(?<=[(\[])\*(?=\w+[,)\]])")
_FIELD = re.compile(r"^(\s*)([\w\\*, ]+) : (.+)$")


def _plain(text: str, in_field: bool) -> str:
    text = _BARS.sub(lambda m: f"\\|{m.group(1)}\\|", text)
    if in_field:  # a shape or type: every * is literal
        return re.sub(r"(?<!\\)\*", r"\\*", text)
    return _SHAPE_STAR.sub(r"\\*", text)  # the * of a shape such as (T, *batch, n)


def escape_line(line: str) -> str:
    m = _FIELD.match(line)
    head, body, in_field = ("", line, False) if m is None else (
        f"{m.group(1)}{m.group(2).replace('*', chr(92) + '*')} : ", m.group(3), True)
    parts = _SPANS.split(body)
    return head + "".join(p if i % 2 else _plain(p, in_field) for i, p in enumerate(parts))


_FIELD_SECTIONS = {"parameters", "other parameters", "attributes", "returns", "yields",
                   "raises", "warns", "keyword arguments"}


def process(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """Escape the plain-text ``*`` and ``|`` (:func:`escape_line`); a paragraph written after
    a Parameters/Attributes section, at the margin, is read as a Notes section (napoleon
    would take its lines for more fields)."""
    in_literal, section, out = False, "", []
    for i, line in enumerate(lines):
        stripped = line.strip()
        nxt = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if nxt and set(nxt) == {"-"} and stripped:
            section = stripped.lower()
        elif (section in _FIELD_SECTIONS and stripped and not line[:1].isspace()
              and not stripped.startswith(">>>") and _FIELD.match(line) is None
              and i > 0 and not lines[i - 1].strip() and not (set(stripped) == {"-"})):
            out += ["Notes", "-----"]
            section = "notes"
        if in_literal and stripped and not line[:1].isspace():
            in_literal = False
        out.append(line if in_literal or stripped.startswith(">>>") else escape_line(line))
        if stripped.endswith("::"):
            in_literal = True
    lines[:] = out


_VARTYPE = re.compile(r"^(\s*):vartype ([^:]+): (.*)$")
_IVAR = re.compile(r"^(\s*):ivar ([^:]+): ?(.*)$")


def attribute_list(app: Any, what: str, name: str, obj: Any, options: Any,
                   lines: list[str]) -> None:
    """After napoleon: the ``:ivar:`` fields of an Attributes section become one field
    "Attributes" listing each as ``name`` (type) -- description, like the parameters. As
    ``:ivar:`` fields Sphinx would cross-reference each name and each word of its type
    (``n`` or ``(T, *batch, n)``: a dozen classes have an ``n``)."""
    types = {}
    for line in lines:
        m = _VARTYPE.match(line)
        if m:
            types[m.group(2)] = m.group(3).replace("\\*", "*").replace("\\|", "|")
    out: list[str] = []
    first = True
    i = 0
    while i < len(lines):
        line = lines[i]
        if _VARTYPE.match(line):
            i += 1
            continue
        m = _IVAR.match(line)
        if m is None:
            out.append(line)
            first = True
            i += 1
            continue
        indent, attr, text = m.groups()
        typ = f" (``{types[attr]}``)" if attr in types else ""
        head = f"{indent}:Attributes: " if first else indent + " " * len(":Attributes: ")
        out.append(f"{head}* **{attr}**{typ} -- {text}")
        pad = " " * len(":Attributes: * ")
        i += 1
        while i < len(lines) and lines[i].startswith(indent + " ") and not _IVAR.match(lines[i]) \
                and not _VARTYPE.match(lines[i]):
            out.append(indent + pad + lines[i].strip())
            i += 1
        first = False
    lines[:] = out


def setup(app: Any) -> dict[str, Any]:
    app.connect("autodoc-process-docstring", process, priority=400)  # before napoleon (500)
    app.connect("autodoc-process-docstring", attribute_list, priority=600)  # after it
    return {"parallel_read_safe": True, "parallel_write_safe": True}
