"""``roboctrl examples [NAME] [--to DIR]``: the example files shipped with the package.

The examples live in one place, the repository's ``examples/`` folder; the package's
``roboctrl/data/scenarios`` is a link to it, so the wheel carries every ``*.toml`` there
(``[tool.setuptools.package-data]``) and a file added to ``examples/`` ships with no
other change.
"""

from __future__ import annotations

import argparse
import pathlib
import tomllib
from importlib.resources import files
from importlib.resources.abc import Traversable

__all__ = ["scenario_folder", "list_examples", "copy_example", "cmd_examples"]

MAX_DESCRIPTION = 100  # characters of a listed description

#: the section that tells which command reads a file (else: simulate)
_KINDS = (("sweep", "sweep"), ("excitation", "identify"), ("plant", "analyse-force"),
          ("contact", "contact-force"),
          ("limits", "time-scaling"), ("redundancy", "redundancy"), ("dh", "derive"))


def scenario_folder() -> Traversable:
    """The folder of the shipped example files (inside the installed package)."""
    return files("roboctrl").joinpath("data", "scenarios")


def _description(text: str) -> str:
    """The file's leading comment, to its first sentence, on one line."""
    import re

    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    joined = " ".join(lines).strip()
    m = re.match(r"(.+?[.:])(\s|$)", joined)
    first = m.group(1).rstrip(":") if m and len(m.group(1)) >= 40 else joined
    return first if len(first) <= MAX_DESCRIPTION else first[:MAX_DESCRIPTION - 1] + "…"


def _kind(text: str) -> str:
    try:
        keys = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return "?"
    return next((cmd for key, cmd in _KINDS if key in keys), "simulate")


def list_examples() -> dict[str, tuple[str, str]]:
    """Name → (the command that reads it, its one-line description), sorted by name."""
    out = {}
    folder = scenario_folder()
    entries = sorted(folder.iterdir(), key=lambda e: e.name) if folder.is_dir() else []
    for entry in entries:
        if entry.name.endswith(".toml") and entry.is_file():
            text = entry.read_text(encoding="utf-8")
            out[entry.name[:-5]] = (_kind(text), _description(text))
    return out


def copy_example(name: str, to: str | pathlib.Path = ".", force: bool = False) -> pathlib.Path:
    """Copy the example ``name`` (with or without ``.toml``) into the folder ``to``; the path
    written. An existing file is kept unless ``force``."""
    from ..scenario import ScenarioError

    stem = name[:-5] if name.endswith(".toml") else name
    known = list_examples()
    if stem not in known:
        import difflib

        close = difflib.get_close_matches(stem, known, n=3, cutoff=0.5)
        hint = f"; did you mean {', '.join(close)}?" if close else "; `roboctrl examples` lists them"
        raise ScenarioError(f"name: no example named {stem!r}{hint}")
    folder = pathlib.Path(to)
    if folder.exists() and not folder.is_dir():
        raise ScenarioError(f"--to: expected a folder, got the file {str(folder)!r}")
    target = folder / f"{stem}.toml"
    if target.exists() and not force:
        raise ScenarioError(f"--to: {str(target)!r} exists; --force to overwrite it")
    folder.mkdir(parents=True, exist_ok=True)
    target.write_text(scenario_folder().joinpath(f"{stem}.toml").read_text(encoding="utf-8"),
                      encoding="utf-8")
    return target


def cmd_examples(args: argparse.Namespace) -> int:
    """List the examples, or copy one out."""
    if args.name is None:
        known = list_examples()
        width = max((len(k) for k in known), default=0)
        kw = max((len(k) for k, _ in known.values()), default=0)
        for name, (kind, text) in known.items():
            print(f"{name:<{width}}  {kind:<{kw}}  {text}")
        return 0
    print(f"wrote: {copy_example(args.name, args.to, args.force)}")
    return 0
