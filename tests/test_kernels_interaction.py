"""Kernels of the contact environment and of the interaction laws; batches of Slotine–Li
and of the Cartesian laws on the compiled path.

The surface's force-sensor kernel and its composition with a robot's model kernel equal
the numpy methods (``normal_force``, ``generalized_force``, ``forward_dynamics`` of
:math:`\\tau + J^TF_c`) at random states in and out of contact; the interaction laws'
kernels equal their ``torque`` and ``state_derivative``; the three shipped examples and
variants on the 2R, a planar 3-joint arm and a 3-axis Cartesian robot run
``backend="compiled"`` in agreement with ``backend="numpy"`` (states, torques and the
recorded contact signals). Independent routes: the clip of the normal force against
``np.where``/``np.maximum``, the elimination against ``np.linalg.solve``. Laws of one
structure share one compiled loop (the variants differ in parameters only).
"""

import pathlib

import numpy as np
import pytest

import roboctrl
from roboctrl.control import (
    PD,
    CartesianFeedbackLinearization,
    HybridForceMotion,
    ImpedanceControl,
    PDContactForceCancellation,
    SlotineLi,
    TaskFrameControl,
)
from roboctrl.errors import SimulationError
from roboctrl.models import CartesianRobot, Planar2R, PlanarArm
from roboctrl.scenario import load_scenario
from roboctrl.simulation import compiled
from roboctrl.simulation.environment import CompliantSurface, surface_force
from roboctrl.trajectory import Circle, Ellipse, Quintic, Sinusoid

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"
RTOL = 1e-9

R2 = Planar2R()
R2_NOMINAL = R2.with_parameters(m=(1.1, 0.9))  # a wrong nominal model
ARM = PlanarArm(l=(1.0, 0.8, 0.5), m=(2.0, 1.5, 1.0), fv=(0.3, 0.2, 0.1))
ARM_NOMINAL = ARM.with_parameters(m=(2.2, 1.3, 1.1))
CART = CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=2, fv=(0.5, 0.0, 0.2))
CART_NOMINAL = CART.with_parameters(m=(2.3, 0.8, 0.6))
WALL = CompliantSurface(point=[1.3, 0.0], normal=[-1.0, 0.0], stiffness=3000.0, damping=20.0)
# tilted and bilateral: the spring pulls too
TILTED = CompliantSurface(point=[1.2, 0.2], normal=[-0.8, -0.6], stiffness=2000.0,
                          damping=30.0, unilateral=False)
ARM_WALL = CompliantSurface(point=[1.9, 0.0], normal=[-1.0, 0.0], stiffness=4000.0,
                            damping=20.0)
CART_WALL = CompliantSurface(point=[0.5, 0.0, 0.0], normal=[-1.0, 0.0, 0.0], stiffness=3000.0,
                             damping=10.0)


def ik(p, elbow=-1.0):
    """Joint angles of the 2R (unit links) with the tool at ``p``."""
    x, y = p
    q2 = elbow * np.arccos((x * x + y * y - 2.0) / 2.0)
    return np.array([np.arctan2(y, x) - np.arctan2(np.sin(q2), 1.0 + np.cos(q2)), q2])


