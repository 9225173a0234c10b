"""Iterative learning of gravity compensation (formulary §9, corrections §9).

At iteration :math:`i = 1, 2, \\dots` the robot runs the PD law with a constant feedforward

.. math:: u = \\gamma K_P(q_d - q) - K_D\\dot q + u_{i-1},\\qquad u_0 = 0,

until it rests at :math:`q_i`; the feedforward is then updated from the measured rest point
only,

.. math:: u_i = \\gamma K_P(q_d - q_i) + u_{i-1}\\quad (= g(q_i)),

and :math:`\\|e_i\\| \\le \\rho\\|e_{i-1}\\|` for :math:`i \\ge 2` with
:math:`\\rho = \\alpha/(\\gamma\\lambda_{min}(K_P) - \\alpha)`, a contraction when
:math:`\\gamma\\lambda_{min}(K_P) > 2\\alpha`. The trials themselves are run by
:func:`roboctrl.analysis.run_iterative_learning`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .._deprecated import moved
from .._validate import as_array, as_vector, check_finite, describe
from ..errors import DimensionError, GainError, ParameterError
from ..trajectory import as_setpoint
from .base import JointLaw, matvec
from .regulation import pd_kernel, saturation

if TYPE_CHECKING:
    from ..kernel import LawKernel
    from ..simulation.result import SimulationResult
    from ..trajectory.base import Reference

__all__ = ["IterativeLearning"]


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
    torque_limit : float or array (n,), optional
        :math:`\\tau_{max}`: the command is :math:`\\mathrm{sat}(u)`, clipped joint by joint
        to :math:`\\pm\\tau_{max}` (the actuator's limit).
    anti_windup : {None, "clamping", "back-calculation"}
        What bounds the learned term against the limit (needs ``torque_limit``). The
        update accumulates :math:`u_i = u_{i-1} + \\gamma K_P e_i` (the command
        :math:`v_i` at the rest point: a discrete integrator over the trials); when the
        limit keeps the robot from :math:`q_d`, :math:`u_i` grows trial after trial far
        past what the actuator delivers. ``"clamping"`` keeps it in the box,
        :math:`u_i = \\mathrm{sat}(v_i)`; ``"back-calculation"`` removes the fraction
        ``k_aw`` :math:`\\in (0, 1]` of the excess,
        :math:`u_i = v_i + k_{aw}(\\mathrm{sat}(v_i) - v_i)` (Åström & Hägglund,
        *Advanced PID Control*, §3.5, applied to the trial integrator; ``k_aw = 1`` is
        clamping).
    k_aw : float or array (n,)
        The back-calculation fraction.

    Examples
    --------
    >>> law = IterativeLearning(Kp=10.0, Kd=5.0, gamma=2.0, q_d=[1.0, 0.0])
    >>> law.torque(0.0, [0.5, 0.0], [0.0, 0.0], None)
    array([10.,  0.])
    >>> law.iteration, law.u_prev
    (1, array([0., 0.]))
    """

    EQUATION = r"u = \gamma K_P(q_d - q) - K_D\dot q + u_{i-1}"

    def __init__(self, Kp: ArrayLike, Kd: ArrayLike, gamma: ArrayLike, q_d: Reference | ArrayLike,
                 *, u_prev: ArrayLike | None = None, iteration: int = 1,
                 torque_limit: ArrayLike | None = None, anti_windup: str | None = None,
                 k_aw: ArrayLike | None = None):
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
        self.torque_limit, self.anti_windup, self.k_aw = saturation(
            n, torque_limit, anti_windup, k_aw)
        if self.k_aw is not None and np.any(self.k_aw > 1):
            raise ParameterError(f"k_aw: expected a fraction in (0, 1] (the share of the "
                                 f"excess removed at each update), got {describe(self.k_aw)}")
        self._freeze()

    @property
    def Kp_hat(self) -> np.ndarray:
        """:math:`\\hat K_P = \\gamma K_P`, the proportional gain actually applied."""
        return self.gamma[..., None, None] * self.Kp

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        u = matvec(self.Kp_hat, self.q_d - q) - matvec(self.Kd, dq) + self.u_prev
        if self.torque_limit is None:
            return u
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: :func:`~roboctrl.control.regulation.pd_kernel` with the gain
        :math:`\\gamma K_P`, the constant feedforward :math:`u_{i-1}` and the clip at
        ``torque_limit``."""
        return pd_kernel(self, n, self.u_prev, Kp=self.Kp_hat, torque_limit=self.torque_limit)

    def update(self, q_i: ArrayLike) -> np.ndarray:
        """:math:`u_i = \\gamma K_P(q_d - q_i) + u_{i-1}` from the rest point ``q_i``, bounded
        by the anti-windup when the law has one."""
        q_i = as_vector("q_i", q_i, self.n)
        v = matvec(self.Kp_hat, self.q_d - q_i) + self.u_prev
        if self.anti_windup is None:
            return v
        s = np.clip(v, -self.torque_limit, self.torque_limit)
        return s if self.anti_windup == "clamping" else v + self.k_aw * (s - v)

    def next_trial(self, result: SimulationResult) -> IterativeLearning:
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
                                 iteration=self.iteration + 1, torque_limit=self.torque_limit,
                                 anti_windup=self.anti_windup, k_aw=self.k_aw)

    def diagnose(self, result: SimulationResult) -> list[str]:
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


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..analysis import learning

    return learning


__getattr__ = moved(__name__, ("run_iterative_learning", "ILCResult"), _new_home)
