"""A kinematics-only serial chain from a standard DH table (for eye-in-hand servoing).

It provides the two members an eye-in-hand simulation needs, with the same meaning as the
full models: ``pose(q)`` → ``(..., 4, 4)`` (last DH frame in the base frame) and
``geometric_jacobian(q)`` → ``(..., 6, n)`` (rows :math:`[v; \\omega]` of that frame's
origin, in the base frame). Any model with these two members can carry the camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector
from ..errors import ModelError
from ..models.frames import dh_chain

if TYPE_CHECKING:
    from ..models.robots import RobotData

__all__ = ["DHKinematics"]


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
        # the numbers of each row for dh_chain, and the frames of the last configuration
        # asked for (pose and Jacobian are asked for at the same q, one after the other)
        rows = tuple((row.joint_type == "R", float(row.a), math.cos(row.alpha),
                      math.sin(row.alpha), float(row.d), math.cos(row.theta),
                      math.sin(row.theta)) for row in dh)
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_last", (None, None))

    @property
    def n(self) -> int:
        return len(self.data.dh)

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_last": (None, None)}  # not the kept frames

    def _frames(self, q) -> np.ndarray:
        """Frames 0..n in the base frame, shape ``(..., n+1, 4, 4)``; those of the last
        single configuration are kept (read-only) for the next call."""
        q = as_vector("q", q, self.n)
        if q.ndim != 1:  # a batch: computed, not kept
            return dh_chain(self._rows, q)
        key = q.tobytes()
        kept, F = self._last  # one read: another thread may replace the pair
        if kept != key:
            F = dh_chain(self._rows, q)
            F.flags.writeable = False
            object.__setattr__(self, "_last", (key, F))
        return F

    def pose(self, q: ArrayLike) -> NDArray[np.float64]:
        """Pose ``(..., 4, 4)`` of the last DH frame in the base frame."""
        return self._frames(q)[..., -1, :, :].copy()

    def geometric_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`J(q)` ``(..., 6, n)``: :math:`[v; \\omega] = J\\dot q`, base frame.

        Column :math:`i`: :math:`[z_{i-1}\\times(p_n - p_{i-1});\\ z_{i-1}]` (revolute)
        or :math:`[z_{i-1}; 0]` (prismatic).
        """
        F = self._frames(q)
        z, p = F[..., :-1, :3, 2], F[..., :-1, :3, 3]  # (..., n, 3)
        rev = np.array([r[0] for r in self._rows])[:, None]
        v = np.where(rev, np.cross(z, F[..., -1:, :3, 3] - p), z)
        w = np.where(rev, z, 0.0)
        return np.ascontiguousarray(np.swapaxes(np.concatenate([v, w], axis=-1), -1, -2))
