"""Regulation laws: PD, PD with gravity cancellation or compensation, PID (formulary §8).

All take a set-point ``q_d`` (a vector, or a :class:`~roboctrl.trajectory.Reference`
for the PID's tracking variant) and symmetric positive definite gains. Sufficient
stability conditions are checked by :func:`roboctrl.analysis.check_regulation`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_positive, describe
from ..errors import DimensionError, ParameterError
from ..trajectory import as_reference, as_setpoint
from .base import JointLaw

if TYPE_CHECKING:
    from ..kernel import LawKernel
    from ..models.base import RobotModel
    from ..trajectory.base import Reference

__all__ = ["PD", "PDGravityCancellation", "PDGravityCompensation", "PID", "pd_kernel",
           "ANTI_WINDUP"]

#: the anti-windup schemes of :class:`PID` and
#: :class:`~roboctrl.control.learning.IterativeLearning`
ANTI_WINDUP = ("clamping", "back-calculation")


def _per_joint(name: str, x: ArrayLike, n: int) -> np.ndarray:
    """A read-only (n,) array of positive values from a scalar or n values."""
    a = as_positive(name, x)
    if a.ndim > 1 or a.size not in (1, n):
        raise DimensionError(f"{name}: expected a scalar or {n} values (one per joint), "
                             f"got {describe(a)}")
    a = np.broadcast_to(a, (n,)).copy()
    a.setflags(write=False)
    return a


def saturation(n: int, torque_limit: ArrayLike | None, anti_windup: str | None,
               k_aw: ArrayLike | None) -> tuple[np.ndarray | None, str | None, np.ndarray | None]:
    """The validated ``(torque_limit (n,), anti_windup, k_aw (n,))`` of a law that saturates
    its command at :math:`\\pm\\tau_{max}` (``None`` entries when unused)."""
    if anti_windup is not None and (not isinstance(anti_windup, str)
                                    or anti_windup not in ANTI_WINDUP):
        raise ParameterError(f"anti_windup: expected None, 'clamping' or 'back-calculation', "
                             f"got {anti_windup!r}")
    if torque_limit is None:
        if anti_windup is not None:
            raise ParameterError(f"anti_windup: {anti_windup!r} needs torque_limit (the "
                                 f"limit the law's command saturates at)")
        if k_aw is not None:
            raise ParameterError("k_aw: only back-calculation has a gain, anti_windup is None")
        return None, None, None
    lim = _per_joint("torque_limit", torque_limit, n)
    k = None
    if anti_windup == "back-calculation":
        if k_aw is None:
            raise ParameterError("k_aw: back-calculation needs the anti-windup gain k_aw "
                                 "(a positive scalar or one value per joint)")
        k = _per_joint("k_aw", k_aw, n)
    elif k_aw is not None:
        raise ParameterError(f"k_aw: only back-calculation has a gain, anti_windup is "
                             f"{anti_windup!r}")
    return lim, anti_windup, k


class _PDBase(JointLaw):
    def __init__(self, Kp, Kd, q_d, n=None):
        if n is None:
            n = q_d.n if hasattr(q_d, "evaluate") else np.size(q_d)
        self.n = int(n)
        self._gains(self.n, Kp=Kp, Kd=Kd)
        self.reference = as_setpoint("q_d", q_d, self.n, law=type(self).__name__)
        self.q_d = self.reference.evaluate(0.0)[0]

    def _pd(self, q, dq):
        return self._times("Kp", self.q_d - q) - self._times("Kd", dq)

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

    def __init__(self, Kp: ArrayLike, Kd: ArrayLike, q_d: Reference | ArrayLike):
        super().__init__(Kp, Kd, q_d)
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        return self._pd(np.asarray(q, float), np.asarray(dq, float))

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: :func:`pd_kernel` with :math:`u_{ff} = 0`."""
        return pd_kernel(self, n, np.zeros(self.n))


