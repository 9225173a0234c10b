"""The reference protocol: desired motion as a function of time.

A joint reference returns :math:`(q_d, \\dot q_d, \\ddot q_d)` from :meth:`evaluate` and
:math:`\\dddot q_d` from :meth:`jerk`, at a scalar time (arrays of shape ``(n,)``) or at an
array of times of shape ``(T,)`` (arrays of shape ``(T, n)``, time-major). A user-written
class with ``n``, ``evaluate`` and ``jerk`` works wherever a reference is expected.
"""

from __future__ import annotations

import abc

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array, check_finite
from ..errors import DimensionError, ParameterError

__all__ = ["Reference", "as_time", "check_order"]


def as_time(t: ArrayLike) -> np.ndarray:
    """Scalar or 1-D array of finite times."""
    t = check_finite("t", as_array("t", t))
    if t.ndim > 1:
        raise DimensionError(f"t: expected a scalar or an array of shape (T,), got shape {t.shape}")
    return t


def check_order(order: int, max_order: int | None = None) -> int:
    """A derivative order: an integer ≥ 0 (and ≤ ``max_order`` when given)."""
    if (isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 0
            or (max_order is not None and order > max_order)):
        span = f"in [0, {max_order}]" if max_order is not None else "≥ 0"
        raise ParameterError(f"order: expected an integer {span}, got {order!r}")
    return int(order)


class Reference(abc.ABC):
    """Base class of the built-in references.

    Attributes
    ----------
    n : int
        Dimension of the reference (joints, or task coordinates for Cartesian ones).
    space : str
        ``"joint"`` or ``"task"``.
    """

    n: int
    space: str = "joint"

    @abc.abstractmethod
    def derivatives(self, t: np.ndarray, order: int) -> list[np.ndarray]:
        """The derivatives of orders ``0 … order`` at times ``t`` (each of shape ``t.shape + (n,)``)."""

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:math:`(q_d(t), \\dot q_d(t), \\ddot q_d(t))`."""
        d = self.derivatives(as_time(t), 2)
        return d[0], d[1], d[2]

    def jerk(self, t: ArrayLike) -> np.ndarray:
        """:math:`\\dddot q_d(t)`, needed by laws that differentiate the commanded acceleration."""
        return self.derivatives(as_time(t), 3)[3]

    def __call__(self, t):
        return self.evaluate(t)
