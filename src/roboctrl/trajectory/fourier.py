"""Finite Fourier series per joint: periodic excitation trajectories at rest at both ends.

Swevers, Ganseman, Tükel, De Schutter and Van Brussel, "Optimal robot excitation and
identification", IEEE Trans. Robotics and Automation 13(5), 1997, eq. (4):

.. math::

    q_i(t) = q_{i,0} + \\sum_{l=1}^{L} \\frac{a_{il}}{\\omega_f l}\\sin(\\omega_f l t)
             - \\frac{b_{il}}{\\omega_f l}\\cos(\\omega_f l t),

so that :math:`\\dot q_i = \\sum_l a_{il}\\cos(\\omega_f l t) + b_{il}\\sin(\\omega_f l t)` and
:math:`\\ddot q_i = \\omega_f\\sum_l l(-a_{il}\\sin(\\omega_f l t) + b_{il}\\cos(\\omega_f l t))`.
The motion is periodic of period :math:`T_f = 2\\pi/\\omega_f`; it starts and ends at rest
(:math:`\\dot q = \\ddot q = 0` at :math:`t = 0` and at every multiple of :math:`T_f`) when,
per joint, :math:`\\sum_l a_{il} = 0` and :math:`\\sum_l l\\,b_{il} = 0`. Outside
:math:`[0, P\\,T_f]` (``periods`` :math:`P`) the reference holds its end point at rest, so a
run longer than the excitation settles.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_positive, check_finite
from ..errors import DimensionError, ParameterError
from .base import check_order
from .joint import _frozen, _JointReference, _kernel_key, _ref_kernel, _vec

if TYPE_CHECKING:
    from ..kernel import ReferenceKernel

__all__ = ["FourierSeries", "rest_coefficients"]

#: relative tolerance of the rest conditions Σ a = 0, Σ l b = 0
REST_TOL = 1e-9


def _coefficients(name: str, x: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    a = check_finite(name, as_array(name, x))
    if a.ndim == 1 and n == 1:
        a = a[None]
    if a.ndim != 2 or a.shape[1] < 1 or (n is not None and a.shape[0] != n):
        want = f"({n}, L)" if n is not None else "(n, L)"
        raise DimensionError(f"{name}: expected shape {want} with L ≥ 1 harmonics, got shape "
                             f"{a.shape}")
    return a


def rest_coefficients(a: ArrayLike, b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Coefficients at rest at both ends: the first harmonic replaced so that, per joint,
    :math:`a_{i1} = -\\sum_{l\\ge2} a_{il}` and :math:`b_{i1} = -\\sum_{l\\ge2} l\\,b_{il}`.

    >>> a, b = rest_coefficients([[0.0, 1.0, 2.0]], [[0.0, 1.0, 1.0]])
    >>> a.tolist(), b.tolist()
    ([[-3.0, 1.0, 2.0]], [[-5.0, 1.0, 1.0]])
    """
    a = _coefficients("a", a).copy()
    b = _coefficients("b", b, a.shape[0]).copy()
    if b.shape != a.shape:
        raise DimensionError(f"b: expected shape {a.shape} like a, got shape {b.shape}")
    ls = np.arange(1, a.shape[1] + 1)
    a[:, 0] = -a[:, 1:].sum(axis=1)
    b[:, 0] = -(ls[1:] * b[:, 1:]).sum(axis=1)
    return a, b


