"""TOML text of a Python spec, for the tests that write mutated scenario files.

The tests folder is not on ``sys.path`` (``--import-mode=importlib``): a test module loads
this file with :func:`importlib.util.spec_from_file_location` (see ``load`` in its users).
"""

from __future__ import annotations

import json
import math


class Raw(str):
    """Text written into the TOML file as it is (a value no Python object round-trips)."""


def quote(x) -> str:
    """A TOML basic string (JSON escapes, plus DEL, which TOML wants escaped); an int as is."""
    return json.dumps(x, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(v) -> str:
    """One TOML value: NaN and infinities as TOML spells them, dicts as inline tables."""
    if isinstance(v, Raw):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else "inf" if v == math.inf else "-inf" if v == -math.inf \
            else repr(v)
    if isinstance(v, int | str):
        return quote(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return "{" + ", ".join(f"{quote(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def _is_rows(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(r, dict) for r in v)


def to_toml(spec: dict) -> str:
    """TOML text of ``spec``: top-level scalars first, tables as [sections], arrays of tables
    as [[rows]]."""
    out = [f"{quote(k)} = {toml_value(v)}" for k, v in spec.items()
           if not isinstance(v, dict) and not _is_rows(v)]
    for k, v in spec.items():
        rows = [v] if isinstance(v, dict) else v if _is_rows(v) else []
        for row in rows:
            out.append(f"[{quote(k)}]" if isinstance(v, dict) else f"[[{quote(k)}]]")
            out += [f"{quote(a)} = {toml_value(b)}" for a, b in row.items()]
    return "\n".join(out) + "\n"
