"""Every peer at its best on W2 and W3: the rows of ``bench_best.py``.

Not a test and not part of the package. Each function runs one peer the way a user who
knows it would, returns plain dicts (one per row) and never raises for a peer that is
missing or fails to build: its row says ``unavailable: <reason>``.

* :func:`pinocchio_cpp_w2`, :func:`pinocchio_cpp_w3` — Pinocchio's C++ algorithms in a
  compiled RK4 loop (``benchmarks/cpp/w2_pinocchio.cpp``, built by :mod:`_cpp`).
* :func:`pinocchio_parallel_w3` — Pinocchio's ``rneaInParallel``/``abaInParallel`` with a
  numpy RK4 over the batch, on a given number of threads.
* :func:`numpy_batch` — the 2R in closed form, hand-vectorised over the batch with numpy
  (structure of arrays), law and plant evaluated separately.
* :func:`drake_idc` — Drake's C++ ``InverseDynamicsController`` in an all-C++ diagram
  (``Sine`` reference, ``MultibodyPlant``), fixed RK3 at 1 ms, the default integrator, and
  RK5 / RK3 with error control tuned until the final error matches a given one.
* :func:`mujoco_c` — MuJoCo's ``mj_step`` (RK4, 1 ms) from C with the law as a C
  ``mjcb_control`` (``benchmarks/cpp/w2_mujoco.c``); :func:`mujoco_step` — the same from
  Python with a Python callback.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import time

import numpy as np
from _common import DT, KD, KP, best_of, peer, rk4_python, track_error
from _peers import _mujoco, _mujoco_M, _mujoco_own, _urdf_file


def exact_error(q, q0, T):
    """max over members of ‖q(T) − q*(T)‖ against the exact closed loop of W2.

    With the exact model the tracking error e = q − q_d obeys ë + K_D ė + K_P e = 0 per
    joint, e(0) = 0, ė(0) = −0.5 (from rest, q̇_d(0) = 0.5); K_D² = 4 K_P (critical
    damping, ω = K_D / 2), so e(t) = −0.5 t e^{−ωt} and q*(T) = q0 + 0.5 sin T − 0.5 T e^{−ωT}:
    the integrator's own error, at any T (the tracking error is that only once the
    transient has died out)."""
    assert abs(KD * KD - 4.0 * KP) < 1e-12
    w = 0.5 * KD
    exact = np.asarray(q0) + 0.5 * math.sin(T) - 0.5 * T * math.exp(-w * T)
    return float(np.max(np.linalg.norm(np.asarray(q) - exact, axis=-1)))


def unavailable(reason, **row):
    return {**row, "status": f"unavailable: {reason}"}


def version(dist):
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


# ------------------------------------------------------------ Pinocchio, compiled C++ --
def _cpp_folder(log, program="pinocchio"):
    import _cpp

    try:
        return _cpp.build(program, log=log), None
    except _cpp.Unavailable as exc:
        return None, str(exc)


def pinocchio_cpp_w2(data, urdf, q0, T, repeats, Mref, qt, log=None):
    """W2 rows of the compiled Pinocchio loop (both variants) on the URDF ``urdf``."""
    import _cpp

    base = dict(tool="pinocchio", version=version("pin"), robot=data.name, sim_time=T)
    folder, why = _cpp_folder(log)
    if folder is None:
        return [unavailable(why, **base, method=f"{_cpp.label()} RK4 loop")]
    try:
        lines = _cpp.run(folder, "w2", urdf, data.gravity, q0, T=T, repeats=repeats,
                         mtest=list(qt))
    except RuntimeError as exc:
        return [unavailable(str(exc), **base, method=f"{_cpp.label()} RK4 loop")]
    head = lines[0]
    dM = float(np.abs(np.array(head["M_test"]) - Mref).max())
    return [{**base, "method": f"{_cpp.label()} RK4 dt=1ms, {d['method']}, URDF by "
             f"pinocchio::urdf::buildModel, Eigen {head['eigen']}", "variant": d["variant"],
             "wall_s": d["wall_s"], "cpu_s": d["cpu_s"], "ns_per_step": d["ns_per_step"],
             "final_err": track_error(d["q_final"], q0, T),
             "exact_err": exact_error(d["q_final"], q0, T), "same_model_max_dM": dM}
            for d in lines[1:]]


def pinocchio_cpp_w3(data, urdf, q0, T, B, threads, repeats, log=None):
    """W3 rows of the compiled Pinocchio loop, member after member, on ``threads`` threads."""
    import _cpp

    base = dict(tool="pinocchio", version=version("pin"), robot=data.name, sim_time=T, batch=B)
    folder, why = _cpp_folder(log)
    if folder is None:
        return [unavailable(why, **base, method=f"{_cpp.label()} batch")]
    try:
        lines = _cpp.run(folder, "w3", urdf, data.gravity, q0, T=T, batch=B,
                         threads=list(threads), repeats=repeats)
    except RuntimeError as exc:
        return [unavailable(str(exc), **base, method=f"{_cpp.label()} batch")]
    return [{**base, "method": f"{_cpp.label()} RK4 dt=1ms, {d['method']}, {d['threads']} "
             f"thread(s) (OpenMP team of {d.get('team', '?')})", "threads": d["threads"],
             "wall_s": d["wall_s"], "cpu_s": d["cpu_s"],
             "robot_steps_per_s": d["robot_steps_per_s"], "max_final_err": d["max_final_err"]}
            for d in lines[1:]]


# ------------------------------------------------------- Pinocchio, Python, parallel --
def pinocchio_parallel_w3(model, q0, T, B, nthreads, repeats):
    """W3 through ``pin.rneaInParallel``/``abaInParallel`` (law, plant) on ``nthreads``
    threads, the RK4 arithmetic in numpy over the batch."""
    pin = peer("pinocchio")
    base = dict(tool="pinocchio", robot="planar_2r", sim_time=T, batch=B, threads=nthreads,
                method=f"python RK4 over the batch (numpy), rneaInParallel (law) + "
                       f"abaInParallel (plant), {nthreads} thread(s)")
    if pin is None or not hasattr(pin, "rneaInParallel"):
        return unavailable("pinocchio with rneaInParallel is not importable", **base)
    n = model.nv
    kp = np.linspace(50.0, 200.0, B)[:, None]
    pool = pin.ModelPool(model, nthreads)
    tau = np.zeros((n, B), order="F")
    ddq = np.zeros((n, B), order="F")

    def acc(t, q, v):
        s, c = math.sin(t), math.cos(t)
        a = np.ascontiguousarray(-0.5 * s + kp * (q0 + 0.5 * s - q) + KD * (0.5 * c - v))
        pin.rneaInParallel(nthreads, pool, q.T, v.T, a.T, tau)
        pin.abaInParallel(nthreads, pool, q.T, v.T, tau, ddq)
        return ddq.T.copy()

    def run(T):
        return rk4_python(acc, np.tile(q0, (B, 1)), T)

    run(0.02)
    wall, cpu, q = best_of(lambda: run(T), repeats)
    steps = B * int(round(T / DT))
    return {**base, "version": pin.__version__, "wall_s": wall, "cpu_s": cpu,
            "robot_steps_per_s": steps / wall, "max_final_err": track_error(q, q0, T)}


# ---------------------------------------------------------------- numpy, closed form --
def planar_2r_terms(data):
    """The constants of the 2R's closed form from its DH table and links:
    M = [[α + 2β c₂, δ + β c₂], [δ + β c₂, δ]], g = (γ₁ c₁ + γ₂ c₁₂, γ₂ c₁₂) ‖g‖,
    h = β s₂ (the Coriolis factor), for links whose centres lie on the DH x axes
    (Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, §7.4)."""
    (l1, _), (m1, m2) = (data.dh[0].a, data.dh[1].a), (data.links[0].mass, data.links[1].mass)
    c1, c2 = l1 + data.links[0].com[0], data.dh[1].a + data.links[1].com[0]
    I1, I2 = data.links[0].inertia[2][2], data.links[1].inertia[2][2]
    g = float(np.linalg.norm(data.gravity))
    beta = m2 * l1 * c2
    delta = I2 + m2 * c2 * c2
    alpha = I1 + m1 * c1 * c1 + I2 + m2 * (l1 * l1 + c2 * c2)
    return alpha, beta, delta, (m1 * c1 + m2 * l1) * g, m2 * c2 * g


def numpy_batch(data, q0, T, B, repeats, Mref=None, qt=None):
    """W3/W4: ``B`` 2R loops with Kp = linspace(50, 200, B) as numpy arrays over the batch
    (one array per coordinate); the law's τ = M a + h + g and the plant's M⁻¹(τ − h − g)
    each evaluate the trigonometry and the terms themselves (2 × 2 inverse in closed form)."""
    A, Bt, D, G1, G2 = planar_2r_terms(data)
    base = dict(tool="numpy", version=np.__version__, robot=data.name, sim_time=T, batch=B,
                method="hand-vectorised numpy RK4 over the batch (closed-form 2R, structure "
                       "of arrays), law and plant evaluate their terms separately")
    if Mref is not None:
        c = math.cos(qt[1])
        M = np.array([[A + 2 * Bt * c, D + Bt * c], [D + Bt * c, D]])
        base["same_model_max_dM"] = float(np.abs(M - Mref).max())
    kp = np.linspace(50.0, 200.0, B)
    cos, sin = np.cos, np.sin

    def terms(q1, q2, v1, v2):
        c2, s2 = cos(q2), sin(q2)
        g12 = G2 * cos(q1 + q2)
        h = Bt * s2
        return (A + 2.0 * Bt * c2, D + Bt * c2, -h * (2.0 * v1 + v2) * v2 + G1 * cos(q1) + g12,
                h * v1 * v1 + g12)

    def acc(t, q1, q2, v1, v2):
        s, c = math.sin(t), math.cos(t)
        a1 = -0.5 * s + kp * (q0[0] + 0.5 * s - q1) + KD * (0.5 * c - v1)
        a2 = -0.5 * s + kp * (q0[1] + 0.5 * s - q2) + KD * (0.5 * c - v2)
        m11, m12, n1, n2 = terms(q1, q2, v1, v2)  # the law
        t1, t2 = m11 * a1 + m12 * a2 + n1, m12 * a1 + D * a2 + n2
        m11, m12, n1, n2 = terms(q1, q2, v1, v2)  # the plant
        r1, r2 = t1 - n1, t2 - n2
        det = m11 * D - m12 * m12
        return (D * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def run(T):
        h, h2, h6 = DT, 0.5 * DT, DT / 6.0
        q1, q2, v1, v2 = np.full(B, q0[0]), np.full(B, q0[1]), np.zeros(B), np.zeros(B)
        for k in range(int(round(T / h))):
            t = k * h
            k1, l1 = acc(t, q1, q2, v1, v2)
            w1, w2 = v1 + h2 * k1, v2 + h2 * l1
            k2, l2 = acc(t + h2, q1 + h2 * v1, q2 + h2 * v2, w1, w2)
            u1, u2 = v1 + h2 * k2, v2 + h2 * l2
            k3, l3 = acc(t + h2, q1 + h2 * w1, q2 + h2 * w2, u1, u2)
            z1, z2 = v1 + h * k3, v2 + h * l3
            k4, l4 = acc(t + h, q1 + h * u1, q2 + h * u2, z1, z2)
            q1 = q1 + h6 * (v1 + 2.0 * (w1 + u1) + z1)
            q2 = q2 + h6 * (v2 + 2.0 * (w2 + u2) + z2)
            v1 = v1 + h6 * (k1 + 2.0 * (k2 + k3) + k4)
            v2 = v2 + h6 * (l1 + 2.0 * (l2 + l3) + l4)
        return np.stack([q1, q2], axis=-1)

    run(0.01)
    wall, cpu, q = best_of(lambda: run(T), repeats)
    steps = B * int(round(T / DT))
    return {**base, "wall_s": wall, "cpu_s": cpu, "robot_steps_per_s": steps / wall,
            "max_final_err": track_error(q, q0, T)}


# --------------------------------------------------------------------- Drake, C++ law --
def _drake_diagram(data, q0):
    """Plant and C++ ``InverseDynamicsController`` (Kp, Kd, Ki = 0, reference acceleration
    fed) with q_d = q0 + 0.5 sin t from a ``Sine`` (value, 1st and 2nd derivative ports):
    every system of the diagram is C++."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import JointIndex
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import Adder, ConstantVectorSource, Multiplexer, Sine

    n = len(q0)
    urdf = str(_urdf_file(data))

    def actuated():
        # the URDF's plant with an actuator (no effort limit) on every joint: the
        # controller requires a fully actuated model
        plant = MultibodyPlant(0.0)
        Parser(plant).AddModels(urdf)
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
        plant.mutable_gravity_field().set_gravity_vector(np.array(data.gravity, float))
        for i in range(plant.num_joints()):
            joint = plant.get_joint(JointIndex(i))
            if joint.num_velocities() == 1:
                plant.AddJointActuator(f"{joint.name()}_motor", joint)
        plant.Finalize()
        return plant

    builder = DiagramBuilder()
    plant = builder.AddSystem(actuated())
    law_plant = actuated()  # the controller's own model of the robot
    idc = builder.AddSystem(InverseDynamicsController(
        law_plant, kp=np.full(n, KP), ki=np.zeros(n), kd=np.full(n, KD),
        has_reference_acceleration=True))
    sine = builder.AddSystem(Sine(np.full(n, 0.5), np.ones(n), np.zeros(n)))
    offset = builder.AddSystem(ConstantVectorSource(np.asarray(q0, float)))
    add = builder.AddSystem(Adder(2, n))
    mux = builder.AddSystem(Multiplexer([n, n]))
    builder.Connect(offset.get_output_port(0), add.get_input_port(0))
    builder.Connect(sine.get_output_port(0), add.get_input_port(1))
    builder.Connect(add.get_output_port(0), mux.get_input_port(0))
    builder.Connect(sine.get_output_port(1), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(0), idc.get_input_port_desired_state())
    builder.Connect(sine.get_output_port(2), idc.get_input_port_desired_acceleration())
    builder.Connect(plant.get_state_output_port(), idc.get_input_port_estimated_state())
    builder.Connect(idc.get_output_port_control(), plant.get_actuation_input_port())
    diagram = builder.Build()
    return diagram, plant, law_plant


