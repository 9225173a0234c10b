"""The compiled fast path: a fused numba loop of robot, law, reference and integrator.

:func:`plan` inspects the parts of a closed loop and returns a :class:`Plan`. When every
part has a compiled kernel the plan runs the whole loop in machine code
(:mod:`roboctrl.simulation.kernels`: model kernel + law kernel + reference kernel + RK4,
batched over the leading axes and parallel across cores); otherwise ``plan.ok`` is False
and ``plan.reason`` says which part has none, and :func:`roboctrl.simulate` falls back to
the numpy path, which stays the reference (design principle 8).

Supported: robots :class:`~roboctrl.models.Planar2R`, :class:`~roboctrl.models.PlanarArm`
(no Slotine–Li: it has no regressor kernel), :class:`~roboctrl.models.CartesianRobot` and
generated symbolic models (``SymbolicModel.numeric()``, through their
``compiled_kernels()``; the law's nominal model must then be of the same generated
structure), as the simulated robot and as a law's nominal model; laws ``PD``,
``PDGravityCancellation``, ``PDGravityCompensation``, ``PID``, ``IterativeLearning`` (a PD
with the gain γK_P and the constant feedforward u_{i-1}), ``FeedbackLinearization``,
``PadenPanja``, ``SlotineLi`` (with its estimate â as state), and, on a closed-form nominal
model (Planar2R, PlanarArm, CartesianRobot) with a planar task,
``CartesianFeedbackLinearization`` and ``TaskFrameControl`` (damped inverse, optional
``JointDamping`` null-space term); references ``Constant``, ``Polynomial`` (``Cubic``,
``Quintic``, degree ≤ 9), ``Sinusoid``, two-point ``Waypoints``, and the task references
``Segment``, ``Ellipse`` / ``Circle``; a constant disturbance vector; ``method="rk4"``.
Not (yet): spline ``Waypoints``, user-written parts, callable disturbances or null-space
terms, environments, ``method="adaptive"``.

Each combination of robot model, nominal model, law and reference compiles its own small
loop (:func:`roboctrl.simulation.kernels.loop_module`) on its first use, cached on disk.

A batch (leading axes of the state and of the gains) is split into a few contiguous
chunks per core, run by GIL-free threads (``$ROBOCTRL_NUM_THREADS`` overrides their
count). The planar 2R with a joint-space law (PD, PD + g cancellation or compensation,
iterative learning, PID, feedback linearisation, Paden–Panja; nominal model a Planar2R)
runs in the lane loop (:func:`roboctrl.simulation.kernels.run_lanes`): the members of a
block of 32 side by side in SIMD lanes, with a vectorisable sine and cosine, unless the
state bound exceeds the range where that sine is exact (``LANE_ANGLE_MAX``); every other
combination runs member after member (:func:`roboctrl.simulation.kernels.run_batch`).

>>> from roboctrl.models import Planar2R
>>> from roboctrl.control import PD
>>> plan(Planar2R(), PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])).ok
True
>>> plan(Planar2R(), PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2]), method="adaptive").reason
"method='adaptive' runs on the numpy path (the compiled loop is fixed-step RK4)"
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

__all__ = ["Plan", "plan"]


@dataclass(frozen=True)
class Plan:
    """The decision of :func:`plan`: ``ok``, the ``reason`` when not, and the ``runner``.

    ``run(x0, t_final, dt, state_bound=, torque_bound=)`` returns the dict
    ``{"t", "x", "u", "dt", "wall_time"}`` that :func:`roboctrl.simulate` expects, or
    raises :class:`~roboctrl.errors.SimulationError` with the partial result attached.
    """

    ok: bool
    reason: str = ""
    runner: object = None

    def run(self, x0, t_final, dt, **opts):
        return self.runner(x0, t_final, dt, **opts)


class _Unsupported(Exception):
    pass


def _law_classes():
    """The built-in law classes by name, importing only the modules that exist."""
    import importlib

    out = {}
    for mod, names in (("regulation", ("PD", "PDGravityCancellation", "PDGravityCompensation",
                                       "PID")),
                       ("tracking", ("FeedbackLinearization", "PadenPanja")),
                       ("adaptive", ("SlotineLi",)), ("learning", ("IterativeLearning",)),
                       ("cartesian", ("CartesianFeedbackLinearization",
                                      "TaskFrameControl"))):
        try:
            m = importlib.import_module(f"roboctrl.control.{mod}")
        except ImportError:
            continue
        for name in names:
            cls = getattr(m, name, None)
            if cls is not None:
                out[cls] = name
    return out


def _reference_params(ref, n):
    """``(code, rp)`` of a built-in joint reference."""
    from ..trajectory.cartesian import Ellipse, Segment
    from ..trajectory.joint import Constant, Polynomial, Sinusoid, Waypoints
    from . import kernels as K

    if type(ref) is Waypoints and ref._poly is not None:
        ref = ref._poly
    if type(ref) is Constant:
        return K.REF_CONSTANT, np.array(ref.q_d, float)
    if type(ref) is Ellipse:
        R = np.asarray(ref._R, float)
        return K.REF_ELLIPSE, np.array([
            *ref.center, ref.a, ref.b, ref.omega, ref.phase, R[0, 0], R[1, 0],
            ref.omega_final, -1.0 if ref.ramp_time is None else ref.ramp_time])
    if type(ref) in (Polynomial, Segment):
        coeffs = []
        for k in range(3):
            c = np.zeros(10)
            ck = ref._s[k].coef if k < len(ref._s) else np.zeros(1)
            if len(ck) > 10:
                raise _Unsupported(f"the Polynomial reference of degree {ref.degree} has no "
                                   f"compiled kernel (degree ≤ 9 has)")
            c[: len(ck)] = ck
            coeffs.append(c)
        return K.REF_POLYNOMIAL, np.concatenate([[ref.t0, ref.T], *coeffs, ref.q0, ref.qf])
    if type(ref) is Sinusoid:
        return K.REF_SINUSOID, np.concatenate([ref.offset, ref.amplitude, ref.omega, ref.phase])
    what = type(ref).__name__
    if type(ref) is Waypoints:
        what = "Waypoints with more than two points (a spline)"
    raise _Unsupported(f"the reference {what} has no compiled kernel")


def _nominal(law, name, n, robot):
    from . import kernels as K

    model = getattr(law, "model", None)
    code = K.model_code(model)
    if code is None:
        raise _Unsupported(f"the nominal model {type(model).__name__} of {name} has no compiled "
                           f"kernels")
    if model.n != n:
        raise _Unsupported(f"the nominal model of {name} has {model.n} joints, the robot {n}")
    robot_generated = K.model_code(robot) == K.MODEL_GENERATED
    if (code == K.MODEL_GENERATED) != robot_generated or (
            robot_generated and model.module is not robot.module):
        raise _Unsupported(f"the nominal model of {name} and the robot are generated from "
                           f"different structures (one compiled loop serves one structure)")
    return code, K.model_parameters(model)


def _law_params(law, n, robot):
    """Everything the law kernel needs: code, gains (with batch axes), vectors, model."""
    from . import kernels as K

    classes = _law_classes()
    name = classes.get(type(law))
    if name is None:
        raise _Unsupported(f"the law {type(law).__name__} has no compiled kernel (user-written "
                           f"laws run on the numpy path)")
    if getattr(law, "n", n) != n:
        raise _Unsupported(f"the law {name} is for {law.n} joints, the robot has {n}")
    eye = np.zeros((n, n))
    gains = {"Kp": eye, "Kd": eye, "K3": eye, "K4": np.zeros((1, 1))}
    v1 = np.zeros(n)
    v2 = np.zeros(n)
    mkn, pn = -1, np.zeros(1)
    rk, rp = -1, np.zeros(1)
    lp = np.zeros(8)
    nz, nr = 0, 0
    if name in ("CartesianFeedbackLinearization", "TaskFrameControl"):
        code, rk, rp, mkn, pn, nr = _cartesian_params(law, name, n, robot, gains, lp)
    else:
        gains["Kp"], gains["Kd"] = law.Kp, law.Kd
    if name in ("PD", "PDGravityCancellation", "PDGravityCompensation", "IterativeLearning"):
        code = {"PD": K.LAW_PD, "PDGravityCancellation": K.LAW_PD_GCANCEL,
                "PDGravityCompensation": K.LAW_PD_GCOMP,
                "IterativeLearning": K.LAW_PD_GCOMP}[name]
        v1 = np.asarray(law.q_d, float)
        if name == "PDGravityCancellation":
            mkn, pn = _nominal(law, name, n, robot)
        if name == "PDGravityCompensation":
            v2 = np.asarray(law.g_d, float)
        if name == "IterativeLearning":
            # u = γK_P (q_d - q) - K_D dq + u_{i-1}: the PD kernel with a constant term
            gains["Kp"], v2 = law.Kp_hat, np.asarray(law.u_prev, float)
    elif name in ("PID", "FeedbackLinearization", "PadenPanja", "SlotineLi"):
        rk, rp = _reference_params(law.reference, n)
        if name == "PID":
            code, nz = K.LAW_PID, n
            gains["K3"] = law.Ki
        elif name in ("FeedbackLinearization", "PadenPanja"):
            code = K.LAW_FEEDBACK_LIN if name == "FeedbackLinearization" else K.LAW_PADEN_PANJA
            mkn, pn = _nominal(law, name, n, robot)
        else:  # SlotineLi
            code = K.LAW_SLOTINE_LI
            mkn, pn = _nominal(law, name, n, robot)
            if mkn == K.MODEL_PLANAR:
                raise _Unsupported("SlotineLi: the PlanarArm has no compiled regressor kernel")
            gains["K3"] = law.Lambda
            gains["K4"] = law.Gamma
            nr = nz = int(law.state_size)
            if np.shape(law.Gamma)[-1] != nr:
                raise _Unsupported("SlotineLi: Gamma does not match the adaptive state")
    if int(law.state_size) != nz:
        raise _Unsupported(f"the law {name} has state_size {law.state_size}, its kernel {nz}")
    return dict(lk=code, gains=gains, v1=v1, v2=v2, mkn=mkn, pn=np.asarray(pn, float), rk=rk,
                rp=np.asarray(rp, float), lp=lp, nr=nr, name=name)


def _cartesian_params(law, name, n, robot, gains, lp):
    """Kernel inputs of the Cartesian laws; fills ``gains`` and the options ``lp``."""
    from ..control.cartesian import JointDamping
    from ..trajectory.cartesian import Ellipse, Segment
    from . import kernels as K

    mkn, pn = _nominal(law, name, n, robot)
    if mkn == K.MODEL_GENERATED:
        raise _Unsupported(f"{name} compiles on the closed-form models (Planar2R, PlanarArm, "
                           f"CartesianRobot), not on a generated model")
    if law.m != 2:
        raise _Unsupported(f"{name} compiles for a planar (2-D) task, got dimension {law.m}")
    ref = law.reference
    if type(ref) not in (Segment, Ellipse):
        raise _Unsupported(f"the task reference {type(ref).__name__} has no compiled kernel "
                           f"(Segment, Ellipse and Circle have)")
    rk, rp = _reference_params(ref, 2)
    if name == "TaskFrameControl":
        code = K.LAW_TASK_FRAME
        gains["Kp"], gains["Kd"] = law.Kp_t, law.Kd_t
        lp[3] = float(law.rotating_terms)
        if type(ref) is Segment:
            d = ref.qf - ref.q0
            lp[5], lp[6] = 1.0, float(np.arctan2(d[1], d[0]))
        elif not (ref.omega * ref.omega_final > 0):
            # the frame atan2(ẏ_d, ẋ_d) is undefined where the phase speed vanishes: the
            # numpy path names the time
            raise _Unsupported("TaskFrameControl: the ellipse's phase speed may vanish (the "
                               "path frame is undefined there)")
    else:
        code = K.LAW_CARTESIAN_FL
        gains["Kp"], gains["Kd"] = law.Kp, law.Kd
    lp[0], lp[1] = law.damping_threshold, law.damping
    lp[2] = 1.0 if law.measure == "manipulability" else 0.0
    ns = law.null_space
    if ns is not None:
        if type(ns) is not JointDamping:
            raise _Unsupported(f"the null-space term {type(ns).__name__} of {name} has no "
                               f"compiled kernel (JointDamping has)")
        K0 = np.asarray(ns.K0, float)
        gains["K3"] = K0 * np.eye(n) if K0.ndim == 0 else K0
        lp[4] = 1.0
    return code, rk, rp, mkn, pn, 0


def plan(robot, controller, *, disturbance=None, environment=None, method="rk4") -> Plan:
    """Decide whether this closed loop can run compiled, and prepare the runner.

    Returns ``Plan(False, reason)`` naming the unsupported part (the method, the robot, the
    law, its nominal model, its reference, a callable disturbance or an environment).
    """
    from . import kernels as K

    if method != "rk4":
        return Plan(False, f"method={method!r} runs on the numpy path (the compiled loop is "
                           f"fixed-step RK4)")
    if environment is not None:
        return Plan(False, "an environment (contact model) has no compiled kernel")
    mk = K.model_code(robot)
    if mk is None:
        return Plan(False, f"the robot model {type(robot).__name__} has no compiled kernels")
    n = robot.n
    if disturbance is not None and callable(disturbance):
        return Plan(False, "a callable disturbance has no compiled kernel (a constant vector "
                           "has)")
    dist = np.zeros(n) if disturbance is None else np.asarray(disturbance, float)
    if dist.shape[-1:] != (n,):
        return Plan(False, "the disturbance is not a vector of shape (..., n)")
    try:
        lp = _law_params(controller, n, robot)
    except _Unsupported as exc:
        return Plan(False, str(exc))
    p = K.model_parameters(robot)
    sym = robot.module if mk == K.MODEL_GENERATED else None

    lanes = (mk == K.MODEL_2R and lp["mkn"] in (-1, K.MODEL_2R)
             and lp["lk"] in K.LANE_LAWS)

    def runner(x0, t_final, dt, *, state_bound=1e6, torque_bound=None):
        # the loop of this combination: generated, compiled or loaded on first use
        mod = K.loop_module(mk, lp["mkn"], lp["lk"], lp["rk"], sym)
        run = _run_lanes if lanes and state_bound <= K.LANE_ANGLE_MAX else _run
        return run(mod, robot, controller, lp, mk, p, dist, x0, t_final, dt, state_bound,
                   torque_bound)

    return Plan(True, "", runner)


def _threads() -> int:
    """Threads for a batch: ``$ROBOCTRL_NUM_THREADS``, else numba's thread count (the cores)."""
    import os

    env = os.environ.get("ROBOCTRL_NUM_THREADS")
    if env:
        return max(1, int(env))
    from numba import config

    return max(1, int(config.NUMBA_NUM_THREADS))


