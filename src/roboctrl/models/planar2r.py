"""The planar 2R arm of the formulary, in closed form.

Two revolute joints in a vertical plane, gravity :math:`g_0` along :math:`-y`. With the
dynamic coefficients (formulary, "Robot 2R"; corrections, "Planar 2R")

.. math::

    a_1 = I_{c1} + m_1 d_{c1}^2 + I_{c2} + m_2 d_{c2}^2 + m_2 l_1^2,\\quad
    a_2 = m_2 l_1 d_{c2},\\quad a_3 = I_{c2} + m_2 d_{c2}^2,

    a_4 = g_0 (m_1 d_{c1} + m_2 l_1),\\quad a_5 = g_0 m_2 d_{c2},

the model is

.. math::

    M(q) = \\begin{pmatrix} a_1 + 2a_2\\cos q_2 & a_3 + a_2\\cos q_2 \\\\
                            a_3 + a_2\\cos q_2 & a_3 \\end{pmatrix},\\quad
    S(q,\\dot q) = a_2\\sin q_2 \\begin{pmatrix} -\\dot q_2 & -(\\dot q_1+\\dot q_2) \\\\
                                             \\dot q_1 & 0 \\end{pmatrix},

    g(q) = \\begin{pmatrix} a_4\\cos q_1 + a_5\\cos(q_1+q_2) \\\\ a_5\\cos(q_1+q_2)\\end{pmatrix}.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_positive, check_finite
from ..errors import ParameterError
from .base import ModelBase

if TYPE_CHECKING:
    from ..kernel import ModelKernel

__all__ = ["Planar2R"]


_PHYSICAL = frozenset({"l", "m", "dc", "I", "g0", "fv", "regress_friction"})
_M = TypeVar("_M", bound=ModelBase)


def replace_physical(model: _M, changes: dict) -> _M:
    """``dataclasses.replace`` for the closed-form arms, refusing unknown names.

    Giving a non-zero ``fv`` turns the friction columns of the regressor on (unless
    ``regress_friction`` is given too).
    """
    unknown = set(changes) - _PHYSICAL
    if unknown:
        raise ParameterError(
            f"with_parameters: unknown parameter(s) {sorted(unknown)}; expected some of "
            f"{sorted(_PHYSICAL)}"
        )
    if "fv" in changes and "regress_friction" not in changes:
        changes["regress_friction"] = model.regress_friction or bool(np.any(changes["fv"]))
    return dataclasses.replace(model, **changes)


def _pair(name: str, x, *, strict: bool) -> tuple[float, float]:
    a = as_positive(name, x, shape=(2,), strict=strict)
    return (float(a[0]), float(a[1]))


@dataclass(frozen=True)
class Planar2R(ModelBase):
    """Closed-form planar 2R robot (formulary, "Robot 2R").

    Parameters
    ----------
    l : (float, float)
        Link lengths :math:`l_1, l_2` [m], positive.
    m : (float, float)
        Link masses :math:`m_1, m_2` [kg], positive.
    dc : (float, float)
        Distances of the centres of mass from the joint axes :math:`d_{c1}, d_{c2}` [m].
    I : (float, float)
        Barycentric inertias about the axis normal to the plane :math:`I_{c1}, I_{c2}` [kg m²].
    g0 : float
        Gravity acceleration [m/s²] along :math:`-y` (0 for a horizontal arm).
    fv : (float, float)
        Viscous friction coefficients [N m s/rad].
    regress_friction : bool or None
        Whether the regressor carries the two friction columns. ``None`` (the default)
        means: when ``fv`` is not zero.

    Examples
    --------
    >>> robot = Planar2R()
    >>> robot.coefficients["a2"]
    0.5
    >>> robot.gravity([0.0, 0.0])
    array([19.62 ,  4.905])
    """

    l: tuple[float, float] = (1.0, 1.0)
    m: tuple[float, float] = (1.0, 1.0)
    dc: tuple[float, float] = (0.5, 0.5)
    I: tuple[float, float] = (1.0 / 12.0, 1.0 / 12.0)
    g0: float = 9.81
    fv: tuple[float, float] = (0.0, 0.0)
    regress_friction: bool | None = None
    n: int = field(default=2, init=False, repr=False)
    joint_types: tuple[str, ...] = field(default=("R", "R"), init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)
        set_("l", _pair("l", self.l, strict=True))
        set_("m", _pair("m", self.m, strict=True))
        set_("dc", _pair("dc", self.dc, strict=False))
        set_("I", _pair("I", self.I, strict=False))
        set_("fv", _pair("fv", self.fv, strict=False))
        g0 = check_finite("g0", np.asarray(self.g0, dtype=float))
        if g0.shape != () or g0 < 0:
            raise ParameterError(f"g0: expected a non-negative scalar, got {self.g0!r}")
        set_("g0", float(g0))
        if self.regress_friction is None:
            set_("regress_friction", bool(any(self.fv)))
        if self.dc[0] > self.l[0]:
            raise ParameterError(
                f"dc: expected dc1 ≤ l1 (centre of mass on the link), got dc1={self.dc[0]} "
                f"> l1={self.l[0]}"
            )

    # -- parameters ----------------------------------------------------------------
    @property
    def coefficients(self) -> dict[str, float]:
        """The dynamic coefficients :math:`a_1 \\dots a_5` by name."""
        (l1, _), (m1, m2), (d1, d2), (I1, I2) = self.l, self.m, self.dc, self.I
        return {
            "a1": I1 + m1 * d1**2 + I2 + m2 * d2**2 + m2 * l1**2,
            "a2": m2 * l1 * d2,
            "a3": I2 + m2 * d2**2,
            "a4": self.g0 * (m1 * d1 + m2 * l1),
            "a5": self.g0 * m2 * d2,
        }

    @functools.cached_property
    def _a(self) -> tuple[float, float, float, float, float]:
        """:math:`(a_1, \\dots, a_5)` read once from :attr:`coefficients` (the model is
        immutable; a subclass may override :attr:`coefficients`): the numpy formulas use
        them at every call."""
        a = self.coefficients
        return (a["a1"], a["a2"], a["a3"], a["a4"], a["a5"])

    @property
    def parameter_names(self) -> tuple[str, ...]:
        names = ("a1", "a2", "a3", "a4", "a5")
        return names + ("fv1", "fv2") if self.regress_friction else names

    @property
    def parameters(self) -> NDArray[np.float64]:
        """The vector :math:`a` with :math:`Y a = M\\ddot q_r + S\\dot q_r + g + F_v\\dot q_r`."""
        a = list(self.coefficients.values())
        return np.array(a + list(self.fv) if self.regress_friction else a)

    def with_parameters(self, **changes: Any) -> Planar2R:
        """A copy with physical parameters changed, e.g. ``robot.with_parameters(m=(1.5, 0.8))``."""
        return replace_physical(self, changes)

    # -- dynamics ------------------------------------------------------------------
    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        a1, a2, a3 = self._a[:3]
        c2 = np.cos(q[..., 1])
        M = np.empty(c2.shape + (2, 2))
        M[..., 0, 0] = a1 + 2 * a2 * c2
        M[..., 0, 1] = M[..., 1, 0] = a3 + a2 * c2
        M[..., 1, 1] = a3
        return M

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        q, dq = self._q(q), self._q(dq, "dq")
        h = self._a[1] * np.sin(q[..., 1])
        d1, d2 = dq[..., 0], dq[..., 1]
        S = np.empty(np.broadcast_shapes(h.shape, d1.shape) + (2, 2))
        S[..., 0, 0] = -h * d2
        S[..., 0, 1] = -h * (d1 + d2)
        S[..., 1, 0] = h * d1
        S[..., 1, 1] = 0.0
        return S

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`c = (-a_2 \\sin q_2 (2\\dot q_1 + \\dot q_2)\\dot q_2,\\ a_2\\sin q_2\\,\\dot q_1^2)`."""
        q, dq = self._q(q), self._q(dq, "dq")
        h = self._a[1] * np.sin(q[..., 1])
        d1, d2 = dq[..., 0], dq[..., 1]
        c = np.empty(np.broadcast_shapes(h.shape, d1.shape) + (2,))
        c[..., 0] = -h * (2 * d1 + d2) * d2
        c[..., 1] = h * d1**2
        return c

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        a4, a5 = self._a[3:]
        g = np.empty(q.shape)
        g[..., 1] = a5 * np.cos(q[..., 0] + q[..., 1])
        g[..., 0] = a4 * np.cos(q[..., 0]) + g[..., 1]
        return g

    def gravity_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """The gravity Jacobian (a symmetric Hessian), exact.

        .. math::

            \\frac{\\partial g}{\\partial q} = -\\begin{pmatrix} a_4 s_1 + a_5 s_{12} & a_5 s_{12}\\\\
                                                     a_5 s_{12} & a_5 s_{12}\\end{pmatrix}
        """
        q = self._q(q)
        a4, a5 = self._a[3:]
        s1, s12 = np.sin(q[..., 0]), np.sin(q[..., 0] + q[..., 1])
        G = np.empty(q.shape + (2,))
        G[..., 0, 1] = G[..., 1, 0] = G[..., 1, 1] = g12 = -a5 * s12
        G[..., 0, 0] = -a4 * s1 + g12
        return G

    def gravity_gradient_bound(self) -> float:
        """The tight bound :math:`\\alpha = \\max_q \\|\\partial g/\\partial q\\|_2` in closed form.

        With :math:`A = a_4\\sin q_1`, :math:`B = a_5\\sin(q_1+q_2)` the eigenvalues of
        :math:`-\\partial g/\\partial q` are :math:`(A+2B)/2 \\pm \\sqrt{A^2/4 + B^2}`. Their
        largest modulus is convex in :math:`(A, B)`, which range independently over a box,
        so the maximum sits at a corner (:math:`q_1 = \\pm\\pi/2,\\ q_2 = 0`):

        .. math:: \\alpha = \\tfrac12\\left(|a_4| + 2|a_5| + \\sqrt{a_4^2 + 4a_5^2}\\right).

        >>> round(Planar2R().gravity_gradient_bound(), 6)
        21.105115
        """
        a = self.coefficients
        a4, a5 = abs(a["a4"]), abs(a["a5"])
        return float(0.5 * (a4 + 2 * a5 + np.hypot(a4, 2 * a5)))

    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`U_g = a_4\\sin q_1 + a_5\\sin(q_1+q_2)`."""
        q = self._q(q)
        a4, a5 = self._a[3:]
        return a4 * np.sin(q[..., 0]) + a5 * np.sin(q[..., 0] + q[..., 1])

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\ddot q = M^{-1}(\\tau - n)` with the 2×2 inverse in closed form."""
        q, dq, tau = self._q(q), self._q(dq, "dq"), self._q(tau, "tau")
        a1, a2, a3 = self._a[:3]
        c2 = np.cos(q[..., 1])
        m11, m12, m22 = a1 + 2 * a2 * c2, a3 + a2 * c2, a3
        r = tau - self.coriolis(q, dq) - self.gravity(q) - np.asarray(self.fv) * dq
        det = m11 * m22 - m12 * m12
        ddq = np.empty(r.shape)
        ddq[..., 0] = (m22 * r[..., 0] - m12 * r[..., 1]) / det
        ddq[..., 1] = (m11 * r[..., 1] - m12 * r[..., 0]) / det
        return ddq

    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]:
        """The 5-column (7 with friction) regressor :math:`Y(q,\\dot q,\\dot q_r,\\ddot q_r)`.

        Columns multiply :math:`(a_1, \\dots, a_5[, f_{v1}, f_{v2}])`:

        .. math::

            Y = \\begin{pmatrix}
              \\ddot q_{r1} & c_2(2\\ddot q_{r1} + \\ddot q_{r2})
                - s_2(\\dot q_2\\dot q_{r1} + (\\dot q_1+\\dot q_2)\\dot q_{r2})
              & \\ddot q_{r2} & c_1 & c_{12} \\\\
              0 & c_2\\ddot q_{r1} + s_2\\dot q_1\\dot q_{r1} & \\ddot q_{r1}+\\ddot q_{r2}
              & 0 & c_{12}\\end{pmatrix}.
        """
        q, dq = self._q(q), self._q(dq, "dq")
        dqr, ddqr = self._q(dq_r, "dq_r"), self._q(ddq_r, "ddq_r")
        shape = np.broadcast_shapes(q.shape, dq.shape, dqr.shape, ddqr.shape)[:-1]
        c1, c12 = np.cos(q[..., 0]), np.cos(q[..., 0] + q[..., 1])
        c2, s2 = np.cos(q[..., 1]), np.sin(q[..., 1])
        d1, d2 = dq[..., 0], dq[..., 1]
        r1, r2 = dqr[..., 0], dqr[..., 1]
        a1, a2 = ddqr[..., 0], ddqr[..., 1]
        Y = np.zeros(shape + (2, 7 if self.regress_friction else 5))
        Y[..., 0, 0] = a1
        Y[..., 0, 1] = c2 * (2 * a1 + a2) - s2 * (d2 * r1 + (d1 + d2) * r2)
        Y[..., 0, 2] = a2
        Y[..., 0, 3] = c1
        Y[..., 0, 4] = Y[..., 1, 4] = c12
        Y[..., 1, 1] = c2 * a1 + s2 * d1 * r1
        Y[..., 1, 2] = a1 + a2
        if self.regress_friction:
            Y[..., 0, 5] = r1
            Y[..., 1, 6] = r2
        return Y

    def friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(self.fv) * self._q(dq, "dq")

    # -- kinematics ----------------------------------------------------------------
    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        """:math:`p(q) = (l_1 c_1 + l_2 c_{12},\\ l_1 s_1 + l_2 s_{12})`."""
        q = self._q(q)
        (l1, l2), q1, q12 = self.l, q[..., 0], q[..., 0] + q[..., 1]
        p = np.empty(q.shape)
        p[..., 0] = l1 * np.cos(q1) + l2 * np.cos(q12)
        p[..., 1] = l1 * np.sin(q1) + l2 * np.sin(q12)
        return p

    def link_points(self, q: ArrayLike) -> NDArray[np.float64]:
        """Base, elbow and tip positions, shape ``(..., 3, 2)`` (for drawing the arm)."""
        q = self._q(q)
        l1 = self.l[0]
        elbow = np.stack([l1 * np.cos(q[..., 0]), l1 * np.sin(q[..., 0])], -1)
        return np.stack([np.zeros_like(elbow), elbow, self.forward_kinematics(q)], -2)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        (l1, l2), q1, q12 = self.l, q[..., 0], q[..., 0] + q[..., 1]
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
        J = np.empty(q.shape + (2,))
        J[..., 0, 0] = -(l1 * s1 + l2 * s12)
        J[..., 0, 1] = -l2 * s12
        J[..., 1, 0] = l1 * c1 + l2 * c12
        J[..., 1, 1] = l2 * c12
        return J

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        q, dq = self._q(q), self._q(dq, "dq")
        (l1, l2), q1, q12 = self.l, q[..., 0], q[..., 0] + q[..., 1]
        w1, w12 = dq[..., 0], dq[..., 0] + dq[..., 1]
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
        Jd = np.empty(np.broadcast_shapes(q1.shape, w1.shape) + (2, 2))
        Jd[..., 0, 0] = -(l1 * c1 * w1 + l2 * c12 * w12)
        Jd[..., 0, 1] = -(l2 * c12 * w12)
        Jd[..., 1, 0] = -(l1 * s1 * w1 + l2 * s12 * w12)
        Jd[..., 1, 1] = -(l2 * s12 * w12)
        return Jd

    # -- compiled form ---------------------------------------------------------------
    def kernel(self) -> ModelKernel:
        """The compiled form (:class:`~roboctrl.kernel.ModelKernel`), with the parameter
        vector ``p = (a1, a2, a3, a4, a5, fv1, fv2, l1, l2)``.

        >>> import numpy as np
        >>> k = Planar2R().kernel()
        >>> g = np.empty(2)
        >>> k.gravity(np.zeros(2), k.p, g)
        >>> g
        array([19.62 ,  4.905])
        """
        a = self.coefficients
        p = np.array([a["a1"], a["a2"], a["a3"], a["a4"], a["a5"], *self.fv, *self.l])
        return dataclasses.replace(_compiled(self.regress_friction), p=p)


