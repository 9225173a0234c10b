"""Optimal excitation: a Fourier series whose base regressor is well conditioned.

Swevers et al. 1997 (§III-B): choose the coefficients of a finite Fourier series per joint
(:class:`~roboctrl.trajectory.fourier.FourierSeries`) to minimise the condition number of
the stacked base regressor along the motion,

.. math::

    \\min_{a, b}\\ \\kappa\\big(W_B(a, b)\\big),\\qquad
    W_B = \\begin{pmatrix} Y_B(q(t_1), \\dot q(t_1), \\ddot q(t_1)) \\\\ \\vdots \\\\
    Y_B(q(t_N), \\dot q(t_N), \\ddot q(t_N)) \\end{pmatrix},

subject to :math:`q_{min} \\le q(t_k) \\le q_{max}`, :math:`|\\dot q(t_k)| \\le \\dot q_{max}`,
:math:`|\\ddot q(t_k)| \\le \\ddot q_{max}` at the samples. The rest conditions at both ends
(:math:`\\sum_l a_{il} = 0`, :math:`\\sum_l l\\,b_{il} = 0`) eliminate the first harmonic, so
the free variables are :math:`a_{il}, b_{il}` for :math:`l \\ge 2`, in which
:math:`q, \\dot q, \\ddot q` are *linear*: the limits are linear inequalities with exact
Jacobians, and only :math:`\\log\\kappa` is differentiated numerically (SLSQP,
``scipy.optimize.minimize``). The offset :math:`q_{i,0}` is the middle of the position range
unless given. After the optimiser a last check on the fine grid of ``check_times`` scales
the coefficients down if any limit is exceeded there (a common scale keeps the
rest conditions), so the result is inside every limit at every sample of that grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, ParameterError
from ..trajectory.fourier import FourierSeries, rest_coefficients
from .base import BaseParameters, base_parameters, stack_regressor

#: the largest condition number of an excitation that is accepted
COND_MAX = 1e10

__all__ = ["Limits", "Excitation", "fourier_basis", "optimise_excitation", "condition_number",
           "random_excitation"]


def _per_joint(name: str, x: ArrayLike, n: int, *, positive: bool = True) -> NDArray[np.float64]:
    a = check_finite(name, as_array(name, x))
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise DimensionError(f"{name}: expected a number or shape ({n},), got shape {a.shape}")
    if positive and np.any(a <= 0):
        raise ParameterError(f"{name}: expected positive values, got {a.tolist()}")
    return a


@dataclass(frozen=True)
class Limits:
    """Joint limits of an excitation: positions ``q_min < q_max``, speeds ``dq_max`` and
    accelerations ``ddq_max`` (numbers or one per joint)."""

    q_min: Any
    q_max: Any
    dq_max: Any
    ddq_max: Any
    n: int = field(default=0)

    def __post_init__(self) -> None:
        n = self.n or max(int(np.size(x)) for x in (self.q_min, self.q_max, self.dq_max,
                                                     self.ddq_max))
        set_ = lambda k, v: object.__setattr__(self, k, v)
        set_("n", n)
        set_("q_min", _per_joint("limits.q_min", self.q_min, n, positive=False))
        set_("q_max", _per_joint("limits.q_max", self.q_max, n, positive=False))
        set_("dq_max", _per_joint("limits.dq_max", self.dq_max, n))
        set_("ddq_max", _per_joint("limits.ddq_max", self.ddq_max, n))
        if np.any(self.q_max <= self.q_min):
            raise ParameterError(f"limits.q_max: expected above q_min {self.q_min.tolist()}, got "
                                 f"{self.q_max.tolist()}")

    def ratio(self, reference: FourierSeries, t: ArrayLike) -> float:
        """The largest use of any limit over the samples ``t`` (≤ 1: inside every limit)."""
        q, dq, ddq = reference.evaluate(np.asarray(t, float))
        off = reference.offset
        up, lo = self.q_max - off, off - self.q_min
        dev = q - off
        rq = np.max(np.where(dev >= 0, dev / up, -dev / lo))
        return float(max(rq, np.max(np.abs(dq) / self.dq_max), np.max(np.abs(ddq) / self.ddq_max)))

    def inside(self, reference: FourierSeries, t: ArrayLike) -> bool:
        """Whether every sample at ``t`` is within every limit."""
        q, dq, ddq = reference.evaluate(np.asarray(t, float))
        return bool(np.all(q >= self.q_min) and np.all(q <= self.q_max)
                    and np.all(np.abs(dq) <= self.dq_max) and np.all(np.abs(ddq) <= self.ddq_max))


@dataclass(frozen=True)
class Excitation:
    """An optimised excitation.

    Attributes
    ----------
    reference : FourierSeries
    initial : FourierSeries
        The starting guess (inside the limits).
    condition, initial_condition : float
        :math:`\\kappa(W_B)` at the samples of the optimisation, after and before.
    limit_ratio : float
        Largest use of a limit on the check grid (≤ 1).
    success : bool
    message : str
    iterations : int
    """

    reference: FourierSeries
    initial: FourierSeries
    condition: float
    initial_condition: float
    limit_ratio: float
    success: bool
    message: str
    iterations: int


def fourier_basis(harmonics: int, omega: float, t: ArrayLike) -> list[NDArray[np.float64]]:
    """:math:`\\Phi_k`, shape ``(T, 2(L-1))``, with :math:`q^{(k)}_i(t) - \\delta_{k0} q_{i,0}
    = \\Phi_k(t)\\,x_i` for the free coefficients :math:`x_i = (a_{i2..L}, b_{i2..L})` of one
    joint (rest conditions eliminated); ``k = 0, 1, 2``."""
    L = int(harmonics)
    if L < 2:
        raise ParameterError(f"harmonics: expected at least 2 (one is fixed by the rest "
                             f"conditions), got {harmonics!r}")
    m = 2 * (L - 1)
    t = np.asarray(t, float)
    cols = [[], [], []]
    for j in range(m):
        x = np.zeros(m)
        x[j] = 1.0
        a, b = rest_coefficients([np.r_[0.0, x[:L - 1]]], [np.r_[0.0, x[L - 1:]]])
        ref = FourierSeries([0.0], a, b, omega=omega)
        for k, d in enumerate(ref.derivatives(t, 2)):
            cols[k].append(d[:, 0])
    return [np.stack(c, axis=1) for c in cols]


def _series(x: NDArray[np.float64], n: int, L: int, offset, omega: float) -> FourierSeries:
    X = x.reshape(n, 2 * (L - 1))
    a, b = rest_coefficients(np.hstack([np.zeros((n, 1)), X[:, :L - 1]]),
                             np.hstack([np.zeros((n, 1)), X[:, L - 1:]]))
    return FourierSeries(offset, a, b, omega=omega)


def _random_coefficients(n: int, L: int, seed: int) -> NDArray[np.float64]:
    """Free coefficients drawn standard normal, harmonic :math:`l` scaled by :math:`1/l`."""
    x = np.random.default_rng(seed).standard_normal(n * 2 * (L - 1))
    return x / np.tile(np.arange(2, L + 1, dtype=float), 2 * n)


def random_excitation(limits: Limits, *, harmonics: int = 5, period: float = 10.0, seed: int = 1,
                      use: float = 0.9, offset: ArrayLike | None = None) -> FourierSeries:
    """A random Fourier series at rest at both ends, scaled to use the fraction ``use`` of
    its tightest limit (on a 1 ms grid): a held-out validation motion."""
    n, L = limits.n, int(harmonics)
    omega = 2.0 * math.pi / period
    offset = (0.5 * (limits.q_min + limits.q_max) if offset is None
              else _per_joint("offset", offset, n, positive=False))
    x = _random_coefficients(n, L, seed)
    ref = _series(x, n, L, offset, omega)
    ratio = limits.ratio(ref, np.arange(0.0, period, 1e-3))
    return _series(x * (use / ratio), n, L, offset, omega)


def _gram_condition(W: NDArray[np.float64]) -> float:
    """:math:`\\kappa(W) = \\sqrt{\\lambda_{max}/\\lambda_{min}}` of :math:`W^TW` (an
    ``r × r`` eigenproblem instead of the SVD of the tall ``W``)."""
    lam = np.linalg.eigvalsh(W.T @ W)
    return float(math.sqrt(lam[-1] / lam[0])) if lam[0] > 0 else math.inf


def condition_number(model: Any, reference: Any, t: ArrayLike,
                     base: BaseParameters | None = None) -> float:
    """:math:`\\kappa(W_B)` of ``model``'s base regressor along ``reference`` at times ``t``."""
    base = base_parameters(model) if base is None else base
    q, dq, ddq = reference.evaluate(np.asarray(t, float))
    W = base.regressor(stack_regressor(model, q, dq, ddq)).reshape(-1, base.rank)
    return float(np.linalg.cond(W))


