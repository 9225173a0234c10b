"""A Cartesian (all-prismatic) robot: decoupled axes, a linear plant.

Joint :math:`i` translates along axis :math:`i` of the base frame and carries the masses
of the links after it, so with :math:`\\mu_i = \\sum_{j \\ge i} m_j`

.. math::

    M = \\operatorname{diag}(\\mu_i),\\quad S = 0,\\quad g_i = g_0 \\mu_i [i = i_g],\\quad
    p(q) = q,\\quad J = I.

With a linear law the closed loop is a linear ODE with a known solution, which makes
this model the reference plant for integrator-accuracy checks and for the
mass–spring–damper contact models of force control (formulary §15).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_positive, check_finite
from ..errors import ParameterError
from .base import ModelBase

__all__ = ["CartesianRobot"]


@dataclass(frozen=True)
class CartesianRobot(ModelBase):
    """Decoupled prismatic axes with masses ``m`` (one per joint).

    Parameters
    ----------
    m : sequence of float
        Link masses [kg], positive; the number of joints is ``len(m)``.
    g0 : float
        Gravity [m/s²] acting against the axis ``gravity_axis`` (``None``: no gravity).
    gravity_axis : int or None
        Index of the vertical joint axis.
    fv : sequence of float
        Viscous friction per joint [N s/m].

    >>> robot = CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1)
    >>> robot.inertia([0.0, 0.0])
    array([[3., 0.],
           [0., 1.]])
    >>> robot.gravity([0.0, 0.0])
    array([0.  , 9.81])
    """

    m: tuple[float, ...] = (1.0, 1.0)
    g0: float = 0.0
    gravity_axis: int | None = None
    fv: tuple[float, ...] | None = None
    n: int = field(default=0, init=False, repr=False)
    joint_types: tuple[str, ...] = field(default=(), init=False, repr=False)

    def __post_init__(self):
        m = as_positive("m", self.m)
        if m.ndim != 1 or m.size == 0:
            raise ParameterError(f"m: expected a non-empty sequence of masses, got {self.m!r}")
        n = m.size
        fv = np.zeros(n) if self.fv is None else as_positive("fv", self.fv, shape=(n,), strict=False)
        g0 = float(check_finite("g0", np.asarray(self.g0, float)))
        ga = self.gravity_axis
        if ga is not None and (isinstance(ga, bool) or not isinstance(ga, int | np.integer)
                               or not 0 <= ga < n):
            raise ParameterError(
                f"gravity_axis: expected an index in 0…{n - 1} or None, got {self.gravity_axis!r}"
            )
        set_ = lambda k, v: object.__setattr__(self, k, v)
        set_("m", tuple(float(x) for x in m))
        set_("fv", tuple(float(x) for x in fv))
        set_("g0", g0)
        set_("n", n)
        set_("joint_types", ("P",) * n)

    @property
    def _mu(self) -> np.ndarray:
        return np.cumsum(np.asarray(self.m)[::-1])[::-1]

    @property
    def _gvec(self) -> np.ndarray:
        g = np.zeros(self.n)
        if self.gravity_axis is not None:
            g[self.gravity_axis] = self.g0 * self._mu[self.gravity_axis]
        return g

    @property
    def parameter_names(self):
        return tuple(f"mu{i + 1}" for i in range(self.n)) + ("g",) + tuple(
            f"fv{i + 1}" for i in range(self.n)
        )

    @property
    def parameters(self) -> np.ndarray:
        gi = self._gvec[self.gravity_axis] if self.gravity_axis is not None else 0.0
        return np.concatenate([self._mu, [gi], np.asarray(self.fv)])

    def with_parameters(self, **changes):
        unknown = set(changes) - {"m", "g0", "gravity_axis", "fv"}
        if unknown:
            raise ParameterError(f"with_parameters: unknown parameter(s) {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    def inertia(self, q):
        q = self._q(q)
        return np.broadcast_to(np.diag(self._mu), q.shape[:-1] + (self.n, self.n)).copy()

    def coriolis_matrix(self, q, dq):
        q, dq = self._q(q), self._q(dq, "dq")
        return np.zeros(np.broadcast_shapes(q.shape, dq.shape)[:-1] + (self.n, self.n))

    def gravity(self, q):
        return np.broadcast_to(self._gvec, self._q(q).shape).copy()

    def gravity_jacobian(self, q):
        return np.zeros(self._q(q).shape + (self.n,))

    def potential_energy(self, q):
        q = self._q(q)
        return q @ self._gvec

    def forward_dynamics(self, q, dq, tau):
        q, dq, tau = self._q(q), self._q(dq, "dq"), self._q(tau, "tau")
        ddq = (tau - self._gvec - np.asarray(self.fv) * dq) / self._mu
        return np.broadcast_to(ddq, np.broadcast_shapes(q.shape, ddq.shape)).copy()

    def forward_kinematics(self, q):
        return self._q(q).copy()

    def jacobian(self, q):
        return np.broadcast_to(np.eye(self.n), self._q(q).shape + (self.n,)).copy()

    def jacobian_dot(self, q, dq):
        q, dq = self._q(q), self._q(dq, "dq")
        return np.zeros(np.broadcast_shapes(q.shape, dq.shape) + (self.n,))

    def regressor(self, q, dq, dq_r, ddq_r):
        q, dq = self._q(q), self._q(dq, "dq")
        ddq_r, dq_r = self._q(ddq_r, "ddq_r"), self._q(dq_r, "dq_r")
        shape = np.broadcast_shapes(q.shape, dq.shape, ddq_r.shape, dq_r.shape)
        eye = np.eye(self.n)
        Ym = eye * np.broadcast_to(ddq_r, shape)[..., None, :]
        yg = np.zeros(shape + (1,))
        if self.gravity_axis is not None:
            yg[..., self.gravity_axis, 0] = 1.0
        Yf = eye * np.broadcast_to(dq_r, shape)[..., None, :]
        return np.concatenate([Ym, yg, Yf], axis=-1)
