"""The compiled path: the same results as the numpy reference path, the same failures.

The agreement tests are generated from one list, :data:`CASES`: every law with a kernel,
run on every model of :data:`MODELS` with every reference of its kind, through both
backends of :func:`roboctrl.simulate` and compared sample by sample to 1e-10. Adding a
law is adding one entry (``docs/extending.md``). A reference's kernel does not depend on
the model, so the 2R runs every law with every reference and the other models run each
law with one reference per reference kernel (a constant, a polynomial, a sinusoid; a
circle and a segment in task space) — each (model, law, reference kind) compiles its own
loop, and a cold cache pays 2–9 s for each, so the default run keeps a covering subset
(every law on two models, every reference once) and the whole cross runs with the slow
tests (``make test-slow``, in CI).

The rest checks what the list cannot: the parts' kernels against their own methods,
closed-form solutions of the imposed error dynamics (an independent route), batches
against single runs, the 2R lane loop (its sine and cosine, blocks of any size), failures
reported as the numpy path reports them, the plan's refusals with their reasons, the
Cartesian laws through the damped region, iterative learning and the backend's reason
in results and on the command line. Everything goes through public surfaces:
``simulate``, :func:`roboctrl.simulation.compiled.plan` and the parts' ``kernel()``.
"""

import functools
import importlib.util
import pathlib
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest
from scipy.linalg import expm

import roboctrl
from roboctrl.analysis import run_iterative_learning
from roboctrl.control import (
    PD,
    PID,
    CartesianFeedbackLinearization,
    FeedbackLinearization,
    IterativeLearning,
    PadenPanja,
    PDGravityCancellation,
    PDGravityCompensation,
    SlotineLi,
    TaskFrameControl,
)
from roboctrl.control.cartesian import JointDamping
from roboctrl.errors import ModelError, SimulationError
from roboctrl.models import CartesianRobot, Planar2R, PlanarArm, derive_robot
from roboctrl.simulation import compiled, lanes
from roboctrl.simulation.lanes import LANES
from roboctrl.trajectory import (
    Circle,
    Constant,
    Cubic,
    Ellipse,
    Polynomial,
    Quintic,
    Segment,
    Sinusoid,
    Waypoints,
)

TOL = 1e-10
EXAMPLE = pathlib.Path(__file__).parent.parent / "examples" / "custom_law.py"


def _example_law():
    """``SaturatedPD`` of examples/custom_law.py, imported by name (docs/extending.md)."""
    if "custom_law" not in sys.modules:
        spec = importlib.util.spec_from_file_location("custom_law", EXAMPLE)
        module = sys.modules["custom_law"] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    return sys.modules["custom_law"].SaturatedPD


SaturatedPD = _example_law()

# ------------------------------------------------------------------------------ models --
ROBOT = Planar2R(fv=(0.3, 0.2))
NOMINAL = ROBOT.with_parameters(m=(1.3, 0.7), fv=(0.1, 0.4))  # a wrong nominal model
Q0 = np.array([0.3, -0.4])
ARM = PlanarArm(l=(1.0, 0.8, 0.5), m=(2.0, 1.5, 1.0), fv=(0.3, 0.2, 0.1))
CART = CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=2, fv=(0.5, 0.0, 0.2))


@functools.cache
def _generated():
    """The planar 3R derived from its DH table (SymPy, generated code; cached on disk)."""
    return derive_robot("planar_3r").numeric()


@functools.cache
def model(name):
    """``(robot, wrong nominal model, q0)`` of a model of the list."""
    if name == "2r":
        return ROBOT, NOMINAL, Q0
    if name == "arm3":
        return ARM, ARM.with_parameters(m=(2.2, 1.3, 1.1)), np.array([0.3, 0.6, -0.4])
    if name == "cart3":
        return CART, CART.with_parameters(m=(1.5, 1.2, 0.4)), np.array([0.0, 0.1, -0.1])
    robot = _generated()
    return robot, robot.with_parameters(m2=1.3, m3=0.7, cx3=-0.4), np.array([0.3, 1.2, 0.9])


MODELS = ("2r", "arm3", "cart3", "gen3r")

# -------------------------------------------------------------------------- references --
# joint references around q0, of the robot's dimension; the polynomials start and end
# inside the run (0.2 s), so their hold before and after is covered too
_STEP = np.array([0.3, -0.25, 0.2])


def _joint_ref(name, q0):
    n = q0.shape[0]
    qf = q0 + _STEP[:n]
    return {
        "constant": lambda: Constant(qf),
        "cubic": lambda: Cubic(q0, qf, T=0.15, t0=0.03),
        "quintic": lambda: Quintic(q0, qf, T=0.15),
        "septic": lambda: Polynomial(q0, qf, T=0.15, degree=7),
        "nonic": lambda: Polynomial(q0, qf, T=0.15, t0=0.03, degree=9),
        "waypoints2": lambda: Waypoints([0.02, 0.17], [q0, qf]),
        "sinusoid": lambda: Sinusoid(q0, [0.3, 0.2, 0.25][:n], [3.0, 4.0, 5.0][:n],
                                     [0.0, 0.4, 0.8][:n]),
    }[name]()


