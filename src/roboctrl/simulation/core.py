"""The closed-loop simulator: robot + law (+ environment) integrated as one system.

The state is :math:`x = (q, \\dot q, z)` with :math:`z` the law's memory, and

.. math::

    \\dot x = \\begin{pmatrix} \\dot q \\\\
        M(q)^{-1}\\left(u + \\tau_{dist} + \\tau_{env} - c(q,\\dot q) - g(q) - F_v\\dot q\\right) \\\\
        \\dot z(t, q, \\dot q, z) \\end{pmatrix},\\qquad u = u(t, q, \\dot q, z).

``method="rk4"`` is the classical fixed-step fourth-order Runge–Kutta scheme;
``method="adaptive"`` steps :class:`scipy.integrate.RK45` (Dormand–Prince) with
``rtol``/``atol`` and samples its dense output every ``dt``.
``backend="auto"`` runs the fused compiled loop of :mod:`roboctrl.simulation.compiled` when
the robot, the law and the reference all provide kernels, and this numpy path otherwise.

Both paths check every sample and every step the same way and report a failure the same way
(:mod:`roboctrl.simulation.failure`): a member of a batch that diverges stops, the others run
to the end. The stored samples (every ``record_every``-th step) are bounded by a memory
budget checked before anything is allocated (:func:`check_memory_budget`); a batch may be
reduced on the fly instead (``summary_only=True``: per member the final state, the largest
error and the peak torque, no trajectory).
"""

from __future__ import annotations

import functools
import math
import sys
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array, as_positive, as_vector, check_finite, describe
from ..errors import DimensionError, ModelError, ParameterError
from .compiled import plan as compiled_plan
from .failure import BAD_SAMPLE, NONFINITE_STEP, STEP_FAILED, settle, stiffness_hint
from .hardware import Actuator, Hardware, JointLimits, Sensor, resolve
from .loop import CHUNK_BYTES, stored_steps
from .result import Deferred, Reduction, SimulationResult, SimulationSummary

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["simulate", "closed_loop_dynamics", "check_memory_budget", "MEMORY_BUDGET"]

_METHODS = ("rk4", "adaptive")
_BACKENDS = ("auto", "numpy", "compiled")
_ON_FAILURE = ("raise", "keep")

#: the default bound [bytes] on what a run stores (:func:`check_memory_budget`)
MEMORY_BUDGET = 2 * 1024**3
#: a numpy run predicted to last longer than this [s] shows a progress bar on a terminal
PROGRESS_AFTER = 3.0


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
        parts = [_fit(dq, ddq.shape), ddq]
        if controller.state_size:
            dz = np.asarray(controller.state_derivative(t, q, dq, z), dtype=float)
            parts.append(_fit(dz, ddq.shape[:-1] + dz.shape[-1:]))
        return np.concatenate(parts, axis=-1), _fit(u, ddq.shape)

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


def _steps(t_final: float, dt: float) -> tuple[int, float]:
    """The RK4 steps of a run and their length (``t_final`` split evenly)."""
    steps = max(1, int(round(t_final / dt)))
    return steps, t_final / steps


def _bytes(b: float) -> str:
    for unit, size in (("GiB", 1024**3), ("MiB", 1024**2), ("KiB", 1024)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b:.0f} B"


def check_memory_budget(t_final: float, dt: float, *, values: int, members: int = 1,
                        record_every: int = 1, summary_only: bool = False,
                        budget: float | None = None, prefix: str = "",
                        budget_name: str = "memory_budget") -> int:
    """The bytes a run stores, checked against ``budget`` before anything is allocated.

    A run of ``t_final / dt`` steps keeps its time grid and, unless it is reduced on the fly
    (``summary_only``), every ``record_every``-th sample (and the last) of ``values`` floats
    (state and torque: :math:`3n + n_z`) for each of ``members``:

    .. math:: 8\\,\\left(N + 1 + (\\lceil N/k \\rceil + 1)\\, v\\, B\\right)\\ \\text{bytes},
        \\qquad N = \\mathrm{round}(t_f / dt).

    Raises :class:`~roboctrl.errors.ParameterError` naming ``t_final``, ``dt`` and the
    budget (``prefix`` before the names, e.g. ``"simulation."`` for a scenario's keys;
    ``budget_name`` the name of the knob) when the estimate exceeds ``budget`` (default
    :data:`MEMORY_BUDGET`, 2 GiB; ``math.inf`` for none).

    >>> check_memory_budget(2.0, 1e-3, values=6, members=10_000, record_every=10)
    96496008
    """
    budget = MEMORY_BUDGET if budget is None else float(_positive_bound(budget_name, budget))
    ratio = float(t_final) / float(dt)
    steps = max(1.0, round(ratio)) if math.isfinite(ratio) else math.inf
    samples = 0.0 if summary_only else math.ceil(steps / record_every) + 1.0 \
        if math.isfinite(steps) else math.inf
    need = 8.0 * (steps + 1.0 + samples * values * members)
    if need > budget:
        what = (f"{samples:.3g} samples × {values} values × {members} member"
                f"{'s' * (members != 1)}" if samples else "its time grid")
        raise ParameterError(
            f"{prefix}t_final = {t_final:g} s at {prefix}dt = {dt:g} s: {steps:.3g} steps, "
            f"{what} need {_bytes(need)}, over {budget_name} = {_bytes(budget)}; raise dt, "
            f"shorten t_final, store fewer samples (record_every=k, summary_only=True) or "
            f"raise {budget_name}")
    return int(need)


def _count(name, k):
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise ParameterError(f"{name}: expected a positive integer, got {describe(k)}")
    return int(k)


