"""Symbolic modelling: from a Denavit–Hartenberg table to M, S, g, the regressor and code
(see :mod:`roboctrl.models.symbolic.model`)."""

from .model import (  # noqa: F401
    DERIVATIONS,
    GeneratedModel,
    SymbolicModel,
    cache_dir,
    derive,
    derive_robot,
    planar,
)
from .model import __all__  # noqa: F401
