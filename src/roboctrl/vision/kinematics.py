"""A kinematics-only serial chain from a standard DH table (for eye-in-hand servoing).

It provides the two members an eye-in-hand simulation needs, with the same meaning as the
full models: ``pose(q)`` → ``(..., 4, 4)`` (last DH frame in the base frame) and
``geometric_jacobian(q)`` → ``(..., 6, n)`` (rows :math:`[v; \\omega]` of that frame's
origin, in the base frame). Any model with these two members can carry the camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from ..errors import ModelError

if TYPE_CHECKING:
    from ..models.robots import RobotData

__all__ = ["DHKinematics"]


def _dh(a, alpha, d, theta) -> np.ndarray:
    """:math:`\\mathrm{Rot}_z(\\theta)\\mathrm{Trans}_z(d)\\mathrm{Trans}_x(a)\\mathrm{Rot}_x(\\alpha)`."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    T = np.zeros(np.shape(theta) + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = ct, -st * ca, st * sa, a * ct
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st, ct * ca, -ct * sa, a * st
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, d
    T[..., 3, 3] = 1.0
    return T


@dataclass(frozen=True)
class DHKinematics:
    """Forward kinematics and geometric Jacobian of a serial chain (standard DH).

    Parameters
    ----------
    data : :class:`roboctrl.models.robots.RobotData`
        The robot's DH table (e.g. :func:`roboctrl.models.robots.ur5`); only the
        kinematic rows are used.

    >>> from roboctrl.models.robots import planar_2r
    >>> arm = DHKinematics(planar_2r())
    >>> arm.pose([0.0, np.pi / 2])[:3, 3].round(12)
    array([1., 1., 0.])
    """

    data: RobotData

    def __post_init__(self) -> None:
        dh = getattr(self.data, "dh", None)
        if not dh:
            raise ModelError(f"data: expected a RobotData with a DH table, got {self.data!r}")

    @property
    def n(self) -> int:
        return len(self.data.dh)

    def _frames(self, q) -> np.ndarray:
        """Frames 0..n in the base frame, shape ``(n+1, ..., 4, 4)``."""
        q = as_vector("q", q, self.n)
        T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
        out = [T]
        for i, row in enumerate(self.data.dh):
            if row.joint_type == "R":
                A = _dh(row.a, row.alpha, row.d, q[..., i] + row.theta)
            else:
                A = _dh(row.a, row.alpha, q[..., i] + row.d, np.full(q.shape[:-1], row.theta))
            T = T @ A
            out.append(T)
        return np.stack(out)

    def pose(self, q: ArrayLike) -> NDArray[np.float64]:
        """Pose ``(..., 4, 4)`` of the last DH frame in the base frame."""
        return self._frames(q)[-1]

    def geometric_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`J(q)` ``(..., 6, n)``: :math:`[v; \\omega] = J\\dot q`, base frame.

        Column :math:`i`: :math:`[z_{i-1}\\times(p_n - p_{i-1});\\ z_{i-1}]` (revolute)
        or :math:`[z_{i-1}; 0]` (prismatic).
        """
        F = self._frames(q)
        pn = F[-1][..., :3, 3]
        cols = []
        for i, row in enumerate(self.data.dh):
            z, p = F[i][..., :3, 2], F[i][..., :3, 3]
            if row.joint_type == "R":
                cols.append(np.concatenate([np.cross(z, pn - p), z], axis=-1))
            else:
                cols.append(np.concatenate([z, np.zeros_like(z)], axis=-1))
        return np.stack(cols, axis=-1)
