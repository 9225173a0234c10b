"""Cartesian references :math:`p_d(t)` and the path-aligned task frame (formulary §13).

Every reference here has ``space = "task"`` and returns, from
``derivatives(t, order)`` with ``order ≤ 3``, the list
:math:`(p_d, \\dot p_d, \\ddot p_d, \\dddot p_d)` (each of shape ``t.shape + (m,)``).

- :class:`Segment`: a straight segment with a polynomial (cubic / quintic / septic)
  rest-to-rest time scaling.
- :class:`Ellipse` (and :func:`Circle`): a planar ellipse traversed with a phase
  :math:`\\varphi(t)` of constant angular speed, or smoothly ramped between two speeds.
- :func:`path_frame`: the tangent/normal frame :math:`R(\\theta_t) = [\\hat t\\ \\hat n]`
  with :math:`\\theta_t = \\operatorname{atan2}(\\dot y_d, \\dot x_d)` and its first two
  time derivatives (corrections §13).
- :func:`task_frame_errors`: :math:`e_t = R^T e` and :math:`\\dot e_t = R^T\\dot e + \\dot R^T e`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_positive, as_vector, check_finite
from ..errors import DimensionError, ParameterError
from .base import Reference, as_time, check_order
from .joint import Polynomial

if TYPE_CHECKING:
    from ..kernel import ReferenceKernel

__all__ = [
    "CartesianReference",
    "Segment",
    "Ellipse",
    "Circle",
    "PathFrame",
    "path_frame",
    "frame_from_derivatives",
    "rotation",
    "task_frame_errors",
]

_E = np.array([[0.0, -1.0], [1.0, 0.0]])  # dR/dθ = R E


def rotation(theta: ArrayLike) -> NDArray[np.float64]:
    """The planar rotation, shape ``theta.shape + (2, 2)``.

    .. math:: R(\\theta) = \\begin{pmatrix}\\cos\\theta & -\\sin\\theta\\\\
              \\sin\\theta & \\cos\\theta\\end{pmatrix}
    """
    theta = np.asarray(theta, float)
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


@dataclass(frozen=True)
class PathFrame:
    """The tangent/normal frame along a planar path and its derivatives.

    Attributes
    ----------
    theta, dtheta, ddtheta : array, shape ``t.shape``
        :math:`\\theta_t`, :math:`\\dot\\theta_t`, :math:`\\ddot\\theta_t` [rad, rad/s, rad/s²].
    R, dR, ddR : array, shape ``t.shape + (2, 2)``
        :math:`R = [\\hat t\\ \\hat n]`, :math:`\\dot R = \\dot\\theta_t R E`,
        :math:`\\ddot R = \\ddot\\theta_t R E - \\dot\\theta_t^2 R`, with
        :math:`E = \\begin{pmatrix}0&-1\\\\1&0\\end{pmatrix}`.
    """

    theta: np.ndarray
    dtheta: np.ndarray
    ddtheta: np.ndarray
    R: np.ndarray
    dR: np.ndarray
    ddR: np.ndarray


def _frame_from_angle(theta, dtheta, ddtheta) -> PathFrame:
    R = rotation(theta)
    RE = R @ _E
    dR = dtheta[..., None, None] * RE
    ddR = ddtheta[..., None, None] * RE - (dtheta**2)[..., None, None] * R
    return PathFrame(theta, dtheta, ddtheta, R, dR, ddR)


def path_frame(reference: Reference, t: ArrayLike, *, speed_tol: float = 1e-9) -> PathFrame:
    """The path-aligned frame :math:`R(\\theta_t) = [\\hat t\\ \\hat n]` of a planar reference.

    .. math::

        \\theta_t = \\operatorname{atan2}(\\dot y_d, \\dot x_d),\\qquad
        \\dot\\theta_t = \\frac{\\dot x_d\\ddot y_d - \\dot y_d\\ddot x_d}{\\|\\dot p_d\\|^2},

        \\ddot\\theta_t = \\frac{\\dot x_d\\dddot y_d - \\dot y_d\\dddot x_d}{\\|\\dot p_d\\|^2}
          - 2\\dot\\theta_t\\,\\frac{\\dot x_d\\ddot x_d + \\dot y_d\\ddot y_d}{\\|\\dot p_d\\|^2}

    (corrections §13; the formulary calls :math:`\\theta_t` α). It needs
    :math:`p_d \\in C^3` and :math:`\\dot p_d \\neq 0`: where
    :math:`\\|\\dot p_d\\| \\le` ``speed_tol`` the frame is undefined and a
    :class:`~roboctrl.errors.ParameterError` names the first such time. A reference may
    provide its own ``path_frame(t)`` (a :class:`Segment` does: its direction is fixed).

    >>> fr = path_frame(Circle(center=[0.0, 0.0], radius=1.0, omega=2.0), 0.0)
    >>> float(fr.theta), float(fr.dtheta), abs(float(fr.ddtheta))
    (1.5707963267948966, 2.0, 0.0)
    """
    own = getattr(reference, "path_frame", None)
    if callable(own):
        return own(t)
    if getattr(reference, "n", 2) != 2:
        raise DimensionError(
            f"reference: the path frame needs a planar (2-D) reference, got dimension {reference.n}"
        )
    t = as_time(t)
    _, v, a, j = reference.derivatives(t, 3)
    return frame_from_derivatives(t, v, a, j, speed_tol=speed_tol)


def frame_from_derivatives(
    t: ArrayLike, v: ArrayLike, a: ArrayLike, j: ArrayLike, *, speed_tol: float = 1e-9
) -> PathFrame:
    """:func:`path_frame` from :math:`\\dot p_d, \\ddot p_d, \\dddot p_d` already evaluated at ``t``."""
    v2 = np.sum(v**2, axis=-1)
    bad = v2 <= speed_tol**2
    if np.any(bad):
        tb = float(np.atleast_1d(t)[np.argmax(np.atleast_1d(bad))])
        raise ParameterError(
            f"reference: the path frame θ_t = atan2(ẏ_d, ẋ_d) is undefined where ṗ_d = 0; "
            f"got ‖ṗ_d‖ ≤ speed_tol = {speed_tol:g} at t = {tb:.6g} s"
        )
    vx, vy, ax, ay, jx, jy = v[..., 0], v[..., 1], a[..., 0], a[..., 1], j[..., 0], j[..., 1]
    theta = np.arctan2(vy, vx)
    dtheta = (vx * ay - vy * ax) / v2
    ddtheta = (vx * jy - vy * jx) / v2 - 2.0 * dtheta * (vx * ax + vy * ay) / v2
    return _frame_from_angle(theta, dtheta, ddtheta)


def task_frame_errors(
    frame: PathFrame, e: ArrayLike, de: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Errors in the path frame: :math:`e_t = R^T e`, :math:`\\dot e_t = R^T\\dot e + \\dot R^T e`.

    ``e``, ``de`` of shape ``(T, *batch, 2)`` with a frame evaluated at the ``T`` times (or
    shape ``(..., 2)`` with a frame at one time). Component 0 is tangential, 1 normal.
    """
    e, de = as_vector("e", e, 2), as_vector("de", de, 2)
    if e.shape != de.shape:
        raise DimensionError(f"de: expected the shape of e {e.shape}, got shape {de.shape}")
    if e.shape[: np.ndim(frame.theta)] != np.shape(frame.theta):
        raise DimensionError(f"e: expected leading axes {np.shape(frame.theta)} (the times of the "
                             f"frame), got shape {e.shape}")
    extra = e.ndim - 1 - np.ndim(frame.theta)
    pad = (slice(None),) * np.ndim(frame.theta) + (None,) * extra
    Rt = np.swapaxes(frame.R, -1, -2)[pad]
    dRt = np.swapaxes(frame.dR, -1, -2)[pad]
    e_t = np.matmul(Rt, e[..., None])[..., 0]
    de_t = np.matmul(Rt, de[..., None])[..., 0] + np.matmul(dRt, e[..., None])[..., 0]
    return e_t, de_t