def _task_ref(name, robot, q0):
    # paths that start at the tool (zero initial position error) and stay within reach
    p0 = robot.forward_kinematics(q0)[:2]
    return {
        "circle": lambda: Circle(p0 - [0.2, 0.0], 0.2, 3.0),
        "ellipse": lambda: Ellipse(p0 - [0.2, 0.1], 0.2, 0.1, 2.0, phase=0.3, tilt=0.4,
                                   omega_final=4.0, ramp_time=0.2),
        "segment": lambda: Segment(p0, p0 + [-0.2, 0.2], T=0.15, t0=0.03),
    }[name]()


SETPOINT = ("constant",)
JOINT = ("constant", "cubic", "quintic", "septic", "nonic", "waypoints2", "sinusoid")
TASK = ("circle", "ellipse", "segment")
# the references off the 2R: one per reference kernel
ONE_PER_KERNEL = ("constant", "quintic", "sinusoid", "circle", "segment")


# ---------------------------------------------------------------------------- the list --
@dataclass(frozen=True)
class Case:
    """A law of the agreement tests: ``make(nominal, reference)`` builds it."""

    law: str
    make: Callable
    refs: tuple = JOINT
    models: tuple = MODELS
    #: model → the reason the compiled path gives for refusing the combination
    refuses: dict = field(default_factory=dict)


def _u_prev(ref):
    return np.linspace(1.0, 2.0, ref.n)


CASES = [
    Case("PD", lambda nominal, ref: PD(Kp=[60.0, 40.0, 30.0][: ref.n], Kd=12.0, q_d=ref),
         refs=SETPOINT),
    Case("PDGravityCancellation", lambda nominal, ref: PDGravityCancellation(
        nominal, Kp=50.0, Kd=10.0, q_d=ref), refs=SETPOINT),
    Case("PDGravityCompensation", lambda nominal, ref: PDGravityCompensation(
        nominal, Kp=80.0, Kd=15.0, q_d=ref), refs=SETPOINT),
    Case("IterativeLearning", lambda nominal, ref: IterativeLearning(
        Kp=60.0, Kd=12.0, gamma=2.0, q_d=ref, u_prev=_u_prev(ref), iteration=2), refs=SETPOINT),
    Case("PID", lambda nominal, ref: PID(Kp=80.0, Ki=30.0, Kd=15.0, q_d=ref)),
    Case("FeedbackLinearization", lambda nominal, ref: FeedbackLinearization(
        nominal, Kp=100.0, Kd=20.0, reference=ref)),
    Case("PadenPanja", lambda nominal, ref: PadenPanja(nominal, Kp=100.0, Kd=20.0,
                                                       reference=ref)),
    Case("SlotineLi", lambda nominal, ref: SlotineLi(nominal, Kp=100.0, Kd=20.0, Gamma=0.8,
                                                     reference=ref),
         refuses={"arm3": "SlotineLi: the nominal model PlanarArm has no compiled regressor "
                          "kernel"}),
    Case("CartesianFeedbackLinearization", lambda nominal, ref: CartesianFeedbackLinearization(
        nominal, 100.0, 20.0, ref), refs=TASK),
    Case("CartesianFeedbackLinearization[batch,manipulability]",
         lambda nominal, ref: CartesianFeedbackLinearization(
             nominal, np.array([60.0, 100.0, 150.0])[:, None, None] * np.eye(2), 20.0, ref,
             measure="manipulability"), refs=("ellipse",), models=("2r",)),
    Case("TaskFrameControl", lambda nominal, ref: TaskFrameControl(
        nominal, [100.0, 400.0], [20.0, 40.0], ref), refs=TASK),
    Case("TaskFrameControl[no rotating terms]", lambda nominal, ref: TaskFrameControl(
        nominal, [100.0, 400.0], [20.0, 40.0], ref, rotating_terms=False),
         refs=("circle",), models=("2r",)),
    # a law that is not built in (examples/custom_law.py, docs/extending.md)
    Case("SaturatedPD", lambda nominal, ref: SaturatedPD(nominal, 80.0, 12.0, 0.3, ref.q_d),
         refs=SETPOINT),
]


def _combinations():
    """Every (law, model, reference) of the list; the default run keeps a covering subset
    (each law on the 2R and on one other model with its first reference, and each
    reference once on the 2R), the rest runs with the slow tests (each combination
    compiles its own loop: on a cold cache 2–9 s)."""
    seen_refs = set()
    for index, case in enumerate(CASES):
        others = [m for m in case.models if m != "2r"]
        second = others[index % len(others)] if others else None
        for m in case.models:
            for r in case.refs:
                if not (m == "2r" or r in ONE_PER_KERNEL):
                    continue
                first_of_ref = m == "2r" and r not in seen_refs
                if m == "2r":
                    seen_refs.add(r)
                default = (r == case.refs[0] and m in ("2r", second)) or first_of_ref
                marks = () if default else (pytest.mark.slow,)
                yield pytest.param(case, m, r, id=f"{case.law}-{m}-{r}", marks=marks)


