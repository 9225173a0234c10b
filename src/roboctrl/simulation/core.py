"""The closed-loop simulator: robot + law (+ environment) integrated as one system.

The state is :math:`x = (q, \\dot q, z)` with :math:`z` the law's memory, and

.. math::

    \\dot x = \\begin{pmatrix} \\dot q \\\\
        M(q)^{-1}\\left(u + \\tau_{dist} + \\tau_{env} - c(q,\\dot q) - g(q) - F_v\\dot q\\right) \\\\
        \\dot z(t, q, \\dot q, z) \\end{pmatrix},\\qquad u = u(t, q, \\dot q, z).

``method="rk4"`` is the classical fixed-step fourth-order Runge–Kutta scheme;
``method="adaptive"`` wraps :func:`scipy.integrate.solve_ivp` with ``rtol``/``atol``.
``backend="auto"`` runs the fused compiled loop of :mod:`roboctrl.simulation.compiled` when
the robot, the law and the reference all provide kernels, and this numpy path otherwise.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.integrate import solve_ivp

from .._validate import as_array, as_positive, as_vector, check_finite, describe
from ..errors import DimensionError, ModelError, ParameterError, SimulationError
from .compiled import plan as compiled_plan
from .failure import bad_sample, diverged
from .result import SimulationResult

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["simulate", "closed_loop_dynamics"]

_METHODS = ("rk4", "adaptive")
_BACKENDS = ("auto", "numpy", "compiled")


def _disturbance_fn(disturbance, n):
    if disturbance is None:
        return None
    if callable(disturbance):
        return disturbance
    d = as_vector("disturbance", disturbance, n)
    return lambda t, q, dq: d


def closed_loop_dynamics(robot: RobotModel, controller: Controller, *,
                         disturbance: ArrayLike | Callable | None = None, environment: Any = None
                         ) -> Callable[[float, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The vector field :math:`f(t, x)` of the closed loop, returning ``(dx, u)``.

    ``x`` has shape ``(..., 2n + state_size)``. Exposed for users who want to integrate
    the loop with their own scheme.
    """
    n = robot.n
    dist = _disturbance_fn(disturbance, n)

    def f(t, x):
        q, dq, z = x[..., :n], x[..., n : 2 * n], x[..., 2 * n :]
        u = np.asarray(controller.torque(t, q, dq, z), dtype=float)
        tau = u
        if dist is not None:
            tau = tau + dist(t, q, dq)
        if environment is not None:
            tau = tau + environment.generalized_force(robot, q, dq)
        ddq = robot.forward_dynamics(q, dq, tau)
        parts = [np.broadcast_to(dq, ddq.shape), ddq]
        if controller.state_size:
            dz = np.asarray(controller.state_derivative(t, q, dq, z), dtype=float)
            parts.append(np.broadcast_to(dz, ddq.shape[:-1] + dz.shape[-1:]))
        return np.concatenate(parts, axis=-1), np.broadcast_to(u, ddq.shape)

    return f


def _positive_bound(name, x, *, allow_none=False):
    """A positive float (``inf`` allowed: no bound), or ``None`` when ``allow_none``."""
    if x is None and allow_none:
        return None
    a = as_array(name, x)
    if a.shape != () or not a > 0:
        raise ParameterError(f"{name}: expected a positive scalar{' or None' * allow_none}, "
                             f"got {describe(x)}")
    return float(a)


def _check_controller(controller, n):
    for member in ("torque", "state_derivative", "initial_state"):
        if not callable(getattr(controller, member, None)):
            raise ModelError(
                f"controller: expected an object with state_size, initial_state(), "
                f"torque(t, q, dq, z) and state_derivative(t, q, dq, z); "
                f"{type(controller).__name__} has no {member}()"
            )
    size = getattr(controller, "state_size", None)
    if not isinstance(size, int | np.integer) or size < 0:
        raise ModelError(f"controller.state_size: expected a non-negative int, got {size!r}")
    law_n = getattr(controller, "n", None)
    if isinstance(law_n, int | np.integer) and law_n != n:
        raise DimensionError(
            f"controller: expected a law for the robot's {n} joints, got a "
            f"{type(controller).__name__} for n = {law_n}"
        )
    return int(size)


