"""Regulation laws: PD, PD with gravity cancellation or compensation, PID (formulary §8).

All take a set-point ``q_d`` (a vector, or a :class:`~roboctrl.trajectory.Reference`
for the PID's tracking variant) and symmetric positive definite gains. Sufficient
stability conditions are checked by :func:`roboctrl.analysis.check_regulation`.
"""

from __future__ import annotations

import numpy as np

from ..trajectory import as_reference, as_setpoint
from .base import JointLaw, matvec

__all__ = ["PD", "PDGravityCancellation", "PDGravityCompensation", "PID"]


class _PDBase(JointLaw):
    def __init__(self, Kp, Kd, q_d, n=None):
        if n is None:
            n = q_d.n if hasattr(q_d, "evaluate") else np.size(q_d)
        self.n = int(n)
        self._gains(self.n, Kp=Kp, Kd=Kd)
        self.reference = as_setpoint("q_d", q_d, self.n, law=type(self).__name__)
        self.q_d = self.reference.evaluate(0.0)[0]

    def _pd(self, q, dq):
        return matvec(self.Kp, self.q_d - q) - matvec(self.Kd, dq)

    def __repr__(self):
        return (f"{type(self).__name__}(Kp={self.Kp.tolist()}, Kd={self.Kd.tolist()}, "
                f"q_d={self.q_d.tolist()})")


class PD(_PDBase):
    """Joint PD: :math:`u = K_P(q_d - q) - K_D\\dot q` (formulary §8).

    With gravity it settles where :math:`K_P(q_d - q) = g(q)`
    (:func:`roboctrl.analysis.pd_equilibrium`): at :math:`q_d` only when :math:`g(q_d) = 0`.

    >>> law = PD(Kp=[10.0, 5.0], Kd=2.0, q_d=[1.0, 0.0])
    >>> law.torque(0.0, [0.0, 0.0], [0.0, 1.0], None)
    array([10., -2.])
    """

    EQUATION = r"u = K_P(q_d - q) - K_D\dot q"

    def __init__(self, Kp, Kd, q_d):
        super().__init__(Kp, Kd, q_d)
        self._freeze()

    def torque(self, t, q, dq, z):
        return self._pd(np.asarray(q, float), np.asarray(dq, float))


class PDGravityCancellation(_PDBase):
    """PD with gravity cancellation: :math:`u = K_P(q_d - q) - K_D\\dot q + \\hat g(q)` (§8).

    Globally asymptotically stable for any symmetric positive definite :math:`K_P, K_D`
    when :math:`\\hat g = g`. ``model`` is the law's own nominal model.
    """

    EQUATION = r"u = K_P(q_d - q) - K_D\dot q + \hat g(q)"

    def __init__(self, model, Kp, Kd, q_d):
        self.model = self._need(model, "gravity", law="PDGravityCancellation")
        super().__init__(Kp, Kd, q_d, n=model.n)
        self._freeze()

    def torque(self, t, q, dq, z):
        q = np.asarray(q, float)
        return self._pd(q, np.asarray(dq, float)) + self.model.gravity(q)


class PDGravityCompensation(_PDBase):
    """PD + constant gravity compensation: :math:`u = K_P(q_d-q) - K_D\\dot q + \\hat g(q_d)` (§8).

    GAS when :math:`\\lambda_{min}(K_P) > \\alpha`, the bound of
    :func:`roboctrl.analysis.gravity_gradient_bound`.
    """

    EQUATION = r"u = K_P(q_d - q) - K_D\dot q + \hat g(q_d)"

    def __init__(self, model, Kp, Kd, q_d):
        self.model = self._need(model, "gravity", law="PDGravityCompensation")
        super().__init__(Kp, Kd, q_d, n=model.n)
        g_d = np.asarray(model.gravity(self.q_d), float)
        g_d.setflags(write=False)
        self.g_d = g_d
        self._freeze()

    def torque(self, t, q, dq, z):
        return self._pd(np.asarray(q, float), np.asarray(dq, float)) + self.g_d


class PID(JointLaw):
    """PID with the integral of the error as controller state (§8, corrected sign; §10).

    .. math::

        u = K_P e + K_I \\int_0^t e\\,d\\tau + K_D \\dot e,\\qquad e = q_d - q,

    which for a set-point is :math:`u = K_P(q_d - q) + K_I\\int(q_d - q) - K_D\\dot q`. The
    state is :math:`z = \\int e`, :math:`\\dot z = e`. With :math:`-K_I` (the formulary's
    typo) the loop is unstable for every :math:`K_I > 0`. ``Ki`` may be positive
    semi-definite (zero disables the integral).

    >>> law = PID(Kp=10.0, Ki=1.0, Kd=2.0, q_d=[1.0, 0.0])
    >>> law.state_size, law.torque(0.0, [0.0, 0.0], [0.0, 0.0], [0.5, 0.0])
    (2, array([10.5,  0. ]))
    """

    EQUATION = r"u = K_P e + K_I\int_0^t e\,d\tau + K_D\dot e"

    def __init__(self, Kp, Ki, Kd, q_d):
        n = q_d.n if hasattr(q_d, "evaluate") else np.size(q_d)
        self.n = int(n)
        self._gains(self.n, Kp=Kp, Ki=Ki, Kd=Kd)
        self.reference = as_reference("q_d", q_d, self.n, space="joint")
        self.q_d = self.reference.evaluate(0.0)[0]
        self.state_size = self.n
        self._freeze()

    def _errors(self, t, q, dq):
        r, dr, _ = self.reference.evaluate(t)
        return r - np.asarray(q, float), dr - np.asarray(dq, float)

    def torque(self, t, q, dq, z):
        e, de = self._errors(t, q, dq)
        return matvec(self.Kp, e) + matvec(self.Ki, np.asarray(z, float)) + matvec(self.Kd, de)

    def state_derivative(self, t, q, dq, z):
        e, _ = self._errors(t, q, dq)
        return np.broadcast_to(e, np.broadcast_shapes(e.shape, self.batch_shape + (self.n,)))