def _build(case, m, r):
    robot, nominal, q0 = model(m)
    ref = _task_ref(r, robot, q0) if r in TASK else _joint_ref(r, q0)
    return robot, case.make(nominal, ref), q0


def _both(robot, law, t_final=0.2, q0=Q0, **kw):
    a = roboctrl.simulate(robot, law, t_final, q0, backend="compiled", **kw)
    b = roboctrl.simulate(robot, law, t_final, q0, backend="numpy", **kw)
    assert a.backend == "compiled" and b.backend == "numpy" and a.backend_reason == ""
    return a, b


def _agree(a, b):
    assert a.q.shape == b.q.shape and a.z.shape == b.z.shape
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("q", "dq", "z", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=TOL,
                                   err_msg=name)


@pytest.mark.parametrize("case, model_name, ref_name", list(_combinations()))
def test_compiled_agrees_with_numpy(case, model_name, ref_name):
    robot, law, q0 = _build(case, model_name, ref_name)
    why = case.refuses.get(model_name)
    if why is not None:
        p = compiled.plan(robot, law)
        assert not p.ok and why in p.reason
        res = roboctrl.simulate(robot, law, 0.01, q0)
        assert res.backend == "numpy" and res.backend_reason == p.reason
        return
    a, b = _both(robot, law, q0=q0, dt=2e-3, disturbance=np.linspace(0.5, -0.3, robot.n))
    _agree(a, b)
    assert np.ptp(a.q, axis=0).max() > 1e-3  # the run moved
    assert a.warnings == b.warnings


# ------------------------------------------------------------------- batches and runs --
SINE = Sinusoid([0.3, -0.4], [0.5, 0.3], [1.5, 2.0], [0.0, 0.4])


def test_batched_gains_and_states_agree_and_match_single_runs():
    # members of a batch give the numbers of the same runs made one at a time
    Kp = np.linspace(50.0, 200.0, 8)[:, None, None] * np.eye(2)
    law = FeedbackLinearization(NOMINAL, Kp=Kp, Kd=20.0, reference=SINE)
    q0 = Q0 + np.linspace(-0.2, 0.2, 8)[:, None] * [1.0, -0.5]
    a, b = _both(ROBOT, law, t_final=0.5, q0=q0)
    assert a.q.shape == (501, 8, 2)
    _agree(a, b)
    for k in (2, 7):
        single = FeedbackLinearization(NOMINAL, Kp=Kp[k], Kd=20.0, reference=SINE)
        c = roboctrl.simulate(ROBOT, single, 0.5, q0[k], backend="compiled")
        np.testing.assert_array_equal(a.q[:, k], c.q)
        np.testing.assert_array_equal(a.tau[:, k], c.tau)


def test_slotine_li_batch_of_gamma_and_a_hat_agrees():
    law = SlotineLi(NOMINAL, Kp=100.0, Kd=20.0, Gamma=np.array([0.2, 1.0, 3.0])[:, None, None]
                    * np.eye(7), reference=SINE)
    a, b = _both(ROBOT, law, t_final=0.6)
    assert a.z.shape == (601, 3, 7)
    _agree(a, b)


def test_a_nominal_model_of_another_structure_than_the_plant():
    # the law's nominal model is compiled into the law's kernel, the plant's into the loop:
    # a generated 3R nominal on a Cartesian-robot plant runs compiled and agrees
    law = FeedbackLinearization(_generated(), Kp=100.0, Kd=20.0,
                                reference=Sinusoid([0.1, 0.2, 0.3], 0.2, [1.0, 2.0, 3.0]))
    _agree(*_both(CART, law, q0=[0.0, 0.1, -0.1]))


def test_feedback_linearization_error_is_the_analytic_solution():
    # independent route: with an exact model e(t) solves ë + Kd ė + Kp e = 0
    kp, kd = 100.0, 15.0
    ref = Sinusoid([0.2, -0.1], 0.4, 1.3)
    law = FeedbackLinearization(ROBOT, Kp=kp, Kd=kd, reference=ref)
    res = roboctrl.simulate(ROBOT, law, 1.0, Q0, backend="compiled")
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    for i in range(2):
        x0 = np.array([res.e[0, i], res.de[0, i]])
        for k in (100, 400, 1000):
            np.testing.assert_allclose(res.e[k, i], (expm(A * res.t[k]) @ x0)[0], atol=1e-9)


def test_pd_gravity_compensation_converges_to_the_set_point():
    law = PDGravityCompensation(ROBOT, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    res = roboctrl.simulate(ROBOT, law, 4.0, [0.0, 0.0])
    assert res.backend == "compiled" and res.backend_reason == ""  # chosen automatically
    assert res.final_error() < 1e-4


# ---------------------------------------------------------------- the parts' kernels --
KERNEL_MODELS = [ROBOT, Planar2R(l=(0.7, 0.4), m=(2.0, 1.5), dc=(0.3, 0.2)),
                 CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1, fv=(0.4, 0.1)), ARM,
                 "gen3r"]


@pytest.mark.parametrize("robot", KERNEL_MODELS, ids=["2r", "2r-other", "cart2", "arm3",
                                                      "gen3r"])