def simulate(
    robot: RobotModel,
    controller: Controller,
    t_final: float,
    q0: ArrayLike,
    dq0: ArrayLike | None = None,
    *,
    dt: float = 1e-3,
    method: str = "rk4",
    disturbance: ArrayLike | Callable | None = None,
    environment: Any = None,
    z0: ArrayLike | None = None,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    state_bound: float = 1e6,
    torque_bound: float | None = None,
    backend: str = "auto",
) -> SimulationResult:
    """Simulate the closed loop of ``robot`` under ``controller`` from ``(q0, dq0)``.

    Parameters
    ----------
    robot : RobotModel
        The simulated ("true") robot.
    controller : Controller
        Any object with ``state_size``, ``initial_state()``, ``torque(t, q, dq, z)`` and
        ``state_derivative(t, q, dq, z)``.
    t_final : float
        Duration [s].
    q0, dq0 : array, shape (..., n)
        Initial state (``dq0`` defaults to rest). Leading axes form a batch, broadcast with
        the controller's batch of gain sets.
    dt : float
        Step of ``"rk4"``; sample spacing of the output of ``"adaptive"``.
    method : {"rk4", "adaptive"}
    disturbance : array (n,) or callable ``(t, q, dq) -> (..., n)``
        A torque added at the joints, unknown to the law.
    environment : object, optional
        Contact model with ``generalized_force(robot, q, dq)``; its optional
        ``signals(robot, q, dq)`` (a dict of arrays) is recorded in ``result.extras``.
    z0 : array, optional
        Initial controller state (default ``controller.initial_state()``).
    state_bound, torque_bound : float
        The run stops with :class:`~roboctrl.errors.SimulationError` when any
        :math:`|q_i|, |\\dot q_i|` exceeds ``state_bound``, any :math:`|u_i|` exceeds
        ``torque_bound``, or anything turns non-finite.
    backend : {"auto", "numpy", "compiled"}

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.control import PDGravityCompensation
    >>> robot = Planar2R()
    >>> law = PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    >>> res = simulate(robot, law, 3.0, q0=[0.0, 0.0])
    >>> bool(res.final_error() < 1e-3)
    True
    """
    n = robot.n
    size = _check_controller(controller, n)
    if method not in _METHODS:
        raise ParameterError(f"method: expected one of {_METHODS}, got {method!r}")
    if backend not in _BACKENDS:
        raise ParameterError(f"backend: expected one of {_BACKENDS}, got {backend!r}")
    t_final = float(as_positive("t_final", t_final, shape=()))
    dt = float(as_positive("dt", dt, shape=()))
    state_bound = _positive_bound("state_bound", state_bound)
    torque_bound = _positive_bound("torque_bound", torque_bound, allow_none=True)
    if method == "adaptive":
        rtol, atol = _positive_bound("rtol", rtol), _positive_bound("atol", atol)
    q0 = as_vector("q0", q0, n)
    dq0 = np.zeros_like(q0) if dq0 is None else as_vector("dq0", dq0, n)
    z0 = np.asarray(controller.initial_state(), dtype=float) if z0 is None else as_array("z0", z0)
    check_finite("z0", z0)
    if z0.shape[-1:] != (size,):
        raise DimensionError(f"z0: expected shape (..., {size}), got shape {z0.shape}")
    batch = np.broadcast_shapes(
        q0.shape[:-1], dq0.shape[:-1], z0.shape[:-1], tuple(getattr(controller, "batch_shape", ()))
    )
    x0 = np.concatenate(
        [np.broadcast_to(q0, batch + (n,)), np.broadcast_to(dq0, batch + (n,)),
         np.broadcast_to(z0, batch + (size,))],
        axis=-1,
    )
    opts = dict(state_bound=state_bound, torque_bound=torque_bound)
    if callable(disturbance):  # a wrong shape would surface as a bare broadcasting error
        d = np.shape(disturbance(0.0, x0[..., :n], x0[..., n : 2 * n]))
        if d[-1:] != (n,):
            raise DimensionError(
                f"disturbance: expected a callable returning shape (..., {n}), got shape {d}"
            )

    reason = "backend='numpy' was asked for"
    if backend in ("auto", "compiled"):
        plan = compiled_plan(robot, controller, disturbance=disturbance,
                             environment=environment, method=method)
        if plan.ok:
            try:
                out = plan.run(x0, t_final, dt, **opts)
            except SimulationError as err:
                err.result = attach_partial(robot, controller, err.result, method, "compiled",
                                            environment)
                raise
            return _finish(robot, controller, out, method, "compiled", environment)
        if backend == "compiled":
            raise ModelError(f"backend='compiled': {plan.reason}")
        reason = plan.reason

    f = closed_loop_dynamics(robot, controller, disturbance=disturbance, environment=environment)
    t0 = _time.perf_counter()
    try:
        if method == "rk4":
            out = _rk4(f, x0, t_final, dt, n, **opts)
        else:
            out = _adaptive(f, x0, t_final, dt, n, rtol=rtol, atol=atol, **opts)
    except SimulationError as err:
        err.result = attach_partial(robot, controller, err.result, method, "numpy", environment)
        raise
    out["wall_time"] = _time.perf_counter() - t0
    out["dt"] = out.get("dt", dt)
    return _finish(robot, controller, out, method, "numpy", environment, reason)


def _rk4(f, x0, t_final, dt, n, *, state_bound, torque_bound):
    steps = max(1, int(round(t_final / dt)))
    h = t_final / steps
    t = np.linspace(0.0, t_final, steps + 1)
    X = np.empty((steps + 1,) + x0.shape)
    U = np.empty((steps + 1,) + x0.shape[:-1] + (n,))
    x = x0.copy()
    X[0] = x
    for k in range(steps):
        tk = t[k]
        k1, u = f(tk, x)
        U[k] = u
        why = bad_sample(x, u, n, state_bound, torque_bound)
        if why is not None:
            diverged(why, t, X, U, k, x, u, n, h)
        k2, _ = f(tk + 0.5 * h, x + (0.5 * h) * k1)
        k3, _ = f(tk + 0.5 * h, x + (0.5 * h) * k2)
        k4, _ = f(tk + h, x + h * k3)
        x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        X[k + 1] = x
        if not np.all(np.isfinite(x)):
            diverged("the state became non-finite", t, X, U, k + 1, x, u, n, h)
    _, u = f(t[-1], x)
    U[-1] = u
    why = bad_sample(x, u, n, state_bound, torque_bound)
    if why is not None:
        diverged(why, t, X, U, steps, x, u, n, h)
    return {"t": t, "x": X, "u": U, "dt": h}