class PDGravityCancellation(_PDBase):
    """PD with gravity cancellation: :math:`u = K_P(q_d - q) - K_D\\dot q + \\hat g(q)` (§8).

    Globally asymptotically stable for any symmetric positive definite :math:`K_P, K_D`
    when :math:`\\hat g = g`. ``model`` is the law's own nominal model.
    """

    EQUATION = r"u = K_P(q_d - q) - K_D\dot q + \hat g(q)"

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, q_d: Reference | ArrayLike):
        self.model = self._need(model, "gravity", law="PDGravityCancellation")
        super().__init__(Kp, Kd, q_d, n=model.n)
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        q = np.asarray(q, float)
        return self._pd(q, np.asarray(dq, float)) + self.model.gravity(q)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: :func:`pd_kernel` with the nominal gravity kernel."""
        return pd_kernel(self, n, np.zeros(self.n), self.model)


class PDGravityCompensation(_PDBase):
    """PD + constant gravity compensation: :math:`u = K_P(q_d-q) - K_D\\dot q + \\hat g(q_d)` (§8).

    GAS when :math:`\\lambda_{min}(K_P) > \\alpha`, the bound of
    :func:`roboctrl.analysis.gravity_gradient_bound`.
    """

    EQUATION = r"u = K_P(q_d - q) - K_D\dot q + \hat g(q_d)"

    def __init__(self, model: RobotModel, Kp: ArrayLike, Kd: ArrayLike, q_d: Reference | ArrayLike):
        self.model = self._need(model, "gravity", law="PDGravityCompensation")
        super().__init__(Kp, Kd, q_d, n=model.n)
        g_d = np.asarray(model.gravity(self.q_d), float)
        g_d.setflags(write=False)
        self.g_d = g_d
        self._freeze()

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        return self._pd(np.asarray(q, float), np.asarray(dq, float)) + self.g_d

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: :func:`pd_kernel` with :math:`u_{ff} = \\hat g(q_d)`."""
        return pd_kernel(self, n, self.g_d)