class CartesianReference(Reference):
    """Base of task-space references (``space = "task"``), defined up to the jerk."""

    space = "task"
    max_order = 3

    def _order(self, order: int) -> int:
        return check_order(order, self.max_order)

    def path_frame(self, t: ArrayLike, *, speed_tol: float = 1e-9) -> PathFrame:
        """:func:`path_frame` of this reference."""
        return path_frame(_Plain(self), t, speed_tol=speed_tol)

    def speed_may_vanish(self) -> str:
        """Why :math:`\\|\\dot p_d\\|` may vanish at some time, or ``""`` when it never does
        (there the path frame is undefined; the compiled task-frame law needs it defined
        at every time)."""
        return f"the speed of {type(self).__name__} is not known to stay away from zero"


class _Plain:
    """A view of a reference without its own ``path_frame`` (to reach the generic formula)."""

    def __init__(self, ref):
        self.n, self.derivatives = ref.n, ref.derivatives


class Segment(Polynomial):
    """A straight segment :math:`p_d = p_0 + (p_f - p_0)\\,s(\\tau)`, :math:`\\tau = (t-t_0)/T`.

    ``degree`` 3, 5 or 7 picks the cubic, quintic or septic rest-to-rest timing law of
    :class:`~roboctrl.trajectory.Polynomial`. The tangent of a segment is fixed, so its
    :meth:`path_frame` is the constant frame of the direction :math:`p_f - p_0` (the limit
    of the generic formula, defined even at rest).

    >>> seg = Segment([0.0, 0.0], [1.0, 1.0], T=2.0)
    >>> seg.derivatives(1.0, 1)[1]
    array([0.9375, 0.9375])
    >>> float(seg.path_frame(0.0).theta)
    0.7853981633974483
    """

    space = "task"

    def __init__(self, p0: ArrayLike, pf: ArrayLike, T: float, t0: float = 0.0, degree: int = 5) -> None:
        super().__init__(p0, pf, T, t0=t0, degree=degree)
        if np.allclose(self.qf, self.q0, rtol=0.0, atol=0.0):
            raise ParameterError(f"pf: expected a point different from p0 = {self.q0.tolist()}")

    @property
    def p0(self) -> NDArray[np.float64]:
        return self.q0

    @property
    def pf(self) -> NDArray[np.float64]:
        return self.qf

    def derivatives(self, t: ArrayLike, order: int) -> list[NDArray[np.float64]]:
        return super().derivatives(as_time(t), check_order(order, 3))

    def path_frame(self, t: ArrayLike, *, speed_tol: float = 1e-9) -> PathFrame:
        if self.n != 2:
            raise DimensionError(
                f"reference: the path frame needs a planar (2-D) segment, got dimension {self.n}"
            )
        t = as_time(t)
        d = self.qf - self.q0
        theta = np.full(t.shape, np.arctan2(d[1], d[0]))
        zero = np.zeros(t.shape)
        return _frame_from_angle(theta, zero, zero)

    def __repr__(self) -> str:
        return (f"Segment(p0={self.q0.tolist()}, pf={self.qf.tolist()}, T={self.T}, "
                f"t0={self.t0}, degree={self.degree})")

    def kernel(self) -> ReferenceKernel:
        """The compiled form: :meth:`Polynomial.kernel` (up to the jerk) and, for a planar
        segment, the parameter ``frame_angle``: the fixed angle
        :math:`\\operatorname{atan2}(\\Delta y, \\Delta x)` of its :meth:`path_frame`, which
        the compiled task-frame law reads."""
        from ..kernel import Params

        rk = super().kernel()
        if self.n != 2:
            return rk
        d = self.qf - self.q0
        return dataclasses.replace(rk, params=rk.params + Params.of(
            frame_angle=(np.arctan2(d[1], d[0]), ())))


