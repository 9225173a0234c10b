"""Lazy re-exports: a package's public names, imported from their modules on first use.

Keeps ``import roboctrl`` cheap (SymPy, Pinocchio and numba load only when needed) and
lets each module own its names.
"""

from __future__ import annotations

import importlib


def lazy_exports(package: str, table: dict[str, str]):
    """Return ``(__getattr__, __dir__)`` for a package whose names live in submodules."""

    def __getattr__(name):
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), name)
        return value

    def __dir__():
        return sorted(table)

    return __getattr__, __dir__