def test_model_kernels_match_the_model_methods(robot, rng):
    robot = model(robot)[0] if isinstance(robot, str) else robot
    mk = robot.kernel()
    n, p = robot.n, mk.p
    assert mk.n == n
    for _ in range(5):
        q, dq, dqr, ddqr, tau = rng.uniform(-2, 2, (5, n))
        checks = {
            "inertia": ((q,), robot.inertia(q)),
            "coriolis_matrix": ((q, dq), robot.coriolis_matrix(q, dq)),
            "gravity": ((q,), robot.gravity(q)),
            "friction": ((dq,), robot.friction(dq)),
            "forward_kinematics": ((q,), robot.forward_kinematics(q)),
            "jacobian": ((q,), robot.jacobian(q)),
            "jacobian_dot": ((q, dq), robot.jacobian_dot(q, dq)),
            "regressor": ((q, dq, dqr, ddqr), robot.regressor(q, dq, dqr, ddqr)),
        }
        for name, (args, want) in checks.items():
            fn = getattr(mk, name)
            if fn is None:  # (PlanarArm: no regressor kernel)
                continue
            out = np.full(np.shape(want), np.nan)
            fn(*args, p, out)
            np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-13, err_msg=name)
        ddq = np.full(n, np.nan)
        mk.forward_dynamics(q, dq, tau, p, ddq, np.zeros(max(mk.work, 1)), False)
        np.testing.assert_allclose(ddq, robot.forward_dynamics(q, dq, tau), rtol=1e-12,
                                   atol=1e-12)


@pytest.mark.parametrize("robot", [ROBOT, KERNEL_MODELS[2], "gen3r"], ids=["2r", "cart2",
                                                                           "gen3r"])
def test_regressor_kernel_times_parameters_is_inverse_dynamics(robot, rng):
    robot = model(robot)[0] if isinstance(robot, str) else robot
    mk, n = robot.kernel(), robot.n
    q, dq, ddq = rng.uniform(-2, 2, (3, n))
    Y = np.empty((n, mk.regressor_columns))
    mk.regressor(q, dq, dq, ddq, mk.p, Y)
    np.testing.assert_allclose(Y @ robot.parameters, robot.inverse_dynamics(q, dq, ddq),
                               rtol=1e-12, atol=1e-12)


ELLIPSE = Ellipse([1.0, 0.5], 0.3, 0.2, 1.0, phase=0.3, tilt=0.4, omega_final=3.0,
                  ramp_time=0.5)
CIRCLE = Circle([1.0, 0.5], 0.3, 2.0)
SEGMENT = Segment([1.0, 0.8], [0.6, 1.2], T=0.5, t0=0.1)


@pytest.mark.parametrize("ref", [
    Constant([0.6, 0.2]), Cubic([0.3, -0.4], [1.0, 0.5], T=0.6, t0=0.1),
    Polynomial([0.3, -0.4], [0.0, 0.8], T=0.6, t0=0.05, degree=9), SINE,
    Waypoints([0.0, 0.7], [[0.3, -0.4], [0.8, 0.1]]), ELLIPSE, CIRCLE, SEGMENT],
    ids=["constant", "cubic", "nonic", "sinusoid", "waypoints2", "ellipse", "circle",
         "segment"])
def test_reference_kernels_match_the_references(ref):
    # the kernel against the reference's own derivatives, inside and outside its time
    # span, up to its order (the jerk, which the task frame needs, for order 3)
    rk = ref.kernel()
    n, P = rk.n, rk.params.rows(())[0]
    assert n == ref.n and rk.order in (2, 3)
    out = np.full(4 * n, np.nan)
    for t in (-0.3, 0.0, 0.13, 0.37, 0.6, 2.5):
        rk.fn(t, P, out)
        want = ref.derivatives(np.asarray(t), rk.order)
        for k in range(rk.order + 1):
            np.testing.assert_allclose(out[k * n:(k + 1) * n], want[k], rtol=1e-13,
                                       atol=1e-13, err_msg=f"order {k}")


# ----------------------------------------------------------------------------- failures --
def _fail(robot, law, backend, t_final=3.0, q0=Q0, **kw):
    with pytest.raises(SimulationError, match="simulation diverged (at t = |in )") as info:
        roboctrl.simulate(robot, law, t_final, q0, backend=backend, **kw)
    return info.value