class Ellipse(CartesianReference):
    """A planar ellipse :math:`p_d = c + R(\\psi)\\,(a\\cos\\varphi,\\ b\\sin\\varphi)`.

    The phase :math:`\\varphi(t)` has angular speed ``omega`` (constant); with
    ``omega_final`` and ``ramp_time`` it moves smoothly from ``omega`` at :math:`t \\le 0`
    to ``omega_final`` at :math:`t \\ge` ``ramp_time`` with the quintic blend
    :math:`\\dot\\varphi = \\omega_0 + (\\omega_1 - \\omega_0)(10\\tau^3 - 15\\tau^4 + 6\\tau^5)`,
    so :math:`p_d \\in C^3`. Derivatives by the chain rule
    (:math:`\\tfrac{d^3}{dt^3}\\cos\\varphi = \\dot\\varphi^3\\sin\\varphi
    - 3\\dot\\varphi\\ddot\\varphi\\cos\\varphi - \\dddot\\varphi\\sin\\varphi`, …).

    Parameters
    ----------
    center : (2,)
        Centre :math:`c` [m].
    a, b : float
        Semi-axes [m], positive.
    omega : float
        Angular speed of the phase [rad/s] (negative: clockwise).
    phase : float
        :math:`\\varphi(0)` [rad].
    tilt : float
        Orientation :math:`\\psi` of the ``a`` axis [rad].
    omega_final, ramp_time : float, optional
        Final angular speed and the duration of the ramp.

    >>> r = Ellipse(center=[1.0, 0.0], a=0.5, b=0.25, omega=1.0)
    >>> r.evaluate(0.0)[0]
    array([1.5, 0. ])
    """

    def __init__(
        self, center: ArrayLike, a: float, b: float, omega: float, phase: float = 0.0,
        tilt: float = 0.0, *, omega_final: float | None = None, ramp_time: float | None = None,
    ) -> None:
        c = check_finite("center", as_array("center", center))
        if c.shape != (2,):
            raise DimensionError(f"center: expected shape (2,), got shape {c.shape}")
        c.setflags(write=False)
        self.center, self.n = c, 2
        self.a = float(as_positive("a", a, shape=()))
        self.b = float(as_positive("b", b, shape=()))
        self.omega = _scalar("omega", omega)
        self.phase = _scalar("phase", phase)
        self.tilt = _scalar("tilt", tilt)
        if (omega_final is None) != (ramp_time is None):
            raise ParameterError(
                "omega_final, ramp_time: expected both (a ramped speed) or neither, got "
                f"omega_final={omega_final!r}, ramp_time={ramp_time!r}"
            )
        self.omega_final = (self.omega if omega_final is None
                            else _scalar("omega_final", omega_final))
        self.ramp_time = (None if ramp_time is None
                          else float(as_positive("ramp_time", ramp_time, shape=())))
        self._R = rotation(self.tilt)

    def phase_derivatives(self, t: ArrayLike) -> tuple[NDArray[np.float64], ...]:
        """:math:`(\\varphi, \\dot\\varphi, \\ddot\\varphi, \\dddot\\varphi)` at times ``t``."""
        t = as_time(t)
        w0, w1, Tr = self.omega, self.omega_final, self.ramp_time
        if Tr is None:
            z = np.zeros(t.shape)
            return self.phase + w0 * t, np.full(t.shape, w0), z, z.copy()
        tau = np.clip(t / Tr, 0.0, 1.0)
        inside = ((t > 0.0) & (t < Tr)).astype(float)
        dw = w1 - w0
        S = 2.5 * tau**4 - 3.0 * tau**5 + tau**6  # ∫ s, s = 10τ³ − 15τ⁴ + 6τ⁵
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) * inside
        dds = (60 * tau - 180 * tau**2 + 120 * tau**3) * inside
        after = np.maximum(t - Tr, 0.0)
        phi = self.phase + w0 * t + dw * (Tr * S + after)
        return phi, w0 + dw * s, dw * ds / Tr, dw * dds / Tr**2

    def derivatives(self, t: ArrayLike, order: int) -> list[NDArray[np.float64]]:
        order = self._order(order)
        t = as_time(t)
        f, f1, f2, f3 = self.phase_derivatives(t)
        c, s = np.cos(f), np.sin(f)
        cs = [
            (c, s),
            (-s * f1, c * f1),
            (-c * f1**2 - s * f2, -s * f1**2 + c * f2),
            (s * f1**3 - 3 * c * f1 * f2 - s * f3, -c * f1**3 - 3 * s * f1 * f2 + c * f3),
        ]
        out = []
        for k in range(order + 1):
            local = np.stack([self.a * cs[k][0], self.b * cs[k][1]], -1)
            p = np.einsum("ij,...j->...i", self._R, local)
            out.append(p + self.center if k == 0 else p)
        return out

    def speed_may_vanish(self) -> str:
        """``""`` when the phase speed keeps its sign (:math:`\\omega\\,\\omega_{final} > 0`:
        the quintic blend is monotone, so :math:`\\|\\dot p_d\\| \\ge \\min(a, b)\\,
        |\\dot\\varphi| > 0`), else the reason."""
        return "" if self.omega * self.omega_final > 0 else "the ellipse's phase speed may vanish"

    def kernel(self) -> ReferenceKernel:
        """The compiled form, up to the jerk (order 3): parameters ``center`` (2,), ``a``,
        ``b``, ``omega``, ``phase``, ``rotation`` (2, 2) :math:`R(\\psi)`, ``omega_final``
        and ``ramp_time`` (0: a constant speed)."""
        from ..kernel import Params, ReferenceKernel

        params = Params.of(center=(self.center, (2,)), a=(self.a, ()), b=(self.b, ()),
                           omega=(self.omega, ()), phase=(self.phase, ()),
                           rotation=(rotation(self.tilt), (2, 2)),
                           omega_final=(self.omega_final, ()),
                           ramp_time=(0.0 if self.ramp_time is None else self.ramp_time, ()))
        fn, key = _compiled_ellipse()
        return ReferenceKernel(n=2, fn=fn, key=key, params=params, order=3)

    def __repr__(self) -> str:
        ramp = (f", omega_final={self.omega_final}, ramp_time={self.ramp_time}"
                if self.ramp_time is not None else "")
        return (f"Ellipse(center={self.center.tolist()}, a={self.a}, b={self.b}, "
                f"omega={self.omega}, phase={self.phase}, tilt={self.tilt}{ramp})")