def optimise_excitation(model: Any, limits: Limits, *, harmonics: int = 5, period: float = 10.0,
                        samples: int = 100, offset: ArrayLike | None = None,
                        base: BaseParameters | None = None, seed: int = 0, maxiter: int = 100,
                        check_times: ArrayLike | None = None) -> Excitation:
    """Optimise a Fourier excitation of ``model`` under ``limits`` (module formula).

    Parameters
    ----------
    harmonics : int
        :math:`L`, harmonics per joint (≥ 2).
    period : float
        :math:`T_f = 2\\pi/\\omega_f` [s]; the excitation runs one period.
    samples : int
        Sample times of the condition number and of the limits in the optimiser.
    check_times : array, optional
        The fine grid of the final limit check (default: 1 ms over the period).
    seed : int
        Seed of the random initial guess.
    """
    n = int(model.n)
    if limits.n != n:
        raise DimensionError(f"limits: expected {n} joints like the model, got {limits.n}")
    if not (isinstance(period, int | float) and math.isfinite(period) and period > 0):
        raise ParameterError(f"period: expected a positive duration [s], got {period!r}")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 4:
        raise ParameterError(f"samples: expected an integer ≥ 4, got {samples!r}")
    L, omega = int(harmonics), 2.0 * math.pi / period
    base = base_parameters(model) if base is None else base
    if samples * n < 2 * base.rank:
        raise ParameterError(f"samples: expected at least {-(-2 * base.rank // n)} (two rows per "
                             f"base parameter, {base.rank} of them), got {samples}")
    offset = (0.5 * (limits.q_min + limits.q_max) if offset is None
              else _per_joint("offset", offset, n, positive=False))
    if np.any(offset <= limits.q_min) or np.any(offset >= limits.q_max):
        raise ParameterError(f"offset: expected inside the position limits, got {offset.tolist()}")
    t = np.linspace(0.0, period, samples, endpoint=False)
    P0, P1, P2 = fourier_basis(L, omega, t)
    m = P0.shape[1]
    # linear limits G x <= h, x = (x_1, …, x_n) stacked per joint
    blocks, h = [], []
    for i in range(n):
        for P, lo, hi in ((P0, limits.q_min[i] - offset[i], limits.q_max[i] - offset[i]),
                          (P1, -limits.dq_max[i], limits.dq_max[i]),
                          (P2, -limits.ddq_max[i], limits.ddq_max[i])):
            Gi = np.zeros((2 * len(t), n * m))
            Gi[: len(t), i * m:(i + 1) * m] = P
            Gi[len(t):, i * m:(i + 1) * m] = -P
            blocks.append(Gi)
            h.append(np.r_[np.full(len(t), hi), np.full(len(t), -lo)])
    G, h = np.vstack(blocks), np.concatenate(h)

    def use(x):
        return float(np.max((G @ x) / h))

    cols = list(base.independent)

    def cond(x):
        X = x.reshape(n, m).T
        q, dq, ddq = offset + P0 @ X, P1 @ X, P2 @ X
        W = np.asarray(model.regressor(q, dq, dq, ddq))[..., cols].reshape(-1, base.rank)
        return _gram_condition(W)

    x0 = _random_coefficients(n, L, seed)
    x0 *= 0.9 / use(x0)
    c0 = cond(x0)

    from scipy.optimize import minimize

    res = minimize(lambda x: math.log(cond(x)), x0, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G}],
                   options={"maxiter": int(maxiter), "ftol": 1e-6})
    x = res.x if np.all(np.isfinite(res.x)) and cond(res.x) < c0 else x0
    ref = _series(x, n, L, offset, omega)
    grid = np.arange(0.0, period, 1e-3) if check_times is None else np.asarray(check_times, float)
    ratio = limits.ratio(ref, grid)
    if ratio > 1.0:
        x = x * ((1.0 - 1e-9) / ratio)
        ref = _series(x, n, L, offset, omega)
        ratio = limits.ratio(ref, grid)
    final = cond(x)
    if not final < COND_MAX:
        raise ParameterError(f"limits: no excitation within these limits excites every base "
                             f"parameter (condition number {final:.3g} of the stacked base "
                             f"regressor); widen them")
    return Excitation(reference=ref, initial=_series(x0, n, L, offset, omega), condition=final,
                      initial_condition=c0, limit_ratio=ratio, success=bool(res.success),
                      message=str(res.message), iterations=int(res.get("nit", 0)))