def _choice(name, value, options):
    if not isinstance(value, str) or value not in options:
        raise ParameterError(f"{name}: expected one of {options}, got {describe(value)}")
    return value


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
    record_every: int = 1,
    summary_only: bool = False,
    on_failure: str = "raise",
    memory_budget: float | None = None,
    progress: bool | None = None,
    control_period: float | None = None,
    control_delay: int = 0,
    actuator: Actuator | None = None,
    sensor: Sensor | None = None,
    joint_limits: JointLimits | None = None,
    reuse_dynamics: bool = True,
) -> SimulationResult | SimulationSummary:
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
        A torque added at the joints, unknown to the law (an array must be finite).
    environment : object, optional
        Contact model with ``generalized_force(robot, q, dq)``; its optional
        ``signals(robot, q, dq)`` (a dict of arrays) is recorded in ``result.extras``.
    z0 : array, optional
        Initial controller state (default ``controller.initial_state()``).
    state_bound, torque_bound : float
        A member fails when any :math:`|q_i|, |\\dot q_i|` of a sample exceeds
        ``state_bound``, any :math:`|u_i|` exceeds ``torque_bound``, or anything turns
        non-finite (a sample, an RK4 stage, a law's output).
    backend : {"auto", "numpy", "compiled"}
    record_every : int
        Store every k-th sample (and the last); the integrator still steps at ``dt``.
    summary_only : bool
        Store no trajectory: return a :class:`~roboctrl.simulation.result.SimulationSummary`
        of each member's final sample, largest and final error norm, RMS error and peak
        torque, reduced on the fly over every step (a 10,000-member batch in a few MB).
    on_failure : {"raise", "keep"}
        What a failure does. ``"raise"``: :class:`~roboctrl.errors.SimulationError` (one
        line naming the failed members and their times, with ``time``, ``state``,
        ``torque``), whose ``result`` holds what ran — every member of a batch, the others
        to the end. ``"keep"``: return that result, with the message in
        ``result.warnings``; ``result.diverged`` / ``result.t_diverged`` mark the failed
        members, whose samples from the failure on are NaN. A run that failed at its
        first sample raises in both cases.
    memory_budget : float, optional
        The bytes the stored samples may take (default :data:`MEMORY_BUDGET`, 2 GiB),
        checked before anything is allocated (:func:`check_memory_budget`).
    progress : bool, optional
        A progress bar on stderr: ``None`` when stderr is a terminal and the numpy run is
        predicted (from its first steps) to last more than :data:`PROGRESS_AFTER` seconds,
        ``True`` always (numpy path), ``False`` never.
    control_period : float, optional
        :math:`T_c` [s], a positive integer multiple of ``dt``: a digital controller
        evaluating the law at :math:`t_k = kT_c` on the measured state, its torque held
        (zero-order hold) and its state advanced by :math:`z_{k+1} = z_k + T_c\\dot z_k`
        (:mod:`roboctrl.simulation.hardware`). ``None``: the law is continuous (evaluated
        at every RK4 stage), unless an ``actuator`` or a ``sensor`` is given, which
        samples it at every step (:math:`T_c = dt`).
    control_delay : int
        Samples of computation delay: :math:`u_k` is applied during
        :math:`[t_{k+d}, t_{k+d+1})` (zero torque before the first command arrives).
    actuator : Actuator, optional
        Torque saturation (clipping) and a rate limit; ``result.saturated_time``.
    sensor : Sensor, optional
        Encoder quantisation, seeded noise and the velocity estimate the law sees;
        ``result.q_measured``, ``result.dq_measured``.
    joint_limits : JointLimits, optional
        Stiff unilateral stops in the plant; ``result.limit_torque``.
    reuse_dynamics : bool
        On the compiled member loop, when the law's nominal model is the simulated robot
        itself, the plant reuses the :math:`M`, :math:`S\\dot q + g` the law computed at the
        same state (a stage evaluates them once). ``False`` evaluates them twice, as a
        simulator that does not share terms between law and plant would (for fair
        benchmarks); the result is the same to rounding.

    Returns
    -------
    SimulationResult, or SimulationSummary with ``summary_only``

    A failure in the first steps names the fastest eigenvalue of the closed loop linearised
    at ``x0`` and a ``dt`` inside RK4's stability interval.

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
    method = _choice("method", method, _METHODS)
    backend = _choice("backend", backend, _BACKENDS)
    on_failure = _choice("on_failure", on_failure, _ON_FAILURE)
    t_final = float(as_positive("t_final", t_final, shape=()))
    dt = float(as_positive("dt", dt, shape=()))
    state_bound = _positive_bound("state_bound", state_bound)
    torque_bound = _positive_bound("torque_bound", torque_bound, allow_none=True)
    record_every = _count("record_every", record_every)
    for name, flag in (("summary_only", summary_only), ("progress", progress),
                       ("reuse_dynamics", reuse_dynamics)):
        if not isinstance(flag, bool | np.bool_) and not (name == "progress" and flag is None):
            raise ParameterError(f"{name}: expected True or False, got {describe(flag)}")
    if method == "adaptive":
        rtol, atol = _positive_bound("rtol", rtol), _positive_bound("atol", atol)
    if disturbance is not None and not callable(disturbance):  # both paths refuse NaN
        disturbance = as_vector("disturbance", disturbance, n)
    q0 = as_vector("q0", q0, n)
    dq0 = np.zeros_like(q0) if dq0 is None else as_vector("dq0", dq0, n)
    z0 = np.asarray(controller.initial_state(), dtype=float) if z0 is None else as_array("z0", z0)
    check_finite("z0", z0)
    if z0.shape[-1:] != (size,):
        raise DimensionError(f"z0: expected shape (..., {size}), got shape {z0.shape}")
    batch = np.broadcast_shapes(
        q0.shape[:-1], dq0.shape[:-1], z0.shape[:-1], tuple(getattr(controller, "batch_shape", ())),
        np.shape(disturbance)[:-1] if disturbance is not None and not callable(disturbance)
        else (),
    )
    hw = resolve(n, dt, control_period=control_period, control_delay=control_delay,
                  actuator=actuator, sensor=sensor, joint_limits=joint_limits)
    if hw is not None and hw.sampled:
        batch = np.broadcast_shapes(batch, hw.batch_shape())
    nx = 2 * n + size
    sampled = hw is not None and hw.sampled
    need = check_memory_budget(t_final, dt, values=nx + n + 3 * n * sampled,
                               members=math.prod(batch), record_every=record_every,
                               summary_only=bool(summary_only), budget=memory_budget)
    if sampled and hw.noisy:  # the noise stream of the run, drawn before it starts
        noise = 8.0 * math.prod(batch) * hw.samples(_steps(t_final, dt)[0]) * n
        budget = MEMORY_BUDGET if memory_budget is None else float(memory_budget)
        if need + noise > budget:
            raise ParameterError(
                f"sensor.noise_std: the noise of {math.prod(batch)} members over "
                f"{hw.samples(_steps(t_final, dt)[0])} samples needs {_bytes(noise)}, with the "
                f"stored samples over memory_budget = {_bytes(budget)}; use fewer members, a "
                f"longer control_period or raise memory_budget")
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
    steps, h = _steps(t_final, dt)
    reduce = (Reduction(math.prod(batch), nx, n, steps, h,
                        _tracking_error(robot, controller, batch, n))
              if summary_only else None)
    record = dict(record_every=record_every, reduce=reduce)

    out, used, reason = None, "numpy", "backend='numpy' was asked for"
    if backend in ("auto", "compiled"):
        plan = compiled_plan(robot, controller, disturbance=disturbance,
                             environment=environment, method=method, hardware=hw,
                             reuse_dynamics=reuse_dynamics)
        if plan.ok:
            out, used = plan.run(x0, t_final, dt, **opts, **record), "compiled"
            reason = plan.reason
        elif backend == "compiled":
            raise ModelError(f"backend='compiled': {plan.reason}")
        else:
            reason = plan.reason
    if out is None:
        limits = None if hw is None else hw.joint_limits
        single = x0.ndim == 1 and getattr(controller, "batch_shape", ()) == ()
        field = _field(robot, controller, disturbance, environment, limits, single)
        t0 = _time.perf_counter()
        # overflow on the way to a divergence is reported by the SimulationError (time,
        # state, partial result), not as NumPy warnings
        with np.errstate(all="ignore"):
            if sampled:
                out = _run_sampled(robot, controller, hw, disturbance, environment, x0,
                                   t_final, dt, state_bound, torque_bound, method=method,
                                   rtol=rtol, atol=atol, progress=progress, **record)
            elif method == "rk4":
                out = _run_rk4(field, x0, t_final, dt, n, state_bound, torque_bound,
                               progress=progress, **record)
            else:
                out = _run_adaptive(field, x0, t_final, dt, n, state_bound, torque_bound,
                                    rtol=rtol, atol=atol, progress=progress, **record)
        out["wall_time"] = _time.perf_counter() - t0

    hint = _stiffness(robot, controller, disturbance, environment, x0, h)
    with np.errstate(all="ignore"):
        err = settle(out, n, state_bound, torque_bound, hint=hint)
    kw = dict(robot=robot, controller=controller, method=method, backend=used,
              backend_reason=reason, dt=out["dt"], wall_time=out["wall_time"])
    if reduce is not None:
        res = reduce.summary(out["batch"], n, diverged=out["diverged"],
                             t_diverged=out["t_diverged"],
                             saturated_time=_saturated_time(out, n), **kw)
    else:
        res = _finish(robot, controller, out, method, used, environment, reason,
                      record_every=record_every, hw=hw) if len(out["t"]) else None
    if err is None:
        return res
    if on_failure == "keep" and res is not None:
        res.warnings.append(str(err))
        return res
    err.result = res
    raise err


def _stiffness(robot, controller, disturbance, environment, x0, h):
    """``hint(member)``: the dt sentence of :func:`~roboctrl.simulation.failure.stiffness_hint`
    from the Jacobian of the closed loop at ``x0`` by central differences."""
    f = closed_loop_dynamics(robot, controller, disturbance=disturbance, environment=environment)
    nx = x0.shape[-1]

    def hint(b):
        def jacobian():
            eps = 1e-6 * np.maximum(1.0, np.abs(x0))
            cols = []
            for i in range(nx):
                dx = np.zeros_like(x0)
                dx[..., i] = eps[..., i]
                cols.append((f(0.0, x0 + dx)[0] - f(0.0, x0 - dx)[0]) / (2.0 * eps[..., i:i + 1]))
            return np.stack(cols, axis=-1).reshape(-1, nx, nx)[b]

        with np.errstate(all="ignore"):
            return stiffness_hint(jacobian, h)

    return hint


def _tracking_error(robot, controller, batch, n):
    """``error(t, X, members)`` of :class:`~roboctrl.simulation.result.Reduction`: the
    reference minus q (joint) or the end-effector position (task), as in the result."""
    ref = getattr(controller, "reference", None)
    space = getattr(ref, "space", "joint")
    if ref is None or space not in ("joint", "task") or (space == "joint" and ref.n != n):
        return None
    m = ref.n

    def error(t, X, members):
        r = np.asarray(ref.evaluate(t)[0], float)
        if r.ndim > 2:  # a batched reference: the rows of these members
            idx = np.unravel_index(np.arange(members.start, members.stop), batch)
            r = np.broadcast_to(r, (len(t),) + batch + (m,))[(slice(None),) + idx]
        else:
            r = r[:, None, :]
        q = X[..., :n]
        y = q if space == "joint" else _rowwise(
            lambda q: robot.forward_kinematics(q)[..., :m], q)
        return r - y

    if space == "joint":  # the reference samples alone (Reduction folds them compiled)
        error.reference = lambda t: ref.evaluate(t)[0]
    return error


def _rowwise(fn, q, *more):
    """``fn(q, *more)`` where the samples blanked to NaN (a failed member's) are computed at
    zero and come out NaN (models refuse non-finite input)."""
    bad = np.isnan(q).any(axis=-1)
    if not bad.any():
        return fn(q, *more)
    out = fn(*(np.where(bad[..., None], 0.0, a) for a in (q, *more)))

    def blank(v):
        v = np.array(v, dtype=float)
        v[bad] = np.nan
        return v

    return {k: blank(v) for k, v in out.items()} if isinstance(out, dict) else blank(out)


# -- the numpy path -------------------------------------------------------------------------
#: up to this many values a test sums a Python list (faster than a ufunc there)
_SMALL = 64


def _rows_bad(a):
    """The members whose row of ``a`` holds a non-finite value, or None when none does. A
    small array is summed as a Python list first (NaN and infinities survive a sum; a sum
    that overflows takes the full test)."""
    if a.size <= _SMALL and math.isfinite(sum(a.ravel().tolist())) or np.isfinite(a).all():
        return None
    return ~np.isfinite(a).all(axis=-1)


def _fit(a, shape):
    """``a`` broadcast to ``shape`` (``a`` itself when it has that shape)."""
    return a if a.shape == shape else np.broadcast_to(a, shape)


def _abs_max(a):
    """:math:`\\max_i |a_i|` of a finite array (a small one as a Python list)."""
    if a.size <= _SMALL:
        return max(map(abs, a.ravel().tolist()), default=0.0)
    return np.abs(a).max()


def _either(a, b):
    return b if a is None else a if b is None else a | b


def _masked(dx, bad, dead):
    """The stage derivative: NaN for members whose stage turned bad (the step fails as it
    would have), zero for failed members (their state stays put, finite); ``None`` masks
    mean no such member."""
    if bad is not None:
        dx = np.where(bad[..., None], np.nan, dx)
    if dead is not None:
        dx = np.where(dead[..., None], 0.0, dx)
    return dx


def _field(robot, controller, disturbance, environment, limits=None, single=False):
    """The checked vector field ``f(t, xs, x, dead) -> (dx, u, bad)`` of the numpy path.

    A member whose stage state ``xs`` or law output is non-finite is ``bad``: the parts see
    its last sample ``x`` and zero torque instead (a model refuses non-finite input), and its
    derivative is NaN, so its step fails at the next sample, as in the compiled loop. The
    masks ``dead`` (the failed members) and ``bad`` are None when empty.

    With ``single`` (one state, a law without batch axes) the law and the plant are called
    through their single-state forms when they have them — ``controller._stage_torque()``,
    ``robot._single_state()`` (a URDF robot's Pinocchio calls) — which skip the checks
    this field has made already (finite float64 vectors of shape (n,)) and give the
    numbers of the public methods."""
    n = robot.n
    external = _external(robot, disturbance, environment, limits)
    torque, forward_dynamics = controller.torque, robot.forward_dynamics
    if single:
        stage = getattr(controller, "_stage_torque", None)
        torque = torque if stage is None else stage()
        plant = getattr(robot, "_single_state", None)
        forward_dynamics = forward_dynamics if plant is None else plant()[1]
    derivative = controller.state_derivative if controller.state_size else None
    # the slices of q, q̇, z (without the ellipsis for one state: a third of the time)
    Q, V, Z = ((slice(0, n), slice(n, 2 * n), slice(2 * n, None)) if single else
               ((..., slice(0, n)), (..., slice(n, 2 * n)), (..., slice(2 * n, None))))
    plain = disturbance is None and environment is None and limits is None  # τ = u

    def f(t, xs, x, dead):
        bad = _rows_bad(xs)
        if bad is not None:
            xs = np.where(bad[..., None], x, xs)
        q, dq, z = xs[Q], xs[V], xs[Z]
        u = _fit(np.asarray(torque(t, q, dq, z), dtype=float), q.shape)
        tau = u if plain else external(u, t, q, dq)
        off = _rows_bad(tau)
        if off is not None:
            bad = _either(bad, off)
            tau = np.where(off[..., None], 0.0, tau)
        ddq = forward_dynamics(q, dq, tau)
        if derivative is None:
            dx = np.concatenate((_fit(dq, ddq.shape), ddq), axis=-1)
        else:
            dz = np.asarray(derivative(t, q, dq, z), dtype=float)
            dx = np.concatenate((_fit(dq, ddq.shape), ddq,
                                 _fit(dz, ddq.shape[:-1] + dz.shape[-1:])), axis=-1)
        return dx if bad is None and dead is None else _masked(dx, bad, dead), u, bad

    return f


def _external(robot, disturbance, environment, limits):
    """``add(u, t, q, dq)``: the torque at the joints, the law's ``u`` plus the disturbance,
    the environment's force and the stops of ``limits`` (those that are given)."""
    n = robot.n
    dist = _disturbance_fn(disturbance, n)

    def add(u, t, q, dq):
        tau = u
        if dist is not None:
            tau = tau + dist(t, q, dq)
        if environment is not None:
            tau = tau + environment.generalized_force(robot, q, dq)
        if limits is not None:
            tau = tau + limits.torque(q, dq, n)
        return tau

    return add


def _plain(f):
    """A plain field ``f(t, x) -> (dx, u)`` in the checked form of :func:`_field`."""

    def g(t, xs, x, dead):
        bad = _rows_bad(xs)
        if bad is not None:
            xs = np.where(bad[..., None], x, xs)
        dx, u = f(t, xs)
        u = np.asarray(u, float)
        bad = _either(bad, _rows_bad(u))
        return _masked(dx, bad, dead), u, bad

    return g


class _Recorder:
    """The samples of a numpy run and each member's failure, in the raw form of the
    compiled loops (:func:`roboctrl.simulation.loop.drive`): every ``record_every``-th
    sample is stored, or, with ``reduce``, folded in by blocks of about CHUNK_BYTES."""

    def __init__(self, shape, n, steps, record_every, reduce, sb, tb, extra=0):
        self.batch, self.n, self.steps, self.sb, self.tb = shape[:-1], n, steps, sb, tb
        self.B, nx = math.prod(self.batch), shape[-1]
        self.reduce = reduce
        self.re = 1 if reduce is not None else record_every
        self.ks = stored_steps(steps, self.re)
        rows = len(self.ks) if reduce is None else max(1, min(
            len(self.ks), CHUNK_BYTES // (8 * (nx + n) * max(self.B, 1))))
        self.X, self.U = np.empty((rows,) + shape), np.empty((rows,) + self.batch + (n,))
        # further signals of every stored sample (the sampled loop's measurements and
        # command), not kept when the run is reduced
        self.E = np.empty((rows if extra and reduce is None else 0,) + self.batch + (extra,))
        self.j = self.j0 = 0
        self.status = np.zeros(self.batch, dtype=np.int64)
        self.fail = np.full(self.batch, -1, dtype=np.int64)
        self.XF, self.UF = np.full(shape, np.nan), np.full(self.batch + (n,), np.nan)
        self.dead = np.zeros(self.batch, dtype=bool)
        self.mask = None  # dead, once a member failed
        self.u = np.full(self.batch + (n,), np.nan)  # the torque of the last sample
        self.message = ""

    def failed(self, mask, code, k, x, u):
        np.copyto(self.status, code, where=mask)
        np.copyto(self.fail, k, where=mask)
        np.copyto(self.XF, x, where=mask[..., None])
        np.copyto(self.UF, u, where=mask[..., None])
        self.dead |= mask
        self.mask = self.dead

    def sample(self, k, x, u, bad, extra=None):
        """Check sample k and record it (with ``extra``, its further signals); the members
        that failed at it, or None."""
        fails = None  # without a bad member, x and u are finite
        if bad is not None or not _abs_max(x[..., : 2 * self.n]) <= self.sb or (
                self.tb is not None and not _abs_max(u) <= self.tb):
            over = (np.abs(x[..., : 2 * self.n]) > self.sb).any(axis=-1)
            if bad is not None:
                over = over | bad
            if self.tb is not None:
                over = over | (np.abs(u) > self.tb).any(axis=-1)
            over = over & ~self.dead
            if over.any():
                fails = over
                self.failed(fails, BAD_SAMPLE, k, x, u)
        self.u = u
        if k % self.re == 0 or k == self.steps:
            self.X[self.j], self.U[self.j] = x, u
            if len(self.E):
                self.E[self.j] = extra
            self.j += 1
            if self.reduce is not None and (self.j == len(self.X) or k == self.steps):
                self.flush()
        return fails

    def step(self, k, xn, x):
        """The state after the step to sample k: a member whose step turned non-finite
        fails there (with its last finite sample) and keeps ``x``."""
        nf = _rows_bad(xn)
        if nf is not None:
            nf = nf & ~self.dead
            self.failed(nf, NONFINITE_STEP, k, x, self.u)
            xn = np.where(nf[..., None], x, xn)
        return xn

    def flush(self):
        m, B = self.j, self.B
        self.reduce(slice(0, B), self.ks[self.j0:self.j0 + m], self.X[:m].reshape(m, B, -1),
                    self.U[:m].reshape(m, B, -1), self.fail.reshape(B))
        self.j0, self.j = self.j0 + m, 0

    def finish(self, t, h):
        if self.reduce is not None and self.j:
            self.flush()
        B = self.B
        out = dict(t=t[self.ks], steps=self.ks, dt=h, batch=self.batch,
                   status=self.status.reshape(B), fail=self.fail.reshape(B),
                   fail_x=self.XF.reshape(B, -1), fail_u=self.UF.reshape(B, -1))
        if self.reduce is None:
            out["x"] = self.X.reshape(len(self.X), B, -1)
            out["u"] = self.U.reshape(len(self.X), B, -1)
            if len(self.E):
                out["e"] = self.E.reshape(len(self.E), B, -1)
        if self.message:
            out["solver_message"] = self.message
        return out


class _Progress:
    """A progress bar on stderr (tqdm) for a run predicted, from the cost of its first steps,
    to last more than PROGRESS_AFTER seconds (``mode`` None: on a terminal only; True:
    every run; False: never)."""

    PROBE = 0.5  # s of steps measured before the prediction

    def __init__(self, total, mode):
        self.total, self.mode, self.bar = total, mode, None
        self.open = mode is not False
        self.check, self.t0 = 1, _time.perf_counter()

    def update(self, k):
        if not self.open:
            return
        if self.bar is not None:
            self.bar.update(k - self.bar.n)
            return
        if k < self.check:
            return
        self.check = 2 * k
        spent = _time.perf_counter() - self.t0
        if self.mode is not True and spent < self.PROBE:
            return
        self.open = self.mode is True or (spent / k * self.total > PROGRESS_AFTER
                                          and sys.stderr.isatty())
        if self.open:
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is a dependency
                self.open = False
                return
            self.bar = tqdm(total=self.total, initial=k, file=sys.stderr, unit="step",
                            desc="simulate", leave=False, mininterval=0.25)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _run_rk4(f, x0, t_final, dt, n, sb, tb, *, record_every=1, reduce=None, progress=False):
    """RK4 on the checked field ``f`` (:func:`_field`); the raw result dict."""
    steps, h = _steps(t_final, dt)
    t = np.linspace(0.0, t_final, steps + 1)
    hh, h6 = 0.5 * h, h / 6.0
    rec = _Recorder(x0.shape, n, steps, record_every, reduce, sb, tb)
    bar = _Progress(steps, progress)
    x = x0.copy()
    for k in range(steps + 1):
        tk = t[k]
        k1, u, bad = f(tk, x, x, rec.mask)
        fails = rec.sample(k, x, u, bad)
        if k == steps or (rec.mask is not None and rec.dead.all()):
            break
        if fails is not None:
            k1 = np.where(fails[..., None], 0.0, k1)
        k2 = f(tk + hh, x + hh * k1, x, rec.mask)[0]
        k3 = f(tk + hh, x + hh * k2, x, rec.mask)[0]
        k4 = f(tk + h, x + h * k3, x, rec.mask)[0]
        x = rec.step(k + 1, x + h6 * (k1 + 2.0 * (k2 + k3) + k4), x)
        bar.update(k + 1)
    bar.close()
    return rec.finish(t, h)


def _run_sampled(robot, controller, hw: Hardware, disturbance, environment, x0, t_final, dt,
                 sb, tb, *, method="rk4", rtol=None, atol=None, record_every=1, reduce=None,
                 progress=False):
    """The sampled-data loop (:mod:`roboctrl.simulation.hardware`) on the numpy path: at
    every ``hw.m``-th step the sensor measures, the law runs on the measurement, its state
    advances by forward Euler and the actuator turns the (delayed) command into the applied
    torque; between samples RK4 (or, with ``method="adaptive"``, Dormand–Prince restarted
    at every sample instant, so no step crosses a jump of the torque, sampled every ``dt``
    from its dense output) integrates the plant under that held torque. The raw result
    dict, with ``e`` (T, B, 3n) = measured q, measured q̇ and the command of each stored
    sample, and ``saturated_time`` (B, n)."""
    n, shape = robot.n, x0.shape
    batch, B = shape[:-1], math.prod(shape[:-1])
    steps, h = _steps(t_final, dt)
    t = np.linspace(0.0, t_final, steps + 1)
    hh, h6 = 0.5 * h, h / 6.0
    period, m, d = hw.m * h, hw.m, hw.delay
    noise = hw.noise(B, steps).transpose(1, 0, 2).reshape((-1,) + batch + (n,)) \
        if hw.noisy else None
    quantise = hw.sensor.quantise if hw.resolution is not None and np.any(hw.resolution) \
        else None
    a, b = hw.filter_coefficients(period)
    external = _external(robot, disturbance, environment, hw.joint_limits)
    torque, forward_dynamics = controller.torque, robot.forward_dynamics
    derivative = controller.state_derivative if controller.state_size else None
    zeros_z = np.zeros(batch + (shape[-1] - 2 * n,))
    held = np.zeros(batch + (n,))

    def plant(ts, xs, x, dead):
        bad = _rows_bad(xs)
        if bad is not None:
            xs = np.where(bad[..., None], x, xs)
        q, dq = xs[..., :n], xs[..., n:2 * n]
        ddq = forward_dynamics(q, dq, external(held, ts, q, dq))
        dx = np.concatenate((_fit(dq, ddq.shape), ddq, zeros_z), axis=-1)
        return dx if bad is None and dead is None else _masked(dx, bad, dead)

    rec = _Recorder(shape, n, steps, record_every, reduce, sb, tb, extra=3 * n)
    bar = _Progress(steps, progress)
    advance = None if method == "rk4" else _Interval(plant, shape, t, m, rtol, atol)
    sat_time = np.zeros(batch + (n,))
    sat = np.zeros(batch + (n,), dtype=bool)
    queue = [np.zeros(batch + (n,)) for _ in range(d)]
    prev_q = velocity = dz = None
    applied = np.zeros(batch + (n,))
    x = x0.copy()
    for k in range(steps + 1):
        tk = t[k]
        if k % m == 0:
            s = k // m
            if derivative is not None and s > 0:
                x = x.copy()
                x[..., 2 * n:] += period * dz
            q, dq, z = x[..., :n], x[..., n:2 * n], x[..., 2 * n:]
            qm = q if noise is None else q + noise[s]
            if quantise is not None:
                qm = quantise(qm, n)
            if hw.velocity == "exact":
                dqm = dq
            else:
                prev_q = qm if prev_q is None else prev_q
                velocity = b * (qm - prev_q) if velocity is None \
                    else a * velocity + b * (qm - prev_q)
                prev_q, dqm = qm, velocity
            ok = rec.dead if rec.mask is not None else None
            qs, dqs = (qm, dqm) if ok is None else (np.where(ok[..., None], 0.0, qm),
                                                     np.where(ok[..., None], 0.0, dqm))
            u = _fit(np.asarray(torque(tk, qs, dqs, z), dtype=float), batch + (n,))
            if derivative is not None:
                dz = _fit(np.asarray(derivative(tk, qs, dqs, z), dtype=float), z.shape)
            if d:
                queue.append(u)
                u = queue.pop(0)
            command = u
            if hw.actuator is not None:
                u = hw.actuator.apply(u, applied, period, n)
                sat = (u != command) | (np.abs(u) >= hw.actuator.limits(n)[0])
            applied = _fit(u, batch + (n,))
            held = np.where(np.isfinite(applied), applied, 0.0)
            extra = np.concatenate(np.broadcast_arrays(qm, dqm, command), axis=-1)
        fails = rec.sample(k, x, applied, _either(_rows_bad(x), _rows_bad(applied)), extra)
        if k == steps or (rec.mask is not None and rec.dead.all()):
            break
        live = sat if rec.mask is None else sat & ~rec.dead[..., None]
        sat_time += h * live
        dead = rec.mask
        if fails is not None:
            dead = rec.dead
        if advance is not None:
            x = rec.step(k + 1, advance(k, x, dead), x)
            bar.update(k + 1)
            continue
        k1 = plant(tk, x, x, dead)
        k2 = plant(tk + hh, x + hh * k1, x, dead)
        k3 = plant(tk + hh, x + hh * k2, x, dead)
        k4 = plant(tk + h, x + h * k3, x, dead)
        x = rec.step(k + 1, x + h6 * (k1 + 2.0 * (k2 + k3) + k4), x)
        bar.update(k + 1)
    bar.close()
    out = rec.finish(t, h)
    out["saturated_time"] = sat_time.reshape(B, n)
    if advance is not None:
        out["nfev"] = advance.nfev
    return out


class _Interval:
    """The adaptive plant integration of the sampled loop: ``advance(k, x, dead)`` is the
    state at step ``k + 1`` from the state ``x`` at step ``k``, by
    :class:`scipy.integrate.RK45` started afresh at each sample instant (every ``m``-th
    step, and after a member failed) and run to the next one. A member whose derivative
    turns non-finite comes back NaN (it fails there) and the others go on from a new start;
    when the solver gives up, every member still running fails."""

    def __init__(self, plant, shape, t, m, rtol, atol):
        from scipy.integrate import RK45  # 0.75 s of import, only for this method

        self.RK45, self.plant, self.shape, self.t, self.m = RK45, plant, shape, t, m
        self.rtol, self.atol = rtol, atol
        self.solver, self.nfev, self.ndead = None, 0, 0

    def __call__(self, k, x, dead):
        failed = None
        while True:
            ndead = 0 if dead is None else int(dead.sum())
            if k % self.m == 0 or self.solver is None or ndead != self.ndead:
                self._start(k, x, dead, ndead)
            try:
                out = self._to(self.t[k + 1])
            except _NonFinite as exc:
                bad = exc.args[0]
                failed = bad if failed is None else failed | bad
                dead = bad if dead is None else dead | bad
                self._stop()
                continue
            break
        if out is None:  # the solver failed: every member still running fails
            out = np.where(np.zeros(self.shape[:-1], bool)[..., None] if dead is None
                           else dead[..., None], x, np.nan)
        elif failed is not None:
            out = np.where(failed[..., None], np.nan, out)
        if out is None or k + 1 == len(self.t) - 1 or (k + 1) % self.m == 0:
            self._stop()
        return out

    def _to(self, target):
        """The state at ``target`` (None when the solver failed)."""
        solver = self.solver
        while solver.t < target and solver.status == "running":
            solver.step()
        if solver.status == "failed":
            return None
        if solver.t == target:
            return solver.y.reshape(self.shape).copy()
        return solver.dense_output()(target).reshape(self.shape)

    def _stop(self):
        if self.solver is not None:
            self.nfev += self.solver.nfev
        self.solver = None

    def _start(self, k, x, dead, ndead):
        self._stop()
        t, steps = self.t, len(self.t) - 1
        end = t[min(steps, (k // self.m + 1) * self.m)]
        self.ndead, shape, plant = ndead, self.shape, self.plant

        def fun(s, y):
            dx = plant(s, y.reshape(shape), x, dead)
            bad = _rows_bad(dx)
            if bad is not None:
                live = bad if dead is None else bad & ~dead
                if live.any():
                    raise _NonFinite(live)
            return dx.ravel()

        self.solver = self.RK45(fun, t[k], x.ravel(), end, rtol=self.rtol, atol=self.atol)


def _saturated_time(out, n):
    """Each member's time with the applied torque off the command, shape (*batch, n)."""
    s = out.get("saturated_time")
    return np.zeros(out["batch"] + (n,)) if s is None else np.asarray(s).reshape(
        out["batch"] + (n,))


class _NonFinite(Exception):
    pass


def _run_adaptive(f, x0, t_final, dt, n, sb, tb, *, rtol, atol, record_every=1, reduce=None,
                  progress=False):
    """Dormand–Prince (:class:`scipy.integrate.RK45`) on the checked field ``f``, sampled
    every ``dt`` from its dense output; the raw result dict. A member whose derivative turns
    non-finite, or whose sample fails, stops at its last good sample and the solver goes on
    from there with the others."""
    from scipy.integrate import RK45  # 0.75 s of import, only for this method

    steps, h = _steps(t_final, dt)
    t = np.linspace(0.0, t_final, steps + 1)
    shape = x0.shape
    rec = _Recorder(shape, n, steps, record_every, reduce, sb, tb)
    bar = _Progress(steps, progress)
    hold = x0.copy()  # each member's last good sample
    k = 0

    def fun(s, y):
        dx, _, bad = f(s, y.reshape(shape), hold, rec.mask)
        if bad is not None and (bad & ~rec.dead).any():
            raise _NonFinite(bad & ~rec.dead)
        return dx.ravel()

    def start(s, y):
        while not rec.dead.all():
            try:
                return RK45(fun, s, np.where(rec.dead[..., None], hold, y).ravel(), t_final,
                            rtol=rtol, atol=atol)
            except _NonFinite as exc:
                rec.failed(exc.args[0], NONFINITE_STEP, k, hold, rec.u)
        return None

    _, u, bad = f(0.0, x0, x0, None)
    rec.sample(0, x0, u, bad)
    k, nfev = 1, 0
    solver = start(0.0, x0)
    while solver is not None and k <= steps:
        again = False
        try:
            message = solver.step()
        except _NonFinite as exc:
            rec.failed(exc.args[0], NONFINITE_STEP, k, hold, rec.u)
            again = True
        else:
            if solver.status == "failed":
                rec.message = str(message).rstrip(".")
                rec.failed(~rec.dead, STEP_FAILED, k, hold, rec.u)
                break
            dense = solver.dense_output()
            while k <= steps and t[k] <= solver.t:
                xk = np.where(rec.dead[..., None], hold, dense(t[k]).reshape(shape))
                _, u, bad = f(t[k], xk, hold, rec.mask)
                again |= rec.sample(k, xk, u, bad) is not None
                hold = np.where(rec.dead[..., None], hold, xk)
                k += 1
            bar.update(k - 1)
        if again and k <= steps:
            nfev += solver.nfev
            solver = start(solver.t, solver.y.reshape(shape))
    bar.close()
    out = rec.finish(t, h)
    out["nfev"] = nfev + (solver.nfev if solver is not None else 0)
    return out


# -- the plain integrators other simulators share -------------------------------------------
def _plain_result(out, n, state_bound, torque_bound):
    """The batch-shaped ``{"t", "x", "u", "dt", ...}`` of a raw run; SimulationError (with
    that dict of the completed samples as ``result``) on a failure."""
    with np.errstate(all="ignore"):
        err = settle(out, n, state_bound, torque_bound)
    batch = out["batch"]
    res = {"t": out["t"], "dt": out["dt"],
           "x": out["x"].reshape((len(out["t"]),) + batch + (-1,)),
           "u": out["u"].reshape((len(out["t"]),) + batch + (n,))}
    if "nfev" in out:
        res["nfev"] = out["nfev"]
    if err is not None:
        err.result = res if len(res["t"]) else None
        raise err
    return res


def _rk4(f, x0, t_final, dt, n, *, state_bound, torque_bound):
    """RK4 on a plain field ``f(t, x) -> (dx, u)``: see :func:`_plain_result`."""
    with np.errstate(all="ignore"):
        out = _run_rk4(_plain(f), x0, t_final, dt, n, state_bound, torque_bound)
    return _plain_result(out, n, state_bound, torque_bound)


def _adaptive(f, x0, t_final, dt, n, *, rtol, atol, state_bound, torque_bound):
    """The adaptive method on a plain field ``f(t, x) -> (dx, u)``: see
    :func:`_plain_result`."""
    with np.errstate(all="ignore"):
        out = _run_adaptive(_plain(f), x0, t_final, dt, n, state_bound, torque_bound,
                            rtol=rtol, atol=atol)
    return _plain_result(out, n, state_bound, torque_bound)


def attach_partial(robot: RobotModel, controller: Controller, partial: Any, method: str,
                   backend: str, environment: Any) -> SimulationResult | None:
    """The part of a failed run that completed, as a SimulationResult (or None)."""
    if not isinstance(partial, dict) or len(partial["t"]) == 0:
        return None
    return _finish(robot, controller, partial, method, backend, environment)


_RAW = ("t", "x", "u", "e", "dt", "wall_time", "steps", "batch", "status", "fail", "fail_x",
        "fail_u", "diverged", "t_diverged", "solver_message", "saturated_time")


def _finish(robot, controller, out, method, backend, environment, reason="", *,
            record_every=1, hw=None):
    """Build the SimulationResult: split the state, add the reference and the errors.

    ``out`` is a raw run (flat members, with its ``batch``) or batch-shaped samples."""
    n = robot.n
    t, X, U = out["t"], out["x"], out["u"]
    if "batch" in out:
        X = X.reshape((len(t),) + out["batch"] + X.shape[-1:])
        U = U.reshape((len(t),) + out["batch"] + U.shape[-1:])
    q, dq, z = X[..., :n], X[..., n : 2 * n], X[..., 2 * n :]
    kw = dict(t=t, q=q, dq=dq, z=z, tau=U, robot=robot, controller=controller, method=method,
              backend=backend, backend_reason=reason, dt=out.get("dt"),
              wall_time=out.get("wall_time", float("nan")), record_every=record_every,
              diverged=out.get("diverged"), t_diverged=out.get("t_diverged"))
    if "batch" in out:
        kw["saturated_time"] = _saturated_time(out, n)
    if "e" in out:
        E = out["e"].reshape(X.shape[:-1] + (3 * n,))
        if hw.sensor is not None:
            kw.update(q_measured=E[..., :n], dq_measured=E[..., n:2 * n])
        kw["tau_commanded"] = E[..., 2 * n:]
    if hw is not None and hw.joint_limits is not None and len(t):
        kw["limit_torque"] = _rowwise(lambda q, dq: hw.joint_limits.torque(q, dq, n), q, dq)
    extras = {k: v for k, v in out.items() if k not in _RAW}
    ref = getattr(controller, "reference", None)
    if ref is not None and len(t):
        # the reference samples (and the task-space signals) are formed on first read
        space = getattr(ref, "space", "joint")

        @functools.cache
        def samples():
            pad = (slice(None),) + (None,) * (q.ndim - 2)
            r, dr, _ = ref.evaluate(t)
            return r[pad], dr[pad]

        @functools.cache
        def task():
            p = _rowwise(lambda q: robot.forward_kinematics(q)[..., : ref.n], q)
            dp = _rowwise(lambda q, dq: np.matmul(robot.jacobian(q), dq[..., None])[..., : ref.n, 0],
                          q, dq)
            return p, dp

        def along(shape, i):
            return Deferred(lambda: np.broadcast_to(samples()[i], shape()))

        if space == "joint" and ref.n == n:
            kw.update(q_d=along(lambda: q.shape, 0), dq_d=along(lambda: q.shape, 1))
        elif space == "task":
            kw.update(p=Deferred(lambda: task()[0]), dp=Deferred(lambda: task()[1]),
                      p_d=along(lambda: task()[0].shape, 0),
                      dp_d=along(lambda: task()[0].shape, 1))
    if environment is not None and hasattr(environment, "signals") and len(t):
        extras.update(_rowwise(lambda q, dq: environment.signals(robot, q, dq), q, dq))
    res = SimulationResult(extras=extras, **kw)
    diagnose = getattr(controller, "diagnose", None)
    if callable(diagnose):
        failed = res.diverged is not None and bool(np.any(res.diverged))
        try:
            res.warnings.extend(diagnose(res))
        except (ValueError, FloatingPointError):
            if not failed:  # a failed member's NaN samples may stop a diagnosis, nothing else
                raise
    return res