def _agree(robot, law, t_final, q0, dq0=None, *, environment, dt=2e-3):
    assert compiled.plan(robot, law, environment=environment).ok, \
        compiled.plan(robot, law, environment=environment).reason
    a = roboctrl.simulate(robot, law, t_final, q0, dq0, environment=environment, dt=dt,
                          backend="compiled")
    b = roboctrl.simulate(robot, law, t_final, q0, dq0, environment=environment, dt=dt,
                          backend="numpy")
    assert a.backend == "compiled" and b.backend == "numpy" and a.backend_reason == ""
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("q", "dq", "z", "tau"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape
        np.testing.assert_allclose(x, y, rtol=RTOL, atol=RTOL * max(1.0, np.abs(y).max(initial=0.0)),
                                   err_msg=name)
    for name in ("contact_force", "penetration"):
        y = b.extras[name]
        np.testing.assert_allclose(a.extras[name], y, rtol=RTOL,
                                   atol=RTOL * max(1.0, np.abs(y).max(initial=0.0)), err_msg=name)
    assert a.warnings == b.warnings
    return a, b


# --------------------------------------------------------------------- the surface --
def test_surface_force_clips_as_max_and_where(rng):
    delta, rate = rng.normal(scale=0.1, size=(2, 400))
    delta[:20] = 0.0  # on the surface: no force
    for K, B in ((3000.0, 0.0), (500.0, 40.0), (10.0, 1e4)):
        f = K * delta - B * rate
        np.testing.assert_array_equal(surface_force(delta, rate, K, B, True),
                                      np.where(delta > 0, np.maximum(f, 0.0), 0.0))
        np.testing.assert_array_equal(surface_force(delta, rate, K, B, False), f)
    assert surface_force(0.02, 0.0, 100.0, 0.0, True) == 2.0


# (robot, surface, a state near the surface)
SURFACES = {"wall": (R2, WALL, ik([1.3, 0.2])), "tilted-bilateral": (R2, TILTED, ik([1.3, 0.2])),
            "arm-wall": (ARM, ARM_WALL, np.array([0.3, 0.3, 0.2])),
            "cart-3d": (CART, CART_WALL, np.array([0.5, 0.1, -0.1]))}


# each model's composed kernel compiles once per process (~3 s): the 3-joint ones run with
# the slow tests (their closed loops run in the default ones)
_SLOW = pytest.mark.slow


@pytest.mark.parametrize("name", [pytest.param(k, marks=_SLOW) if k in ("arm-wall", "cart-3d")
                                  else k for k in SURFACES])
def test_surface_kernels_equal_the_numpy_methods(name, rng):
    robot, surface, q0 = SURFACES[name]
    n, sk = robot.n, surface.force_kernel()
    mk = robot.kernel()
    plant = surface.kernel(mk)
    assert plant.key != mk.key and not plant.lane and not plant.reuses_dynamics
    E = sk.params.rows(())[0]
    touched = 0
    for _ in range(40):
        q = q0 + rng.normal(scale=0.1, size=n)
        dq, tau = rng.normal(size=(2, n))
        x, J = np.empty(mk.task_dim), np.empty((mk.task_dim, n))
        mk.forward_kinematics(q, mk.p, x)
        mk.jacobian(q, mk.p, J)
        f = sk.normal(x, J, dq, E)
        assert f == pytest.approx(surface.normal_force(robot, q, dq), rel=1e-13, abs=1e-10)
        touched += f != 0.0
        jf = tau.copy()
        sk.joint_force(J, f, E, jf)
        np.testing.assert_allclose(jf, tau + surface.generalized_force(robot, q, dq),
                                   rtol=1e-13, atol=1e-10)
        ddq = np.full(n, np.nan)
        plant.forward_dynamics(q, dq, tau, plant.p, ddq, np.full(plant.work, np.nan), False)
        np.testing.assert_allclose(
            ddq, robot.forward_dynamics(q, dq, tau + surface.generalized_force(robot, q, dq)),
            rtol=1e-12, atol=1e-10)
    assert 5 < touched < 40 or not surface.unilateral


def test_surface_is_immutable_and_its_kernel_follows_a_new_surface():
    with pytest.raises(AttributeError, match="CompliantSurface is immutable"):
        WALL.stiffness = 10.0
    softer = CompliantSurface([1.3, 0.0], [-1.0, 0.0], stiffness=300.0, damping=20.0)
    assert softer.force_kernel().key == WALL.force_kernel().key  # one structure, any values
    E = softer.force_kernel().params
    assert E.rows(())[0][E.offset("stiffness")] == 300.0


def test_elimination_equals_numpy_solve(rng):
    from roboctrl.control.interaction import _gauss_solve
    from roboctrl.kernel import jit

    solve = jit(_gauss_solve)
    for n in (1, 2, 3, 5):
        for _ in range(10):
            A, b = rng.normal(size=(n, n)), rng.normal(size=n)
            A[0, 0] = 1e-14  # a pivot that must be exchanged
            w = np.concatenate([[7.0], A.ravel()])
            x = b.copy()
            solve(w, 1, n, x)
            np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)