def _own(a):
    return np.array(a, dtype=float, order="C")


def _flat(a, batch, tail=None):
    """Broadcast ``a`` to ``batch + tail`` and flatten the batch: ``(B, *tail)``, contiguous.

    ``tail`` defaults to the last two axes of ``a`` (a gain matrix)."""
    a = np.asarray(a, float)
    tail = a.shape[-2:] if tail is None else tail
    a = np.broadcast_to(a, batch + tail)
    # always a fresh writable C array: one compiled signature for every call
    return np.array(a.reshape((-1,) + tail), dtype=float, order="C")


def _grid(x0, t_final, dt):
    """The batch shape, state size, member count and the time grid of a run."""
    batch = x0.shape[:-1]
    steps = max(1, int(round(t_final / dt)))
    t = np.linspace(0.0, t_final, steps + 1)
    return batch, x0.shape[-1], int(np.prod(batch, dtype=int)), t, t_final / steps, steps


def _run(loop, robot, controller, lp, mk, p, dist, x0, t_final, dt, state_bound,
         torque_bound):
    """Any supported closed loop: :func:`~roboctrl.simulation.kernels.run_batch`, one member
    after the other, member-major buffers."""
    from . import kernels as K

    n = robot.n
    batch, nx, B, t, h, steps = _grid(x0, t_final, dt)
    g = lp["gains"]
    # member-major buffers (each member writes contiguous memory), returned as time-major
    # views
    Xm = np.empty((B, steps + 1, nx))
    Um = np.empty((B, steps + 1, n))
    Xm[:, 0] = x0.reshape(B, nx)
    status = np.zeros(B, dtype=np.int64)
    fail = np.full(B, -1, dtype=np.int64)
    # the law's nominal model is the robot itself (same generated model, same parameters):
    # the forward dynamics reuse the M, S, g the law computed at the same state
    share = int(lp["lk"] in (K.LAW_FEEDBACK_LIN, K.LAW_PADEN_PANJA) and mk == lp["mkn"]
                == K.MODEL_GENERATED and np.array_equal(p, lp["pn"]))
    args = (t, n, mk, _own(p), lp["lk"], _flat(g["Kp"], batch), _flat(g["Kd"], batch),
            _flat(g["K3"], batch), _flat(g["K4"], batch), _flat(lp["v1"], batch, (n,)),
            _flat(lp["v2"], batch, (n,)), lp["mkn"], _own(lp["pn"]), _own(lp["rp"]),
            _own(lp["lp"]), _flat(dist, batch, (n,)), share,
            float(state_bound), float("inf") if torque_bound is None else float(torque_bound),
            Xm, Um, status, fail)
    t0 = _time.perf_counter()
    _in_threads(B, 1, lambda: K.scratch(n, nx, lp["nr"]),
                lambda b0, b1, work: loop.run_batch(b0, b1, *args, *work))
    wall = _time.perf_counter() - t0
    X = Xm.transpose(1, 0, 2).reshape((steps + 1,) + batch + (nx,))
    U = Um.transpose(1, 0, 2).reshape((steps + 1,) + batch + (n,))
    _raise_on_failure(robot, controller, t, X, U, status, fail, n, h, state_bound,
                      torque_bound)
    return {"t": t, "x": X, "u": U, "dt": h, "wall_time": wall}


