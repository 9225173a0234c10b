"""Running iterative learning of gravity compensation trial after trial (corrections §9).

The law of one trial is :class:`roboctrl.control.IterativeLearning`; here the trials are
simulated until the rest point meets the tolerance. With the gravity bound :math:`\\alpha`,

.. math::

    \\|e_i\\| \\le \\rho\\|e_{i-1}\\|\\ (i \\ge 2),\\qquad
    \\rho = \\frac{\\alpha}{\\gamma\\lambda_{min}(K_P) - \\alpha},\\qquad
    i \\ge 1 + \\frac{\\ln(\\mathrm{tol}/\\|e_1\\|)}{\\ln\\rho},

a contraction when :math:`\\gamma\\lambda_{min}(K_P) > 2\\alpha`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._deprecated import warn_moved
from .._validate import as_positive, as_vector
from ..control.learning import IterativeLearning
from ..errors import DimensionError, ParameterError
from ..simulation import simulate
from .gravity import _alpha_of
from .regulation import check_regulation

__all__ = ["run_iterative_learning", "ILCResult"]


@dataclass(frozen=True, eq=False)
class ILCResult:
    """The outcome of :func:`run_iterative_learning`.

    Attributes
    ----------
    errors : numpy.ndarray, shape (k, *batch)
        :math:`\\|e_i\\| = \\|q_d - q_i\\|` at the end of trials :math:`i = 1 \\dots k`.
    feedforward : numpy.ndarray, shape (k + 1, *batch, n)
        :math:`u_0 = 0, u_1, \\dots, u_k`.
    rest_points : numpy.ndarray, shape (k, *batch, n)
        The final configurations :math:`q_i`.
    residual_speed : numpy.ndarray, shape (k, *batch)
        :math:`\\|\\dot q\\|` at the end of each trial (how well it had settled).
    rho : float
        The a-priori contraction factor :math:`\\alpha/(\\gamma\\lambda_{min}(K_P) - \\alpha)`
        (``inf`` when :math:`\\gamma\\lambda_{min}(K_P) \\le \\alpha`; worst batch member).
    alpha : float
        The gravity bound used.
    iteration_bound : float
        :math:`1 + \\ln(\\mathrm{tol}/\\|e_1\\|)/\\ln\\rho` (``inf`` when :math:`\\rho \\ge 1`).
    tol : float
    converged : bool
        Whether the last error is below ``tol`` (for every batch member).
    law : IterativeLearning
        The law of the next trial (it carries :math:`u_k`).
    report : ConditionReport
        :func:`roboctrl.analysis.check_regulation` of the first law.
    results : list of SimulationResult or None
        The trials themselves (``keep_results=True``).
    """

    errors: np.ndarray
    feedforward: np.ndarray
    rest_points: np.ndarray
    residual_speed: np.ndarray
    rho: float
    alpha: float
    iteration_bound: float
    tol: float
    converged: bool
    law: IterativeLearning
    report: object = None
    results: list | None = None
    warnings: list = field(default_factory=list)

    @property
    def trials(self) -> int:
        return int(self.errors.shape[0])

    @property
    def ratios(self) -> np.ndarray:
        """Measured contractions :math:`\\|e_i\\|/\\|e_{i-1}\\|`, :math:`i = 2 \\dots k`."""
        return self.errors[1:] / self.errors[:-1]

    def bound_curve(self) -> np.ndarray:
        """The a-priori envelope :math:`\\|e_1\\|\\rho^{i-1}`, :math:`i = 1 \\dots k`."""
        i = np.arange(self.trials).reshape((-1,) + (1,) * (self.errors.ndim - 1))
        with np.errstate(over="ignore"):
            return self.errors[0] * self.rho**i

    def plot(self, ax: Any = None) -> Any:
        """Deprecated: :func:`roboctrl.plot.plot_ilc` draws ‖e_i‖ against the iteration."""
        from ..plot.learning import plot_ilc  # the deprecation shim (tests/test_layers.py)

        warn_moved("ILCResult.plot()", "roboctrl.plot.plot_ilc(result)")
        return plot_ilc(self, ax=ax)


def _iteration_bound(e1: float, rho: float, tol: float) -> float:
    """:math:`1 + \\ln(tol/\\|e_1\\|)/\\ln\\rho`; its limit 1 for :math:`\\rho = 0` (no gravity)."""
    if rho == 0.0:
        return 1.0
    if not (0 < rho < 1):
        return math.inf
    if e1 <= tol:
        return 1.0
    return 1.0 + math.log(tol / e1) / math.log(rho)


def run_iterative_learning(
    robot: Any,
    law: IterativeLearning,
    q0: ArrayLike,
    *,
    trials: int = 20,
    settle_time: float = 5.0,
    tol: float = 1e-6,
    dq0: ArrayLike | None = None,
    restart: str = "continue",
    keep_results: bool = False,
    alpha: Any = None,
    **simulate_kw: Any,
) -> ILCResult:
    """Run trials of iterative learning until :math:`\\|e_i\\| \\le` ``tol`` (corrections §9).

    Each trial simulates ``law`` on ``robot`` for ``settle_time`` seconds, takes its final
    sample as the rest point :math:`q_i` and builds the next law with
    :meth:`IterativeLearning.next_trial`. The a-priori factor is

    .. math::

        \\rho = \\frac{\\alpha}{\\gamma\\lambda_{min}(K_P) - \\alpha},\\qquad
        i \\ge 1 + \\frac{\\ln(\\mathrm{tol}/\\|e_1\\|)}{\\ln\\rho}.

    Parameters
    ----------
    robot : RobotModel
        The simulated robot (its gravity is what is learnt; the law never sees it).
    law : IterativeLearning
        The first trial's law.
    q0 : array (..., n)
        Initial configuration :math:`q_0` (at rest, unless ``dq0``).
    trials : int
        Maximum number of trials.
    settle_time : float
        Duration of each trial [s]; long enough for the robot to come to rest.
    tol : float
        Stop as soon as :math:`\\|e_i\\| \\le` ``tol``.
    restart : {"continue", "initial"}
        Start each trial where the previous one ended (the robot stays where it rested) or
        from ``q0`` again.
    keep_results : bool
        Keep every trial's :class:`~roboctrl.simulation.SimulationResult`.
    alpha : float or GravityBound, optional
        Gravity bound of ``robot`` for :math:`\\rho` (default: computed).
    **simulate_kw
        Passed to :func:`roboctrl.simulate` (``dt``, ``method``, ``disturbance``, …).

    Returns
    -------
    ILCResult

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> law = IterativeLearning(Kp=60.0, Kd=[30.0, 8.0], gamma=2.0, q_d=[0.8, 0.3])
    >>> res = run_iterative_learning(Planar2R(), law, q0=[0.0, 0.0], trials=6,
    ...                              settle_time=1.5, tol=1e-3, dt=5e-3)
    >>> res.converged, bool(res.rho < 0.3), res.trials
    (True, True, 4)
    """
    if not isinstance(law, IterativeLearning):
        raise ParameterError(f"law: expected an IterativeLearning law, got {type(law).__name__}")
    if int(trials) != trials or trials < 1:
        raise ParameterError(f"trials: expected an integer ≥ 1, got {trials!r}")
    settle_time = float(as_positive("settle_time", settle_time, shape=()))
    tol = float(as_positive("tol", tol, shape=()))
    if restart not in ("continue", "initial"):
        raise ParameterError(f"restart: expected 'continue' or 'initial', got {restart!r}")
    n = int(robot.n)
    if law.n != n:
        raise DimensionError(f"law: expected a law for {n} joints (the robot's), got n = {law.n}")
    q0 = as_vector("q0", q0, n)
    dq0 = np.zeros_like(q0) if dq0 is None else as_vector("dq0", dq0, n)

    a, _ = _alpha_of(robot, alpha)
    report = check_regulation(law, robot, alpha=a)
    gl = np.asarray(law.gamma) * np.linalg.eigvalsh(law.Kp)[..., 0]
    gl_min = float(np.min(gl))
    rho = a / (gl_min - a) if gl_min > a else math.inf

    errors, rests, speeds, ff, results, warns = [], [], [], [law.u_prev], [], []
    q_start, dq_start = q0, dq0
    current = law
    for _ in range(int(trials)):
        res = simulate(robot, current, settle_time, q_start, dq_start, **simulate_kw)
        q_i = np.asarray(res.q[-1])
        errors.append(np.linalg.norm(current.q_d - q_i, axis=-1))
        rests.append(q_i)
        speeds.append(np.linalg.norm(np.asarray(res.dq[-1]), axis=-1))
        warns.extend(res.warnings)
        if keep_results:
            results.append(res)
        current = current.next_trial(res)
        ff.append(np.broadcast_to(current.u_prev, q_i.shape))
        if restart == "continue":
            q_start, dq_start = q_i, np.asarray(res.dq[-1])
        if np.all(errors[-1] <= tol):
            break
    errors = np.asarray(errors)
    shape = errors.shape[1:]
    feed = np.stack([np.broadcast_to(u, shape + (n,)) for u in ff])
    e1 = float(np.max(errors[0]))
    return ILCResult(
        errors=errors, feedforward=feed, rest_points=np.asarray(rests),
        residual_speed=np.asarray(speeds), rho=float(rho), alpha=float(a),
        iteration_bound=_iteration_bound(e1, rho, tol), tol=tol,
        converged=bool(np.all(errors[-1] <= tol)), law=current, report=report,
        results=results if keep_results else None, warnings=warns,
    )
