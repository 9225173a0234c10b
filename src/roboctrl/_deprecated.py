"""Names that moved to another module: still importable from the old place, with a warning.

A module whose names moved ends with a PEP 562 ``__getattr__``::

    def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
        from ..analysis import learning

        return learning

    __getattr__ = moved(__name__, ("run_iterative_learning", "ILCResult"), _new_home)

The new home is imported only when an old name is used, so the old module does not depend
on the layer above it; :class:`DeprecationWarning` names the new place and points at the
caller's line (not at roboctrl's own frames). A result's drawing method that moved to
:mod:`roboctrl.plot` imports its plot function in its body and calls :func:`warn_moved`.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable, Iterable
from types import ModuleType
from typing import Any

from ._lazy import lazy_exports

__all__ = ["moved", "warn_moved", "lazy_exports_with_moved"]

_PACKAGE_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def _caller_stacklevel() -> int:
    """The ``stacklevel`` of the first frame outside roboctrl (importlib's frames skipped)."""
    level, frame = 2, sys._getframe(2)  # stacklevel 2: the caller of warn_moved
    while frame is not None:
        name = frame.f_code.co_filename
        internal = "importlib" in name and "_bootstrap" in name  # skipped by warnings too
        if not internal:
            if not os.path.abspath(name).startswith(_PACKAGE_DIR):
                break
            level += 1
        frame = frame.f_back
    return level


def warn_moved(old: str, new: str) -> None:
    """Warn that ``old`` (a dotted name, or a call) is deprecated in favour of ``new``."""
    warnings.warn(f"{old} is deprecated and will be removed; use {new}", DeprecationWarning,
                  stacklevel=_caller_stacklevel())


def moved(module: str, names: Iterable[str], new_home: Callable[[], ModuleType],
          fallback: Callable[[str], Any] | None = None) -> Callable[[str], Any]:
    """A module ``__getattr__`` serving ``names`` from ``new_home()`` with a warning.

    ``fallback`` (another ``__getattr__``, e.g. a package's lazy exports) answers every
    other name; without one, other names raise :class:`AttributeError`.
    """
    names = frozenset(names)

    def __getattr__(name: str):
        if name in names:
            home = new_home()
            warn_moved(f"{module}.{name}", f"{home.__name__}.{name}")
            return getattr(home, name)
        if fallback is not None:
            return fallback(name)
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__


def lazy_exports_with_moved(package: str, table: dict[str, str], moved_table: dict[str, str]
                            ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """:func:`~roboctrl._lazy.lazy_exports` of ``table``, plus the names of ``moved_table``.

    A moved name is served by its old module (``moved_table`` maps it there), whose shim
    warns; it is left out of ``dir()``, so ``from package import *`` does not touch it.
    """
    lazy, dir_ = lazy_exports(package, table)
    old, _ = lazy_exports(package, moved_table)

    def __getattr__(name: str):
        return old(name) if name in moved_table else lazy(name)

    return __getattr__, dir_
