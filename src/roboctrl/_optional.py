"""Optional dependencies: import one, or say which extra of roboctrl installs it.

Every import of a package that is not a core dependency goes through :func:`require`,
so that a missing one raises a single :class:`~roboctrl.errors.MissingDependencyError`
naming the feature, the package and the extra (``pip install 'roboctrl[urdf]'``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import MissingDependencyError

__all__ = ["OPTIONAL", "require"]

#: importable name -> (name in messages, distribution on PyPI, extra of roboctrl installing it)
OPTIONAL: dict[str, tuple[str, str, str]] = {
    "pinocchio": ("Pinocchio", "pin", "urdf"),
    "pandas": ("pandas", "pandas", "study"),
    "xarray": ("xarray", "xarray", "study"),
    "dask": ("Dask", "dask", "study"),
    "distributed": ("dask.distributed", "distributed", "study"),
    "meshcat": ("meshcat", "meshcat", "viz"),
    "trimesh": ("trimesh", "trimesh", "viz"),
}


def require(module: str, feature: str) -> ModuleType:
    """Import and return ``module`` (a key of :data:`OPTIONAL` or one of its submodules).

    Raises :class:`~roboctrl.errors.MissingDependencyError` when it cannot be imported;
    ``feature`` (what needs it, e.g. ``"URDFRobot"``) starts the message.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        label, _, extra = OPTIONAL[module.partition(".")[0]]
        raise MissingDependencyError(
            f"{feature} needs {label}: pip install 'roboctrl[{extra}]'",
            name=module, extra=extra, feature=feature,
        ) from exc