# ------------------------------------------------------------------- law kernels --
def _laws():
    s_d = Quintic([-0.3], [0.3], T=1.5)
    sine = Sinusoid(offset=[1.35, 0.3], amplitude=[0.08, 0.1], omega=3.0)
    return {
        "impedance": (R2, ImpedanceControl(R2_NOMINAL, Md=[2.0, 1.0], Dd=[[40.0, 5.0], [5.0, 30.0]],
                                           Kd=[200.0, 400.0], p_d=[1.4, 0.3], environment=WALL)),
        "impedance-robot": (R2, ImpedanceControl(R2_NOMINAL, Md="robot", Dd=60.0, Kd=300.0,
                                                 p_d=sine)),
        "hybrid": (R2, HybridForceMotion(R2_NOMINAL, WALL, f_d=25.0, s_d=s_d, stiffness=2000.0)),
        "pd-contact": (R2, PDContactForceCancellation(R2_NOMINAL, 200.0, 40.0, ik([1.35, 0.2]),
                                                      TILTED)),
        "arm-pd-contact": (ARM, PDContactForceCancellation(ARM_NOMINAL, 150.0, [30.0, 20.0, 10.0],
                                                           [0.2, 0.3, 0.1], ARM_WALL)),
        "cart-impedance": (CART, ImpedanceControl(CART_NOMINAL, Md=[1.0, 2.0, 1.5], Dd=40.0,
                                                  Kd=[300.0, 200.0, 100.0], p_d=[0.6, 0.2, 0.0],
                                                  environment=CART_WALL)),
    }


@pytest.mark.parametrize("name", [pytest.param(k, marks=_SLOW) if k in (
    "pd-contact", "arm-pd-contact", "cart-impedance") else k for k in _laws()])
def test_law_kernels_equal_torque_and_state_derivative(name, rng):
    robot, law = _laws()[name]
    n = robot.n
    lk = law.kernel(n)
    assert lk.state_size == law.state_size and lk.lane is None and not lk.leaves_dynamics
    P = lk.params.rows(())[0]
    q0 = {"arm-pd-contact": np.array([0.2, 0.3, 0.1]),
          "cart-impedance": np.array([0.5, 0.1, -0.1])}.get(name, ik([1.3, 0.2]))
    env = getattr(law, "environment", None) or WALL
    touched = 0
    for _ in range(25):
        q, dq = q0 + rng.normal(scale=0.1, size=n), rng.normal(size=n)
        z, t = rng.normal(size=law.state_size), float(rng.uniform(0.0, 2.0))
        u, dz = np.full(n, np.nan), np.full(law.state_size, np.nan)
        lk.fn(t, q, dq, z, P, u, dz, np.full(lk.work, np.nan))
        np.testing.assert_allclose(u, law.torque(t, q, dq, z), rtol=1e-11, atol=1e-9)
        np.testing.assert_allclose(dz, law.state_derivative(t, q, dq, z), rtol=1e-11,
                                   atol=1e-9)
        touched += env.normal_force(law.model, q, dq) != 0.0
    assert touched > 3


# ------------------------------------------------------------------- closed loops --
@pytest.mark.parametrize("example", ["impedance_wall", "hybrid_wall",
                                     "pd_contact_force_cancellation"])
def test_examples_run_compiled_in_agreement_with_numpy(example):
    sc = load_scenario(EXAMPLES / f"{example}.toml")
    env = sc.simulation["environment"]
    a, _ = _agree(sc.robot, sc.law, 0.6, sc.simulation["q0"], environment=env,
                  dt=sc.simulation["dt"])
    assert a.extras["penetration"].max() > 1e-3  # in contact


