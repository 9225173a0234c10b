"""Lazy re-exports: a package's public names, imported from their modules on first use.

Keeps ``import roboctrl`` cheap (SymPy, Pinocchio and numba load only when needed) and
lets each module own its names.
"""

from __future__ import annotations

import importlib
import sys

TYPE_CHECKING = False  # typing itself is not imported: ``import roboctrl`` stays cheap
if TYPE_CHECKING:
    from collections.abc import Callable, Iterable
    from typing import Any


def lazy_exports(
    package: str, table: dict[str, str], submodules: Iterable[str] = ()
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """Return ``(__getattr__, __dir__)`` for a package whose names live in submodules.

    ``table`` maps a public name to the (relative) module defining it; ``submodules`` are
    names of subpackages or modules of ``package`` imported on first access. Call it from
    the package's ``__init__``: ``__dir__`` lists the package's ``__all__`` (its eager
    public names, read when called), the lazy names and the submodules.
    """
    namespace = vars(sys.modules[package])
    submodules = frozenset(submodules)

    def __getattr__(name: str) -> Any:
        if name in submodules:
            return importlib.import_module(f"{package}.{name}")
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace.get("__all__", ()), *table, *submodules})

    return __getattr__, __dir__
