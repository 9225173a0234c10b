"""Sphinx: write one API page per public package from its ``__all__`` (before reading).

Each page documents every public name of the package with autodoc (classes with their
members, functions, exceptions, data), so the reference follows the code: a name added to a
package's ``__all__`` appears in the next build.
"""

from __future__ import annotations

import importlib
import inspect
import pathlib
from typing import Any

PACKAGES = {
    "roboctrl": "the top-level shortcuts",
    "roboctrl.models": "robot models",
    "roboctrl.control": "control laws",
    "roboctrl.analysis": "conditions, bounds and worked analyses",
    "roboctrl.simulation": "closed-loop simulation",
    "roboctrl.trajectory": "references",
    "roboctrl.vision": "visual servoing",
    "roboctrl.identification": "dynamic identification",
    "roboctrl.plot": "figures",
    "roboctrl.report": "reports and the tour",
    "roboctrl.scenario": "scenario files",
    "roboctrl.study": "parameter studies",
    "roboctrl.errors": "errors",
}


def _directive(obj: Any) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj) or callable(obj):
        return "autofunction"
    return "autodata"


def page(package: str, summary: str, seen: dict[int, str]) -> str:
    """The page of ``package``; an object already documented under another package's name
    (``seen``: id → full name) is a link to it, not a second description."""
    mod = importlib.import_module(package)
    title = f"``{package}``: {summary}"
    lines = [title, "=" * len(title), "", f".. automodule:: {package}", "   :no-members:", "",
             f".. currentmodule:: {package}", ""]
    links = []
    for name in sorted(getattr(mod, "__all__", ())):
        obj = getattr(mod, name)
        if inspect.ismodule(obj):
            continue
        if id(obj) in seen:
            links.append(f"* ``{name}``: :py:obj:`{seen[id(obj)]}`")
            continue
        seen[id(obj)] = f"{package}.{name}"
        lines += [f".. {_directive(obj)}:: {name}", ""]
    if links:
        lines += ["Also here", "---------", "", *links, ""]
    return "\n".join(lines)


def write_pages(app: Any) -> None:
    out = pathlib.Path(app.srcdir) / "_generated" / "api"
    out.mkdir(parents=True, exist_ok=True)
    index = ["API reference", "=============", "",
             "Generated from the docstrings of the public packages.", "", ".. toctree::",
             "   :maxdepth: 1", ""]
    seen: dict[int, str] = {}
    # the subpackages describe their objects; the top level's shortcuts link to them
    for package in sorted(PACKAGES, key=lambda p: p == "roboctrl"):
        _write(out / f"{package}.rst", page(package, PACKAGES[package], seen))
    index += [f"   {package}" for package in PACKAGES]
    _write(out / "index.rst", "\n".join(index) + "\n")


def _write(path: pathlib.Path, text: str) -> None:
    """Write only when changed (an unchanged page is not re-read by an incremental build)."""
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", write_pages)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
