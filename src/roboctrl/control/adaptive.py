"""Adaptive trajectory control: the Slotine–Li law (formulary §12, corrections §12).

The law is written against the model protocol only: any model with
``regressor(q, dq, dq_r, ddq_r)`` (shape ``(..., n, p)``) and ``parameters`` (shape
``(p,)``) serves, whether closed-form, symbolic or URDF-based. The estimates
:math:`\\hat a` are the controller state :math:`z` and are integrated with the robot.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array, as_gain, as_matrix_gain, as_vector, check_finite, describe
from ..errors import GainError, ModelError
from ..trajectory import as_reference
from .base import JointLaw, matvec
from .regulation import (
    _nominal_kernel,
    _reference_kernel,
    _tracking_errors,
    _tracking_work,
)

if TYPE_CHECKING:
    from ..kernel import LawKernel
    from ..models.base import RobotModel
    from ..simulation.result import SimulationResult
    from ..trajectory.base import Reference

__all__ = ["SlotineLi"]


def _as_lambda(x, n: int) -> np.ndarray:
    """Λ given by the user: scalar, diagonal or (..., n, n), eigenvalues with Re > 0."""
    a = as_matrix_gain("Lambda", x, n)
    eig = np.linalg.eigvals(a)
    if np.any(eig.real <= 0):
        raise GainError(
            f"Lambda: expected an {n}×{n} matrix whose eigenvalues have positive real parts "
            f"(so that s → 0 implies e → 0), got {describe(a)} with eigenvalues "
            f"{np.array2string(eig, precision=4, separator=', ')}"
        )
    a = a.copy()
    a.setflags(write=False)
    return a


class SlotineLi(JointLaw):
    """The Slotine–Li adaptive tracking law (formulary §12, corrections §12).

    .. math::

        \\dot q_r = \\dot q_d + \\Lambda e,\\quad \\ddot q_r = \\ddot q_d + \\Lambda\\dot e,
        \\quad s = \\dot q_r - \\dot q,\\quad \\Lambda = K_D^{-1}K_P,

        u = Y(q, \\dot q, \\dot q_r, \\ddot q_r)\\,\\hat a + K_D s,\\qquad
        \\dot{\\hat a} = \\Gamma\\, Y^T(q, \\dot q, \\dot q_r, \\ddot q_r)\\, s,

    where :math:`Y a = M\\ddot q_r + S\\dot q_r + g + F_v\\dot q_r` with the Christoffel
    :math:`S`. Since :math:`K_D s = K_P e + K_D\\dot e` for the default :math:`\\Lambda`, this
    is the formulary's :math:`u = Y\\hat a + K_P e + K_D\\dot e`. Along the closed loop
    :math:`V = \\tfrac12 s^T M s + \\tfrac12\\tilde a^T\\Gamma^{-1}\\tilde a`
    (:math:`\\tilde a = \\hat a - a`) has :math:`\\dot V = -s^T(K_D + F_v)s \\le 0`, so
    :math:`e \\to 0` from any initial error and any :math:`\\hat a(0)`; :math:`\\hat a \\to a`
    only if the reference is persistently exciting. With the update's sign flipped the
    loop diverges.

    Parameters
    ----------
    model : RobotModel
        Provides ``regressor`` and ``parameters`` (its physical values matter only as the
        default :math:`\\hat a(0)`).
    Kp, Kd : float, array (n,) or array (..., n, n)
        Symmetric positive definite gains; leading axes are a batch of gain sets.
    Gamma : float, array (p,) or array (..., p, p)
        Symmetric positive definite adaptation gain, :math:`p` = ``len(model.parameters)``.
    reference : Reference or array (n,)
        Desired motion :math:`q_d(t)` (twice differentiable).
    a_hat0 : array (..., p), optional
        Initial estimate :math:`\\hat a(0)`; default ``model.parameters``.
    Lambda : float, array (n,) or array (..., n, n), optional
        Overrides :math:`\\Lambda = K_D^{-1}K_P`; its eigenvalues need positive real parts.

    Attributes
    ----------
    Kp, Kd, Lambda, Gamma : numpy.ndarray
        The validated gains, shapes ``(..., n, n)``, ``(..., n, n)``, ``(..., n, n)``,
        ``(..., p, p)``.
    a_hat0 : numpy.ndarray, shape (..., p)
    state_size : int
        :math:`p`, the number of estimated parameters.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> robot = Planar2R()
    >>> law = SlotineLi(robot, Kp=100.0, Kd=20.0, Gamma=0.5, reference=[0.0, 0.0])
    >>> law.state_size, law.Lambda[0, 0]
    (5, np.float64(5.0))
    >>> bool(np.allclose(law.torque(0.0, [0.0, 0.0], [0.0, 0.0], law.initial_state()),
    ...                  robot.gravity([0.0, 0.0])))
    True
    """

    EQUATION = (r"u = Y(q,\dot q,\dot q_r,\ddot q_r)\hat a + K_D s,\quad "
                r"\dot{\hat a} = \Gamma Y^T s,\quad s = \dot q_r - \dot q,\quad "
                r"\dot q_r = \dot q_d + \Lambda e")

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, Gamma: ArrayLike,
                 reference: Reference | ArrayLike, a_hat0: ArrayLike | None = None, *,
                 Lambda: ArrayLike | None = None):
        n = getattr(model, "n", None)
        if not isinstance(n, int | np.integer) or n < 1:
            raise ModelError(f"SlotineLi: model: expected a robot model with n ≥ 1 joints, "
                             f"got {model!r}")
        self.n = n = int(n)
        self.model = self._need(model, "regressor", law="SlotineLi")
        params = getattr(model, "parameters", None)
        if params is None:
            raise ModelError(
                f"SlotineLi: the model {type(model).__name__} does not provide `parameters` "
                f"(the vector a of its linear parametrisation), which this law needs"
            )
        params = check_finite("model.parameters", as_array("model.parameters", params))
        if params.ndim != 1 or params.size == 0:
            raise ModelError(f"SlotineLi: model.parameters: expected shape (p,) with p ≥ 1, "
                             f"got shape {params.shape}")
        p = params.shape[0]
        self.n_parameters = p
        try:
            Y = np.asarray(model.regressor(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)))
        except NotImplementedError as exc:
            raise ModelError(
                f"SlotineLi: the model {type(model).__name__} has no regressor "
                f"(regressor() raised NotImplementedError), which this law needs"
            ) from exc
        if Y.shape != (n, p):
            raise ModelError(
                f"SlotineLi: model.regressor: expected shape ({n}, {p}) (n joints × "
                f"len(parameters)), got shape {Y.shape}"
            )
        self._gains(n, Kp=Kp, Kd=Kd)
        self.Gamma = as_gain("Gamma", Gamma, p)
        if Lambda is None:
            lam = np.linalg.solve(self.Kd, self.Kp)
            lam.setflags(write=False)
            self.Lambda = lam
        else:
            self.Lambda = _as_lambda(Lambda, n)
        a0 = params if a_hat0 is None else as_vector("a_hat0", a_hat0, p)
        a0 = np.array(a0, dtype=float)
        a0.setflags(write=False)
        self.a_hat0 = a0
        self.reference = as_reference("reference", reference, n, space="joint")
        self.state_size = p
        object.__setattr__(self, "_batch", np.broadcast_shapes(
            self._batch, self.Gamma.shape[:-2], self.Lambda.shape[:-2], a0.shape[:-1]))
        self._freeze()

    # -- protocol ------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """:math:`\\hat a(0)`, shape ``batch_shape + (p,)``."""
        return np.broadcast_to(self.a_hat0, self.batch_shape + (self.state_size,)).copy()

    def reference_signals(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike) -> tuple[np.ndarray, ...]:
        """:math:`(e, \\dot e, \\dot q_r, \\ddot q_r, s)` at time ``t`` and state ``(q, dq)``."""
        q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
        q_d, dq_d, ddq_d = self.reference.evaluate(t)
        e, de = q_d - q, dq_d - dq
        dq_r = dq_d + matvec(self.Lambda, e)
        ddq_r = ddq_d + matvec(self.Lambda, de)
        return e, de, dq_r, ddq_r, dq_r - dq

    def _regressor(self, t, q, dq):
        q, dq = np.asarray(q, dtype=float), np.asarray(dq, dtype=float)
        _, _, dq_r, ddq_r, s = self.reference_signals(t, q, dq)
        return self.model.regressor(q, dq, dq_r, ddq_r), s

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        Y, s = self._regressor(t, q, dq)
        return matvec(Y, np.asarray(z, dtype=float)) + matvec(self.Kd, s)

    def state_derivative(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        Y, s = self._regressor(t, q, dq)
        Yts = np.einsum("...ij,...i->...j", Y, s)
        dz = matvec(self.Gamma, Yts)
        shape = np.broadcast_shapes(dz.shape, np.shape(z)[:-1] + (self.state_size,))
        return np.broadcast_to(dz, shape)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form (:func:`_slotine_li_factory`), with the parameters ``Kd``,
        ``Lambda`` (n, n), ``Gamma`` (p, p), the reference's and ``model.p``; the state is
        :math:`\\hat a`. Refused when the nominal model's kernel has no regressor, or one
        whose columns are not the p estimates."""
        from ..kernel import LawKernel, NoKernel, Params, kernel_key, memo

        rk = _reference_kernel(self, n)
        mk = _nominal_kernel(self, self.model, n)
        p = self.state_size
        if mk.regressor is None:
            raise NoKernel(f"SlotineLi: the nominal model {type(self.model).__name__} has no "
                           f"compiled regressor kernel")
        if mk.regressor_columns != p:
            raise NoKernel(f"SlotineLi: the regressor kernel of {type(self.model).__name__} has "
                           f"{mk.regressor_columns} columns, the adaptive state {p}")
        if self.Gamma.shape[-2:] != (p, p):
            raise NoKernel("SlotineLi: Gamma does not match the adaptive state")
        params = (Params.of(Kd=(self.Kd, (n, n)), Lambda=(self.Lambda, (n, n)),
                            Gamma=(self.Gamma, (p, p)))
                  + rk.params.prefixed("reference.")
                  + Params.of(**{"model.p": (mk.p, mk.p.shape)}))
        key = kernel_key(_slotine_li_factory, n, p, rk, mk)
        return LawKernel(fn=memo(key, lambda: _slotine_li_factory(n, p, rk, mk)), key=key,
                         params=params, state_size=p, work=_tracking_work(n, n * p + 3 * n + p),
                         nominal=mk)

    # -- views ---------------------------------------------------------------------
    def lyapunov(self, result: SimulationResult, robot: RobotModel,
                 a_true: ArrayLike | None = None) -> np.ndarray:
        """:math:`V = \\tfrac12 s^T M s + \\tfrac12\\tilde a^T\\Gamma^{-1}\\tilde a` along a run.

        ``robot`` is the true (simulated) robot, whose :math:`M(q)` enters :math:`V`;
        ``a_true`` defaults to ``robot.parameters``. Returns shape ``(T, *batch)``.
        """
        a_true = robot.parameters if a_true is None else a_true
        a_true = as_vector("a_true", a_true, self.state_size)
        pad = (slice(None),) + (None,) * (result.q.ndim - 2)
        q_d, dq_d, _ = self.reference.evaluate(result.t)
        e = q_d[pad] - result.q
        s = dq_d[pad] + matvec(self.Lambda, e) - result.dq
        M = robot.inertia(result.q)
        at = result.z - a_true
        Ginv = np.linalg.inv(self.Gamma)
        return 0.5 * np.einsum("...i,...i->...", s, matvec(M, s)) + 0.5 * np.einsum(
            "...i,...i->...", at, matvec(Ginv, at))

    def __repr__(self):
        return (f"SlotineLi(model={type(self.model).__name__}, Kp={self.Kp.tolist()}, "
                f"Kd={self.Kd.tolist()}, Gamma=<{self.state_size}×{self.state_size}>, "
                f"reference={self.reference!r})")