class FourierSeries(_JointReference):
    """A finite Fourier series per joint (Swevers et al. 1997), at rest at both ends.

    Parameters
    ----------
    offset : array (n,)
        :math:`q_{i,0}`, the mean position of each joint [rad or m].
    a, b : arrays (n, L)
        Sine and cosine coefficients of the *velocity* (module formula) [rad/s]; they must
        satisfy the rest conditions (see :func:`rest_coefficients`).
    omega : float
        Fundamental pulsation :math:`\\omega_f` [rad/s]; the period is :math:`2\\pi/\\omega_f`.
    periods : int
        Number of periods :math:`P` run before the reference holds its end point.

    >>> import numpy as np
    >>> a, b = rest_coefficients([[0.0, 0.4]], [[0.0, 0.2]])
    >>> r = FourierSeries([0.1], a, b, omega=2 * np.pi / 5)
    >>> [np.round(x, 12).tolist() for x in r.evaluate(0.0)]  # q(0) = q0 - Σ b/(ω l), at rest
    [[0.338732414638], [0.0], [0.0]]
    >>> [np.round(x, 12).tolist() for x in r.evaluate(r.period)]
    [[0.338732414638], [0.0], [0.0]]
    """

    def __init__(self, offset: ArrayLike, a: ArrayLike, b: ArrayLike, omega: float,
                 periods: int = 1) -> None:
        self.offset = _vec("offset", offset)
        self.n = n = self.offset.shape[0]
        self.a = _frozen(_coefficients("a", a, n))
        self.b = _frozen(_coefficients("b", b, n))
        if self.b.shape != self.a.shape:
            raise DimensionError(f"b: expected shape {self.a.shape} like a, got shape "
                                 f"{self.b.shape}")
        self.omega = float(as_positive("omega", omega, ()))
        if isinstance(periods, bool) or not isinstance(periods, int | np.integer) or periods < 1:
            raise ParameterError(f"periods: expected an integer ≥ 1, got {periods!r}")
        self.periods = int(periods)
        self.harmonics = L = self.a.shape[1]
        ls = np.arange(1, L + 1, dtype=float)
        scale = max(1.0, float(np.abs(self.a).max()), float(np.abs(ls * self.b).max()))
        for name, s in (("a", self.a.sum(axis=1)), ("b", (ls * self.b).sum(axis=1))):
            if np.any(np.abs(s) > REST_TOL * scale * L):
                what = "Σ_l a_il" if name == "a" else "Σ_l l b_il"
                raise ParameterError(
                    f"{name}: expected {what} = 0 for every joint (at rest at both ends), got "
                    f"{s.tolist()}; see rest_coefficients")
        self._ls = _frozen(ls)

    @property
    def period(self) -> float:
        """:math:`T_f = 2\\pi/\\omega_f` [s]."""
        return 2.0 * math.pi / self.omega

    @property
    def duration(self) -> float:
        """:math:`P\\,T_f`, the time the excitation runs [s]."""
        return self.periods * self.period

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        t = np.asarray(t, dtype=float)
        inside = (t >= 0.0) & (t <= self.duration)
        tc = np.where(inside, t, 0.0)  # held at rest: q(0) = q(P T_f)
        w, ls = self.omega, self._ls
        arg = w * tc[..., None] * ls  # (..., L)
        s, c = np.sin(arg), np.cos(arg)
        out = []
        for k in range(order + 1):
            # d^k/dt^k of (a/(wl)) sin − (b/(wl)) cos: (wl)^(k-1) [a sin^(k) − b cos^(k)]
            f = (w * ls) ** (k - 1)
            sk = (s, c, -s, -c)[k % 4]
            ck = (c, -s, -c, s)[k % 4]
            val = np.einsum("...l,il->...i", sk * f, self.a) - np.einsum("...l,il->...i", ck * f,
                                                                             self.b)
            if k == 0:
                val = self.offset + val
            else:
                val = val * inside[..., None]
            out.append(val)
        return out

    def __repr__(self) -> str:
        return (f"FourierSeries(offset={self.offset.tolist()}, a={self.a.tolist()}, "
                f"b={self.b.tolist()}, omega={self.omega!r}, periods={self.periods})")

    def kernel(self) -> ReferenceKernel:
        """The compiled form: parameters ``offset`` (n,), ``a``, ``b`` (n, L), ``omega``,
        ``duration``."""
        from ..kernel import Params, ReferenceKernel

        n, L = self.n, self.harmonics
        params = Params.of(offset=(self.offset, (n,)), a=(self.a, (n, L)), b=(self.b, (n, L)),
                           omega=(self.omega, ()), duration=(self.duration, ()))
        return ReferenceKernel(n=n, fn=_ref_kernel(_fourier_factory, n, L), params=params,
                               key=_kernel_key(_fourier_factory, n, L), order=3)


def _fourier_factory(n, L):
    """The series and its first three derivatives, on one time (module formula)."""
    from ..kernel import jit

    A, B, W, D = n, n + n * L, n + 2 * n * L, n + 2 * n * L + 1

    def fourier(t, P, out):
        w = P[W]
        inside = 0.0 <= t <= P[D]
        tc = t if inside else 0.0
        for i in range(n):
            out[i] = P[i]
            out[n + i] = 0.0
            out[2 * n + i] = 0.0
            out[3 * n + i] = 0.0
        for j in range(L):
            wl = w * (j + 1)
            s, c = math.sin(wl * tc), math.cos(wl * tc)
            for i in range(n):
                a, b = P[A + i * L + j], P[B + i * L + j]
                out[i] += (a * s - b * c) / wl
                if inside:
                    out[n + i] += a * c + b * s
                    out[2 * n + i] += wl * (-a * s + b * c)
                    out[3 * n + i] += wl * wl * (-a * c - b * s)

    return jit(fourier, cache=False)
