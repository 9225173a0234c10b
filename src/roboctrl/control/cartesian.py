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
:meth:`diagnose` as a warning carrying the times the arm entered and left the damped region.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_array, as_gain, as_positive, check_finite
from ..errors import DimensionError, ParameterError
from ..trajectory.base import as_time
from ..trajectory.cartesian import CartesianReference, frame_from_derivatives, path_frame
from .base import JointLaw, matvec

__all__ = ["CartesianFeedbackLinearization", "TaskFrameControl", "JointDamping"]

_MEASURES = ("singular_value", "manipulability")


class JointDamping:
    """The null-space acceleration :math:`a_0 = -K_0\\dot q` (joint damping of self-motion).

    >>> JointDamping(2.0)(0.0, [0.0, 0.0, 0.0], [1.0, 0.0, -1.0])
    array([-2., -0.,  2.])
    """

    def __init__(self, K0, n: int | None = None):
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

    def __init__(self, model, Kp, Kd, reference, *, null_space=None, damping_threshold=1e-2,
                 damping=5e-2, measure="singular_value"):
        self._setup(model, reference, null_space, damping_threshold, damping, measure,
                    "CartesianFeedbackLinearization")
        self._gains(self.m, Kp=Kp, Kd=Kd)
        self._freeze()

    def commanded_acceleration(self, t, p, dp):
        """:math:`\\ddot p_{cmd} = \\ddot p_d + K_D(\\dot p_d - \\dot p) + K_P(p_d - p)`."""
        p_d, dp_d, ddp_d = self.reference.evaluate(t)
        return ddp_d + matvec(self.Kd, dp_d - dp) + matvec(self.Kp, p_d - p)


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

    def __init__(self, model, Kp_t, Kd_t, reference, *, rotating_terms=True, null_space=None,
                 damping_threshold=1e-2, damping=5e-2, measure="singular_value"):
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

    def commanded_acceleration(self, t, p, dp):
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