def test_2r_variants_share_the_loops_of_the_examples():
    # a wrong nominal model, batched gains and states, a wrong stiffness estimate, a
    # tilted bilateral surface: parameters of the examples' structures
    Kd = np.stack([200.0 * np.eye(2), np.diag([400.0, 100.0]), 800.0 * np.eye(2)])
    law = ImpedanceControl(R2_NOMINAL, Md=np.diag([2.0, 1.0]), Dd=60.0, Kd=Kd,
                           p_d=[1.4, 0.3], environment=WALL)
    q0 = ik([1.2, 0.3]) + np.linspace(-0.05, 0.05, 3)[:, None]
    a, _ = _agree(R2, law, 0.4, q0, environment=WALL)
    assert a.q.shape == (201, 3, 2)
    one = ImpedanceControl(R2_NOMINAL, Md=np.diag([2.0, 1.0]), Dd=60.0, Kd=Kd[1],
                           p_d=[1.4, 0.3], environment=WALL)
    single = roboctrl.simulate(R2, one, 0.4, q0[1], environment=WALL, dt=2e-3)
    assert single.backend == "compiled"
    np.testing.assert_array_equal(a.q[:, 1], single.q)
    hybrid = HybridForceMotion(R2_NOMINAL, WALL, f_d=25.0, s_d=Quintic([-0.3], [0.3], T=1.5),
                               stiffness=2000.0)
    _agree(R2, hybrid, 0.6, ik([1.25, 0.3]), environment=WALL)
    pd = PDContactForceCancellation(R2_NOMINAL, 200.0, 40.0, ik([1.35, 0.2]), TILTED)
    _agree(R2, pd, 0.6, ik([1.15, 0.2]), environment=TILTED)


def test_3_joint_arms_run_compiled_in_agreement_with_numpy():
    _, arm_law = _laws()["arm-pd-contact"]
    a, _ = _agree(ARM, arm_law, 0.5, [0.5, 0.3, 0.2], [0.5, 0.0, 0.0], environment=ARM_WALL)
    assert a.extras["penetration"].max() > 1e-3
    _, cart_law = _laws()["cart-impedance"]
    a, _ = _agree(CART, cart_law, 0.5, [0.3, 0.1, -0.1], environment=CART_WALL)
    assert a.extras["penetration"].max() > 1e-3


@pytest.mark.slow  # two more loops: a law that needs no sensor, a law that senses none
def test_laws_without_sensing_run_against_a_compiled_environment():
    _, law = _laws()["impedance-robot"]
    a, _ = _agree(R2, law, 0.6, ik([1.25, 0.25]), environment=WALL)
    assert a.extras["penetration"].max() > 1e-3
    _agree(R2, PD(80.0, 15.0, ik([1.45, 0.2])), 0.6, ik([1.2, 0.2]), environment=TILTED)


@pytest.mark.slow  # one more loop: a generated (symbolic) 3R under a sensing law
def test_a_generated_model_runs_compiled_against_a_surface():
    from roboctrl.models import derive_robot

    robot = derive_robot("planar_3r").numeric()
    q0 = np.array([0.3, 0.6, -0.4])
    tip = robot.forward_kinematics(q0)
    wall = CompliantSurface([tip[0] - 0.05, 0.0], [-1.0, 0.0], stiffness=3000.0, damping=20.0)
    law = PDContactForceCancellation(robot.with_parameters(m2=1.3), 100.0, 20.0, q0 + 0.1,
                                     wall)
    a, _ = _agree(robot, law, 0.3, q0, environment=wall)
    assert a.extras["penetration"].max() > 1e-2


def test_a_singular_start_fails_on_the_compiled_path_at_its_first_sample():
    law = HybridForceMotion(R2, WALL, f_d=25.0, s_d=Quintic([-0.3], [0.3], T=1.5))
    with pytest.raises(SimulationError, match="t = 0 s"):
        roboctrl.simulate(R2, law, 0.1, [0.0, 0.0], environment=WALL, backend="compiled")


