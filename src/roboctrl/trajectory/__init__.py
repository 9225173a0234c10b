"""References: desired joint motion (this package) and Cartesian paths (:mod:`.cartesian`)."""

from .base import Reference, as_time
from .cartesian import (
    CartesianReference,
    Circle,
    Ellipse,
    PathFrame,
    Segment,
    path_frame,
    task_frame_errors,
)
from .expression import ExpressionReference, parse_expression
from .fourier import FourierSeries, rest_coefficients
from .joint import (
    Constant,
    Cubic,
    Polynomial,
    Quintic,
    Sinusoid,
    Waypoints,
    as_reference,
    as_setpoint,
    is_constant,
)

__all__ = [
    "Reference",
    "as_time",
    "Constant",
    "Cubic",
    "Quintic",
    "Polynomial",
    "Sinusoid",
    "Waypoints",
    "FourierSeries",
    "rest_coefficients",
    "as_reference",
    "as_setpoint",
    "is_constant",
    "CartesianReference",
    "Segment",
    "Ellipse",
    "Circle",
    "PathFrame",
    "path_frame",
    "task_frame_errors",
    "ExpressionReference",
    "parse_expression",
]
