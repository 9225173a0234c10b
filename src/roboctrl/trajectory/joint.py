"""Joint-space references: set-points, rest-to-rest polynomials, sinusoids, waypoints."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_positive, check_finite
from ..errors import DimensionError, ParameterError
from .base import Reference, check_order

#: durations of a rest-to-rest polynomial whose powers T**k (derivatives up to order 9)
#: are finite and non-zero
T_RANGE = (1e-30, 1e30)

if TYPE_CHECKING:
    from ..kernel import ReferenceKernel

__all__ = ["Constant", "Cubic", "Quintic", "Polynomial", "Sinusoid", "Waypoints", "as_reference",
           "as_setpoint", "is_constant"]


def _vec(name, x, n=None) -> NDArray[np.float64]:
    a = check_finite(name, as_array(name, x))
    if a.ndim == 0:
        a = a[None] if n is None else np.full(n, float(a))
    if a.ndim != 1 or (n is not None and a.shape[0] != n):
        want = f"({n},)" if n is not None else "(n,)"
        raise DimensionError(f"{name}: expected shape {want}, got shape {a.shape}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _frozen(a) -> NDArray[np.float64]:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _horner(c, x: float) -> float:
    """:math:`\\sum_k c_k x^k` at a float by Horner's rule, the operations of
    ``numpy.polynomial.polynomial.polyval``."""
    acc = c[-1] + x * 0.0
    for ck in c[-2::-1]:
        acc = ck + acc * x
    return acc


class _JointReference(Reference):
    """A built-in joint reference: at one finite scalar time (a simulation's), evaluated
    without the array checks of :func:`~roboctrl.trajectory.base.as_time`, which it passes
    by construction."""

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:math:`(q_d(t), \\dot q_d(t), \\ddot q_d(t))`."""
        if isinstance(t, float) and math.isfinite(t):
            d = self.derivatives(np.float64(t), 2)
            return d[0], d[1], d[2]
        return super().evaluate(t)


class Constant(_JointReference):
    """A set-point :math:`q_d` held forever (regulation, formulary section 8).

    >>> Constant([1.0, 2.0]).evaluate(0.5)[0]
    array([1., 2.])
    """

    def __init__(self, q_d: ArrayLike) -> None:
        self.q_d = _vec("q_d", q_d)
        self.n = self.q_d.shape[0]

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        q = self.q_d.copy() if t.ndim == 0 else np.broadcast_to(self.q_d, t.shape + (self.n,)).copy()
        return [q] + [np.zeros_like(q) for _ in range(order)]

    def __repr__(self) -> str:
        return f"Constant(q_d={self.q_d.tolist()})"

    def kernel(self) -> ReferenceKernel:
        """The compiled form: parameters ``q_d`` (n,), every derivative zero."""
        from ..kernel import Params, ReferenceKernel

        n = self.n
        return ReferenceKernel(n=n, fn=_ref_kernel(_constant_factory, n), params=Params.of(
            q_d=(self.q_d, (n,))), key=_kernel_key(_constant_factory, n), order=3)


class Polynomial(_JointReference):
    """Rest-to-rest motion :math:`q_d = q_0 + (q_f - q_0)\\,s(\\tau)`, :math:`\\tau = (t - t_0)/T`.

    ``s`` is the normalised timing law of the given ``degree``: 3 (cubic,
    :math:`3\\tau^2 - 2\\tau^3`, zero boundary velocity), 5 (quintic,
    :math:`10\\tau^3 - 15\\tau^4 + 6\\tau^5`, zero boundary velocity and acceleration), 7
    (:math:`35\\tau^4 - 84\\tau^5 + 70\\tau^6 - 20\\tau^7`, also zero boundary jerk) or 9
    (:math:`126\\tau^5 - 420\\tau^6 + 540\\tau^7 - 315\\tau^8 + 70\\tau^9`, also zero
    boundary snap). The reference holds :math:`q_0` before :math:`t_0` and
    :math:`q_f` after :math:`t_0 + T`.
    """

    _COEFFS = {  # s(τ) = Σ c_k τ^k
        3: [0, 0, 3, -2],
        5: [0, 0, 0, 10, -15, 6],
        7: [0, 0, 0, 0, 35, -84, 70, -20],
        9: [0, 0, 0, 0, 0, 126, -420, 540, -315, 70],
    }

    def __init__(self, q0: ArrayLike, qf: ArrayLike, T: float, t0: float = 0.0, degree: int = 5) -> None:
        self.q0 = _vec("q0", q0)
        self.qf = _vec("qf", qf, self.q0.shape[0])
        self.T = float(as_positive("T", T, shape=()))
        if not T_RANGE[0] <= self.T <= T_RANGE[1]:  # T**k of the derivatives stays finite
            raise ParameterError(f"T: expected a duration between {T_RANGE[0]:g} and "
                                 f"{T_RANGE[1]:g} s, got {self.T:.3g}")
        t0 = check_finite("t0", as_array("t0", t0))
        if t0.shape != ():
            raise DimensionError(f"t0: expected a scalar start time, got shape {t0.shape}")
        self.t0 = float(t0)
        if degree not in self._COEFFS:
            raise ParameterError(f"degree: expected one of {sorted(self._COEFFS)}, got {degree!r}")
        self.degree = degree
        self.n = self.q0.shape[0]
        c = np.polynomial.Polynomial(self._COEFFS[degree])
        self._s = [c.deriv(k) for k in range(degree + 1)]  # s^(k) = 0 for k > degree
        self._coef = [tuple(sk.coef.tolist()) for sk in self._s]
        self._delta = _frozen(self.qf - self.q0)

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        one = t.ndim == 0  # one time: s and its derivatives on floats, the same operations
        if one:
            t = float(t)
            tau = min(max((t - self.t0) / self.T, 0.0), 1.0)
            inside = float(self.t0 <= t <= self.t0 + self.T)
        else:
            tau = np.clip((t - self.t0) / self.T, 0.0, 1.0)
            inside = ((t >= self.t0) & (t <= self.t0 + self.T)).astype(float)
        dq = self._delta
        out = []
        for k in range(order + 1):
            if k >= len(self._s):
                sk = 0.0 if one else np.zeros(np.shape(tau))
            else:
                sk = (_horner(self._coef[k], tau) if one else self._s[k](tau)) / self.T**k
            if k > 0:
                sk = sk * inside
            out.append((self.q0 if k == 0 else 0.0) + (sk * dq if one else sk[..., None] * dq))
        return out

    def peaks(self) -> dict[str, NDArray[np.float64]]:
        """Peak |velocity|, |acceleration| and |jerk| per coordinate, in closed form.

        For the cubic: :math:`1.5\\,\\Delta/T`, :math:`6\\Delta/T^2`, :math:`12\\Delta/T^3`;
        for the quintic: :math:`1.875\\,\\Delta/T`, :math:`(10/\\sqrt3)\\Delta/T^2`,
        :math:`60\\Delta/T^3`; for the septic: :math:`2.1875\\,\\Delta/T`,
        :math:`7.5132\\,\\Delta/T^2`, :math:`52.5\\,\\Delta/T^3`; for degree 9:
        :math:`(315/128)\\Delta/T`, :math:`9.3720\\,\\Delta/T^2`, :math:`78.75\\,\\Delta/T^3`
        (maxima of :math:`|s^{(k)}|` on [0, 1], at the roots of :math:`s^{(k+1)}`).
        """
        d = np.abs(self.qf - self.q0)
        res = {}
        for k, name in ((1, "velocity"), (2, "acceleration"), (3, "jerk")):
            sk, crit = self._s[k], self._s[k].deriv().roots()
            cand = [0.0, 1.0] + [r.real for r in crit if abs(r.imag) < 1e-12 and 0 <= r.real <= 1]
            res[name] = max(abs(sk(c)) for c in cand) * d / self.T**k
        return res

    def __repr__(self) -> str:
        return (
            f"Polynomial(q0={self.q0.tolist()}, qf={self.qf.tolist()}, T={self.T}, "
            f"t0={self.t0}, degree={self.degree})"
        )

    def kernel(self) -> ReferenceKernel:
        """The compiled form, one kernel for every degree: parameters ``q0``, ``qf`` (n,),
        ``t0``, ``T_powers`` :math:`(T, T^2, T^3)` and ``s`` (4, 10), the coefficients of
        :math:`s, s', s'', s'''` (lowest first, padded with zeros), evaluated by Horner's
        rule as :meth:`derivatives` does."""
        from ..kernel import Params, ReferenceKernel

        n = self.n
        s = np.zeros((4, 10))
        for k in range(4):
            c = self._s[k].coef
            s[k, : len(c)] = c
        params = Params.of(q0=(self.q0, (n,)), qf=(self.qf, (n,)), t0=(self.t0, ()),
                           T_powers=([self.T**k for k in (1, 2, 3)], (3,)), s=(s, (4, 10)))
        return ReferenceKernel(n=n, fn=_ref_kernel(_polynomial_factory, n), params=params,
                               key=_kernel_key(_polynomial_factory, n), order=3)


def Cubic(q0: ArrayLike, qf: ArrayLike, T: float, t0: float = 0.0) -> Polynomial:
    """Rest-to-rest cubic: :math:`s(\\tau) = 3\\tau^2 - 2\\tau^3`."""
    return Polynomial(q0, qf, T, t0, degree=3)


def Quintic(q0: ArrayLike, qf: ArrayLike, T: float, t0: float = 0.0) -> Polynomial:
    """Rest-to-rest quintic (minimum jerk): :math:`s(\\tau) = 10\\tau^3 - 15\\tau^4 + 6\\tau^5`.

    >>> r = Quintic([0.0], [1.0], T=2.0)
    >>> float(r.evaluate(1.0)[0][0]), float(r.evaluate(1.0)[1][0])
    (0.5, 0.9375)
    """
    return Polynomial(q0, qf, T, t0, degree=5)


class Sinusoid(_JointReference):
    """Per joint :math:`q_{d,i} = o_i + A_i \\sin(\\omega_i t + \\varphi_i)`.

    >>> r = Sinusoid(offset=[0.0, 1.0], amplitude=0.5, omega=1.0)
    >>> r.evaluate(0.0)[1]
    array([0.5, 0.5])
    """

    def __init__(
        self, offset: ArrayLike, amplitude: ArrayLike, omega: ArrayLike, phase: ArrayLike = 0.0
    ) -> None:
        self.offset = _vec("offset", offset)
        self.n = n = self.offset.shape[0]
        self.amplitude = _vec("amplitude", amplitude, n)
        self.omega = _vec("omega", omega, n)
        self.phase = _vec("phase", phase, n)
        self._scale = [_frozen(self._factor(k)) for k in range(4)]
        w, phase = self.omega, self.phase
        common = np.all(w == w[0]) and np.all(phase == phase[0])
        self._common = (float(w[0]), float(phase[0])) if common else None

    def evaluate(self, t: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:math:`(q_d(t), \\dot q_d(t), \\ddot q_d(t))`; at one finite float time with one
        :math:`\\omega` and :math:`\\varphi` for all joints (a simulation's usual case), the
        series of :meth:`derivatives` at once, without its checks."""
        if self._common is not None and isinstance(t, float) and math.isfinite(t):
            s, c = self._sincos(t)  # the series of order 2, spelled out
            return self.offset + self.amplitude * s, self._scale[1] * c, self._scale[2] * s
        return super().evaluate(t)

    def _sincos(self, t: float) -> tuple[float, float]:
        """:math:`\\sin` and :math:`\\cos` of :math:`\\omega t + \\varphi` at one time, when
        every joint has the same :math:`\\omega` and :math:`\\varphi`."""
        w, phase = self._common
        arg = w * t + phase
        return math.sin(arg), math.cos(arg)

    def _series(self, s: float | NDArray[np.float64], c: float | NDArray[np.float64],
                order: int) -> list[NDArray[np.float64]]:
        """The derivatives 0 … ``order`` from the sines ``s`` and cosines ``c``:
        :math:`o + A\\sin`, then :math:`\\pm A\\omega^k` times the cosine (odd k) or sine."""
        out = [self.offset + self.amplitude * s]
        for k in range(1, order + 1):
            scale = self._scale[k] if k < 4 else self._factor(k)
            out.append(scale * (c if k % 2 else s))
        return out

    def _factor(self, k: int) -> NDArray[np.float64]:
        """:math:`A\\omega^k` with the sign of the k-th derivative (sin, cos, -sin, -cos)."""
        return self.amplitude * self.omega**k * (1.0, 1.0, -1.0, -1.0)[k % 4]

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        if t.ndim == 0 and self._common is not None:  # one argument: one sin, one cos
            s, c = self._sincos(float(t))
        else:
            arg = self.omega * t[..., None] + self.phase
            s, c = np.sin(arg), np.cos(arg)
        return self._series(s, c, order)

    def __repr__(self) -> str:
        return (
            f"Sinusoid(offset={self.offset.tolist()}, amplitude={self.amplitude.tolist()}, "
            f"omega={self.omega.tolist()}, phase={self.phase.tolist()})"
        )

    def kernel(self) -> ReferenceKernel:
        """The compiled form: parameters ``offset``, ``amplitude``, ``omega``, ``phase``."""
        from ..kernel import Params, ReferenceKernel

        n = self.n
        params = Params.of(offset=(self.offset, (n,)), amplitude=(self.amplitude, (n,)),
                           omega=(self.omega, (n,)), phase=(self.phase, (n,)))
        return ReferenceKernel(n=n, fn=_ref_kernel(_sinusoid_factory, n), params=params,
                               key=_kernel_key(_sinusoid_factory, n), order=3)


class Waypoints(_JointReference):
    """A smooth (C⁴ quintic B-spline) interpolation through waypoints, at rest at both ends.

    The spline (``scipy.interpolate.make_interp_spline``, degree 5, :math:`\\dot q = \\ddot
    q = 0` at both ends) holds :math:`q(t_0)` before the first time and :math:`q(t_{K-1})`
    after the last; two waypoints are the quintic rest-to-rest law
    (:class:`Polynomial`). Its compiled form (:meth:`kernel`) evaluates the same piecewise
    quintic from its Taylor coefficients at the segments' midpoints.

    Parameters
    ----------
    times : array, shape (K,)
        Strictly increasing times, K ≥ 2.
    points : array, shape (K, n)
        The joint positions to pass through.
    """

    def __init__(self, times: ArrayLike, points: ArrayLike) -> None:
        times = check_finite("times", as_array("times", times))
        pts = check_finite("points", as_array("points", points))
        if times.ndim != 1 or times.shape[0] < 2:
            raise DimensionError(f"times: expected shape (K,) with K ≥ 2, got shape {times.shape}")
        if pts.ndim == 1:
            pts = pts[:, None]
        if pts.shape[0] != times.shape[0]:
            raise DimensionError(
                f"points: expected shape ({times.shape[0]}, n) to match times, got {pts.shape}"
            )
        if np.any(np.diff(times) <= 0):
            raise ParameterError(f"times: expected strictly increasing values, got {times.tolist()}")
        self.times, self.points, self.n = times, pts, pts.shape[1]
        K = times.shape[0]
        if K == 2:  # a spline through two points at rest is the quintic rest-to-rest law
            self._poly = Polynomial(pts[0], pts[1], times[1] - times[0], times[0], degree=5)
            self._spl = None
        else:
            from scipy.interpolate import make_interp_spline  # (0.7 s: not at import)

            bc = ([(1, np.zeros(self.n)), (2, np.zeros(self.n))],) * 2
            self._spl = make_interp_spline(times, pts, k=5, bc_type=bc)
            self._poly = None

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        if self._poly is not None:
            return self._poly.derivatives(t, order)
        tc = np.clip(t, self.times[0], self.times[-1])
        inside = ((t >= self.times[0]) & (t <= self.times[-1])).astype(float)[..., None]
        out = [self._spl(tc)]
        for k in range(1, order + 1):
            out.append(self._spl(tc, nu=k) * inside)
        return out

    def __repr__(self) -> str:
        return f"Waypoints(times={self.times.tolist()}, points={self.points.tolist()})"

    def kernel(self) -> ReferenceKernel:
        """The compiled form. Two waypoints: the quintic's (:meth:`Polynomial.kernel`).
        More: parameters ``times`` (K,) and ``coef`` (K-1, 6, n), the Taylor coefficients
        :math:`c_{s,j} = q^{(j)}(m_s)/j!` of the spline's quintic piece on segment
        :math:`s` about its midpoint :math:`m_s = (t_s + t_{s+1})/2`, so that there

        .. math:: q^{(k)}(t) = \\sum_{j=k}^{5} \\frac{j!}{(j-k)!}\\,c_{s,j}\\,(t - m_s)^{j-k}

        (the segment found by bisection of ``times``; before the first time and after the
        last, the end point at rest as in :meth:`derivatives`)."""
        if self._poly is not None:
            return self._poly.kernel()
        from ..kernel import Params, ReferenceKernel

        n, K = self.n, self.times.shape[0]
        mids = 0.5 * (self.times[:-1] + self.times[1:])
        coef = np.stack([self._spl(mids, nu=j) / math.factorial(j) for j in range(6)], 1)
        params = Params.of(times=(self.times, (K,)), coef=(coef, (K - 1, 6, n)))
        return ReferenceKernel(n=n, fn=_ref_kernel(_spline_factory, n, K), params=params,
                               key=_kernel_key(_spline_factory, n, K), order=3)


def as_reference(name: str, x: Reference | ArrayLike, n: int, *, space: str | None = None) -> Reference:
    """Accept a reference object, or a constant set-point given as a vector.

    With ``space`` (``"joint"`` or ``"task"``) a reference object of the other space is
    refused: a joint-space law handed a Cartesian path would track :math:`p_d(t)` as if it
    were :math:`q_d(t)`.
    """
    if hasattr(x, "evaluate"):
        if getattr(x, "n", n) != n:
            raise DimensionError(f"{name}: expected a reference of dimension {n}, got {x.n}")
        got = getattr(x, "space", "joint")
        if space is not None and got != space:
            raise ParameterError(
                f"{name}: expected a {space}-space reference, got the {got}-space {x!r}"
            )
        return x
    ref = Constant(x)
    if ref.n != n:
        raise DimensionError(f"{name}: expected shape ({n},), got shape ({ref.n},)")
    return ref


#: times at which :func:`is_constant` samples a reference that is not a :class:`Constant`
_PROBE_TIMES = np.concatenate([np.linspace(0.0, 20.0, 2001), np.geomspace(20.0, 1e4, 400)])


def is_constant(ref: Reference) -> bool:
    """Whether a reference holds one set-point: a :class:`Constant`, or a reference whose
    position never leaves :math:`q_d(0)` and whose velocity is zero at every probe time
    (a dense grid over [0, 20] s and a geometric one up to 10⁴ s, and the span of a
    :class:`Polynomial` or :class:`Waypoints`)."""
    if isinstance(ref, Constant):
        return True
    spans = [_PROBE_TIMES]
    t0, T, times = (getattr(ref, k, None) for k in ("t0", "T", "times"))
    if t0 is not None and T is not None:
        spans.append(np.linspace(float(t0), float(t0) + float(T), 201))
    if times is not None:
        spans.append(np.linspace(float(times[0]), float(times[-1]), 201))
    q, dq, _ = ref.evaluate(np.concatenate(spans))
    q0 = ref.evaluate(0.0)[0]
    return bool(np.all(dq == 0.0) and np.all(q == q0))


def as_setpoint(name: str, x: Reference | ArrayLike, n: int, *, law: str) -> Reference:
    """:func:`as_reference` for set-point laws: a moving reference is refused (a law that
    regulates would silently hold :math:`q_d(0)`)."""
    ref = as_reference(name, x, n, space="joint")
    if not is_constant(ref):
        raise ParameterError(
            f"{name}: expected a constant set-point for {law} (a vector or a Constant), got "
            f"the moving reference {ref!r}; track it with a tracking law or PID"
        )
    return ref


# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel): fn(t, P, out) writes r, ṙ, r̈, r⃛ into out
# ---------------------------------------------------------------------------------------
def _kernel_key(factory, *parts):
    from ..kernel import kernel_key

    return kernel_key(factory, *parts)


def _ref_kernel(factory, *parts):
    """The compiled kernel ``factory(*parts)``, built once per process."""
    from ..kernel import memo

    return memo(_kernel_key(factory, *parts), lambda: factory(*parts))


def _constant_factory(n):
    from ..kernel import jit

    def constant(t, P, out):
        for i in range(n):
            out[i] = P[i]
            out[n + i] = 0.0
            out[2 * n + i] = 0.0
            out[3 * n + i] = 0.0

    return jit(constant, cache=False)


def _sinusoid_factory(n):
    """:math:`r_i = o_i + A_i\\sin(\\omega_i t + \\varphi_i)` and its derivatives."""
    from ..kernel import jit

    def sinusoid(t, P, out):
        prev, s, c = math.nan, 0.0, 0.0
        for i in range(n):
            A, w = P[n + i], P[2 * n + i]
            arg = w * t + P[3 * n + i]
            if arg != prev:  # joints of the same frequency and phase share sin, cos
                s, c = math.sin(arg), math.cos(arg)
                prev = arg
            out[i] = P[i] + A * s
            out[n + i] = A * w * c
            out[2 * n + i] = -A * w * w * s
            out[3 * n + i] = -A * w * w * w * c

    return jit(sinusoid, cache=False)


def _polynomial_factory(n):
    """:math:`r = q_0 + (q_f - q_0)\\,s(\\tau)` and its derivatives
    :math:`(q_f - q_0)\\,s^{(k)}(\\tau)/T^k`, zero outside :math:`[t_0, t_0 + T]`."""
    from ..kernel import jit

    Q0, QF, T0, TP, SC = 0, n, 2 * n, 2 * n + 1, 2 * n + 4

    def polynomial(t, P, out):
        t0, T = P[T0], P[TP]
        tau = min(max((t - t0) / T, 0.0), 1.0)
        inside = 1.0 if (t >= t0 and t <= t0 + T) else 0.0
        for k in range(4):
            c = SC + 10 * k
            s = P[c + 9]
            for j in range(8, -1, -1):
                s = P[c + j] + s * tau
            if k > 0:
                s = s / P[TP + k - 1] * inside
            for i in range(n):
                out[k * n + i] = (P[Q0 + i] if k == 0 else 0.0) + s * (P[QF + i] - P[Q0 + i])

    return jit(polynomial, cache=False)


def _spline_factory(n, K):
    """The piecewise quintic of :meth:`Waypoints.kernel` through ``K`` waypoints."""
    from ..kernel import jit

    C, S, LAST = K, 6 * n, K - 2  # coefficients' offset, floats per segment, last segment

    def spline(t, P, out):
        tc = min(max(t, P[0]), P[K - 1])
        inside = 1.0 if (t >= P[0] and t <= P[K - 1]) else 0.0
        lo, hi = 0, LAST  # the last segment s with times[s] <= tc
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if P[mid] <= tc:
                lo = mid
            else:
                hi = mid - 1
        tau = tc - 0.5 * (P[lo] + P[lo + 1])
        base = C + lo * S
        for k in range(4):
            for i in range(n):
                acc = 0.0
                for j in range(5, k - 1, -1):  # Horner's rule on j!/(j-k)! c_j tau^(j-k)
                    f = 1.0
                    for m in range(k):
                        f *= j - m
                    acc = acc * tau + f * P[base + j * n + i]
                out[k * n + i] = acc if k == 0 else acc * inside

    return jit(spline, cache=False)
