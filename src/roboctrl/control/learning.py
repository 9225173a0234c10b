"""Iterative learning of gravity compensation (formulary §9, corrections §9).

At iteration :math:`i = 1, 2, \\dots` the robot runs the PD law with a constant feedforward

.. math:: u = \\gamma K_P(q_d - q) - K_D\\dot q + u_{i-1},\\qquad u_0 = 0,

until it rests at :math:`q_i`; the feedforward is then updated from the measured rest point
only,

.. math:: u_i = \\gamma K_P(q_d - q_i) + u_{i-1}\\quad (= g(q_i)),

and :math:`\\|e_i\\| \\le \\rho\\|e_{i-1}\\|` for :math:`i \\ge 2` with
:math:`\\rho = \\alpha/(\\gamma\\lambda_{min}(K_P) - \\alpha)`, a contraction when
:math:`\\gamma\\lambda_{min}(K_P) > 2\\alpha`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_array, as_positive, as_vector, check_finite, describe
from ..errors import DimensionError, GainError, ParameterError
from ..trajectory import as_setpoint
from .base import JointLaw, matvec

__all__ = ["IterativeLearning", "run_iterative_learning", "ILCResult"]


class IterativeLearning(JointLaw):
    """One trial of iterative learning of gravity compensation (corrections §9).

    .. math:: u = \\gamma K_P(q_d - q) - K_D\\dot q + u_{i-1}

    Parameters
    ----------
    Kp, Kd : scalar, (n,) or (..., n, n)
        Symmetric positive definite gains.
    gamma : float or array (...)
        The learning gain :math:`\\gamma > 0` (the theorem asks :math:`\\gamma \\ge 2`).
    q_d : array (n,)
        The set-point.
    u_prev : array (..., n), optional
        The feedforward :math:`u_{i-1}` learnt so far (default :math:`u_0 = 0`).
    iteration : int
        The index :math:`i` of this trial (1 for the first).

    Examples
    --------
    >>> law = IterativeLearning(Kp=10.0, Kd=5.0, gamma=2.0, q_d=[1.0, 0.0])
    >>> law.torque(0.0, [0.5, 0.0], [0.0, 0.0], None)
    array([10.,  0.])
    >>> law.iteration, law.u_prev
    (1, array([0., 0.]))
    """

    EQUATION = r"u = \gamma K_P(q_d - q) - K_D\dot q + u_{i-1}"

    def __init__(self, Kp, Kd, gamma, q_d, *, u_prev=None, iteration: int = 1):
        n = int(q_d.n if hasattr(q_d, "evaluate") else np.size(q_d))
        self.n = n
        self._gains(n, Kp=Kp, Kd=Kd)
        g = check_finite("gamma", as_array("gamma", gamma))
        if np.any(g <= 0):
            raise GainError(f"gamma: expected a positive learning gain (γ ≥ 2 for the "
                            f"convergence theorem), got {describe(g)}")
        g = g.copy()
        g.setflags(write=False)
        self.gamma = g
        self.reference = as_setpoint("q_d", q_d, n, law="iterative learning")
        self.q_d = self.reference.evaluate(0.0)[0]
        try:
            batch = np.broadcast_shapes(self._batch, g.shape)
        except ValueError:
            raise DimensionError(
                f"gamma: expected a scalar or an array broadcastable with the gain batch "
                f"{self._batch}, got shape {g.shape}"
            ) from None
        object.__setattr__(self, "_batch", batch)
        u = np.zeros(n) if u_prev is None else as_vector("u_prev", u_prev, n)
        u = u.copy()
        u.setflags(write=False)
        self.u_prev = u
        if int(iteration) != iteration or iteration < 1:
            raise ParameterError(f"iteration: expected an integer ≥ 1, got {iteration!r}")
        self.iteration = int(iteration)
        self._freeze()

    @property
    def Kp_hat(self) -> np.ndarray:
        """:math:`\\hat K_P = \\gamma K_P`, the proportional gain actually applied."""
        return self.gamma[..., None, None] * self.Kp

    def torque(self, t, q, dq, z):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return matvec(self.Kp_hat, self.q_d - q) - matvec(self.Kd, dq) + self.u_prev

    def update(self, q_i) -> np.ndarray:
        """:math:`u_i = \\gamma K_P(q_d - q_i) + u_{i-1}` from the rest point ``q_i``."""
        q_i = as_vector("q_i", q_i, self.n)
        return matvec(self.Kp_hat, self.q_d - q_i) + self.u_prev

    def next_trial(self, result) -> IterativeLearning:
        """A NEW law for trial :math:`i+1`, updated from the final sample of ``result``.

        ``result`` is the :class:`~roboctrl.simulation.SimulationResult` of this trial (or
        anything with a time-major ``q``); its last sample is taken as the rest point.
        """
        q = getattr(result, "q", None)
        if q is None:
            raise ParameterError(
                f"result: expected a SimulationResult of this trial, got {type(result).__name__}"
            )
        return IterativeLearning(self.Kp, self.Kd, self.gamma, self.q_d,
                                 u_prev=self.update(np.asarray(q)[-1]),
                                 iteration=self.iteration + 1)

    def diagnose(self, result) -> list[str]:
        """Warn when a trial ends before the robot rests (the update assumes a rest point)."""
        dq = np.asarray(result.dq)
        if not len(dq):
            return []
        v = float(np.max(np.linalg.norm(dq[-1], axis=-1)))
        if v > 1e-3:
            return [f"IterativeLearning trial {self.iteration}: the robot is still moving at "
                    f"t = {result.t[-1]:.4g} s (‖q̇‖ = {v:.3g}); the update assumes a rest "
                    f"point — lengthen settle_time or raise Kd"]
        return []

    def __repr__(self):
        return (f"IterativeLearning(Kp={self.Kp.tolist()}, Kd={self.Kd.tolist()}, "
                f"gamma={self.gamma.tolist()}, q_d={self.q_d.tolist()}, "
                f"iteration={self.iteration})")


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

    def plot(self, ax=None):
        """‖e_i‖ against the iteration (log scale) with the bound; returns the figure."""
        from ..plot.learning import plot_ilc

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
    robot,
    law: IterativeLearning,
    q0,
    *,
    trials: int = 20,
    settle_time: float = 5.0,
    tol: float = 1e-6,
    dq0=None,
    restart: str = "continue",
    keep_results: bool = False,
    alpha=None,
    **simulate_kw,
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
    from ..analysis.regulation import _alpha_of, check_regulation
    from ..simulation import simulate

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
