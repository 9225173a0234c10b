"""Interaction control: impedance, PD with contact-force cancellation, hybrid force/motion.

Formulary §15–16 with corrections §15–16. The contact force :math:`F_c` is the force the
environment exerts **on the robot**, :math:`M\\ddot q + n = \\tau + J^T(q)F_c`; laws that
need it hold the environment as their force-sensor model and call its
``contact_force(model, q, dq)`` (see :class:`roboctrl.simulation.environment.CompliantSurface`).

The three task-space laws share one form, :math:`\\tau = M J^{-1}y + n(q, \\dot q) + J^T w`
(:meth:`_TaskLaw._task_torque`), with :math:`y` and :math:`w` of each law. Their kernels
(``kernel(n)``) compute the same form on one state, with the force sensor's kernel
(``environment.force_kernel()``) on the nominal model's kinematics, as the numpy methods
call ``contact_force`` with the nominal model.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_positive, as_vector, describe
from ..errors import DimensionError, InfeasibleError, ModelError
from ..trajectory import Reference, as_reference, as_setpoint
from .base import JointLaw, matvec
from .regulation import _nominal_kernel, _part_kernel, pd_kernel

if TYPE_CHECKING:
    from ..kernel import LawKernel, ModelKernel, ReferenceKernel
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

    def kernel(self) -> ReferenceKernel:
        """The kernel of the reference it views (the same derivatives)."""
        from ..kernel import NoKernel

        make = getattr(self.base, "kernel", None)
        if not callable(make):
            raise NoKernel(f"the reference {type(self.base).__name__} has no compiled kernel")
        return make()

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

    def _task_torque(self, q, dq, J, y, w):
        """:math:`\\tau = M J^{-1}y + n(q, \\dot q) + J^T w` of the nominal model."""
        md = self.model
        return matvec(md.inertia(q), _solve(J, y)) + md.bias(q, dq) + matvec(_T(J), w)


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

    Computed as (:math:`J^T M_p M_d^{-1} = M J^{-1} M_d^{-1}` and
    :math:`M J^{-1} M_p^{-1} = J^T`)

    .. math::

        \\tau = M J^{-1}\\left[\\ddot p_d + M_d^{-1}(D_d\\dot e + K_d e + F_c) - \\dot J\\dot q
               \\right] + n - J^T F_c,\\qquad
        \\tau_{M_d = M_p} = M J^{-1}(\\ddot p_d - \\dot J\\dot q) + n + J^T(D_d\\dot e + K_d e).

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
        p, dp, J, Jdq = self._kin(q, dq)
        r, dr, ddr = self.reference.evaluate(t)
        spring = matvec(self.Dd, dr - dp) + matvec(self.Kd, r - p)
        if self.robot_inertia:
            return self._task_torque(q, dq, J, ddr - Jdq, spring)
        Fc = np.asarray(self.environment.contact_force(self.model, q, dq), float)
        return self._task_torque(q, dq, J, ddr + _solve(self.Md, spring + Fc) - Jdq, -Fc)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_task_kernel`), with the parameters ``Dd``, ``Kd`` and
        (unless ``Md="robot"``) ``Md`` (m, m), the reference's, the force sensor's
        (``environment.``) and ``model.p``."""
        return _task_kernel(self, n, "impedance_robot" if self.robot_inertia else "impedance")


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

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: the kernel of :func:`~roboctrl.control.regulation.pd_kernel`
        (:math:`K_P(q_d - q) - K_D\\dot q + \\hat g(q)`, its parameters) less
        :math:`J^T F_c` of the force sensor's kernel (parameters ``environment.``)."""
        return _pd_contact_kernel(self, n)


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
        env = self.environment
        p, dp, J, Jdq = self._kin(q, dq)
        sd, dsd, ddsd = (x[..., 0] for x in self.s_d.evaluate(t))
        tt, nn = env.tangent, env.normal
        Fc = np.asarray(env.contact_force(self.model, q, dq), float)
        a_t, a_n = hybrid_accelerations(sd, dsd, ddsd, (p - env.point) @ tt, dp @ tt, dp @ nn,
                                        self.f_d - Fc @ nn, z[..., 0], self.Kp_t, self.Kd_t,
                                        self.Kf, self.Ki, self.Kd_n, self.stiffness)
        a = a_t[..., None] * tt + a_n[..., None] * nn
        return self._task_torque(q, dq, J, a - Jdq, -Fc)

    def state_derivative(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        return self.force_error(np.asarray(q, float), np.asarray(dq, float))[..., None]

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_task_kernel`), with the parameters ``f_d``, ``Kp_t``,
        ``Kd_t``, ``Kf``, ``Ki``, ``Kd_n``, ``stiffness`` (:math:`\\hat k`), those of
        ``s_d`` (``reference.``), the force sensor's (``environment.``) and ``model.p``."""
        return _task_kernel(self, n, "hybrid")


def hybrid_accelerations(sd: Any, dsd: Any, ddsd: Any, s: Any, ds: Any, dpn: Any, e_f: Any,
                         z: Any, Kp_t: float, Kd_t: float, Kf: float, Ki: float, Kd_n: float,
                         k_hat: float) -> tuple[Any, Any]:
    """The task-frame accelerations of :class:`HybridForceMotion` (§16),

    .. math::

        a_t = \\ddot s_d + K_{D,t}(\\dot s_d - \\dot s) + K_{P,t}(s_d - s),\\qquad
        a_n = -K_{D,n}\\dot p_n - \\hat k^{-1}(K_F e_f + K_I z),

    on scalars or arrays (``dpn`` = :math:`\\dot p_n`, ``z`` = :math:`\\int e_f`): the one
    body of the law's numpy torque and of its kernel.

    >>> hybrid_accelerations(1.0, 0.0, 0.0, 0.5, 0.0, 0.0, 2.0, 0.0, 10.0, 1.0, 5.0, 1.0, 1.0, 10.0)
    (5.0, -1.0)
    """
    a_t = ddsd + Kd_t * (dsd - ds) + Kp_t * (sd - s)
    a_n = -Kd_n * dpn - (Kf * e_f + Ki * z) / k_hat
    return a_t, a_n


# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel)
# ---------------------------------------------------------------------------------------
def _gauss_solve(A, off, n, b):
    """``b ← A⁻¹ b`` for the n×n matrix ``A`` stored row-major at ``A[off:off+n*n]``, by
    Gaussian elimination with partial pivoting (LAPACK's ``gesv`` of ``np.linalg.solve``);
    ``A`` is overwritten. A singular ``A`` gives non-finite values, which stop the run."""
    for k in range(n):
        piv, big = k, abs(A[off + k * n + k])
        for i in range(k + 1, n):
            if abs(A[off + i * n + k]) > big:
                piv, big = i, abs(A[off + i * n + k])
        if piv != k:
            for j in range(k, n):
                a, c = off + k * n + j, off + piv * n + j
                A[a], A[c] = A[c], A[a]
            b[k], b[piv] = b[piv], b[k]
        for i in range(k + 1, n):
            lik = A[off + i * n + k] / A[off + k * n + k]
            for j in range(k + 1, n):
                A[off + i * n + j] -= lik * A[off + k * n + j]
            b[i] -= lik * b[k]
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= A[off + i * n + j] * b[j]
        b[i] = acc / A[off + i * n + i]


def _kinematic_kernel(law: Any, n: int, jacobian_dot: bool) -> ModelKernel:
    """The nominal model's kernel with the kinematics the law's kernel calls, or
    :class:`~roboctrl.kernel.NoKernel` saying why not."""
    from ..kernel import NoKernel

    mk = _nominal_kernel(law, law.model, n)
    if mk.forward_kinematics is None or mk.jacobian is None or (
            jacobian_dot and mk.jacobian_dot is None):
        raise NoKernel(f"{type(law).__name__} compiles on nominal models whose kernel has "
                       f"forward_kinematics, jacobian{' and jacobian_dot' * jacobian_dot}, "
                       f"not on the {type(law.model).__name__}")
    return mk


def _sensor_kernel(law: Any, mk: ModelKernel) -> Any:
    """The kernel of the law's force sensor (``environment.force_kernel()``), or
    :class:`~roboctrl.kernel.NoKernel` saying why not."""
    from ..kernel import NoKernel

    env, name = law.environment, type(law).__name__
    make = getattr(env, "force_kernel", None)
    if not callable(make):
        raise NoKernel(f"the force sensor {type(env).__name__} of {name} has no compiled "
                       f"kernel (a sensor opts in with force_kernel(), as CompliantSurface "
                       f"does)")
    sk = make()
    if sk.d > mk.task_dim:
        raise NoKernel(f"the force sensor of {name} is given in {sk.d} task coordinates, the "
                       f"nominal model's kernel has {mk.task_dim}")
    return sk


def _pd_contact_kernel(law: PDContactForceCancellation, n: int) -> LawKernel:
    """:class:`PDContactForceCancellation` compiled: :math:`u = u_{PD+g} - J^T F_c`."""
    from ..kernel import LawKernel, kernel_key, memo

    base = pd_kernel(law, n, np.zeros(n), law.model)
    mk = _kinematic_kernel(law, n, False)
    sk = _sensor_kernel(law, mk)
    parts = (n, base.params.size, base.params.offset("model.p"), base, mk, sk)
    key = kernel_key(_pd_contact_factory, *parts)
    return LawKernel(fn=memo(key, lambda: _pd_contact_factory(*parts)), key=key,
                     params=base.params + sk.params.prefixed("environment."),
                     work=base.work + mk.task_dim * (n + 1), nominal=mk)


def _pd_contact_factory(n, EP, PM, base, mk, sk):
    from ..kernel import jit, matrix_view

    view = matrix_view()
    pd, fk, jac = base.fn, mk.forward_kinematics, mk.jacobian
    normal, joint_force = sk.normal, sk.joint_force
    m, NP, NE = mk.task_dim, mk.p.shape[0], sk.params.size
    WX, WJ = base.work, base.work + m

    def pd_contact(t, q, dq, z, P, u, dz, w):
        pd(t, q, dq, z, P, u, dz, w)
        p, E = P[PM:PM + NP], P[EP:EP + NE]
        x, J = w[WX:WX + m], view(w, WJ, m, n)
        fk(q, p, x)
        jac(q, p, J)
        joint_force(J, -normal(x, J, dq, E), E, u)

    return jit(pd_contact, cache=False)


def _task_kernel(law: ImpedanceControl | HybridForceMotion, n: int, kind: str) -> LawKernel:
    """The kernel of a task-space law (``kind``: ``"impedance"``, ``"impedance_robot"``
    — :math:`M_d = M_p` — or ``"hybrid"``): :func:`_task_factory`, or
    :class:`~roboctrl.kernel.NoKernel` saying why not.

    Parameter row: the law's own (``Dd``, ``Kd`` [, ``Md``] (m, m); or ``f_d``, ``Kp_t``,
    ``Kd_t``, ``Kf``, ``Ki``, ``Kd_n``, ``stiffness``), its reference's (``reference.``;
    :math:`s_d` for the hybrid law), the force sensor's (``environment.``, unless
    :math:`M_d = M_p`) and the nominal model's ``model.p``.
    """
    from ..kernel import LawKernel, NoKernel, Params, kernel_key, memo

    mk = _kinematic_kernel(law, n, True)
    m, name = law.m, type(law).__name__
    if kind == "hybrid":
        rk = _part_kernel(law, law.s_d, "reference s_d", 1, "coordinate")
        params = Params.of(**{k: (getattr(law, k), ()) for k in (
            "f_d", "Kp_t", "Kd_t", "Kf", "Ki", "Kd_n", "stiffness")})
    else:
        rk = _part_kernel(law, law.reference, "reference", m, "coordinates")
        gains = ("Dd", "Kd") if kind == "impedance_robot" else ("Dd", "Kd", "Md")
        params = Params.of(**{k: (getattr(law, k), (m, m)) for k in gains})
    LP = params.size
    params = params + rk.params.prefixed("reference.")
    sk = None
    if kind != "impedance_robot":
        sk = _sensor_kernel(law, mk)
        if kind == "impedance" and sk.d != m:
            raise NoKernel(f"{name}: the force sensor is given in {sk.d} task coordinates, "
                           f"the law's M_d in {m}")
        params = params + sk.params.prefixed("environment.")
    params = params + Params.of(**{"model.p": (mk.p, mk.p.shape)})
    parts = (n, kind, LP, rk.params.size, 0 if sk is None else sk.params.size,
             mk.p.shape[0], rk, mk, sk)
    key = kernel_key(_task_factory, *parts)
    return LawKernel(fn=memo(key, lambda: _task_factory(*parts)), key=key, params=params,
                     state_size=int(kind == "hybrid"), work=_task_offsets(n, rk.n)[-1],
                     nominal=mk)


def _task_offsets(n, nr):
    """Where the terms of :func:`_task_factory` lie in its scratch ``w``: M̂ (then Ŝ), J,
    J̇, J's elimination and M_d's factorisation (n·n each), then p, ṗ, y, the spring
    (then M_d⁻¹(…)), Jᵀw, ĝ, f̂ (n each), the reference's derivatives (4 nr) and its
    time; the last entry is the size."""
    NN = n * n
    X = 5 * NN
    R = X + 7 * n
    return (NN, 2 * NN, 3 * NN, 4 * NN) + tuple(X + k * n for k in range(7)) + (
        R, R + 4 * nr, R + 4 * nr + 1)


def _task_factory(n, kind, LP, NR, NE, NP, rk, mk, sk):
    """:math:`\\tau = \\hat M J^{-1}y + \\hat S\\dot q + \\hat g + \\hat F_v\\dot q + J^T w`
    (:meth:`_TaskLaw._task_torque`) with the law's :math:`y, w` (see the laws' numpy
    torques, whose formulas these restate term by term)."""
    from ..kernel import cholesky_solve, jit, matrix_view, memo

    view = matrix_view()
    chol = cholesky_solve()
    gauss = memo("roboctrl.control.interaction.gauss_solve", lambda: jit(_gauss_solve))
    hybrid = memo("roboctrl.control.interaction.hybrid_accelerations",
                  lambda: jit(hybrid_accelerations))
    WJ, WJD, WLU, WMD, WX, WDP, WY, WS, WV, WG, WF, WR, WT, _ = _task_offsets(n, rk.n)
    NN, NRF = n * n, rk.n
    RP, EP = LP, LP + NR
    PM = EP + NE
    HYBRID, ROBOT = kind == "hybrid", kind == "impedance_robot"
    ref, fk, jac, jacd = rk.fn, mk.forward_kinematics, mk.jacobian, mk.jacobian_dot
    inertia, coriolis, gravity, friction = (mk.inertia, mk.coriolis_matrix, mk.gravity,
                                            mk.friction)
    normal, joint_force, D = (None, None, 0) if sk is None else (sk.normal, sk.joint_force,
                                                                  sk.d)

    def task_law(t, q, dq, z, P, u, dz, w):
        if t != w[WT]:  # the reference once per time (RK4's stages 2 and 3 share it)
            ref(t, P[RP:RP + NR], w[WR:WR + 4 * NRF])
            w[WT] = t
        p = P[PM:PM + NP]
        M, J, Jd = view(w, 0, n, n), view(w, WJ, n, n), view(w, WJD, n, n)
        x, dp, y, s, v = (w[WX:WX + n], w[WDP:WDP + n], w[WY:WY + n], w[WS:WS + n],
                          w[WV:WV + n])
        fk(q, p, x)
        jac(q, p, J)
        jacd(q, dq, p, Jd)
        for i in range(n):  # ṗ = J q̇; y holds J̇ q̇ until the law's y replaces it
            a, b = 0.0, 0.0
            for j in range(n):
                a += J[i, j] * dq[j]
                b += Jd[i, j] * dq[j]
            dp[i] = a
            y[i] = b
            v[i] = 0.0
        if HYBRID:  # y = t̂ a_t + n̂ a_n − J̇ q̇, w = −J^T F_c, ż = f_d − f
            E = P[EP:EP + NE]
            f = normal(x, J, dq, E)
            n0, n1 = E[D], E[D + 1]
            t0, t1 = -n1, n0
            a_t, a_n = hybrid(w[WR], w[WR + 1], w[WR + 2],
                              (x[0] - E[0]) * t0 + (x[1] - E[1]) * t1,
                              dp[0] * t0 + dp[1] * t1, dp[0] * n0 + dp[1] * n1,
                              P[0] - ((f * n0) * n0 + (f * n1) * n1), z[0],
                              P[1], P[2], P[3], P[4], P[5], P[6])
            y0 = (a_t * t0 + a_n * n0) - y[0]
            y[1] = (a_t * t1 + a_n * n1) - y[1]
            y[0] = y0
            joint_force(J, -f, E, v)
            dz[0] = P[0] - f
        else:  # the spring D_d(ṗ_d − ṗ) + K_d(p_d − p)
            for i in range(n):
                a, b = 0.0, 0.0
                for j in range(n):
                    a += P[i * n + j] * (w[WR + n + j] - dp[j])
                    b += P[NN + i * n + j] * (w[WR + j] - x[j])
                s[i] = a + b
            if ROBOT:  # y = p̈_d − J̇ q̇, w = J^T(spring)
                for j in range(n):
                    y[j] = w[WR + 2 * n + j] - y[j]
                    acc = 0.0
                    for i in range(n):
                        acc += J[i, j] * s[i]
                    v[j] = acc
            else:  # y = p̈_d + M_d⁻¹(spring + F_c) − J̇ q̇, w = −J^T F_c
                E = P[EP:EP + NE]
                f = normal(x, J, dq, E)
                for i in range(n):
                    s[i] += f * E[D + i]
                for k in range(NN):
                    w[WMD + k] = P[2 * NN + k]
                chol(w, WMD, n, s)
                for i in range(n):
                    y[i] = (w[WR + 2 * n + i] + s[i]) - y[i]
                joint_force(J, -f, E, v)
        # τ = M̂ J⁻¹ y + ((Ŝ q̇ + ĝ) + F̂_v q̇) + w
        for k in range(NN):
            w[WLU + k] = w[WJ + k]
        gauss(w, WLU, n, y)
        inertia(q, p, M)
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += M[i, j] * y[j]
            u[i] = acc
        coriolis(q, dq, p, M)
        gravity(q, p, w[WG:WG + n])
        friction(dq, p, w[WF:WF + n])
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += M[i, j] * dq[j]
            u[i] = u[i] + ((acc + w[WG + i]) + w[WF + i]) + v[i]

    return jit(task_law, cache=False)
