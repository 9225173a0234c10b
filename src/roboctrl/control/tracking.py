"""Trajectory-tracking laws: feedback linearisation and Paden–Panja (formulary §10).

Both laws track a joint reference :math:`q_d(t)` (any object with ``evaluate(t)`` →
:math:`(q_d, \\dot q_d, \\ddot q_d)`; a vector is a constant set-point) and use their own
nominal model, which may differ from the simulated robot. The model terms are always
evaluated at the *measured* state :math:`(q, \\dot q)` (corrections §10); the reference
enters only through :math:`\\ddot q_d`, :math:`\\dot q_d` and the errors
:math:`e = q_d - q`, :math:`\\dot e = \\dot q_d - \\dot q`.

The tracking variant of the PID is :class:`roboctrl.control.PID` given a reference.
:func:`roboctrl.simulation.compare_laws` runs several laws on one robot and tabulates RMS
and final errors and peak torques.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .._deprecated import moved
from .._validate import as_vector
from ..errors import ModelError, ParameterError
from ..trajectory import as_reference
from .base import JointLaw, matvec
from .regulation import (
    _nominal_kernel,
    _reference_kernel,
    _tracking_errors,
    _tracking_work,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from ..kernel import LawKernel
    from ..models.base import RobotModel
    from ..simulation.result import SimulationResult
    from ..trajectory.base import Reference

__all__ = ["FeedbackLinearization", "PadenPanja"]


class _TrackingLaw(JointLaw):
    """Shared plumbing: nominal model, gains ``Kp``, ``Kd`` and the reference."""

    _NEEDS: tuple[str, ...] = ()

    def __init__(self, model, Kp, Kd, reference):
        name = type(self).__name__
        n = getattr(model, "n", None)
        if not isinstance(n, int | np.integer) or n < 1:
            raise ModelError(
                f"{name}: model: expected a robot model with n ≥ 1 joints, got {model!r}"
            )
        self.model = self._need(model, *self._NEEDS, law=name)
        self.n = int(n)
        self._gains(self.n, Kp=Kp, Kd=Kd)
        self.reference = as_reference("reference", reference, self.n, space="joint")

    def _errors(self, t, q, dq):
        q_d, dq_d, ddq_d = self.reference.evaluate(t)
        return q_d - q, dq_d - dq, dq_d, ddq_d

    @staticmethod
    def _state(q, dq):
        return np.asarray(q, dtype=float), np.asarray(dq, dtype=float)

    def _law_kernel(self, n, factory, kind):
        """The compiled form made by ``factory(n, reference kernel, nominal kernel)``, with
        the parameters ``Kp``, ``Kd`` (n, n), the reference's and ``model.p``. It leaves
        :math:`\\hat M(q)` in ``w[0:n*n]`` and :math:`\\hat S(q, \\dot q)\\dot q + \\hat g(q)` in
        ``w[n*n:n*n+n]`` (a plant with the same model may reuse them). Feedback
        linearisation on a model with an inverse-dynamics kernel also gets its one-pass form
        (``alone``: same parameters, scratch and lane form; it leaves nothing in ``w``)."""
        from ..kernel import LaneForm, LawKernel, Params, kernel_key, memo

        rk = _reference_kernel(self, n)
        mk = _nominal_kernel(self, self.model, n)
        params = (Params.of(Kp=(self.Kp, (n, n)), Kd=(self.Kd, (n, n)))
                  + rk.params.prefixed("reference.")
                  + Params.of(**{"model.p": (mk.p, mk.p.shape)}))
        key = kernel_key(factory, n, rk, mk)
        lane = (LaneForm(kind, self.Kp, self.Kd, nominal=mk.p[:7], reference=rk)
                if mk.lane else None)
        lk = LawKernel(fn=memo(key, lambda: factory(n, rk, mk)), key=key, params=params,
                       work=_tracking_work(n, _base(n, mk)), nominal=mk, leaves_dynamics=True,
                       lane=lane)
        if kind != "feedback_linearization" or mk.inverse_dynamics is None:
            return lk
        k1 = kernel_key(_feedback_linearization_inverse_factory, n, rk, mk)
        alone = dataclasses.replace(lk, key=k1, leaves_dynamics=False, fn=memo(
            k1, lambda: _feedback_linearization_inverse_factory(n, rk, mk)))
        return dataclasses.replace(lk, alone=alone)

    def __repr__(self):
        return (f"{type(self).__name__}(model={type(self.model).__name__}, "
                f"Kp={self.Kp.tolist()}, Kd={self.Kd.tolist()}, reference={self.reference!r})")


class FeedbackLinearization(_TrackingLaw):
    """Feedback linearisation (computed torque) for tracking (formulary §10, corrections §10).

    .. math::

        u = \\hat M(q)\\left[\\ddot q_d + K_P(q_d - q) + K_D(\\dot q_d - \\dot q)\\right]
            + \\hat n(q, \\dot q),\\qquad
        \\hat n = \\hat c(q, \\dot q) + \\hat g(q) + \\hat F_v\\dot q,

    with the nominal model's terms at the measured state. With an exact model the error
    obeys the linear, decoupled (for diagonal gains) dynamics
    :math:`\\ddot e + K_D\\dot e + K_P e = 0`; with a wrong model a residual error stays.

    Parameters
    ----------
    model : RobotModel
        The law's nominal model (providing ``inertia``, ``coriolis``, ``gravity``,
        ``friction``; :math:`u` is its ``inverse_dynamics(q, q̇, a)`` at the commanded
        acceleration :math:`a` when it has one, one call).
    Kp, Kd : float, array (n,) or array (..., n, n)
        Symmetric positive definite gains [1/s², 1/s]; leading axes are a batch.
    reference : Reference or array (n,)
        Desired motion :math:`q_d(t)`.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> robot = Planar2R()
    >>> law = FeedbackLinearization(robot, Kp=25.0, Kd=10.0, reference=[0.0, 0.0])
    >>> u = law.torque(0.0, [0.0, 0.0], [0.0, 0.0], None)  # at rest on q_d: u = g(q)
    >>> bool(np.allclose(u, robot.gravity([0.0, 0.0])))
    True
    """

    EQUATION = (r"u = \hat M(q)\left[\ddot q_d + K_P(q_d - q) + K_D(\dot q_d - \dot q)\right]"
                r" + \hat c(q,\dot q) + \hat g(q) + \hat F_v\dot q")
    _NEEDS = ("inertia", "coriolis", "gravity", "friction")

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, reference: Reference | ArrayLike):
        super().__init__(model, Kp, Kd, reference)
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq = self._state(q, dq)
        e, de, _, ddq_d = self._errors(t, q, dq)
        a = ddq_d + self._times("Kp", e) + self._times("Kd", de)
        return _inverse_dynamics(self.model, q, dq, a)

    def _stage_torque(self) -> Callable:
        """``torque(t, q, dq, z)`` for the stages of a simulation on the numpy path (one
        finite float64 state of shape ``(n,)``, at a float time): the numbers of
        :meth:`torque`, with the nominal model's single-state inverse dynamics
        (``model._single_state()``, a URDF robot's) in place of its checked method; the
        public method itself when the model has none or a gain is not diagonal."""
        single = getattr(self.model, "_single_state", None)
        kp, kd = self._products["Kp"], self._products["Kd"]
        if single is None or kp is None or kd is None:
            return self.torque
        inverse, evaluate = single()[0], self.reference.evaluate

        def torque(t, q, dq, z):
            q_d, dq_d, ddq_d = evaluate(t)
            return inverse(q, dq, ddq_d + kp * (q_d - q) + kd * (dq_d - dq))

        return torque

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_feedback_linearization_factory`)."""
        return self._law_kernel(n, _feedback_linearization_factory, "feedback_linearization")

    def imposed_error(self, t: ArrayLike, e0: ArrayLike, de0: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The error an exact model imposes, solving :math:`\\ddot e + K_D\\dot e + K_P e = 0`.

        .. math::

            \\begin{pmatrix} e(t) \\\\ \\dot e(t) \\end{pmatrix}
            = \\exp\\left(\\begin{pmatrix} 0 & I \\\\ -K_P & -K_D \\end{pmatrix} t\\right)
              \\begin{pmatrix} e_0 \\\\ \\dot e_0 \\end{pmatrix}

        Parameters
        ----------
        t : array (T,)
            Times [s] from the start of the transient.
        e0, de0 : array (n,) or (*batch, n)
            Initial error and error rate.

        Returns
        -------
        e, de : arrays (T, *batch, n)

        >>> from roboctrl.models import CartesianRobot
        >>> law = FeedbackLinearization(CartesianRobot(m=(1.0,)), 4.0, 4.0, reference=[0.0])
        >>> e, de = law.imposed_error([0.0, 1.0], [1.0], [0.0])  # (1 + 2t) exp(-2t)
        >>> bool(np.isclose(e[1, 0], 3 * np.exp(-2.0)))
        True
        """
        from scipy.linalg import expm

        from ..trajectory import as_time

        t = np.atleast_1d(as_time(t))
        n = self.n
        e0, de0 = as_vector("e0", e0, n), as_vector("de0", de0, n)
        batch = np.broadcast_shapes(self.batch_shape, e0.shape[:-1], de0.shape[:-1])
        A = np.zeros(batch + (2 * n, 2 * n))
        A[..., :n, n:] = np.eye(n)
        A[..., n:, :n] = -self.Kp
        A[..., n:, n:] = -self.Kd
        x0 = np.concatenate([np.broadcast_to(e0, batch + (n,)),
                             np.broadcast_to(de0, batch + (n,))], -1)
        Phi = expm(A * t.reshape((-1,) + (1,) * (len(batch) + 2)))
        X = matvec(Phi, x0)
        return X[..., :n], X[..., n:]


class PadenPanja(_TrackingLaw):
    """The Paden–Panja global tracking law (formulary §10, corrections §10).

    .. math::

        u = M(q)\\ddot q_d + S(q, \\dot q)\\dot q_d + g(q) + F_v\\dot q_d + K_P e + K_D\\dot e,
        \\qquad e = q_d - q,

    with :math:`S` the model's Christoffel factorisation (:math:`\\dot M - 2S` skew). It
    does not cancel the nonlinearities; with an exact model
    :math:`V = \\tfrac12\\dot e^T M\\dot e + \\tfrac12 e^T K_P e` has
    :math:`\\dot V = -\\dot e^T(K_D + F_v)\\dot e \\le 0` and :math:`(e, \\dot e) \\to 0`.

    Parameters
    ----------
    model : RobotModel
        The law's nominal model (``inertia``, ``coriolis_matrix``, ``gravity``, ``friction``).
    Kp, Kd : float, array (n,) or array (..., n, n)
        Symmetric positive definite gains [N m/rad, N m s/rad]; leading axes are a batch.
    reference : Reference or array (n,)
        Desired motion :math:`q_d(t)`.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> law = PadenPanja(Planar2R(g0=0.0), Kp=100.0, Kd=20.0, reference=[1.0, 0.0])
    >>> law.torque(0.0, [0.0, 0.0], [0.0, 0.0], None)
    array([100.,   0.])
    """

    EQUATION = (r"u = M(q)\ddot q_d + S(q,\dot q)\dot q_d + g(q) + F_v\dot q_d"
                r" + K_P e + K_D\dot e")
    _NEEDS = ("inertia", "coriolis_matrix", "gravity", "friction")

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, reference: Reference | ArrayLike):
        super().__init__(model, Kp, Kd, reference)
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q, dq = self._state(q, dq)
        e, de, dq_d, ddq_d = self._errors(t, q, dq)
        m = self.model
        return (matvec(m.inertia(q), ddq_d) + matvec(m.coriolis_matrix(q, dq), dq_d)
                + m.gravity(q) + m.friction(dq_d) + self._times("Kp", e) + self._times("Kd", de))

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_paden_panja_factory`)."""
        return self._law_kernel(n, _paden_panja_factory, "paden_panja")

    def lyapunov(self, result: SimulationResult, robot: RobotModel) -> np.ndarray:
        """:math:`V = \\tfrac12\\dot e^T M(q)\\dot e + \\tfrac12 e^T K_P e` along a run.

        Returns shape ``(T, *batch)``.

        ``robot`` is the simulated robot, whose :math:`M(q)` enters :math:`V`; with an
        exact model :math:`\\dot V = -\\dot e^T(K_D + F_v)\\dot e \\le 0`.
        """
        if result.e is None:
            raise ParameterError("result: this run has no joint reference, so no error")
        M = robot.inertia(result.q)
        de, e = result.de, result.e
        return 0.5 * np.einsum("...i,...i->...", de, matvec(M, de)) + 0.5 * np.einsum(
            "...i,...i->...", e, matvec(self.Kp, e))


# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel). Scratch w: M̂ (n·n, row-major), h = Ŝq̇ + ĝ (n), Ŝ
# (n·n), a, c, f (n each), then the reference block of _tracking_errors, placed past the
# nominal model's own scratch (a plant reusing M̂, h gets w as its scratch).
# ---------------------------------------------------------------------------------------
def _offsets(n):
    """M, h, S, a, c, f: where the law's terms lie in w."""
    return 0, n * n, n * n + n, 2 * n * n + n, 2 * n * n + 2 * n, 2 * n * n + 3 * n


def _base(n, mk):
    """Where the reference block starts in w."""
    return max(2 * n * n + 4 * n, mk.work)


def _dynamics(n, mk):
    """``nominal(q, dq, p, w)``: M̂(q), Ŝ(q, q̇) and ĝ(q) (into h) of the nominal model of
    parameters ``p`` into ``w``."""
    from ..kernel import jit, matrix_view

    _, H, S, _, _, _ = _offsets(n)
    inertia, coriolis_matrix, gravity = mk.inertia, mk.coriolis_matrix, mk.gravity
    view = matrix_view()

    def nominal(q, dq, p, w):
        inertia(q, p, view(w, 0, n, n))
        coriolis_matrix(q, dq, p, view(w, S, n, n))
        gravity(q, p, w[H:H + n])

    return jit(nominal, cache=False)


def _bias_dynamics(n, mk):
    """``nominal(q, dq, p, w)``: :math:`\\hat M(q)` into ``w[0:n*n]`` and :math:`\\hat h =
    \\hat S(q, \\dot q)\\dot q + \\hat g(q)` into ``w[n*n:n*n+n]`` — the model's fused
    ``dynamics`` kernel when it has one (no :math:`S` matrix formed), else
    :func:`_dynamics` and the product :math:`\\hat S\\dot q`."""
    from ..kernel import jit, matvec_add

    if mk.dynamics is not None:
        return mk.dynamics
    _, H, S, _, C, _ = _offsets(n)
    terms, mva = _dynamics(n, mk), matvec_add()

    def nominal(q, dq, p, w):
        terms(q, dq, p, w)
        c = w[C:C + n]
        for i in range(n):
            c[i] = 0.0
        mva(w, S, dq, n, c)
        for i in range(n):
            w[H + i] = c[i] + w[H + i]

    return jit(nominal, cache=False)


def _parts(n, rk, mk):
    """What both kernels close over: in P the offset of K_D, of ``model.p`` and its size
    (the reference's parameters lie between, after K_P, K_D), in w the start of the
    reference block, and the kernels ``errors``, ``friction``."""
    RP, W = 2 * n * n, _base(n, mk)
    return (n * n, RP + rk.params.size, mk.p.shape[0], W, _tracking_errors(n, rk, RP, W),
            mk.friction)


def _commanded_acceleration(n, rk, mk):
    """``command(t, q, dq, P, w)``: the reference and the errors (:func:`_tracking_errors`)
    and :math:`a = \\ddot q_d + K_P e + K_D\\dot e` into ``w[A:A+n]`` (``A`` of
    :func:`_offsets`), for both forms of feedback linearisation."""
    from ..kernel import jit, matvec_add

    mva = matvec_add()
    KD, _, _, W, errors, _ = _parts(n, rk, mk)
    A = _offsets(n)[3]
    DDR, E, DE = W + 2 * n, W + 4 * n + 1, W + 5 * n + 1

    def command(t, q, dq, P, w):
        errors(t, q, dq, P, w)
        a = w[A:A + n]
        for i in range(n):
            a[i] = w[DDR + i]
        mva(P, 0, w[E:E + n], n, a)
        mva(P, KD, w[DE:DE + n], n, a)

    return jit(command, cache=False)


def _feedback_linearization_factory(n, rk, mk):
    """:math:`u = \\hat M(q)[\\ddot q_d + K_P e + K_D\\dot e] + \\hat S(q, \\dot q)\\dot q
    + \\hat g(q) + \\hat F_v\\dot q`; leaves :math:`\\hat M` and :math:`\\hat S\\dot q + \\hat g`
    in ``w``."""
    from ..kernel import jit, matvec_add

    mva = matvec_add()
    _, PM, NP, _, _, friction = _parts(n, rk, mk)
    command, nominal = _commanded_acceleration(n, rk, mk), _bias_dynamics(n, mk)
    _, H, _, A, _, F = _offsets(n)

    def feedback_linearization(t, q, dq, z, P, u, dz, w):
        command(t, q, dq, P, w)
        p = P[PM:PM + NP]
        for i in range(n):
            u[i] = 0.0
        nominal(q, dq, p, w)
        friction(dq, p, w[F:F + n])
        mva(w, 0, w[A:A + n], n, u)
        for i in range(n):
            u[i] = u[i] + w[H + i] + w[F + i]

    return jit(feedback_linearization, cache=False)


def _feedback_linearization_inverse_factory(n, rk, mk):
    """The same :math:`u` by the nominal model's inverse dynamics in one pass,
    :math:`u = \\hat\\tau(q, \\dot q, a) + \\hat F_v\\dot q` with
    :math:`a = \\ddot q_d + K_P e + K_D\\dot e` (a generated model's Newton–Euler kernel):
    the form of a run whose plant does not reuse the law's terms (a wrong nominal model,
    or ``reuse_dynamics=False``); it leaves nothing in ``w`` for the plant."""
    from ..kernel import jit

    _, PM, NP, _, _, friction = _parts(n, rk, mk)
    command, inverse = _commanded_acceleration(n, rk, mk), mk.inverse_dynamics
    _, _, _, A, _, F = _offsets(n)

    def feedback_linearization(t, q, dq, z, P, u, dz, w):
        command(t, q, dq, P, w)
        p = P[PM:PM + NP]
        inverse(q, dq, w[A:A + n], p, u)
        friction(dq, p, w[F:F + n])
        for i in range(n):
            u[i] = u[i] + w[F + i]

    return jit(feedback_linearization, cache=False)


def _paden_panja_factory(n, rk, mk):
    """:math:`u = \\hat M\\ddot q_d + \\hat S(q, \\dot q)\\dot q_d + \\hat g + \\hat F_v\\dot q_d
    + K_P e + K_D\\dot e`; leaves :math:`\\hat M` and :math:`\\hat S\\dot q + \\hat g` (S applied
    to the measured :math:`\\dot q` once more, for the plant) in ``w``."""
    from ..kernel import jit, matvec_add

    mva = matvec_add()
    KD, PM, NP, W, errors, friction = _parts(n, rk, mk)
    nominal = _dynamics(n, mk)
    _, H, S, _, C, F = _offsets(n)
    DR, DDR, E, DE = W + n, W + 2 * n, W + 4 * n + 1, W + 5 * n + 1

    def paden_panja(t, q, dq, z, P, u, dz, w):
        errors(t, q, dq, P, w)
        p = P[PM:PM + NP]
        dr, c = w[DR:DR + n], w[C:C + n]
        for i in range(n):
            u[i] = 0.0
            c[i] = 0.0
        nominal(q, dq, p, w)
        mva(w, 0, w[DDR:DDR + n], n, u)
        mva(w, S, dr, n, u)
        friction(dr, p, w[F:F + n])
        for i in range(n):
            u[i] = u[i] + w[H + i] + w[F + i]
        mva(P, 0, w[E:E + n], n, u)
        mva(P, KD, w[DE:DE + n], n, u)
        mva(w, S, dq, n, c)
        for i in range(n):
            w[H + i] = c[i] + w[H + i]

    return jit(paden_panja, cache=False)


def _inverse_dynamics(m, q, dq, a):
    """:math:`\\hat M(q)a + \\hat c(q, \\dot q) + \\hat g(q) + \\hat F_v\\dot q`, the nominal
    model's inverse dynamics at the acceleration :math:`a`: one call of the model's
    ``inverse_dynamics`` (one Newton–Euler pass for a URDF robot) when it has one."""
    inverse = getattr(m, "inverse_dynamics", None)
    if inverse is not None:
        return inverse(q, dq, a)
    return matvec(m.inertia(q), a) + m.coriolis(q, dq) + m.gravity(q) + m.friction(dq)


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..simulation import compare

    return compare


__getattr__ = moved(__name__, ("compare_laws", "ComparisonTable"), _new_home)