# ---------------------------------------------------------------------------------------
# Kernels: the same formulas on one state, scalar, writing into ``out`` (numba-compiled by
# :func:`_compiled`; see :mod:`roboctrl.kernel`). p = (a1 … a5, fv1, fv2, l1, l2).
# ---------------------------------------------------------------------------------------
def k_inertia(q: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    c2 = math.cos(q[1])
    out[0, 0] = p[0] + 2.0 * p[1] * c2
    out[0, 1] = p[2] + p[1] * c2
    out[1, 0] = out[0, 1]
    out[1, 1] = p[2]


def k_coriolis_matrix(
    q: NDArray[np.float64], dq: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    h = p[1] * math.sin(q[1])
    out[0, 0] = -h * dq[1]
    out[0, 1] = -h * (dq[0] + dq[1])
    out[1, 0] = h * dq[0]
    out[1, 1] = 0.0


def k_gravity(q: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    c12 = math.cos(q[0] + q[1])
    out[0] = p[3] * math.cos(q[0]) + p[4] * c12
    out[1] = p[4] * c12


def k_friction(dq: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    out[0] = p[5] * dq[0]
    out[1] = p[6] * dq[1]


def k_regressor(
    q: NDArray[np.float64], dq: NDArray[np.float64], dqr: NDArray[np.float64], ddqr: NDArray[np.float64],
    p: NDArray[np.float64], out: NDArray[np.float64],
) -> None:
    """Columns multiply (a1 … a5[, fv1, fv2]); 7 columns when ``out`` has them."""
    c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    d1, d2, r1, r2, a1, a2 = dq[0], dq[1], dqr[0], dqr[1], ddqr[0], ddqr[1]
    out[0, 0] = a1
    out[0, 1] = c2 * (2 * a1 + a2) - s2 * (d2 * r1 + (d1 + d2) * r2)
    out[0, 2] = a2
    out[0, 3] = c1
    out[0, 4] = c12
    out[1, 0] = 0.0
    out[1, 1] = c2 * a1 + s2 * d1 * r1
    out[1, 2] = a1 + a2
    out[1, 3] = 0.0
    out[1, 4] = c12
    if out.shape[1] == 7:
        out[0, 5] = r1
        out[0, 6] = 0.0
        out[1, 5] = 0.0
        out[1, 6] = r2


def accel(
    tau1: float, tau2: float, v1: float, v2: float, c1: float, c2: float, s2: float, c12: float, a1: float,
    a2: float, a3: float, a4: float, a5: float, f1: float, f2: float,
) -> tuple[float, float]:
    """:math:`\\ddot q = M^{-1}(\\tau - S\\dot q - g - F_v\\dot q)` of the 2R, scalar, with
    the 2×2 inverse in closed form (``a1 … a5, f1, f2`` = a1 … a5, fv1, fv2; ``c1, c2, s2,
    c12`` the cosines and sine of the state). The one body of the 2R forward dynamics of
    every compiled loop, the SIMD lane loop included."""
    m11 = a1 + 2.0 * a2 * c2
    m12 = a3 + a2 * c2
    m22 = a3
    h = a2 * s2
    r0 = tau1 - (-h * (2.0 * v1 + v2) * v2) - (a4 * c1 + a5 * c12) - f1 * v1
    r1 = tau2 - h * v1 * v1 - a5 * c12 - f2 * v2
    det = m11 * m22 - m12 * m12
    return (m22 * r0 - m12 * r1) / det, (m11 * r1 - m12 * r0) / det


def k_forward_kinematics(q: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    q12 = q[0] + q[1]
    out[0] = p[7] * math.cos(q[0]) + p[8] * math.cos(q12)
    out[1] = p[7] * math.sin(q[0]) + p[8] * math.sin(q12)


def k_jacobian(q: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    q12 = q[0] + q[1]
    s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q12), math.cos(q12)
    out[0, 0] = -(p[7] * s1 + p[8] * s12)
    out[0, 1] = -p[8] * s12
    out[1, 0] = p[7] * c1 + p[8] * c12
    out[1, 1] = p[8] * c12


def k_jacobian_dot(
    q: NDArray[np.float64], dq: NDArray[np.float64], p: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    q12 = q[0] + q[1]
    w1, w12 = dq[0], dq[0] + dq[1]
    s1, c1, s12, c12 = math.sin(q[0]), math.cos(q[0]), math.sin(q12), math.cos(q12)
    out[0, 0] = -(p[7] * c1 * w1 + p[8] * c12 * w12)
    out[0, 1] = -(p[8] * c12 * w12)
    out[1, 0] = -(p[7] * s1 * w1 + p[8] * s12 * w12)
    out[1, 1] = -(p[8] * s12 * w12)


@functools.cache
def _compiled(regress_friction: bool):
    """The jitted kernels (numba is imported here, on first use, not with the model)."""
    from ..kernel import ModelKernel, jit, kernel_key

    fns = {name: jit(globals()["k_" + name]) for name in (
        "inertia", "coriolis_matrix", "gravity", "friction", "regressor",
        "forward_kinematics", "jacobian", "jacobian_dot")}
    accel_ = jit(accel)

    def forward_dynamics(q, dq, tau, p, out, w, share):
        """The forward dynamics through :func:`accel`; with ``share``, from the
        :math:`M` (``w[0:4]``) and :math:`S\\dot q + g` (``w[4:6]``) a law on this model
        left at this state, by the same closed-form 2×2 inverse (no trigonometry)."""
        if share:
            m11, m12, m22 = w[0], w[1], w[3]
            r0 = tau[0] - w[4] - p[5] * dq[0]
            r1 = tau[1] - w[5] - p[6] * dq[1]
            det = m11 * m22 - m12 * m12
            out[0] = (m22 * r0 - m12 * r1) / det
            out[1] = (m11 * r1 - m12 * r0) / det
            return
        c1, c12 = math.cos(q[0]), math.cos(q[0] + q[1])
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        out[0], out[1] = accel_(tau[0], tau[1], dq[0], dq[1], c1, c2, s2, c12,
                                p[0], p[1], p[2], p[3], p[4], p[5], p[6])

    return ModelKernel(n=2, p=np.zeros(9), key=kernel_key(_compiled, regress_friction),
                       regressor_columns=7 if regress_friction else 5, task_dim=2, lane=True,
                       reuses_dynamics=True,
                       forward_dynamics=jit(forward_dynamics, cache=False), **fns)
