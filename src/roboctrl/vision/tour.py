"""The square target of the tour's IBVS case (the case itself, with its figures, is
:func:`roboctrl.report.vision.tour_section`)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecated import moved

__all__ = ["square_target"]


def square_target(
    center: ArrayLike, side: float = 0.2, normal_frame: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Four corners ``(4, 3)`` of a square of given side, in the plane of the frame's x–y axes."""
    c = np.asarray(center, float)
    R = np.eye(3) if normal_frame is None else np.asarray(normal_frame, float)
    a = side / 2
    local = np.array([[a, a, 0.0], [-a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0]])
    return c + local @ R.T


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..report import vision

    return vision


__getattr__ = moved(__name__, ("tour_section",), _new_home)
