"""Cartesian control: feedback linearisation in task space and the path-aligned task frame (§13).

Both laws compute a commanded end-effector acceleration :math:`\\ddot p_{cmd}` and map it to
joint accelerations through the Jacobian of their own nominal model,

.. math::

    a = J^{\\#}(\\ddot p_{cmd} - \\dot J\\dot q) + (I - J^{\\#}J)\\,a_0,\\qquad
    u = M(q)a + c(q, \\dot q) + g(q) + F_v\\dot q,

with :math:`J^{\\#} = J^{-1}` for a square Jacobian, :math:`J^T(JJ^T)^{-1}` for a redundant
arm (then :math:`a_0` is a user-chosen null-space acceleration, e.g. joint damping
:math:`a_0 = -K_0\\dot q`), and, near a singularity, the damped least-squares inverse
:math:`J^T(JJ^T + \\lambda^2 I)^{-1}` with the variable damping
:math:`\\lambda^2 = \\lambda_{max}^2\\,(1 - (\\sigma_{min}/\\varepsilon)^2)` when the
singularity measure (smallest singular value :math:`\\sigma_{min}` of :math:`J`, or the
manipulability :math:`\\sqrt{\\det JJ^T}`) falls below the threshold :math:`\\varepsilon`.
The damping is continuous in the state (no switching) and is reported after a run by
:meth:`diagnose` as a warning carrying the times the arm entered and left the damped region
(computed from the run's states, so the compiled path reports the same warnings).

Both laws compile (``kernel(n)``) on a planar task with a nominal model whose kernel has
the kinematics, a reference with a kernel and no null-space term or :class:`JointDamping`;
the damped inverse of the 2 × n Jacobian is then taken in closed form.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array, as_gain, as_positive, check_finite
from ..errors import DimensionError, ParameterError
from ..trajectory.base import as_time
from ..trajectory.cartesian import CartesianReference, frame_from_derivatives, path_frame
from .base import JointLaw, matvec

if TYPE_CHECKING:
    from ..kernel import LawKernel
    from ..models.base import RobotModel
    from ..trajectory.base import Reference

__all__ = ["CartesianFeedbackLinearization", "TaskFrameControl", "JointDamping"]

_MEASURES = ("singular_value", "manipulability")


class JointDamping:
    """The null-space acceleration :math:`a_0 = -K_0\\dot q` (joint damping of self-motion).

    >>> JointDamping(2.0)(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, -1.0])
    array([-2., -0.,  2.])
    """

    def __init__(self, K0: ArrayLike, n: int | None = None):
        K0 = check_finite("K0", as_array("K0", K0))
        self.n = n if n is not None else (K0.shape[-1] if K0.ndim else None)
        if self.n is None:  # a scalar for any number of joints: k0 ≥ 0
            K0 = as_positive("K0", K0, shape=(), strict=False)
        else:  # symmetric positive semi-definite: damping, never energy injection
            K0 = as_gain("K0", K0, int(self.n), definite="semi")
        self.K0 = K0

    def __call__(self, t, q, dq):
        dq = np.asarray(dq, float)
        K0 = self.K0 if self.K0.ndim >= 2 else as_gain("K0", self.K0, dq.shape[-1])
        return -matvec(K0, dq)

    def __repr__(self):
        return f"JointDamping(K0={self.K0.tolist()})"


def _measure(J, kind):
    if kind == "singular_value":
        return np.linalg.svd(J, compute_uv=False)[..., -1]
    JJt = np.matmul(J, np.swapaxes(J, -1, -2))
    return np.sqrt(np.maximum(np.linalg.det(JJt), 0.0))


def _damped_gains(s, mu, threshold, damping):
    """:math:`\\lambda^2` and the inverse gains :math:`\\sigma_i/(\\sigma_i^2 + \\lambda^2)`.

    ``s`` are the singular values ``(..., r)``, ``mu`` the singularity measure ``(...)``.
    ``threshold`` None: constant damping :math:`\\lambda^2 = ` ``damping``²; > 0: the
    variable damping :math:`\\lambda_{max}^2(1 - (\\mu/\\varepsilon)^2)` below it, 0 above;
    0: no damping. A zero singular value without damping gets gain 0 (the Moore–Penrose
    limit) instead of a division by zero.
    """
    if threshold is None:
        lam2 = np.full(np.shape(mu), damping**2)
    elif threshold > 0:
        r = np.clip(mu / threshold, 0.0, 1.0)
        lam2 = np.where(mu < threshold, damping**2 * (1.0 - r**2), 0.0)
    else:
        lam2 = np.zeros_like(mu)
    denom = s**2 + lam2[..., None]
    return lam2, np.divide(s, denom, out=np.zeros_like(s), where=denom > 0)


def _damped_solve(J, b, threshold, damping, measure):
    """:math:`J^{\\#}b` (damped when the measure is below the threshold) and the projector.

    Returns ``(x, P, lam2, mu)``: the solution, :math:`I - J^{\\#}J` (exact, from the
    damped inverse when damping is active), the damping :math:`\\lambda^2` and the measure.
    """
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    mu = s[..., -1] if measure == "singular_value" else np.prod(s, axis=-1)
    lam2, f = _damped_gains(s, mu, threshold, damping)
    Utb = np.einsum("...ji,...j->...i", U, b)
    x = np.einsum("...ji,...j->...i", Vt, f * Utb)
    w = s * f  # σ²/(σ² + λ²)
    n = J.shape[-1]
    P = np.eye(n) - np.einsum("...ki,...k,...kj->...ij", Vt, w, Vt)
    return x, P, lam2, mu


def _intervals(t, mask):
    """Start/end times of the runs of True in ``mask`` (shape (T,))."""
    out = []
    k, T = 0, len(mask)
    while k < T:
        if mask[k]:
            j = k
            while j + 1 < T and mask[j + 1]:
                j += 1
            out.append((k, j))
            k = j + 1
        else:
            k += 1
    return out


class _CartesianLaw(JointLaw):
    """Shared plumbing: nominal model, inverse with damping and null space, diagnostics."""

    def _setup(self, model, reference, null_space, damping_threshold, damping, measure, law):
        self.model = self._need(model, "inertia", "coriolis", "gravity", "forward_kinematics",
                                "jacobian", "jacobian_dot", "inverse_dynamics", law=law)
        self.n = int(model.n)
        if not hasattr(reference, "derivatives") or getattr(reference, "space", None) != "task":
            raise ParameterError(
                f"reference: expected a task-space reference (space = 'task', e.g. "
                f"roboctrl.trajectory.Circle), got {reference!r}"
            )
        m = int(reference.n)
        task = int(np.shape(model.forward_kinematics(np.zeros(self.n)))[-1])
        if m > task or m > self.n:
            raise DimensionError(
                f"reference: expected dimension ≤ {min(task, self.n)} (the task space of "
                f"{type(model).__name__} with {self.n} joints), got {m}"
            )
        self.m, self.reference = m, reference
        if measure not in _MEASURES:
            raise ParameterError(f"measure: expected one of {_MEASURES}, got {measure!r}")
        self.measure = measure
        self.damping_threshold = float(as_positive("damping_threshold", damping_threshold,
                                                   shape=(), strict=False))
        self.damping = float(as_positive("damping", damping, shape=(), strict=False))
        if self.damping_threshold > 0 and self.damping == 0:
            raise ParameterError(
                "damping: expected a positive value when damping_threshold > 0, got 0"
            )
        if null_space is not None:
            if m == self.n:
                raise ParameterError(
                    f"null_space: the arm has {self.n} joints for a {m}-D task, so J has no "
                    f"null space; expected None, got {null_space!r}"
                )
            if not callable(null_space):
                null_space = JointDamping(as_gain("K0", null_space, self.n, definite="semi"))
        self.null_space = null_space

    # -- kinematics of the nominal model ----------------------------------------------
    def _kin(self, q, dq):
        m = self.m
        p = self.model.forward_kinematics(q)[..., :m]
        J = self.model.jacobian(q)[..., :m, :]
        dp = matvec(J, dq)
        dJdq = matvec(self.model.jacobian_dot(q, dq)[..., :m, :], dq)
        return p, dp, J, dJdq

    def commanded_acceleration(self, t, q, dq):  # pragma: no cover - abstract
        raise NotImplementedError

    def joint_acceleration(self, t, q, dq):
        """:math:`a = J^{\\#}(\\ddot p_{cmd} - \\dot J\\dot q) + (I - J^{\\#}J)a_0`."""
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        p, dp, J, dJdq = self._kin(q, dq)
        acc = self.commanded_acceleration(t, p, dp)
        J, b = np.broadcast_arrays(J, (acc - dJdq)[..., None])
        a, P, _, _ = _damped_solve(J, b[..., 0], self.damping_threshold, self.damping,
                                   self.measure)
        if self.null_space is not None:
            a = a + matvec(P, np.asarray(self.null_space(t, q, dq), float))
        return a

    def torque(self, t, q, dq, z):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        a = self.joint_acceleration(t, q, dq)
        q, dq = np.broadcast_to(q, a.shape), np.broadcast_to(dq, a.shape)
        return self.model.inverse_dynamics(q, dq, a)

    # -- diagnostics ----------------------------------------------------------------
    def singularity_measure(self, q) -> np.ndarray:
        """The measure the damping watches (σ_min of J or √det(JJᵀ)), shape ``(...)``."""
        J = self.model.jacobian(np.asarray(q, float))[..., : self.m, :]
        return _measure(J, self.measure)

    def diagnose(self, result) -> list[str]:
        """Warnings for the simulator: when the damped least-squares inverse was active.

        One message per interval (per batch member) with the times the measure went below
        and back above the threshold, and its smallest value.
        """
        if self.damping_threshold <= 0 or len(result.t) == 0:
            return []
        mu = self.singularity_measure(result.q)  # (T, *batch)
        mu2 = mu.reshape(mu.shape[0], -1)
        name = "σ_min(J)" if self.measure == "singular_value" else "√det(JJᵀ)"
        msgs = []
        for b in range(mu2.shape[1]):
            idx = tuple(int(i) for i in np.unravel_index(b, mu.shape[1:]))
            who = f" (batch member {idx})" if mu.ndim > 1 else ""
            for i, j in _intervals(result.t, mu2[:, b] < self.damping_threshold):
                left = (f"left it at t = {result.t[j + 1]:.4g} s" if j + 1 < len(result.t)
                        else "was still in it at the end of the run")
                msgs.append(
                    f"{type(self).__name__}{who}: near a singularity the damped least-squares "
                    f"inverse was active: the arm entered the damped region "
                    f"({name} < {self.damping_threshold:g}) at t = {result.t[i]:.4g} s and "
                    f"{left}; min {name} = {mu2[i:j + 1, b].min():.3g}"
                )
        return msgs

    def __repr__(self):
        return (f"{type(self).__name__}(model={type(self.model).__name__}, "
                f"reference={self.reference!r})")


class CartesianFeedbackLinearization(_CartesianLaw):
    """Feedback linearisation in task space (formulary §13, corrections §13).

    .. math::

        \\ddot p_{cmd} = \\ddot p_d + K_D(\\dot p_d - \\dot p) + K_P(p_d - p),\\qquad
        a = J^{\\#}(\\ddot p_{cmd} - \\dot J\\dot q)\\ [+ (I - J^{\\#}J)a_0],\\qquad
        u = M a + c + g,

    so that with an exact model (and away from the damped region) the Cartesian error
    :math:`e = p_d - p` obeys :math:`\\ddot e + K_D\\dot e + K_P e = 0`.

    Parameters
    ----------
    model : RobotModel
        The law's own nominal model (:math:`M, c, g, J, \\dot J`).
    Kp, Kd : scalar, (m,) or (..., m, m)
        Symmetric positive definite task-space gains [1/s², 1/s] (leading axes: a batch).
    reference : CartesianReference
        :math:`p_d(t)` with ``space = "task"`` and dimension ``m`` (the first ``m``
        coordinates of ``model.forward_kinematics``).
    null_space : callable ``(t, q, dq) -> (..., n)``, gain, or None
        The null-space acceleration :math:`a_0` of a redundant arm; a gain ``K0`` means
        :class:`JointDamping` :math:`a_0 = -K_0\\dot q`.
    damping_threshold : float
        :math:`\\varepsilon`: damping starts when the measure falls below it (0 disables).
    damping : float
        :math:`\\lambda_{max}`, the damping at the singularity itself.
    measure : {"singular_value", "manipulability"}

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.trajectory import Circle
    >>> robot = Planar2R()
    >>> law = CartesianFeedbackLinearization(robot, 100.0, 20.0, Circle([1.0, 0.5], 0.3, 1.0))
    >>> law.torque(0.0, [0.3, 0.9], [0.0, 0.0], None).shape
    (2,)
    """

    EQUATION = (r"u = M(q)J^{\#}\left(\ddot p_d + K_D(\dot p_d - \dot p) + K_P(p_d - p) "
                r"- \dot J\dot q\right) + c(q,\dot q) + g(q)")

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike,
                 reference: Reference | ArrayLike, *, null_space: Any = None,
                 damping_threshold: float = 1e-2, damping: float = 5e-2,
                 measure: str = "singular_value"):
        self._setup(model, reference, null_space, damping_threshold, damping, measure,
                    "CartesianFeedbackLinearization")
        self._gains(self.m, Kp=Kp, Kd=Kd)
        self._freeze()

    def commanded_acceleration(self, t: ArrayLike, p: ArrayLike, dp: ArrayLike) -> np.ndarray:
        """:math:`\\ddot p_{cmd} = \\ddot p_d + K_D(\\dot p_d - \\dot p) + K_P(p_d - p)`."""
        p_d, dp_d, ddp_d = self.reference.evaluate(t)
        return ddp_d + matvec(self.Kd, dp_d - dp) + matvec(self.Kp, p_d - p)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_cartesian_kernel`), with the parameters ``Kp``, ``Kd``
        (2, 2)."""
        return _cartesian_kernel(self, n, self.Kp, self.Kd)


class TaskFrameControl(_CartesianLaw):
    """Decoupled tangential/normal tracking in the path-aligned frame (corrections §13).

    With :math:`R = R(\\theta_t) = [\\hat t\\ \\hat n]` of the reference
    (:func:`~roboctrl.trajectory.path_frame`), :math:`e = p_d - p`, :math:`e_t = R^T e`,
    :math:`\\dot e_t = R^T\\dot e + \\dot R^T e`,

    .. math::

        \\ddot p_{cmd} = \\ddot p_d + R\\left[K_{D,t}\\dot e_t + K_{P,t}e_t
           + 2\\dot R^T\\dot e + \\ddot R^T e\\right],

    then :math:`a` and :math:`u` as in :class:`CartesianFeedbackLinearization`. With an
    exact model :math:`\\ddot e_t + K_{D,t}\\dot e_t + K_{P,t}e_t = 0`: the tangential and
    normal errors are decoupled when the gains are diagonal. ``rotating_terms=False``
    drops :math:`2\\dot R^T\\dot e + \\ddot R^T e` (the usual mistake), which couples them.

    Parameters
    ----------
    model : RobotModel
    Kp_t, Kd_t : scalar, (2,) or (..., 2, 2)
        Gains on the (tangential, normal) components.
    reference : planar CartesianReference with :math:`\\dot p_d \\neq 0`
    rotating_terms : bool
    null_space, damping_threshold, damping, measure
        As in :class:`CartesianFeedbackLinearization`.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.trajectory import Circle
    >>> law = TaskFrameControl(Planar2R(), [100.0, 400.0], [20.0, 40.0],
    ...                        Circle([1.0, 0.5], 0.3, 1.0))
    >>> law.torque(0.0, [0.3, 0.9], [0.0, 0.0], None).shape
    (2,)
    """

    EQUATION = (r"\ddot p_{cmd} = \ddot p_d + R\left[K_{D,t}\dot e_t + K_{P,t}e_t + "
                r"2\dot R^T\dot e + \ddot R^T e\right],\ u = MJ^{\#}(\ddot p_{cmd} - "
                r"\dot J\dot q) + c + g")

    def __init__(self, model: RobotModel, Kp_t: ArrayLike, Kd_t: ArrayLike,
                 reference: Reference | ArrayLike, *, rotating_terms: bool = True,
                 null_space: Any = None, damping_threshold: float = 1e-2, damping: float = 5e-2,
                 measure: str = "singular_value"):
        self._setup(model, reference, null_space, damping_threshold, damping, measure,
                    "TaskFrameControl")
        if self.m != 2:
            raise DimensionError(
                f"reference: the task frame needs a planar (2-D) reference, got dimension {self.m}"
            )
        path_frame(reference, 0.0)  # fail now, with the reason, if the frame is undefined
        self._gains(2, Kp_t=Kp_t, Kd_t=Kd_t)
        self.rotating_terms = bool(rotating_terms)
        own = getattr(type(reference), "path_frame", None)
        self._generic_frame = own is None or own is CartesianReference.path_frame
        self._freeze()

    def commanded_acceleration(self, t: ArrayLike, p: ArrayLike, dp: ArrayLike) -> np.ndarray:
        t = as_time(t)
        p_d, dp_d, ddp_d, jerk = self.reference.derivatives(t, 3)
        fr = (frame_from_derivatives(t, dp_d, ddp_d, jerk) if self._generic_frame
              else self.reference.path_frame(t))
        Rt, dRt, ddRt = (np.swapaxes(x, -1, -2) for x in (fr.R, fr.dR, fr.ddR))
        e, de = p_d - p, dp_d - dp
        e_t = matvec(Rt, e)
        de_t = matvec(Rt, de) + matvec(dRt, e)
        inner = matvec(self.Kd_t, de_t) + matvec(self.Kp_t, e_t)
        if self.rotating_terms:
            inner = inner + 2.0 * matvec(dRt, de) + matvec(ddRt, e)
        return ddp_d + matvec(fr.R, inner)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_cartesian_kernel`), with the parameters ``Kp``, ``Kd``
        (2, 2) (the gains ``Kp_t``, ``Kd_t``) and ``rotating_terms``. The frame is
        :math:`\\theta_t = \\operatorname{atan2}(\\dot y_d, \\dot x_d)` of the reference's kernel
        (up to the jerk) when the reference's speed never vanishes
        (``reference.speed_may_vanish()`` is empty), or the fixed angle ``frame_angle`` of
        the reference's kernel when the reference has its own path frame (a
        :class:`~roboctrl.trajectory.Segment`)."""
        return _cartesian_kernel(self, n, self.Kp_t, self.Kd_t,
                                 frame="atan2" if self._generic_frame else "fixed")



# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel)
# ---------------------------------------------------------------------------------------
def _cartesian_kernel(law, n, Kp, Kd, frame=None):
    """The kernel of a Cartesian law on a planar task (``frame`` None: task-space feedback
    linearisation; ``"atan2"`` or ``"fixed"``: the task frame), or
    :class:`~roboctrl.kernel.NoKernel` saying why not.

    Parameter row: ``Kp``, ``Kd`` (2, 2), ``damping_threshold``, ``damping``,
    ``manipulability`` (1.0 for the measure √det JJᵀ, 0.0 for σ_min), ``rotating_terms``,
    ``K0`` (n, n) with a :class:`JointDamping` null-space term, the reference's parameters
    (``reference.``) and the nominal model's ``model.p``.
    """
    from ..kernel import LawKernel, NoKernel, Params, kernel_key, memo
    from .regulation import _nominal_kernel

    name = type(law).__name__
    mk = _nominal_kernel(law, law.model, n)
    if mk.forward_kinematics is None or mk.jacobian is None or mk.jacobian_dot is None:
        raise NoKernel(f"{name} compiles on nominal models whose kernel has "
                       f"forward_kinematics, jacobian and jacobian_dot (the closed-form models "
                       f"Planar2R, PlanarArm, CartesianRobot and the generated models), not on "
                       f"the {type(law.model).__name__}")
    if law.m != 2:
        raise NoKernel(f"{name} compiles for a planar (2-D) task, got dimension {law.m}")
    ref = law.reference
    make = getattr(ref, "kernel", None)
    if not callable(make):
        raise NoKernel(f"the task reference {type(ref).__name__} has no compiled kernel "
                       f"(Segment, Ellipse and Circle have)")
    rk = make()
    if frame == "atan2":
        vanish = getattr(ref, "speed_may_vanish", None)
        why = vanish() if callable(vanish) else (
            f"the speed of {type(ref).__name__} is not known to stay away from zero")
        if why:
            raise NoKernel(f"{name}: {why} (the path frame is undefined there)")
        if rk.order < 3:
            raise NoKernel(f"{name}: the kernel of the task reference {type(ref).__name__} "
                           f"has no jerk (order {rk.order}), which the path frame needs")
    elif frame == "fixed" and "frame_angle" not in rk.params.names:
        raise NoKernel(f"{name}: the path frame of {type(ref).__name__} has no compiled "
                       f"kernel (a fixed frame is the parameter frame_angle of the "
                       f"reference's kernel)")
    ns = law.null_space
    if ns is not None and type(ns) is not JointDamping:
        raise NoKernel(f"the null-space term {type(ns).__name__} of {name} has no compiled "
                       f"kernel (JointDamping has)")
    params = Params.of(Kp=(Kp, (2, 2)), Kd=(Kd, (2, 2)),
                       damping_threshold=(law.damping_threshold, ()),
                       damping=(law.damping, ()),
                       manipulability=(float(law.measure == "manipulability"), ()),
                       rotating_terms=(float(getattr(law, "rotating_terms", False)), ()))
    if ns is not None:
        K0 = np.asarray(ns.K0, float)
        params = params + Params.of(K0=(K0 * np.eye(n) if K0.ndim == 0 else K0, (n, n)))
    RP = params.size
    FA = RP + rk.params.offset("frame_angle") if frame == "fixed" else -1
    params = (params + rk.params.prefixed("reference.")
              + Params.of(**{"model.p": (mk.p, mk.p.shape)}))
    parts = (n, frame, ns is not None, RP, FA, rk, mk)
    key = kernel_key(_cartesian_factory, *parts)
    return LawKernel(fn=memo(key, lambda: _cartesian_factory(*parts)), key=key,
                     params=params, work=_cartesian_work(n, mk), nominal=mk)


def _cartesian_offsets(n, mk):
    """Where the kernel's terms lie in its scratch ``w``: M̂ (then Ŝ; n·n), J, J̇ (m·n
    each, m the model's task dimension), p (m), the reference's (p_d, ṗ_d, p̈_d, p⃛_d) (8)
    and its time, then a, a₀ (or Ŝq̇), J^#Ja₀ (or f̂), ĝ (n each)."""
    m = mk.task_dim
    J = n * n
    JD = J + m * n
    X = JD + m * n
    R = X + m
    T = R + 8
    A = T + 1
    return J, JD, X, R, T, A, A + n, A + 2 * n, A + 3 * n


def _cartesian_work(n, mk):
    return _cartesian_offsets(n, mk)[-1] + n


def _cartesian_factory(n, frame, null_space, RP, FA, rk, mk):
    """:math:`a = J^{\\#}(\\ddot p_{cmd} - \\dot J\\dot q) + (I - J^{\\#}J)a_0`,
    :math:`u = \\hat M a + \\hat S\\dot q + \\hat g + \\hat F_v\\dot q`, with :math:`\\ddot p_{cmd}`
    of the law (``frame``) and the damped inverse of the 2 × n Jacobian in closed form.

    The singular values of :math:`J` (2 × n) follow from :math:`\\sigma_1^2 + \\sigma_2^2 =
    \\|J\\|_F^2` and :math:`\\sigma_1\\sigma_2 = \\sqrt{\\det JJ^T}` (Cauchy–Binet: the sum of
    the squared 2 × 2 minors, free of cancellation), and :math:`J^T(JJ^T + \\lambda^2I)^{-1}`
    from the 2 × 2 inverse, :math:`\\det(JJ^T + \\lambda^2 I) = \\det JJ^T + \\lambda^2
    \\|J\\|_F^2 + \\lambda^4`."""
    import math

    from ..kernel import jit, matrix_view, matvec_add

    view = matrix_view()

    mva = matvec_add()
    m = mk.task_dim
    WJ, WJD, WX, WR, WT, WA, WB, WY, WG = _cartesian_offsets(n, mk)
    KD, EPS, LAM, MEAS, ROT, K0 = 4, 8, 9, 10, 11, 12
    NR = rk.params.size
    PM, NP = RP + NR, mk.p.shape[0]
    ref = rk.fn
    fk, jac, jacd = mk.forward_kinematics, mk.jacobian, mk.jacobian_dot
    inertia, coriolis, gravity, friction = (mk.inertia, mk.coriolis_matrix, mk.gravity,
                                            mk.friction)
    TASK_FRAME, FIXED, NULL = frame is not None, frame == "fixed", bool(null_space)

    def damped_apply(J, lam2, det, F, b0, b1, out):
        """out = Jᵀ(JJᵀ + λ²I)⁻¹ b; without damping at an exact singularity (det = 0) the
        Moore–Penrose limit of the rank-1 Jacobian, Jᵀb/‖J‖²_F (0 for J = 0), as the SVD
        of the numpy path gives."""
        if det > 0.0:
            g00, g01, g11 = 0.0, 0.0, 0.0
            for j in range(n):
                g00 += J[0, j] * J[0, j]
                g01 += J[0, j] * J[1, j]
                g11 += J[1, j] * J[1, j]
            y0 = ((g11 + lam2) * b0 - g01 * b1) / det
            y1 = ((g00 + lam2) * b1 - g01 * b0) / det
        elif F > 0.0:
            y0, y1 = b0 / F, b1 / F
        else:
            y0, y1 = 0.0, 0.0
        for j in range(n):
            out[j] = J[0, j] * y0 + J[1, j] * y1

    damped_apply = jit(damped_apply, cache=False)

    def cartesian(t, q, dq, z, P, u, dz, w):
        if t != w[WT]:  # the reference once per time (RK4's stages 2 and 3 share it)
            ref(t, P[RP:RP + NR], w[WR:WR + 8])
            w[WT] = t
        p = P[PM:PM + NP]
        J = view(w, WJ, m, n)
        Jd = view(w, WJD, m, n)
        fk(q, p, w[WX:WX + m])
        jac(q, p, J)
        jacd(q, dq, p, Jd)
        # e = p_d − p, ė = ṗ_d − J q̇ and J̇ q̇ on the two task coordinates
        dp0, dp1, h0, h1 = 0.0, 0.0, 0.0, 0.0
        for j in range(n):
            dp0 += J[0, j] * dq[j]
            dp1 += J[1, j] * dq[j]
            h0 += Jd[0, j] * dq[j]
            h1 += Jd[1, j] * dq[j]
        ex, ey = w[WR] - w[WX], w[WR + 1] - w[WX + 1]
        dex, dey = w[WR + 2] - dp0, w[WR + 3] - dp1
        if TASK_FRAME:
            # p̈_cmd = p̈_d + R[K_D,t ė_t + K_P,t e_t + 2Ṙᵀė + R̈ᵀe] in the path frame R(θ_t)
            if FIXED:
                th, dth, ddth = P[FA], 0.0, 0.0
            else:  # θ_t = atan2(ẏ_d, ẋ_d) and its derivatives (corrections §13)
                vx, vy = w[WR + 2], w[WR + 3]
                ax, ay = w[WR + 4], w[WR + 5]
                jx, jy = w[WR + 6], w[WR + 7]
                v2 = vx**2 + vy**2
                th = math.atan2(vy, vx)
                dth = (vx * ay - vy * ax) / v2
                ddth = (vx * jy - vy * jx) / v2 - 2.0 * dth * (vx * ax + vy * ay) / v2
            c, s = math.cos(th), math.sin(th)
            # R = [[c, −s], [s, c]], RE = [[−s, −c], [c, −s]], Ṙ = θ̇ RE, R̈ = θ̈ RE − θ̇² R
            r00, r01, r10, r11 = c, -s, s, c
            d00, d01, d10, d11 = dth * -s, dth * -c, dth * c, dth * -s
            w2 = dth**2
            e00, e01 = ddth * -s - w2 * c, ddth * -c - w2 * -s
            e10, e11 = ddth * c - w2 * s, ddth * -s - w2 * c
            et0, et1 = r00 * ex + r10 * ey, r01 * ex + r11 * ey
            det0 = (r00 * dex + r10 * dey) + (d00 * ex + d10 * ey)
            det1 = (r01 * dex + r11 * dey) + (d01 * ex + d11 * ey)
            in0 = (P[KD] * det0 + P[KD + 1] * det1) + (P[0] * et0 + P[1] * et1)
            in1 = (P[KD + 2] * det0 + P[KD + 3] * det1) + (P[2] * et0 + P[3] * et1)
            if P[ROT] != 0.0:
                in0 = in0 + 2.0 * (d00 * dex + d10 * dey) + (e00 * ex + e10 * ey)
                in1 = in1 + 2.0 * (d01 * dex + d11 * dey) + (e01 * ex + e11 * ey)
            acc0 = w[WR + 4] + (r00 * in0 + r01 * in1)
            acc1 = w[WR + 5] + (r10 * in0 + r11 * in1)
        else:  # p̈_cmd = p̈_d + K_D ė + K_P e
            acc0 = w[WR + 4] + (P[KD] * dex + P[KD + 1] * dey) + (P[0] * ex + P[1] * ey)
            acc1 = w[WR + 5] + (P[KD + 2] * dex + P[KD + 3] * dey) + (P[2] * ex + P[3] * ey)
        # the singularity measure and the variable damping λ²
        F, D2 = 0.0, 0.0
        for j in range(n):
            F += J[0, j] * J[0, j] + J[1, j] * J[1, j]
            for k in range(j + 1, n):
                mnr = J[0, j] * J[1, k] - J[0, k] * J[1, j]
                D2 += mnr * mnr
        D = math.sqrt(D2)
        smax = math.sqrt(0.5 * (F + math.sqrt(max(F * F - 4.0 * D2, 0.0))))
        mu = D if P[MEAS] != 0.0 else (D / smax if smax > 0.0 else 0.0)
        eps = P[EPS]
        lam2 = 0.0
        if eps > 0.0 and mu < eps:
            r = min(max(mu / eps, 0.0), 1.0)
            lam2 = P[LAM] ** 2 * (1.0 - r**2)
        det = D2 + lam2 * F + lam2 * lam2
        a = w[WA:WA + n]
        damped_apply(J, lam2, det, F, acc0 - h0, acc1 - h1, a)
        if NULL:  # a += a₀ − J^#(J a₀), a₀ = −K₀ q̇
            a0, y = w[WB:WB + n], w[WY:WY + n]
            for i in range(n):
                a0[i] = 0.0
            mva(P, K0, dq, n, a0)
            b0, b1 = 0.0, 0.0
            for j in range(n):
                a0[j] = -a0[j]
                b0 += J[0, j] * a0[j]
                b1 += J[1, j] * a0[j]
            damped_apply(J, lam2, det, F, b0, b1, y)
            for i in range(n):
                a[i] += a0[i] - y[i]
        # u = M̂ a + (Ŝ q̇ + ĝ) + F̂_v q̇
        for i in range(n):
            u[i] = 0.0
            w[WB + i] = 0.0
        inertia(q, p, view(w, 0, n, n))
        mva(w, 0, a, n, u)
        coriolis(q, dq, p, view(w, 0, n, n))
        mva(w, 0, dq, n, w[WB:WB + n])
        gravity(q, p, w[WG:WG + n])
        friction(dq, p, w[WY:WY + n])
        for i in range(n):
            u[i] += (w[WB + i] + w[WG + i]) + w[WY + i]

    return jit(cartesian, cache=False)