# ----------------------------------------------------------------------- refusals --
class _Field:
    """A contact model written by a user: a generalized force, no kernel."""

    def generalized_force(self, robot, q, dq):
        return -np.asarray(dq)


class _Sticky(CompliantSurface):
    """A surface whose generalized force is its own (its parent's kernel does not run it)."""

    def generalized_force(self, robot, q, dq):
        return 2.0 * super().generalized_force(robot, q, dq)


class _Sensor:
    """A force sensor without a kernel."""

    def contact_force(self, robot, q, dq):
        return np.zeros(np.shape(q)[:-1] + (2,))


def test_parts_without_kernels_fall_back_with_the_reason():
    law = PD(80.0, 15.0, [0.3, 0.2])
    sticky = _Sticky([1.3, 0.0], [-1.0, 0.0], stiffness=100.0)
    cases = [
        (law, _Field(), "the environment _Field has no compiled kernel"),
        (law, sticky, "the environment _Sticky overrides generalized_force() of "
                      "CompliantSurface"),
        (PDContactForceCancellation(R2, 10.0, 2.0, [0.0, 0.2], _Sensor()), WALL,
         "the force sensor _Sensor of PDContactForceCancellation has no compiled kernel"),
        (ImpedanceControl(CART, Md=1.0, Dd=10.0, Kd=100.0, p_d=[0.6, 0.2, 0.0],
                          environment=CompliantSurface([0.5, 0.0], [-1.0, 0.0], 100.0)),
         CART_WALL, "ImpedanceControl: the force sensor is given in 2 task coordinates, the "
                    "law's M_d in 3"),
    ]
    for law_, env, match in cases:
        robot = CART if isinstance(law_, ImpedanceControl) else R2
        p = compiled.plan(robot, law_, environment=env)
        assert not p.ok and match in p.reason, p.reason
    res = roboctrl.simulate(R2, law, 0.01, [0.3, 0.2], environment=_Field())
    assert res.backend == "numpy" and "_Field has no compiled kernel" in res.backend_reason


# ------------------------------------------- Slotine–Li and the Cartesian laws in batches --
SINE = Sinusoid([0.3, -0.4], [0.5, 0.3], [1.5, 2.0], [0.0, 0.4])


def _batched_laws():
    kp = np.linspace(60.0, 150.0, 3)[:, None, None] * np.eye(2)
    a0 = R2_NOMINAL.parameters * np.linspace(0.6, 1.4, 3)[:, None]  # batched initial estimates
    return {
        "slotine-li": SlotineLi(R2_NOMINAL, Kp=kp, Kd=20.0, Gamma=0.8, reference=SINE,
                                a_hat0=a0),
        "cartesian-fl": CartesianFeedbackLinearization(
            R2_NOMINAL, kp, 20.0, Ellipse([0.8, 0.9], 0.2, 0.1, 2.0, phase=0.3)),
        "task-frame": TaskFrameControl(R2_NOMINAL, [100.0, 400.0], [20.0, 40.0],
                                       Circle([0.8, 0.9], 0.2, 3.0)),
    }


@pytest.mark.parametrize("name", list(_batched_laws()))
def test_slotine_li_and_cartesian_batches_run_compiled(name):
    law = _batched_laws()[name]
    q0 = np.array([0.3, 0.9]) + np.linspace(-0.1, 0.1, 3)[:, None] * [1.0, -0.5]
    a = roboctrl.simulate(R2, law, 0.3, q0, backend="compiled")
    b = roboctrl.simulate(R2, law, 0.3, q0, backend="numpy")
    assert a.backend == "compiled" and a.q.shape == (301, 3, 2)
    for x in ("q", "dq", "z", "tau"):
        y = getattr(b, x)
        np.testing.assert_allclose(getattr(a, x), y, rtol=RTOL,
                                   atol=RTOL * max(1.0, np.abs(y).max(initial=0.0)), err_msg=x)
    assert not np.allclose(a.q[:, 0], a.q[:, 2])  # the members differ