def Circle(
    center: ArrayLike, radius: float, omega: float, phase: float = 0.0, *, omega_final: float | None = None,
    ramp_time: float | None = None,
) -> Ellipse:
    """A circle of the given ``radius``: an :class:`Ellipse` with equal semi-axes.

    >>> Circle([0.0, 0.0], 2.0, omega=0.5).evaluate(0.0)[1]
    array([0., 1.])
    """
    return Ellipse(center, radius, radius, omega, phase, omega_final=omega_final,
                   ramp_time=ramp_time)


def _scalar(name, x) -> float:
    a = check_finite(name, as_array(name, x))
    if a.shape != ():
        raise DimensionError(f"{name}: expected a scalar, got shape {a.shape}")
    return float(a)


# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel): fn(t, P, out) writes p_d, ṗ_d, p̈_d, p⃛_d into out
# ---------------------------------------------------------------------------------------
def k_ellipse(t: float, P: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """:meth:`Ellipse.derivatives` of orders 0 … 3 at one time (the parameters of
    :meth:`Ellipse.kernel`: c 0:2, a 2, b 3, ω 4, φ(0) 5, R 6:10, ω_final 10, ramp 11)."""
    # math.pow for the powers above 2, as numpy takes them: bit-for-bit the numpy method
    w0, Tr = P[4], P[11]
    if Tr > 0.0:
        tau = min(max(t / Tr, 0.0), 1.0)
        inside = 1.0 if (t > 0.0 and t < Tr) else 0.0
        dw = P[10] - w0
        S = 2.5 * math.pow(tau, 4.0) - 3.0 * math.pow(tau, 5.0) + math.pow(tau, 6.0)
        s = 10 * math.pow(tau, 3.0) - 15 * math.pow(tau, 4.0) + 6 * math.pow(tau, 5.0)
        ds = (30 * tau**2 - 60 * math.pow(tau, 3.0) + 30 * math.pow(tau, 4.0)) * inside
        dds = (60 * tau - 180 * tau**2 + 120 * math.pow(tau, 3.0)) * inside
        f = P[5] + w0 * t + dw * (Tr * S + max(t - Tr, 0.0))
        f1, f2, f3 = w0 + dw * s, dw * ds / Tr, dw * dds / Tr**2
    else:
        f, f1, f2, f3 = P[5] + w0 * t, w0, 0.0, 0.0
    c, s = math.cos(f), math.sin(f)
    a, b = P[2], P[3]
    for k in range(4):
        # cos φ, sin φ and their derivatives (chain rule), scaled by the semi-axes, then R
        if k == 0:
            x, y = c, s
        elif k == 1:
            x, y = -s * f1, c * f1
        elif k == 2:
            x, y = -c * f1**2 - s * f2, -s * f1**2 + c * f2
        else:
            x = s * math.pow(f1, 3.0) - 3 * c * f1 * f2 - s * f3
            y = -c * math.pow(f1, 3.0) - 3 * s * f1 * f2 + c * f3
        x, y = a * x, b * y
        out[2 * k] = P[6] * x + P[7] * y
        out[2 * k + 1] = P[8] * x + P[9] * y
    out[0] += P[0]
    out[1] += P[1]


def _compiled_ellipse():
    """``(fn, key)`` of :func:`k_ellipse`, jitted on first use."""
    from ..kernel import jit, kernel_key, memo

    key = kernel_key(_compiled_ellipse)
    return memo(key, lambda: jit(k_ellipse)), key