def _in_threads(B, block, work, call):
    """Run ``call(b0, b1, work_arrays)`` on contiguous chunks of ``range(B)`` (multiples of
    ``block``), a few per core, in GIL-free threads that each own one set of work arrays
    (``work()``); a core shared with other work then takes fewer chunks."""
    workers = min(-(-B // block), _threads())
    if workers == 1:
        call(0, B, work())
        return
    import threading
    from concurrent.futures import ThreadPoolExecutor

    chunks = min(-(-B // block), 4 * workers)
    edges = np.minimum(np.linspace(0, -(-B // block), chunks + 1).round().astype(int) * block, B)
    local = threading.local()

    def chunk(a, b):
        if not hasattr(local, "work"):
            local.work = work()
        call(int(a), int(b), local.work)

    with ThreadPoolExecutor(workers) as pool:
        for job in [pool.submit(chunk, a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]:
            job.result()


def _run_lanes(loop, robot, controller, lp, mk, p, dist, x0, t_final, dt, state_bound,
               torque_bound):
    """The 2R with a joint-space law: :func:`~roboctrl.simulation.kernels.run_lanes`, the
    members side by side in vector lanes, time-major buffers."""
    from . import kernels as K

    batch, nx, B, t, h, steps = _grid(x0, t_final, dt)
    g = lp["gains"]
    # the per-member gains and vectors as the columns of G (rows K.G_*)
    G = np.empty((K.NG, B))
    for row, a, tail in ((K.G_KP, g["Kp"], None), (K.G_KD, g["Kd"], None),
                         (K.G_K3, g["K3"], None), (K.G_V1, lp["v1"], (2,)),
                         (K.G_V2, lp["v2"], (2,)), (K.G_DIST, dist, (2,))):
        cols = _flat(a, batch, tail).reshape(B, -1)
        G[row: row + cols.shape[1]] = cols.T
    pn = np.zeros(9)  # the nominal 2R's (a1 … a5, fv1, fv2, l1, l2); zeros for laws without
    if lp["mkn"] >= 0:
        pn[: lp["pn"].size] = lp["pn"]
    X = np.empty((steps + 1, B, nx))
    U = np.empty((steps + 1, B, 2))
    X[0] = x0.reshape(B, nx)
    status = np.zeros(B, dtype=np.int64)
    fail = np.full(B, -1, dtype=np.int64)
    args = (t, _own(p), pn, _own(lp["rp"]), G, float(state_bound),
            float("inf") if torque_bound is None else float(torque_bound), X, U, status, fail)
    t0 = _time.perf_counter()
    _in_threads(B, K.LANES, K.lane_scratch,
                lambda b0, b1, work: loop.run_lanes(b0, b1, *args, *work))
    wall = _time.perf_counter() - t0
    X = X.reshape((steps + 1,) + batch + (nx,))
    U = U.reshape((steps + 1,) + batch + (2,))
    _raise_on_failure(robot, controller, t, X, U, status, fail, 2, h, state_bound,
                      torque_bound)
    return {"t": t, "x": X, "u": U, "dt": h, "wall_time": wall}


def _raise_on_failure(robot, controller, t, X, U, status, fail, n, h, state_bound,
                      torque_bound):
    """Raise :class:`~roboctrl.errors.SimulationError` at the first failed sample of the
    batch, with the partial result, as the numpy path does."""
    from ..errors import SimulationError
    from . import core
    from . import kernels as K

    steps = t.shape[0] - 1
    if np.any(status != K.OK):
        # the first bad sample over the batch; a non-finite RK4 step is detected before the
        # check of that sample, as in the numpy path
        sample = np.where(status != K.OK, fail, steps + 1)
        s = int(sample.min())
        at = status[sample == s]
        try:
            if np.any(at == K.NONFINITE_STEP):
                core._diverged("the state became non-finite", t, X, U, s, X[s], U[s - 1], n, h)
            why = core._bad(X[s], U[s], n, state_bound, torque_bound)
            core._diverged(why, t, X, U, s, X[s], U[s], n, h)
        except SimulationError as err:
            err.result = core.attach_partial(robot, controller, err.result, "rk4", "compiled",
                                             None)
            raise
