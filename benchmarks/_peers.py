"""The W2 workload through MuJoCo, Drake and Robotics Toolbox, when they are importable.

Not a test and not part of the package: the benchmark scripts call :func:`w2_peers` to run
the same closed loop as roboctrl — computed torque with the exact model,
q_d = q0 + 0.5 sin t per joint, Kp = 100, Kd = 20, from rest at q0 — on a model of the
same robot built from the same DH table (URDF written by
:func:`roboctrl.models.urdf.urdf_from_robot_data` for MuJoCo and Drake, DH links for
Robotics Toolbox), and print one JSON line per run. Each tool runs

* ``rk4``: the fixed-step RK4 at 1 ms written in Python around the tool's dynamics
  (inverse dynamics for the law, forward dynamics for the plant, as the Pinocchio run), and
* ``own``: the tool's own simulator with the law as a Python callback (MuJoCo: RK4 at
  1 ms with a control callback; Drake: ``Simulator`` with its default error-controlled
  integrator, and with its third-order Runge–Kutta at fixed 1-ms steps (it has no RK4);
  Robotics Toolbox: ``fdyn`` with SciPy's RK45 at its default tolerances).

Before timing, each prints the largest difference between its M(q) and roboctrl's at a test
configuration (the same robot), and after it the final tracking error (the same accuracy
as the RK4 run of roboctrl, or not). Install them in the benchmarks' own environment
(``make bench-env``); they are not project dependencies.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
from _common import DT, KD, KP, best_of, emit, not_installed, peer, rk4_python, track_error


def _law(q0, t, q, v, n):
    """(q̈_d + K_D ė + K_P e) of W2 at time t."""
    s, c = math.sin(t), math.cos(t)
    return (-0.5 * s) * np.ones(n) + KP * (q0 + 0.5 * s - q) + KD * (0.5 * c - v)


def _urdf_file(data, extra=""):
    from roboctrl.models.urdf import urdf_from_robot_data

    text = urdf_from_robot_data(data)
    if extra:
        text = text.replace("</robot>", extra + "\n</robot>")
    path = Path(tempfile.mkdtemp(prefix="roboctrl-peer-")) / f"{data.name}.urdf"
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------- MuJoCo --
def _mujoco(mj, data):
    # keep every link (no fusing of the fixed end-effector frame into a body of its own)
    path = _urdf_file(data, '  <mujoco><compiler discardvisual="true" fusestatic="false"/>'
                            '</mujoco>')
    m = mj.MjModel.from_xml_path(str(path))
    m.opt.gravity[:] = data.gravity
    m.opt.timestep = DT
    m.opt.integrator = mj.mjtIntegrator.mjINT_RK4
    m.dof_damping[:] = [link.damping for link in data.links]
    return m


def _mujoco_M(mj, m, q):
    d = mj.MjData(m)
    d.qpos[:] = q
    mj.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mj.mj_fullM(m, d, M)
    return M


def _mujoco_rk4(mj, m, q0, T):
    dc, dp = mj.MjData(m), mj.MjData(m)
    n = m.nv

    def acc(t, q, v):
        dc.qpos[:], dc.qvel[:], dc.qacc[:] = q, v, _law(q0, t, q, v, n)
        mj.mj_inverse(m, dc)  # the law: τ = M a + c + g
        dp.qpos[:], dp.qvel[:], dp.qfrc_applied[:] = q, v, dc.qfrc_inverse
        mj.mj_forward(m, dp)  # the plant
        return dp.qacc.copy()

    return rk4_python(acc, q0, T)


def _mujoco_own(mj, m, q0, T):
    d = mj.MjData(m)
    n = m.nv
    d.qpos[:] = q0
    a = np.zeros(n)

    def control(m_, d_):
        # called at every RK4 stage with M and c + g of that stage in d_
        a[:] = _law(q0, d_.time, d_.qpos, d_.qvel, n)
        mj.mj_mulM(m_, d_, d_.qfrc_applied, a)
        d_.qfrc_applied[:] += d_.qfrc_bias

    mj.set_mjcb_control(control)
    try:
        for _ in range(int(round(T / DT))):
            mj.mj_step(m, d)
    finally:
        mj.set_mjcb_control(None)
    return d.qpos.copy()


# ----------------------------------------------------------------------------- Drake --
def _drake(data):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(_urdf_file(data)))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link"))
    plant.mutable_gravity_field().set_gravity_vector(np.array(data.gravity, float))
    plant.Finalize()
    return plant


def _drake_terms(plant, ctx, q, v):
    """M, c(q, v) q̇ and g(q) (Drake's generalized gravity force is −g)."""
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    return (plant.CalcMassMatrix(ctx), plant.CalcBiasTerm(ctx),
            -plant.CalcGravityGeneralizedForces(ctx))


def _drake_rk4(plant, data, q0, T):
    ctx = plant.CreateDefaultContext()
    n = plant.num_velocities()
    damping = np.array([link.damping for link in data.links])

    def acc(t, q, v):
        M, c, g = _drake_terms(plant, ctx, q, v)
        tau = M @ _law(q0, t, q, v, n) + c + g + damping * v  # the law
        M, c, g = _drake_terms(plant, ctx, q, v)  # the plant, evaluated on its own
        return np.linalg.solve(M, tau - c - g - damping * v)

    return rk4_python(acc, q0, T)


def _drake_own(data, q0, T, fixed):
    from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

    builder = DiagramBuilder()
    plant = builder.AddSystem(_drake(data))
    n = plant.num_velocities()
    law_plant = _drake(data)
    law_ctx = law_plant.CreateDefaultContext()
    damping = np.array([link.damping for link in data.links])

    class ComputedTorque(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorInputPort("x", BasicVector(2 * n))
            self.DeclareVectorOutputPort("tau", BasicVector(n), self._tau)

        def _tau(self, context, out):
            x = self.get_input_port(0).Eval(context)
            q, v = x[:n], x[n:]
            M, c, g = _drake_terms(law_plant, law_ctx, q, v)
            # (+ the joint damping, which the plant applies)
            out.SetFromVector(M @ _law(q0, context.get_time(), q, v, n) + c + g + damping * v)

    ctl = builder.AddSystem(ComputedTorque())
    builder.Connect(plant.get_state_output_port(), ctl.get_input_port(0))
    builder.Connect(ctl.get_output_port(0), plant.get_applied_generalized_force_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    pctx = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(pctx, q0)
    if fixed:
        # (this Drake has no RK4 scheme: its third-order Runge–Kutta at fixed 1-ms steps)
        ResetIntegratorFromFlags(sim, "runge_kutta3", DT).set_fixed_step_mode(True)
    sim.Initialize()
    sim.AdvanceTo(T)
    return plant.GetPositions(pctx)


# ------------------------------------------------------------------ Robotics Toolbox --
def _rtb(rtb, data):
    links = []
    for row, link in zip(data.dh, data.links):
        kw = dict(d=row.d, a=row.a, alpha=row.alpha, offset=row.theta, m=link.mass,
                  r=list(link.com), I=np.array(link.inertia, float), B=link.damping, G=1.0,
                  Jm=0.0, Tc=[0.0, 0.0])
        links.append(rtb.RevoluteDH(**kw) if row.joint_type == "R" else
                     rtb.PrismaticDH(**{k: v for k, v in kw.items() if k != "d"},
                                     theta=row.theta))
    robot = rtb.DHRobot(links, name=data.name)
    robot.gravity = np.array(data.gravity, float)
    return robot


def _rtb_rk4(robot, q0, T):
    n = robot.n

    def acc(t, q, v):
        tau = robot.rne(q, v, _law(q0, t, q, v, n))  # the law
        return robot.accel(q, v, tau)  # the plant

    return rk4_python(acc, q0, T)


def _rtb_own(robot, q0, T):
    n = robot.n

    def torque(r, t, q, qd):
        return r.rne(q, qd, _law(q0, t, q, qd, n))

    out = robot.fdyn(T, q0, torque, dt=DT)
    return np.asarray(out.q)[-1]


# ---------------------------------------------------------------------------- driver --
def w2_peers(data, roboctrl_model, q0, T, ours, case, repeats=2, own_T=None):
    """Run W2 through every installed peer; ``ours`` is roboctrl's wall time for ``T``."""
    q0 = np.asarray(q0, float)
    qt = q0 + np.linspace(-0.4, 0.3, q0.size)  # a test configuration for M(q)
    Mref = roboctrl_model.inertia(qt)
    own_T = T if own_T is None else own_T
    base = dict(workload="W2", case=case, robot=data.name, sim_time=T)

    def report(tool, version, method, dM, fn, t_sim=T, reps=repeats):
        fn(min(t_sim, 0.05))  # warm up
        wall, cpu, qf = best_of(lambda: fn(t_sim), reps)
        emit(**{**base, "sim_time": t_sim}, tool=tool, version=version, method=method,
             same_model_max_dM=float(dM), wall_s=wall, cpu_s=cpu,
             final_err=track_error(qf, q0, t_sim),
             ratio_peer_over_roboctrl=wall / (ours * t_sim / T))

    mj = peer("mujoco")
    if mj is None:
        not_installed("mujoco", "W2")
    else:
        m = _mujoco(mj, data)
        dM = np.abs(_mujoco_M(mj, m, qt) - Mref).max()
        report("mujoco", mj.__version__, "python RK4 dt=1ms, mj_inverse (law) + mj_forward "
               "(plant) per stage", dM, lambda t: _mujoco_rk4(mj, m, q0, t))
        report("mujoco", mj.__version__, "mj_step RK4 dt=1ms, law in mjcb_control", dM,
               lambda t: _mujoco_own(mj, m, q0, t))
    if peer("pydrake") is None:
        not_installed("pydrake", "W2")
    else:
        import importlib.metadata

        plant = _drake(data)
        ctx = plant.CreateDefaultContext()
        dM = np.abs(_drake_terms(plant, ctx, qt, np.zeros(q0.size))[0] - Mref).max()
        version = importlib.metadata.version("drake")
        report("drake", version, "python RK4 dt=1ms, CalcMassMatrix/CalcBiasTerm/gravity "
               "(law and plant) per stage", dM, lambda t: _drake_rk4(plant, data, q0, t))
        report("drake", version, "Simulator, default error-controlled integrator, law as a "
               "LeafSystem", dM, lambda t: _drake_own(data, q0, t, fixed=False), own_T)
        report("drake", version, "Simulator, runge_kutta3 fixed dt=1ms, law as a "
               "LeafSystem", dM, lambda t: _drake_own(data, q0, t, fixed=True), own_T)
    rtb = peer("roboticstoolbox")
    if rtb is None:
        not_installed("roboticstoolbox", "W2")
    else:
        robot = _rtb(rtb, data)
        dM = np.abs(robot.inertia(qt) - Mref).max()
        report("roboticstoolbox", rtb.__version__, "python RK4 dt=1ms, rne (law) + accel "
               "(plant) per stage", dM, lambda t: _rtb_rk4(robot, q0, t), own_T, 1)
        report("roboticstoolbox", rtb.__version__, "fdyn (SciPy RK45, default tolerances), "
               "law rne", dM, lambda t: _rtb_own(robot, q0, t), own_T, 1)
