"""Interaction control: impedance, PD with contact-force cancellation, hybrid force/motion.

Formulary §15–16 with corrections §15–16. The contact force :math:`F_c` is the force the
environment exerts **on the robot**, :math:`M\\ddot q + n = \\tau + J^T(q)F_c`; laws that
need it hold the environment as their force-sensor model and call its
``contact_force(model, q, dq)`` (see :class:`roboctrl.simulation.environment.CompliantSurface`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_positive, as_vector, describe
from ..errors import DimensionError, InfeasibleError, ModelError
from ..trajectory import Reference, as_reference, as_setpoint
from .base import JointLaw, matvec

if TYPE_CHECKING:
    from ..models.base import RobotModel

__all__ = ["ImpedanceControl", "PDContactForceCancellation", "HybridForceMotion",
           "task_reference"]


class _TaskReference(Reference):
    """A task-space view of a reference (``space = "task"``) for results and laws."""

    space = "task"

    def __init__(self, base):
        self.base, self.n = base, base.n

    def derivatives(self, t, order):
        return self.base.derivatives(t, order)

    def __repr__(self):
        return f"task_reference({self.base!r})"


def task_reference(name: str, p_d: Reference | ArrayLike, m: int) -> Reference:
    """A Cartesian reference of dimension ``m``: a constant vector or any reference object."""
    ref = as_reference(name, p_d, m)
    return ref if getattr(ref, "space", "joint") == "task" else _TaskReference(ref)


def _solve(A, b):
    """``A⁻¹b`` over batches; a singular ``A`` (the Jacobian at a singular configuration)
    is reported, not left as a bare LinAlgError."""
    try:
        return np.linalg.solve(A, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        raise InfeasibleError(
            f"q: the task Jacobian (or M_d) is singular here ({describe(A)}); interaction laws "
            f"need a non-singular square Jacobian — start away from the singularity"
        ) from None


def _T(A):
    return np.swapaxes(A, -1, -2)


def _sensor(environment, law):
    if environment is None or not callable(getattr(environment, "contact_force", None)):
        raise ModelError(f"{law}: environment: expected a force-sensor model with "
                         f"contact_force(robot, q, dq), got {environment!r}")
    return environment


class _TaskLaw(JointLaw):
    def _task_model(self, model, law):
        self.model = self._need(model, "inertia", "bias", "gravity", "forward_kinematics",
                                "jacobian", "jacobian_dot", law=law)
        self.n = model.n
        m = int(np.shape(model.forward_kinematics(np.zeros(model.n)))[-1])
        if m != model.n:
            raise ModelError(f"{law}: needs a square Jacobian (task dimension = joints); the "
                             f"model {type(model).__name__} has {m} task coordinates and "
                             f"{model.n} joints")
        self.m = m

    def _kin(self, q, dq):
        md = self.model
        J = md.jacobian(q)
        return md.forward_kinematics(q), matvec(J, dq), J, matvec(md.jacobian_dot(q, dq), dq)


class ImpedanceControl(_TaskLaw):
    """Impedance control: imposes a mass–damper–spring at the end effector (corrections §15).

    The closed loop obeys the target impedance

    .. math::

        M_d(\\ddot p - \\ddot p_d) + D_d(\\dot p - \\dot p_d) + K_d(p - p_d) = F_c

    under the law

    .. math::

        \\tau = M J^{-1}\\left[\\ddot p_d + M_d^{-1}(D_d\\dot e + K_d e) - \\dot J\\dot q\\right]
               + n + J^T\\left(M_p M_d^{-1} - I\\right)F_c,\\qquad
        M_p = J^{-T} M J^{-1},

    :math:`e = p_d - p`. With ``Md="robot"`` the apparent inertia is kept,
    :math:`M_d = M_p(q)`, and the force term vanishes: no force sensor needed. At rest in
    contact the deflection is :math:`p - p_d = K_d^{-1}F_c`.

    Parameters
    ----------
    model : RobotModel
        The law's nominal model (square Jacobian: a non-redundant arm, e.g. the 2R).
    Md : gain or ``"robot"``
        Desired inertia :math:`M_d` (symmetric positive definite, m×m).
    Dd, Kd : gain
        Desired damping and stiffness (symmetric positive definite).
    p_d : array (m,) or task reference
        The equilibrium (rest) position of the impedance, possibly moving.
    environment : object with ``contact_force(robot, q, dq)``
        The force sensor (needed unless ``Md="robot"``).

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> law = ImpedanceControl(Planar2R(g0=0.0), Md="robot", Dd=20.0, Kd=100.0, p_d=[1.0, 1.0])
    >>> law.torque(0.0, [0.0, 1.5707963267948966], [0.0, 0.0], None).round(6)
    array([0., 0.])
    """

    EQUATION = (r"\tau = MJ^{-1}\left[\ddot p_d + M_d^{-1}(D_d\dot e + K_d e) - \dot J\dot q"
                r"\right] + n + J^T(M_pM_d^{-1} - I)F_c")

    def __init__(self, model: RobotModel, Md: ArrayLike | str, Dd: ArrayLike, Kd: ArrayLike,
                 p_d: Reference | ArrayLike, environment: Any = None):
        self._task_model(model, "ImpedanceControl")
        self.robot_inertia = isinstance(Md, str)
        if self.robot_inertia and Md != "robot":
            raise ModelError(f"Md: expected a gain or 'robot' (M_d = M_p, no force sensing), "
                             f"got {Md!r}")
        gains = dict(Dd=Dd, Kd=Kd) if self.robot_inertia else dict(Md=Md, Dd=Dd, Kd=Kd)
        self._gains(self.m, **gains)
        if self.robot_inertia:
            self.Md = None
            self.environment = environment
        else:
            self.environment = _sensor(environment, "ImpedanceControl")
        self.reference = task_reference("p_d", p_d, self.m)
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        md = self.model
        p, dp, J, Jdq = self._kin(q, dq)
        r, dr, ddr = self.reference.evaluate(t)
        e, de = r - p, dr - dp
        M = md.inertia(q)
        nvec = md.bias(q, dq)
        spring = matvec(self.Dd, de) + matvec(self.Kd, e)
        if self.robot_inertia:
            Mp_inv = J @ np.linalg.solve(M, _T(J))  # M_p⁻¹ = J M⁻¹ Jᵀ
            y = ddr + matvec(Mp_inv, spring)
            return matvec(M, _solve(J, y - Jdq)) + nvec
        y = ddr + _solve(self.Md, spring)
        tau = matvec(M, _solve(J, y - Jdq)) + nvec
        Fc = np.asarray(self.environment.contact_force(md, q, dq), float)
        # Jᵀ M_p M_d⁻¹ F_c = M J⁻¹ M_d⁻¹ F_c
        return tau + matvec(M, _solve(J, _solve(self.Md, Fc))) - matvec(_T(J), Fc)


class PDContactForceCancellation(_TaskLaw):
    """Joint PD with gravity and measured-contact-force cancellation (formulary §15).

    .. math:: \\tau = g(q) - J^T(q)F_c + K_P(q_d - q) - K_D\\dot q

    The formulary calls this law "impedance control"; it cancels the measured contact
    force and applies a joint PD, so the arm settles at :math:`q_d` whatever it touches —
    it imposes no end-effector impedance (that is :class:`ImpedanceControl`).

    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.simulation.environment import CompliantSurface
    >>> wall = CompliantSurface([1.5, 0.0], [-1.0, 0.0], stiffness=1000.0)
    >>> law = PDContactForceCancellation(Planar2R(g0=0.0), 10.0, 2.0, [0.0, 0.2], wall)
    >>> q, dq = [0.3, 0.0], [0.0, 0.0]                 # the tip is 0.41 m into the wall
    >>> (law.torque(0.0, q, dq, None) + wall.generalized_force(law.model, q, dq)).round(6)
    array([-3.,  2.])
    """

    EQUATION = r"\tau = g(q) - J^T(q)F_c + K_P(q_d - q) - K_D\dot q"

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, q_d: Reference | ArrayLike,
                 environment: Any):
        self.model = self._need(model, "gravity", "jacobian", law="PDContactForceCancellation")
        self.n = model.n
        self._gains(self.n, Kp=Kp, Kd=Kd)
        # a regulation law: a moving q_d(t) would silently be held at q_d(0)
        self.reference = as_setpoint("q_d", q_d, self.n, law="PDContactForceCancellation")
        self.q_d = self.reference.evaluate(0.0)[0]
        self.environment = _sensor(environment, "PDContactForceCancellation")
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        md = self.model
        J = md.jacobian(q)
        Fc = np.asarray(self.environment.contact_force(md, q, dq), float)
        J = J[..., : Fc.shape[-1], :]
        return (md.gravity(q) - matvec(_T(J), Fc) + matvec(self.Kp, self.q_d - q)
                - matvec(self.Kd, dq))


class _SurfacePath(Reference):
    """p_d(t) = p_0 + t̂ s_d(t) − n̂ f_d/k̂: the ideal position of the hybrid task."""

    space = "task"

    def __init__(self, surface, s_d, offset):
        self.surface, self.s_d, self.offset, self.n = surface, s_d, float(offset), 2

    def derivatives(self, t, order):
        sd = self.s_d.derivatives(t, order)
        out = []
        for k, d in enumerate(sd):
            p = d[..., :1] * self.surface.tangent
            if k == 0:
                p = p + self.surface.point - self.offset * self.surface.normal
            out.append(p)
        return out


class HybridForceMotion(_TaskLaw):
    """Planar hybrid force/motion law: slide along a surface at a desired normal force (§16).

    The task frame is the surface's :math:`(\\hat t, \\hat n)`: the tangent is
    velocity-controlled (:math:`K = 1`), the normal force-controlled (:math:`2 - K`). With
    the measured contact force cancelled, feedback linearisation makes
    :math:`\\ddot p = a = \\hat t a_t + \\hat n a_n`:

    .. math::

        a_t = \\ddot s_d + K_{D,t}(\\dot s_d - \\dot s) + K_{P,t}(s_d - s),\\qquad
        a_n = -K_{D,n}\\dot p_n - \\hat k^{-1}\\left(K_F e_f + K_I\\textstyle\\int e_f\\right),

        \\tau = MJ^{-1}(a - \\dot J\\dot q) + n - J^TF_c,

    :math:`s = \\hat t^T(p - p_0)`, :math:`p_n = \\hat n^T p`, :math:`e_f = f_d - f` with
    :math:`f` the measured normal force, :math:`\\hat k` the estimated contact stiffness.
    On a spring contact (:math:`f = k\\delta`) the force error obeys
    :math:`\\dddot e_f + K_{D,n}\\ddot e_f + (k/\\hat k)(K_F\\dot e_f + K_I e_f) = 0`:
    by Routh, stable iff :math:`K_{D,n}K_F > K_I` — for any estimate :math:`\\hat k > 0`
    (the ratio :math:`k/\\hat k` scales both sides; it changes the speed, not stability) —
    and the integral removes the steady error. The tangential
    error obeys :math:`\\ddot e_t + K_{D,t}\\dot e_t + K_{P,t}e_t = 0`. The state is
    :math:`z = \\int e_f`.

    Parameters
    ----------
    model : RobotModel
        Planar, square Jacobian (the 2R).
    environment : CompliantSurface
        The surface (with ``tangent``, ``normal``, ``point``) and force sensor.
    f_d : float
        Desired normal force [N] (positive: pressing).
    s_d : float or 1-D reference
        Tangential position along ``environment.tangent`` from ``environment.point``.
    Kp_t, Kd_t, Kf, Ki, Kd_n : float
        Positive gains (``Ki`` may be zero).
    stiffness : float, optional
        :math:`\\hat k` (default the environment's stiffness).
    """

    EQUATION = (r"\tau = MJ^{-1}(\hat t a_t + \hat n a_n - \dot J\dot q) + n - J^TF_c,\ "
                r"a_n = -K_{D,n}\dot p_n - \hat k^{-1}(K_F e_f + K_I\int e_f)")
    state_size = 1

    def __init__(self, model: RobotModel, environment: Any, f_d: Reference | ArrayLike,
                 s_d: Reference | ArrayLike, *, Kp_t: ArrayLike = 100.0, Kd_t: ArrayLike = 20.0,
                 Kf: ArrayLike = 200.0, Ki: ArrayLike = 1000.0, Kd_n: ArrayLike = 30.0,
                 stiffness: float | None = None):
        self._task_model(model, "HybridForceMotion")
        env = _sensor(environment, "HybridForceMotion")
        if getattr(env, "d", None) != 2 or not hasattr(env, "tangent"):
            raise ModelError("HybridForceMotion: environment: expected a planar surface "
                             f"(CompliantSurface in 2-D), got {env!r}")
        if self.m != 2:
            raise DimensionError(f"HybridForceMotion: expected a planar arm (2 task "
                                 f"coordinates), got {self.m}")
        self.environment = env
        self.f_d = float(as_vector("f_d", np.atleast_1d(f_d), 1, batch=False)[0])
        for name, val, strict in (("Kp_t", Kp_t, True), ("Kd_t", Kd_t, True), ("Kf", Kf, True),
                                  ("Ki", Ki, False), ("Kd_n", Kd_n, True)):
            object.__setattr__(self, name, float(as_positive(name, val, shape=(), strict=strict)))
        k_hat = env.stiffness if stiffness is None else stiffness
        self.stiffness = float(as_positive("stiffness", k_hat, shape=()))
        self.s_d = as_reference("s_d", s_d, 1)
        self.reference = _SurfacePath(env, self.s_d, self.f_d / self.stiffness)
        object.__setattr__(self, "_batch", ())
        self._freeze()

    def initial_state(self) -> np.ndarray:
        return np.zeros(1)

    def force_error(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`e_f = f_d - f` with the measured normal force, shape ``(...)``."""
        return self.f_d - self.environment.normal_force(self.model, q, dq)

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq, z = np.asarray(q, float), np.asarray(dq, float), np.asarray(z, float)
        env, md = self.environment, self.model
        p, dp, J, Jdq = self._kin(q, dq)
        sd, dsd, ddsd = (x[..., 0] for x in self.s_d.evaluate(t))
        tt, nn = env.tangent, env.normal
        s, ds = (p - env.point) @ tt, dp @ tt
        a_t = ddsd + self.Kd_t * (dsd - ds) + self.Kp_t * (sd - s)
        Fc = np.asarray(env.contact_force(md, q, dq), float)
        e_f = self.f_d - Fc @ nn
        a_n = -self.Kd_n * (dp @ nn) - (self.Kf * e_f + self.Ki * z[..., 0]) / self.stiffness
        a = a_t[..., None] * tt + a_n[..., None] * nn
        return (matvec(md.inertia(q), _solve(J, a - Jdq)) + md.bias(q, dq)
                - matvec(_T(J), Fc))

    def state_derivative(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        return self.force_error(np.asarray(q, float), np.asarray(dq, float))[..., None]