class _NonFinite(Exception):
    pass


def _adaptive(f, x0, t_final, dt, n, *, rtol, atol, state_bound, torque_bound):
    shape = x0.shape
    steps = max(1, int(round(t_final / dt)))
    t_eval = np.linspace(0.0, t_final, steps + 1)

    def fun(t, y):
        dx, _ = f(t, y.reshape(shape))
        if not np.all(np.isfinite(dx)):
            raise _NonFinite(t)
        return dx.ravel()

    def blowup(t, y):
        return state_bound - np.max(np.abs(y.reshape(shape)[..., : 2 * n]))

    blowup.terminal = True
    try:
        sol = solve_ivp(fun, (0.0, t_final), x0.ravel(), t_eval=t_eval, rtol=rtol, atol=atol,
                        events=blowup)
    except _NonFinite as exc:
        t_bad = float(exc.args[0])
        raise SimulationError(
            f"simulation diverged at t = {t_bad:.6g} s: the state derivative became non-finite",
            time=t_bad, state=None, torque=None, result=None,
        ) from None
    X = sol.y.T.reshape((-1,) + shape)
    tt = sol.t
    U = np.stack([f(tk, xk)[1] for tk, xk in zip(tt, X)]) if len(tt) else np.empty((0,))
    for k in range(len(tt)):
        why = bad_sample(X[k], U[k], n, state_bound, torque_bound)
        if why is not None:
            diverged(why, tt, X, U, k, X[k], U[k], n, dt)
    if sol.status == 1 or not sol.success:
        t_end = float(sol.t_events[0][0]) if sol.status == 1 else float(tt[-1] if len(tt) else 0.0)
        why = (f"|q| or |dq| exceeded state_bound = {state_bound:g}" if sol.status == 1
               else f"the integrator failed ({sol.message})")
        x_end = sol.y_events[0][0].reshape(shape) if sol.status == 1 else X[-1]
        raise SimulationError(
            f"simulation diverged at t = {t_end:.6g} s: {why}; q = {describe(x_end[..., :n])}, "
            f"dq = {describe(x_end[..., n:2 * n])}",
            time=t_end, state=x_end, torque=U[-1] if len(U) else None,
            result={"t": tt, "x": X, "u": U, "dt": dt},
        )
    return {"t": tt, "x": X, "u": U, "dt": dt, "nfev": sol.nfev}


def attach_partial(robot: RobotModel, controller: Controller, partial: Any, method: str,
                   backend: str, environment: Any) -> SimulationResult | None:
    """The part of a failed run that completed, as a SimulationResult (or None)."""
    if not isinstance(partial, dict) or len(partial["t"]) == 0:
        return None
    return _finish(robot, controller, partial, method, backend, environment)


def _finish(robot, controller, out, method, backend, environment, reason=""):
    """Build the SimulationResult: split the state, add the reference and the errors."""
    n = robot.n
    t, X, U = out["t"], out["x"], out["u"]
    q, dq, z = X[..., :n], X[..., n : 2 * n], X[..., 2 * n :]
    kw = dict(t=t, q=q, dq=dq, z=z, tau=U, robot=robot, controller=controller, method=method,
              backend=backend, backend_reason=reason, dt=out.get("dt"),
              wall_time=out.get("wall_time", float("nan")))
    extras = {k: v for k, v in out.items() if k not in ("t", "x", "u", "dt", "wall_time")}
    ref = getattr(controller, "reference", None)
    if ref is not None and len(t):
        pad = (slice(None),) + (None,) * (q.ndim - 2)
        r, dr, _ = ref.evaluate(t)
        r, dr = r[pad], dr[pad]
        if getattr(ref, "space", "joint") == "joint" and ref.n == n:
            kw.update(q_d=np.broadcast_to(r, q.shape), dq_d=np.broadcast_to(dr, q.shape))
        elif getattr(ref, "space", "joint") == "task":
            p = robot.forward_kinematics(q)[..., : ref.n]
            dp = np.matmul(robot.jacobian(q), dq[..., None])[..., : ref.n, 0]
            kw.update(p=p, dp=dp, p_d=np.broadcast_to(r, p.shape),
                      dp_d=np.broadcast_to(dr, p.shape))
    if environment is not None and hasattr(environment, "signals") and len(t):
        extras.update(environment.signals(robot, q, dq))
    res = SimulationResult(extras=extras, **kw)
    diagnose = getattr(controller, "diagnose", None)
    if callable(diagnose):
        res.warnings.extend(diagnose(res))
    return res
