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
import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_positive, check_finite
from ..errors import ParameterError
from .base import ModelBase

if TYPE_CHECKING:
    from ..kernel import ModelKernel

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

    def __post_init__(self) -> None:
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
    def _mu(self) -> NDArray[np.float64]:
        return np.cumsum(np.asarray(self.m)[::-1])[::-1]

    @property
    def _gvec(self) -> NDArray[np.float64]:
        g = np.zeros(self.n)
        if self.gravity_axis is not None:
            g[self.gravity_axis] = self.g0 * self._mu[self.gravity_axis]
        return g

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(f"mu{i + 1}" for i in range(self.n)) + ("g",) + tuple(
            f"fv{i + 1}" for i in range(self.n)
        )

    @property
    def parameters(self) -> NDArray[np.float64]:
        gi = self._gvec[self.gravity_axis] if self.gravity_axis is not None else 0.0
        return np.concatenate([self._mu, [gi], np.asarray(self.fv)])

    def with_parameters(self, **changes: Any) -> CartesianRobot:
        unknown = set(changes) - {"m", "g0", "gravity_axis", "fv"}
        if unknown:
            raise ParameterError(f"with_parameters: unknown parameter(s) {sorted(unknown)}")
        return dataclasses.replace(self, **changes)

    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        return np.broadcast_to(np.diag(self._mu), q.shape[:-1] + (self.n, self.n)).copy()

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        q, dq = self._q(q), self._q(dq, "dq")
        return np.zeros(np.broadcast_shapes(q.shape, dq.shape)[:-1] + (self.n, self.n))

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        return np.broadcast_to(self._gvec, self._q(q).shape).copy()

    def gravity_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return np.zeros(self._q(q).shape + (self.n,))

    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        return q @ self._gvec

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        q, dq, tau = self._q(q), self._q(dq, "dq"), self._q(tau, "tau")
        ddq = (tau - self._gvec - np.asarray(self.fv) * dq) / self._mu
        return np.broadcast_to(ddq, np.broadcast_shapes(q.shape, ddq.shape)).copy()

    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        return self._q(q).copy()

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return np.broadcast_to(np.eye(self.n), self._q(q).shape + (self.n,)).copy()

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        q, dq = self._q(q), self._q(dq, "dq")
        return np.zeros(np.broadcast_shapes(q.shape, dq.shape) + (self.n,))

    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]:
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

    # -- compiled form ---------------------------------------------------------------
    def kernel(self) -> ModelKernel:
        """The compiled form (:class:`~roboctrl.kernel.ModelKernel`), with the parameter
        vector ``p = (μ_1 … μ_n, g_1 … g_n, f_{v1} … f_{vn}, i_g)``: the diagonal of
        :math:`M`, the (constant) gravity vector, the friction coefficients and the index
        of the gravity axis (−1: none; the regressor's gravity column).

        >>> import numpy as np
        >>> k = CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1).kernel()
        >>> ddq = np.empty(2)
        >>> k.forward_dynamics(np.zeros(2), np.zeros(2), np.array([3.0, 9.81]), k.p, ddq,
        ...                    np.zeros(1), False)
        >>> ddq
        array([1., 0.])
        """
        ax = -1.0 if self.gravity_axis is None else float(self.gravity_axis)
        p = np.concatenate([self._mu, self._gvec, np.asarray(self.fv, float), [ax]])
        return dataclasses.replace(_compiled(self.n), p=p)


@functools.cache
def _compiled(n: int):
    """The kernels of an n-axis Cartesian robot (n a compile-time constant), jitted on first
    use. ``p = (μ, g, f_v, i_g)`` as in :meth:`CartesianRobot.kernel`."""
    from ..kernel import ModelKernel, jit, kernel_key

    def inertia(q, p, M):
        for i in range(n):
            for j in range(n):
                M[i, j] = 0.0
            M[i, i] = p[i]

    def coriolis_matrix(q, dq, p, S):
        for i in range(n):
            for j in range(n):
                S[i, j] = 0.0

    def gravity(q, p, g):
        for i in range(n):
            g[i] = p[n + i]

    def friction(dq, p, f):
        for i in range(n):
            f[i] = p[2 * n + i] * dq[i]

    def regressor(q, dq, dqr, ddqr, p, Y):
        """Columns multiply (μ_1 … μ_n, g, f_v1 … f_vn)."""
        for i in range(n):
            for j in range(2 * n + 1):
                Y[i, j] = 0.0
            Y[i, i] = ddqr[i]
            Y[i, n + 1 + i] = dqr[i]
        ax = int(p[3 * n])
        if ax >= 0:
            Y[ax, n] = 1.0

    def forward_dynamics(q, dq, tau, p, ddq, w, share):
        """:math:`\\ddot q_i = (\\tau_i - g_i - f_{vi}\\dot q_i)/\\mu_i` (``share`` unused)."""
        for i in range(n):
            ddq[i] = (tau[i] - p[n + i] - p[2 * n + i] * dq[i]) / p[i]

    def forward_kinematics(q, p, x):
        for i in range(n):
            x[i] = q[i]

    def jacobian(q, p, J):
        for i in range(n):
            for j in range(n):
                J[i, j] = 1.0 if i == j else 0.0

    def jacobian_dot(q, dq, p, Jd):
        for i in range(n):
            for j in range(n):
                Jd[i, j] = 0.0

    fns = {f.__name__: jit(f, cache=False) for f in (
        inertia, coriolis_matrix, gravity, friction, regressor, forward_dynamics,
        forward_kinematics, jacobian, jacobian_dot)}
    return ModelKernel(n=n, p=np.zeros(3 * n + 1), key=kernel_key(_compiled, n),
                       regressor_columns=2 * n + 1, task_dim=n, **fns)