# ---------------------------------------------------------------------------------------
# compiled form (see roboctrl.kernel)
# ---------------------------------------------------------------------------------------
def _slotine_li_factory(n, p, rk, mk):
    """:math:`\\dot q_r = \\dot q_d + \\Lambda e`, :math:`\\ddot q_r = \\ddot q_d + \\Lambda\\dot e`,
    :math:`s = \\dot q_r - \\dot q`, :math:`u = Y\\hat a + K_D s`,
    :math:`\\dot{\\hat a} = \\Gamma Y^T s` with the nominal model's regressor kernel.

    Scratch ``w``: Y (n·p, row-major), q̇_r, q̈_r, s (n each), Yᵀs (p), then the reference
    block of :func:`~roboctrl.control.regulation._tracking_errors`."""
    from ..kernel import jit, matrix_view, matvec_add

    mva = matvec_add()
    LAM, GAM = n * n, 2 * n * n
    RP = GAM + p * p
    PM, NP = RP + rk.params.size, mk.p.shape[0]
    QR, AR, S, YS = n * p, n * p + n, n * p + 2 * n, n * p + 3 * n
    W = YS + p
    DR, DDR, E, DE = W + n, W + 2 * n, W + 4 * n + 1, W + 5 * n + 1
    errors, regressor, view = _tracking_errors(n, rk, RP, W), mk.regressor, matrix_view()

    def slotine_li(t, q, dq, z, P, u, dz, w):
        errors(t, q, dq, P, w)
        qr, ar, s, ys = w[QR:QR + n], w[AR:AR + n], w[S:S + n], w[YS:YS + p]
        for i in range(n):
            qr[i] = w[DR + i]
            ar[i] = w[DDR + i]
        mva(P, LAM, w[E:E + n], n, qr)
        mva(P, LAM, w[DE:DE + n], n, ar)
        for i in range(n):
            s[i] = qr[i] - dq[i]
        regressor(q, dq, qr, ar, P[PM:PM + NP], view(w, 0, n, p))
        for i in range(n):
            acc = 0.0
            for j in range(p):
                acc += w[i * p + j] * z[j]
            u[i] = acc
        mva(P, 0, s, n, u)
        for j in range(p):
            acc = 0.0
            for i in range(n):
                acc += w[i * p + j] * s[i]
            ys[j] = acc
            dz[j] = 0.0
        mva(P, GAM, ys, p, dz)

    return jit(slotine_li, cache=False)