def test_torque_bound_stops_like_the_numpy_path():
    law = PD(Kp=400.0, Kd=5.0, q_d=[1.5, 1.0])
    ea = _fail(ROBOT, law, "compiled", torque_bound=300.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=300.0)
    assert "torque_bound = 300" in str(ea)
    assert str(ea) == str(eb) and ea.time == eb.time == 0.0
    law = PID(Kp=50.0, Ki=200.0, Kd=5.0, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", torque_bound=80.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=80.0)
    assert ea.time == eb.time > 0 and str(ea) == str(eb)
    assert ea.result.backend == "compiled" and len(ea.result.t) == len(eb.result.t)
    np.testing.assert_allclose(ea.result.q, eb.result.q, atol=TOL)
    np.testing.assert_allclose(ea.torque, eb.torque, atol=TOL)


def test_state_bound_and_non_finite_state_are_reported():
    # a weak PD lets the arm fall under gravity: |dq| leaves the bound
    law = PD(Kp=1e-6, Kd=1e-6, q_d=[0, 0])
    ea = _fail(ROBOT, law, "compiled", t_final=5.0, state_bound=3.0)
    eb = _fail(ROBOT, law, "numpy", t_final=5.0, state_bound=3.0)
    assert "state_bound = 3" in str(ea) and ea.time == eb.time > 0
    np.testing.assert_allclose(ea.state, eb.state, atol=TOL)
    # a huge step makes RK4 blow up to non-finite numbers (member loop: an unbounded state)
    law = PD(Kp=1e6, Kd=1e3, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", t_final=5.0, dt=0.05, state_bound=float("inf"))
    with np.errstate(all="ignore"):
        eb = _fail(ROBOT, law, "numpy", t_final=5.0, dt=0.05, state_bound=float("inf"))
    assert "non-finite" in str(ea)
    assert ea.time == eb.time and str(ea) == str(eb)


def test_one_diverging_member_is_named_and_the_others_run_to_the_end():
    Kp = np.array([50.0, 400.0, 100.0])[:, None, None] * np.eye(2)
    law = PD(Kp=Kp, Kd=5.0, q_d=[1.0, 0.5])
    ea = _fail(ROBOT, law, "compiled", torque_bound=200.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=200.0)
    assert str(ea) == str(eb) and "[1] at t = 0 s" in str(ea)
    for e in (ea, eb):
        np.testing.assert_array_equal(e.result.diverged, [False, True, False])
        assert e.result.t[-1] == 3.0 and np.all(np.isfinite(e.result.q[:, [0, 2]]))


# -------------------------------------------------------------------- the 2R lane loop --
def test_lane_sincos_matches_libm(rng):
    # the vectorisable sine and cosine of the lane loop against libm, to a few ulp, over
    # the whole range it serves, near the multiples of π/2 (where the reduction matters)
    # and at small angles
    k = np.concatenate([np.arange(-40, 41), rng.integers(-10**6, 10**6, 2000)])
    x = np.concatenate([
        rng.uniform(-lanes.LANE_ANGLE_MAX, lanes.LANE_ANGLE_MAX, 20000),
        rng.uniform(-10.0, 10.0, 20000), k * (np.pi / 2),
        k * (np.pi / 2) + rng.uniform(-1e-6, 1e-6, k.size), [0.0, -0.0, 1e-300, 1e-9]])
    x = x[np.abs(x) < lanes.LANE_ANGLE_MAX]
    s_scale = np.spacing(np.maximum(np.abs(np.sin(x)), 1e-300))
    c_scale = np.spacing(np.maximum(np.abs(np.cos(x)), 1e-300))
    # the plain-Python form, and compiled with the loop's contraction (fused multiply-adds
    # round differently: the two may differ in the last bit, both within 4 ulp)
    for fn in (lanes._lane_sincos, lanes.lane_sincos):
        s, c = np.array([fn(v) for v in x]).T
        assert np.max(np.abs(s - np.sin(x)) / s_scale) <= 4
        assert np.max(np.abs(c - np.cos(x)) / c_scale) <= 4


@pytest.fixture
def lane_runs(monkeypatch):
    """How many runs of a test went through the lane loop (the others: the member loop)."""
    seen = []
    run = lanes.run

    def spy(*a, **k):
        seen.append(1)
        return run(*a, **k)

    monkeypatch.setattr(lanes, "run", spy)
    return seen


@pytest.mark.parametrize("B", [1, 5, LANES + 1])
def test_lane_loop_blocks_of_any_size_agree_with_numpy_and_single_runs(B, lane_runs):
    # a block with spare lanes (1, 5), and a full block plus one member: every member
    # as the numpy path has it, as the member loop has it, and bit-identical to the same
    # run alone (its lane does not matter); per-member gain matrices, initial states and
    # disturbances
    s = np.linspace(0.0, 1.0, B)
    Kp = (60.0 + 80.0 * s)[:, None, None] * np.eye(2) + 5.0 * s[:, None, None]
    Kd = (10.0 + 5.0 * s)[:, None, None] * np.array([[1.0, 0.2], [0.2, 0.8]])
    dist = np.stack([0.5 * s, -0.3 * s], axis=-1)
    law = PDGravityCompensation(NOMINAL, Kp=Kp, Kd=Kd, q_d=[0.6, 0.2])
    q0 = Q0 + s[:, None] * [0.1, -0.2]
    a, b = _both(ROBOT, law, t_final=0.4, q0=q0, disturbance=dist)
    assert len(lane_runs) == 1
    _agree(a, b)
    # the member loop (a state bound beyond the exact range of the lane sine) agrees
    m = roboctrl.simulate(ROBOT, law, 0.4, q0, backend="compiled", disturbance=dist,
                          state_bound=1e9)
    assert len(lane_runs) == 1
    _agree(a, m)
    for k in sorted({0, B // 2, B - 1}):
        one = PDGravityCompensation(NOMINAL, Kp=Kp[k], Kd=Kd[k], q_d=[0.6, 0.2])
        c = roboctrl.simulate(ROBOT, one, 0.4, q0[k], backend="compiled", disturbance=dist[k])
        np.testing.assert_array_equal(a.q[:, k], c.q)
        np.testing.assert_array_equal(a.tau[:, k], c.tau)


def test_lane_loop_serves_the_2r_joint_laws_and_the_member_loop_the_rest(lane_runs):
    laws = {c.law: _build(c, "2r", "sinusoid" if "sinusoid" in c.refs else c.refs[0])[1]
            for c in CASES}
    for name in ("PD", "PDGravityCancellation", "PID", "FeedbackLinearization", "PadenPanja"):
        assert lanes.accepts(ROBOT.kernel(), laws[name].kernel(2), 1e6), name
        roboctrl.simulate(ROBOT, laws[name], 0.05, Q0, backend="compiled")
    assert len(lane_runs) == 5
    # Slotine–Li (its adaptive state), a user's law, the Cartesian laws, a state bound
    # beyond the exact range of the lane sine, and a law on another robot run member by
    # member
    for name in ("SlotineLi", "SaturatedPD", "CartesianFeedbackLinearization"):
        assert not lanes.accepts(ROBOT.kernel(), laws[name].kernel(2), 1e6), name
        roboctrl.simulate(ROBOT, laws[name], 0.05, Q0, backend="compiled")
    roboctrl.simulate(ROBOT, laws["PD"], 0.05, Q0, backend="compiled", state_bound=1e9)
    roboctrl.simulate(ARM, PD(50.0, 10.0, [0.1, 0.2, 0.3]), 0.05, [0.0, 0.0, 0.0],
                      backend="compiled")
    assert len(lane_runs) == 5


def test_a_member_failing_in_the_second_lane_block_stops_the_batch_like_numpy(lane_runs):
    # LANES + 5 members: one full block and one of 5; member LANES + 2 winds its integral up
    # and leaves the torque bound first; then every member but one diverges to huge states
    # (state bound, lane loop)
    B = LANES + 5
    Ki = np.full(B, 20.0)
    Ki[LANES + 2] = 200.0
    law = PID(Kp=50.0, Ki=Ki[:, None, None] * np.eye(2), Kd=5.0, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", torque_bound=80.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=80.0)
    assert str(ea) == str(eb) and ea.time == eb.time > 0
    assert ea.result.q.shape == eb.result.q.shape and ea.result.q.shape[1] == B
    np.testing.assert_allclose(ea.result.q, eb.result.q, rtol=0, atol=TOL)
    Kp = np.full(B, 1e6)
    Kp[3] = 50.0
    law = PD(Kp=Kp[:, None, None] * np.eye(2), Kd=1e3, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", t_final=5.0, dt=0.05)
    with np.errstate(all="ignore"):
        eb = _fail(ROBOT, law, "numpy", t_final=5.0, dt=0.05)
    assert "state_bound" in str(ea) and str(ea) == str(eb) and ea.time == eb.time
    assert len(lane_runs) == 2


# ---------------------------------------------------- fallbacks and the backend's reason --
class _MyLaw:
    state_size = 0

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        return -10.0 * np.asarray(q) - 2.0 * np.asarray(dq)

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


class _Env:
    def generalized_force(self, robot, q, dq):
        return np.zeros_like(q)


class _MyRobot(Planar2R):
    kernel = None  # a model of the user's without a compiled form


_PD = PD(Kp=50.0, Kd=10.0, q_d=[0.5, 0.5])
FALLBACKS = [
    (dict(method="adaptive"), "method='adaptive' runs on the numpy path"),
    (dict(disturbance=lambda t, q, dq: np.zeros(2)), "callable disturbance"),
    (dict(environment=_Env()), "environment"),
    (dict(law=_MyLaw()), "the law _MyLaw has no compiled kernel"),
    (dict(robot=_MyRobot()), "the robot model _MyRobot has no compiled kernel"),
    (dict(law=PDGravityCancellation(_MyRobot(), 50.0, 10.0, [0.5, 0.5])),
     "the nominal model _MyRobot of PDGravityCancellation has no compiled kernel"),
    (dict(law=CartesianFeedbackLinearization(CART, 100.0, 20.0, CIRCLE,
                                             null_space=lambda t, q, dq: -np.asarray(dq)),
          robot=CART, q0=[0.0, 0.1, -0.1]), "null-space term"),
    (dict(law=TaskFrameControl(ROBOT, 100.0, 20.0, Ellipse([1.0, 0.5], 0.3, 0.2, 1.0,
                                                           omega_final=-1.0, ramp_time=1.0))),
     "phase speed may vanish"),
]


@pytest.mark.parametrize("case, match", FALLBACKS, ids=[m for _, m in FALLBACKS])
def test_unsupported_parts_are_named_and_fall_back(case, match):
    case = dict(case)
    law, robot = case.pop("law", _PD), case.pop("robot", ROBOT)
    q0, method = case.pop("q0", Q0), case.pop("method", "rk4")
    p = compiled.plan(robot, law, method=method, **case)
    assert not p.ok and match in p.reason
    with pytest.raises(ModelError) as info:
        roboctrl.simulate(robot, law, 0.01, q0, backend="compiled", method=method, **case)
    assert str(info.value) == f"backend='compiled': {p.reason}"
    res = roboctrl.simulate(robot, law, 0.01, q0, method=method, **case)
    assert res.backend == "numpy" and res.backend_reason == p.reason


def test_the_result_says_why_it_ran_on_the_numpy_path():
    assert roboctrl.simulate(ROBOT, _PD, 0.01, Q0).backend_reason == ""
    res = roboctrl.simulate(ROBOT, _MyLaw(), 0.01, Q0)
    assert res.backend_reason == ("the law _MyLaw has no compiled kernel (a part opts in with "
                                  "a kernel() method, see docs/extending.md)")
    res = roboctrl.simulate(ROBOT, _PD, 0.01, Q0, backend="numpy")
    assert res.backend == "numpy" and res.backend_reason == "backend='numpy' was asked for"
    res = roboctrl.simulate(ROBOT, _PD, 0.01, Q0, method="adaptive")
    assert res.backend_reason == ("method='adaptive' runs on the numpy path (the compiled "
                                  "loop is fixed-step RK4)")


def test_the_command_line_prints_the_reason_once(tmp_path, capsys):
    from roboctrl.cli.main import main

    base = ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 50\nKd = 10\nq_d = [0.5, 0.5]\n"
            "[simulation]\nt_final = 0.05\nq0 = [0, 0]\n")
    f = tmp_path / "s.toml"
    f.write_text(base)
    assert main(["simulate", str(f)]) == 0
    out = capsys.readouterr().out
    assert "backend: compiled" in out and "reason" not in out
    f.write_text(base + "method = 'adaptive'\n")
    assert main(["simulate", str(f)]) == 0
    lines = capsys.readouterr().out.splitlines()
    why = [ln for ln in lines if "method='adaptive' runs on the numpy path" in ln]
    assert len(why) == 1 and why[0].split(":", 1)[0].strip() == "backend_reason"
    assert lines.index(why[0]) == 1 + next(i for i, ln in enumerate(lines)
                                           if ln.strip() == "backend: numpy")
    assert main(["simulate", str(f), "--json"]) == 0
    assert '"backend_reason": "method=' in capsys.readouterr().out


# ------------------------------------------------------------------ iterative learning --
def test_iterative_learning_trial_agrees_with_numpy():
    # a batch of learning gains with a batch of learnt feedforwards
    law = IterativeLearning(Kp=60.0, Kd=[30.0, 8.0], gamma=np.array([2.0, 3.0]), q_d=[0.8, 0.3],
                            u_prev=[[5.0, 1.0], [4.0, 2.0]], iteration=2)
    a, b = _both(ROBOT, law, t_final=0.5)
    assert a.q.shape == (501, 2, 2)
    _agree(a, b)
    # u(0) = γ K_P (q_d − q0) + u_{i−1} at rest, by hand
    want = np.array([[2.0], [3.0]]) * 60.0 * (np.array([0.8, 0.3]) - Q0) + [[5.0, 1.0], [4.0, 2.0]]
    np.testing.assert_allclose(a.tau[0], want, rtol=1e-14)


def test_run_iterative_learning_runs_compiled_and_matches_numpy():
    law = IterativeLearning(Kp=60.0, Kd=[30.0, 8.0], gamma=2.0, q_d=[0.8, 0.3])
    kw = dict(trials=3, settle_time=3.0, tol=1e-9, dt=2e-3, keep_results=True)
    a = run_iterative_learning(ROBOT, law, [0.0, 0.0], **kw)
    b = run_iterative_learning(ROBOT, law, [0.0, 0.0], backend="numpy", **kw)
    assert [r.backend for r in a.results] == ["compiled"] * 3
    assert [r.backend for r in b.results] == ["numpy"] * 3
    np.testing.assert_allclose(a.errors, b.errors, rtol=0, atol=TOL)
    np.testing.assert_allclose(a.feedforward, b.feedforward, rtol=0, atol=TOL)
    # independent route: at a rest point the update is the robot's gravity there,
    # u_i = γK_P(q_d − q_i) + u_{i−1} = g(q_i); the trials have settled to ‖q̇‖ < 1e-7
    assert np.all(a.residual_speed < 1e-7)
    np.testing.assert_allclose(a.feedforward[1:], ROBOT.gravity(a.rest_points), atol=1e-5)
    assert a.errors[-1] < 0.2 * a.errors[0]  # and it learns


# ---------------------------------------------------------------------- Cartesian laws --
Q0_TASK = np.array([0.3, 0.9])


def test_task_frame_batch_matches_single_runs():
    kp = np.linspace(100.0, 300.0, 8)[:, None, None] * np.diag([1.0, 2.0])
    law = TaskFrameControl(NOMINAL, kp, [20.0, 40.0], ELLIPSE)
    a = roboctrl.simulate(ROBOT, law, 0.6, Q0_TASK, backend="compiled")
    single = TaskFrameControl(NOMINAL, kp[5], [20.0, 40.0], ELLIPSE)
    c = roboctrl.simulate(ROBOT, single, 0.6, Q0_TASK, backend="compiled")
    assert a.q.shape == (601, 8, 2)
    np.testing.assert_array_equal(a.q[:, 5], c.q)


@pytest.mark.parametrize("law", [
    CartesianFeedbackLinearization(ROBOT, 100.0, 20.0, Circle([1.0, 0.5], 0.95, 2.0),
                                   damping_threshold=0.2, damping=0.1),
    TaskFrameControl(ROBOT, [100.0, 100.0], [20.0, 20.0], Circle([1.0, 0.5], 0.95, 2.0),
                     damping_threshold=0.2, damping=0.1),
], ids=["cfl", "tfc"])
def test_cartesian_laws_agree_through_the_damped_region(law):
    # the circle leaves the reach of the arm (|c| + r > l1 + l2): the damped inverse acts
    a, b = _both(ROBOT, law, t_final=0.7, q0=Q0_TASK)
    _agree(a, b)
    mu = law.singularity_measure(a.q)
    assert mu.min() < law.damping_threshold and mu[0] > law.damping_threshold
    assert len(a.warnings) == 1 and "damped least-squares inverse was active" in a.warnings[0]
    assert a.warnings == b.warnings


def _task_error_is_analytic(robot, res, ref, kp, kd, samples):
    """e = p_d − p solves ë + Kd ė + Kp e = 0 (the first two task coordinates)."""
    p = robot.forward_kinematics(res.q)[:, :2]
    dp = np.einsum("tij,tj->ti", robot.jacobian(res.q), res.dq)[:, :2]
    pd, dpd, _ = ref.evaluate(res.t)
    e, de = pd - p, dpd - dp
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    for i in range(2):
        for k in samples:
            np.testing.assert_allclose(e[k, i], (expm(A * res.t[k]) @ [e[0, i], de[0, i]])[0],
                                       atol=1e-9)


def test_cartesian_feedback_linearization_error_is_the_analytic_solution():
    # independent route: with an exact model the task error obeys the imposed dynamics
    law = CartesianFeedbackLinearization(ROBOT, 100.0, 15.0, ELLIPSE)
    res = roboctrl.simulate(ROBOT, law, 1.0, Q0_TASK, backend="compiled")
    _task_error_is_analytic(ROBOT, res, ELLIPSE, 100.0, 15.0, (100, 400, 1000))


def test_cartesian_law_null_space_damping_on_a_redundant_robot():
    law = CartesianFeedbackLinearization(CART, 100.0, 20.0, Circle([0.1, 0.2], 0.3, 2.0),
                                         null_space=JointDamping(3.0))
    q0, dq0 = [0.0, 0.1, -0.1], [0.0, 0.0, 1.0]
    a = roboctrl.simulate(CART, law, 1.0, q0, dq0, backend="compiled")
    b = roboctrl.simulate(CART, law, 1.0, q0, dq0, backend="numpy")
    _agree(a, b)
    # independent route: J = [I 0], so the null-space joint obeys q̈3 = −K0 q̇3 exactly
    np.testing.assert_allclose(a.dq[:, 2], np.exp(-3.0 * a.t), atol=1e-9)


def test_redundant_planar_arm_cartesian_law_with_null_space():
    ref = Circle([1.2, 0.6], 0.3, 2.0)
    law = CartesianFeedbackLinearization(ARM, 100.0, 20.0, ref, null_space=JointDamping(2.0))
    q0, dq0 = [0.3, 0.6, -0.4], [0.0, 0.0, 0.5]
    a = roboctrl.simulate(ARM, law, 0.6, q0, dq0, backend="compiled")
    b = roboctrl.simulate(ARM, law, 0.6, q0, dq0, backend="numpy")
    _agree(a, b)
    assert np.ptp(a.q[:, 2]) > 1e-2 and not a.warnings
    # independent route: the null-space term does not reach the task (J P = 0), so with
    # the exact model the task error obeys the imposed dynamics
    _task_error_is_analytic(ARM, a, ref, 100.0, 20.0, (100, 300, 600))


@pytest.mark.parametrize("robot", ["2r", "gen3r"])
def test_deprecated_model_kernels_still_computes_the_inertia(robot, rng):
    """`simulation.kernels.model_kernels` (deprecated) hands out callables that compute what
    the model's method does, also for a generated model (whose compiled kernel is machine
    code without a plain-Python body)."""
    from roboctrl.simulation.kernels import model_kernels

    robot = model(robot)[0] if robot == "gen3r" else ROBOT
    with pytest.warns(DeprecationWarning, match=r"model\.kernel\(\)"):
        fns, p = model_kernels(robot)
    q = rng.uniform(-2, 2, robot.n)
    out = np.full((robot.n, robot.n), np.nan)
    fns["inertia"](q, p, out)
    np.testing.assert_allclose(out, robot.inertia(q), rtol=1e-13, atol=1e-13)