class PID(JointLaw):
    """PID with the integral of the error as controller state (§8, corrected sign; §10).

    .. math::

        u = K_P e + K_I \\int_0^t e\\,d\\tau + K_D \\dot e,\\qquad e = q_d - q,

    which for a set-point is :math:`u = K_P(q_d - q) + K_I\\int(q_d - q) - K_D\\dot q`. The
    state is :math:`z = \\int e`, :math:`\\dot z = e`. With :math:`-K_I` (the formulary's
    typo) the loop is unstable for every :math:`K_I > 0`. ``Ki`` may be positive
    semi-definite (zero disables the integral).

    **Saturation and anti-windup.** With ``torque_limit`` :math:`\\tau_{max}` the command is
    :math:`u = \\mathrm{sat}(v)`, :math:`v` the PID sum above clipped joint by joint to
    :math:`\\pm\\tau_{max}` (the limit of the actuator the law drives). While a joint is
    saturated the plain integrator keeps integrating the error and "winds up": the
    integral term grows far past what the limit lets through and must be unwound by an
    error of the opposite sign (overshoot). ``anti_windup`` (Åström & Hägglund,
    *Advanced PID Control*, ISA 2006, §3.5; Åström & Murray, *Feedback Systems*, §10.4):

    - ``"clamping"`` (conditional integration): :math:`\\dot z_i = 0` while joint
      :math:`i` is saturated (:math:`v_i \\ne \\mathrm{sat}(v_i)`) and the error would drive
      it further (:math:`e_i v_i > 0`), else :math:`\\dot z_i = e_i`;
    - ``"back-calculation"``: :math:`\\dot z = e + k_{aw}\\,(\\mathrm{sat}(v) - v)`, the
      excess fed back with the gain ``k_aw`` [rad/(N m)] per joint (:math:`\\dot z` is in
      rad, the excess in N m). For a diagonal :math:`K_I` this is Åström–Hägglund's tracking form
      :math:`\\dot I = K_I e + (u - v)/T_t` of the integral term :math:`I = K_I z` with the
      tracking time constant :math:`T_t = 1/(K_I k_{aw})`; they suggest
      :math:`T_t = \\sqrt{T_i T_d}` with :math:`T_i = K_P/K_I`,
      :math:`T_d = K_D/K_P`.

    Without ``torque_limit`` (the default) the law is the unsaturated PID above.

    >>> law = PID(Kp=10.0, Ki=1.0, Kd=2.0, q_d=[1.0, 0.0])
    >>> law.state_size, law.torque(0.0, [0.0, 0.0], [0.0, 0.0], [0.5, 0.0])
    (2, array([10.5,  0. ]))
    """

    EQUATION = r"u = K_P e + K_I\int_0^t e\,d\tau + K_D\dot e"

    def __init__(self, Kp: ArrayLike, Ki: ArrayLike, Kd: ArrayLike, q_d: Reference | ArrayLike,
                 *, torque_limit: ArrayLike | None = None, anti_windup: str | None = None,
                 k_aw: ArrayLike | None = None):
        n = q_d.n if hasattr(q_d, "evaluate") else np.size(q_d)
        self.n = int(n)
        self._gains(self.n, Kp=Kp, Ki=Ki, Kd=Kd)
        self.reference = as_reference("q_d", q_d, self.n, space="joint")
        self.q_d = self.reference.evaluate(0.0)[0]
        self.state_size = self.n
        self.torque_limit, self.anti_windup, self.k_aw = saturation(
            self.n, torque_limit, anti_windup, k_aw)
        self._freeze()

    def _errors(self, t, q, dq):
        r, dr, _ = self.reference.evaluate(t)
        return r - np.asarray(q, float), dr - np.asarray(dq, float)

    def _sum(self, e, de, z):
        return (self._times("Kp", e) + self._times("Ki", np.asarray(z, float))
                + self._times("Kd", de))

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        e, de = self._errors(t, q, dq)
        v = self._sum(e, de, z)
        if self.torque_limit is None:
            return v
        return np.clip(v, -self.torque_limit, self.torque_limit)

    def state_derivative(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        e, de = self._errors(t, q, dq)
        if self.anti_windup is not None:
            v = self._sum(e, de, z)
            s = np.clip(v, -self.torque_limit, self.torque_limit)
            if self.anti_windup == "clamping":
                e = np.where((v != s) & (e * v > 0), 0.0, e)
            else:
                e = e + self.k_aw * (s - v)
        shape = np.broadcast_shapes(e.shape, self.batch_shape + (self.n,))
        return e if e.shape == shape else np.broadcast_to(e, shape)

    def kernel(self, n: int) -> LawKernel:
        """The compiled form: :math:`u = K_P e + K_I z + K_D\\dot e`, :math:`\\dot z = e`, with
        the parameters ``Kp``, ``Ki``, ``Kd`` (n, n) and the reference's."""
        from ..kernel import LaneForm, LawKernel, Params, kernel_key, memo

        rk = _reference_kernel(self, n)
        params = Params.of(Kp=(self.Kp, (n, n)), Ki=(self.Ki, (n, n)), Kd=(self.Kd, (n, n))
                           ) + rk.params.prefixed("reference.")
        key = kernel_key(_pid_factory, n, rk)
        if self.torque_limit is not None:  # u = sat(v) and the anti-windup ż
            mode = ANTI_WINDUP.index(self.anti_windup) + 1 if self.anti_windup else 0
            inner = memo(key, lambda: _pid_factory(n, rk))
            key = kernel_key(_saturated_factory, n, key, mode)
            k_aw = np.zeros(n) if self.k_aw is None else self.k_aw
            UM = params.size
            params = params + Params.of(torque_limit=(self.torque_limit, (n,)),
                                        k_aw=(k_aw, (n,)))
            return LawKernel(fn=memo(key, lambda: _saturated_factory(n, inner, mode, UM)),
                             key=key, params=params, state_size=n, work=_tracking_work(n))
        return LawKernel(fn=memo(key, lambda: _pid_factory(n, rk)), key=key, params=params,
                         state_size=n, work=_tracking_work(n),
                         lane=LaneForm("pid", self.Kp, self.Kd, K3=self.Ki, reference=rk))


# ---------------------------------------------------------------------------------------
# compiled forms (see roboctrl.kernel)
# ---------------------------------------------------------------------------------------
def pd_kernel(law: JointLaw, n: int, u_ff: ArrayLike, model: RobotModel | None = None,
              Kp: ArrayLike | None = None, torque_limit: ArrayLike | None = None) -> LawKernel:
    """The kernel of the PD family: :math:`u = K_P(q_d - q) - K_D\\dot q + u_{ff}
    [+ \\hat g(q)]`.

    Parameter row: ``Kp`` (n, n), ``Kd`` (n, n), ``q_d`` (n,), ``u_ff`` (n,) and, with a
    nominal ``model`` (gravity cancellation), its vector ``model.p``. ``Kp`` overrides the
    law's proportional gain (iterative learning runs this kernel with :math:`\\gamma K_P`).
    With ``torque_limit`` (n,) the command is clipped to :math:`\\pm` it (then followed by
    the parameters ``torque_limit`` and ``k_aw``, unused).
    """
    from ..kernel import LaneForm, LawKernel, Params, kernel_key, memo

    Kp = law.Kp if Kp is None else Kp
    params = Params.of(Kp=(Kp, (n, n)), Kd=(law.Kd, (n, n)), q_d=(law.q_d, (n,)),
                       u_ff=(u_ff, (n,)))
    mk = None
    if model is not None:
        mk = _nominal_kernel(law, model, n)
        params = params + Params.of(**{"model.p": (mk.p, mk.p.shape)})
    key = kernel_key(_pd_factory, n, mk)
    fn = memo(key, lambda: _pd_factory(n, mk))
    lane = None
    if mk is None or mk.lane:
        lane = LaneForm("pd" if mk is None else "pd+g", Kp, law.Kd, v1=law.q_d, v2=u_ff,
                        nominal=None if mk is None else mk.p[:7])
    if torque_limit is not None:
        UM = params.size
        params = params + Params.of(torque_limit=(torque_limit, (n,)), k_aw=(np.zeros(n), (n,)))
        inner, key = fn, kernel_key(_saturated_factory, n, key, 0)
        fn = memo(key, lambda: _saturated_factory(n, inner, 0, UM))
        lane = None
    return LawKernel(fn=fn, key=key, params=params, work=n, nominal=mk, lane=lane)


def _nominal_kernel(law, model, n):
    """The nominal model's kernel, or :class:`~roboctrl.kernel.NoKernel` saying why not."""
    return _part_kernel(law, model, "nominal model", n, "joints")


def _reference_kernel(law, n):
    """The kernel of the law's reference, or :class:`~roboctrl.kernel.NoKernel` saying why
    not."""
    return _part_kernel(law, law.reference, "reference", n, "coordinates")


def _part_kernel(law, part, what, n, unit):
    from ..kernel import NoKernel

    name = type(law).__name__
    make = getattr(part, "kernel", None)
    if not callable(make):
        raise NoKernel(f"the {what} {type(part).__name__} of {name} has no compiled kernel (a "
                       f"part opts in with a kernel() method, see docs/extending.md)")
    k = make()
    if k.n != n:
        raise NoKernel(f"the {what} of {name} has {k.n} {unit}, the robot {n} joints")
    return k


def _pd_factory(n, mk):
    from ..kernel import jit, matvec_add

    mva = matvec_add()
    KD, QD, UF = n * n, 2 * n * n, 2 * n * n + n
    PM = 2 * n * n + 2 * n
    gravity = None if mk is None else mk.gravity
    NP = 0 if mk is None else mk.p.shape[0]

    def pd(t, q, dq, z, P, u, dz, w):
        for i in range(n):
            u[i] = P[UF + i]
            w[i] = P[QD + i] - q[i]
        mva(P, 0, w, n, u)
        for i in range(n):
            w[i] = -dq[i]
        mva(P, KD, w, n, u)

    def pd_gravity(t, q, dq, z, P, u, dz, w):
        pd(t, q, dq, z, P, u, dz, w)
        gravity(q, P[PM:PM + NP], w)
        for i in range(n):
            u[i] += w[i]

    pd = jit(pd, cache=False)
    return pd if gravity is None else jit(pd_gravity, cache=False)


def _tracking_work(n, base=0):
    """The scratch floats of a tracking law whose :func:`_tracking_errors` block starts at
    ``base``: the reference's :math:`(r, \\dot r, \\ddot r, \\dddot r)`, its time, e and ė."""
    return base + 6 * n + 1


def _tracking_errors(n, rk, RP, W):
    """``errors(t, q, dq, P, w)``: the reference ``rk`` (parameters at ``P[RP:]``) at ``t``
    into ``w[W:W+4n]`` (r, ṙ, r̈, r⃛), and :math:`e = r - q`, :math:`\\dot e = \\dot r - \\dot q`
    into ``w[W+4n+1:W+6n+1]``. The reference is evaluated once per time (``t`` is kept at
    ``w[W+4n]``, NaN at the start of a run): RK4's stages 2 and 3 share it."""
    from ..kernel import jit

    ref, NR = rk.fn, rk.params.size
    TS, E, DE = W + 4 * n, W + 4 * n + 1, W + 5 * n + 1

    def errors(t, q, dq, P, w):
        if t != w[TS]:
            ref(t, P[RP:RP + NR], w[W:W + 4 * n])
            w[TS] = t
        for i in range(n):
            w[E + i] = w[W + i] - q[i]
            w[DE + i] = w[W + n + i] - dq[i]

    return jit(errors, cache=False)


def _pid_factory(n, rk):
    from ..kernel import jit, matvec_add

    mva = matvec_add()
    KI, KD, RP = n * n, 2 * n * n, 3 * n * n
    E, DE = 4 * n + 1, 5 * n + 1
    errors = _tracking_errors(n, rk, RP, 0)

    def pid(t, q, dq, z, P, u, dz, w):
        errors(t, q, dq, P, w)
        for i in range(n):
            u[i] = 0.0
        mva(P, 0, w[E:E + n], n, u)
        mva(P, KI, z, n, u)
        mva(P, KD, w[DE:DE + n], n, u)
        for i in range(n):
            dz[i] = w[E + i]

    return jit(pid, cache=False)


def _saturated_factory(n, inner, mode, UM):
    """The law kernel ``inner`` (it writes :math:`v` into ``u`` and :math:`e` into ``dz``)
    with :math:`u = \\mathrm{sat}(v)` at :math:`\\pm` ``P[UM:UM+n]`` and, by ``mode``, no
    anti-windup (0), clamping (1: :math:`\\dot z_i = 0` when saturated with
    :math:`e_i v_i > 0`) or back-calculation (2: :math:`\\dot z = e + k_{aw}(\\mathrm{sat}(v)
    - v)`, ``k_aw`` at ``P[UM+n:UM+2n]``); ``dz`` may be empty (a law without state)."""
    from ..kernel import jit

    KA = UM + n

    def saturated(t, q, dq, z, P, u, dz, w):
        inner(t, q, dq, z, P, u, dz, w)
        for i in range(n):
            v, lim = u[i], P[UM + i]
            s = min(max(v, -lim), lim)
            u[i] = s
            if mode == 1:
                if v != s and dz[i] * v > 0:
                    dz[i] = 0.0
            elif mode == 2:
                dz[i] = dz[i] + P[KA + i] * (s - v)

    return jit(saturated, cache=False)