def drake_idc(data, q0, T, repeats, target_err, Mref=None, qt=None, quick=False,
              tune_budget_s=120.0):
    """Rows of Drake's C++ ``InverseDynamicsController`` diagram: fixed RK3 at 1 ms (Drake
    has no RK4), the default integrator, and RK5 / RK3 with error control at the loosest
    target accuracy (half decades 1e-6 … 1e-14) whose error against the exact solution
    (:func:`exact_error`) is within 2× ``target_err``."""
    base = dict(tool="drake", version=version("drake"), robot=data.name, sim_time=T)
    if peer("pydrake") is None:
        return [unavailable("pydrake is not importable here (`make bench-peers` installs "
                            "it in .venv-bench)", **base, method="InverseDynamicsController")]
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator, SimulatorConfig

    diagram, plant, _law_plant = _drake_diagram(data, q0)
    if Mref is not None:
        ctx = plant.CreateDefaultContext()
        plant.SetPositions(ctx, np.asarray(qt, float))
        base["same_model_max_dM"] = float(np.abs(plant.CalcMassMatrix(ctx) - Mref).max())
    start = diagram.CreateDefaultContext()
    plant.SetPositions(plant.GetMyMutableContextFromRoot(start), np.asarray(q0, float))
    sim = Simulator(diagram)

    def configure(config):
        ApplySimulatorConfig(config, sim)
        return sim.get_mutable_integrator()

    def run(t_end):
        root = sim.get_mutable_context()
        root.SetTimeStateAndParametersFrom(start)
        sim.Initialize()
        sim.AdvanceTo(t_end)
        return plant.GetPositions(plant.GetMyContextFromRoot(root))

    def row(method, config, reps=repeats, **extra):
        integ = configure(config)
        run(min(T, 0.05))
        wall, cpu, qf = best_of(lambda: run(T), reps)
        return {**base, "method": method, "wall_s": wall, "cpu_s": cpu,
                "final_err": track_error(qf, q0, T), "exact_err": exact_error(qf, q0, T),
                "steps_taken":
                integ.get_num_steps_taken(), **extra}

    def scheme(name, accuracy):
        return SimulatorConfig(integration_scheme=name, max_step_size=0.1, accuracy=accuracy,
                               use_error_control=True)

    law = "C++ InverseDynamicsController (Sine reference, all-C++ diagram)"
    rows = [row(f"Simulator, runge_kutta3 fixed dt=1ms, {law}",
                SimulatorConfig(integration_scheme="runge_kutta3", max_step_size=DT,
                                use_error_control=False))]
    d = SimulatorConfig()
    rows.append(row(f"Simulator, default integrator ({d.integration_scheme}, accuracy "
                    f"{d.accuracy:g}, error control), {law}", d))
    for name in ("runge_kutta5", "runge_kutta3"):
        found, tried, spent = None, [], 0.0
        for half in range(12, 29):  # 1e-6, 3.2e-7, 1e-7, … 1e-14
            acc = 10.0 ** (-half / 2)
            configure(scheme(name, acc))
            t0 = time.perf_counter()
            err = exact_error(run(T), q0, T)
            spent += time.perf_counter() - t0
            tried.append([acc, err])
            if err <= 2.0 * target_err:
                found = acc
                break
            if spent > (tune_budget_s / 4 if quick else tune_budget_s):
                break
        if found is None:
            rows.append(unavailable(f"no target accuracy down to {tried[-1][0]:.2g} reached "
                                    f"the error {target_err:.2g} within the tuning budget "
                                    f"(tried {tried})", **base,
                                    method=f"Simulator, {name} error-controlled, matched "
                                           f"accuracy, {law}"))
            continue
        rows.append(row(f"Simulator, {name} error-controlled at target accuracy {found:.2g} "
                        f"(matched to the error {target_err:.2g}), {law}", scheme(name, found),
                        reps=max(1, repeats // 2), matched_to=target_err,
                        target_accuracy=found, tuning=tried))
    return rows


# -------------------------------------------------------------------------- MuJoCo --
MJ_URDF_OPTIONS = '  <mujoco><compiler discardvisual="true" fusestatic="false"/></mujoco>'


def mujoco_c(data, q0, T, repeats, Mref=None, qt=None, log=None):
    """MuJoCo ``mj_step`` (RK4 at 1 ms) from C, the law a C ``mjcb_control``
    (``benchmarks/cpp/w2_mujoco.c``; the robots of W2 have no joint damping)."""
    import _cpp

    base = dict(tool="mujoco", version=version("mujoco"), robot=data.name, sim_time=T,
                method=f"{_cpp.label().replace('C++', 'C').replace(' -fopenmp', '')}: "
                       f"mj_step RK4 dt=1ms, law a C mjcb_control (mj_mulM + qfrc_bias of "
                       f"the stage)")
    if any(link.damping for link in data.links):
        return unavailable("w2_mujoco.c sets no joint damping", **base)
    folder, why = _cpp_folder(log, "mujoco")
    if folder is None:
        return unavailable(why, **base)
    if Mref is not None and peer("mujoco") is not None:
        mj = peer("mujoco")
        base["same_model_max_dM"] = float(np.abs(_mujoco_M(mj, _mujoco(mj, data),
                                                           np.asarray(qt)) - Mref).max())
    try:
        d = _cpp.run_mujoco(folder, _urdf_file(data, MJ_URDF_OPTIONS), data.gravity, q0, T,
                            DT, KP, KD, repeats)
    except RuntimeError as exc:
        return unavailable(str(exc), **base)
    return {**base, "wall_s": d["wall_s"], "cpu_s": d["cpu_s"], "ns_per_step": d["ns_per_step"],
            "final_err": track_error(d["q_final"], q0, T),
            "exact_err": exact_error(d["q_final"], q0, T)}


def mujoco_step(data, q0, T, repeats, Mref=None, qt=None):
    """MuJoCo ``mj_step`` (its RK4 at 1 ms) with the law in ``mjcb_control`` (M and the
    bias of the stage from MuJoCo's own data)."""
    base = dict(tool="mujoco", version=version("mujoco"), robot=data.name, sim_time=T,
                method="mj_step RK4 dt=1ms, law in mjcb_control (Python callback, "
                       "mj_mulM + qfrc_bias of the stage)")
    mj = peer("mujoco")
    if mj is None:
        return unavailable("mujoco is not importable here (`make bench-peers` installs it "
                           "in .venv-bench)", **base)
    m = _mujoco(mj, data)
    if Mref is not None:
        base["same_model_max_dM"] = float(np.abs(_mujoco_M(mj, m, np.asarray(qt)) - Mref).max())
    _mujoco_own(mj, m, q0, min(T, 0.05))
    wall, cpu, qf = best_of(lambda: _mujoco_own(mj, m, q0, T), repeats)
    return {**base, "wall_s": wall, "cpu_s": cpu, "final_err": track_error(qf, q0, T),
            "exact_err": exact_error(qf, q0, T)}


def load_average():
    return list(os.getloadavg())
