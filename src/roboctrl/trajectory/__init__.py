"""References: desired joint motion (this package) and Cartesian paths (:mod:`.cartesian`)."""

from .base import Reference, as_time
from .joint import Constant, Cubic, Polynomial, Quintic, Sinusoid, Waypoints, as_reference

__all__ = [
    "Reference",
    "as_time",
    "Constant",
    "Cubic",
    "Quintic",
    "Polynomial",
    "Sinusoid",
    "Waypoints",
    "as_reference",
]
