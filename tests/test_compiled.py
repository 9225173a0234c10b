"""The compiled fast path: same results as the numpy reference path, same failures.

Every supported (robot, law, reference) combination is run through both backends and
compared sample by sample to 1e-10 (the Cartesian laws also through the damped region
near a singularity, with the same warnings); the model kernels are checked against the
models' own methods; closed-form solutions of the imposed error dynamics check the
compiled runs by an independent route; divergence is reported like the numpy path;
unsupported parts fall back. Each (robot, nominal, law, reference) combination compiles
its own loop, so the cases below share combinations where they can (cold-cache cost).
"""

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
from roboctrl.models import CartesianRobot, Planar2R, PlanarArm
from roboctrl.simulation import compiled, kernels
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

ROBOT = Planar2R(fv=(0.3, 0.2))
NOMINAL = ROBOT.with_parameters(m=(1.3, 0.7), fv=(0.1, 0.4))  # a wrong nominal model
Q0 = np.array([0.3, -0.4])
REFS = {
    "cubic": Cubic([0.3, -0.4], [1.0, 0.5], T=0.6, t0=0.1),
    "quintic": Quintic([0.3, -0.4], [-0.5, 0.9], T=0.5),
    "septic": Polynomial([0.3, -0.4], [0.9, 0.0], T=0.5, degree=7),
    "nonic": Polynomial([0.3, -0.4], [0.0, 0.8], T=0.6, t0=0.05, degree=9),
    "sinusoid": Sinusoid([0.3, -0.4], [0.5, 0.3], [1.5, 2.0], [0.0, 0.4]),
    "waypoints2": Waypoints([0.0, 0.7], [[0.3, -0.4], [0.8, 0.1]]),
}


def _laws(robot, nominal, ref):
    q_d = [0.6, 0.2] if robot.n == 2 else np.linspace(0.2, 0.5, robot.n)
    return {
        "PD": PD(Kp=[60.0, 40.0][: robot.n] if robot.n == 2 else 50.0, Kd=12.0, q_d=q_d),
        "PDGravityCancellation": PDGravityCancellation(nominal, Kp=50.0, Kd=[10.0] * robot.n,
                                                       q_d=q_d),
        "PDGravityCompensation": PDGravityCompensation(nominal, Kp=80.0, Kd=15.0, q_d=q_d),
        "PID": PID(Kp=80.0, Ki=30.0, Kd=15.0, q_d=ref),
        "FeedbackLinearization": FeedbackLinearization(nominal, Kp=100.0, Kd=20.0, reference=ref),
        "PadenPanja": PadenPanja(nominal, Kp=100.0, Kd=20.0, reference=ref),
        "SlotineLi": SlotineLi(nominal, Kp=100.0, Kd=20.0, Gamma=0.8, reference=ref),
    }


def _both(robot, law, t_final=0.5, q0=Q0, **kw):
    a = roboctrl.simulate(robot, law, t_final, q0, backend="compiled", **kw)
    b = roboctrl.simulate(robot, law, t_final, q0, backend="numpy", **kw)
    assert a.backend == "compiled" and b.backend == "numpy"
    return a, b


def _agree(a, b):
    assert a.q.shape == b.q.shape and a.z.shape == b.z.shape
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("q", "dq", "z", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=TOL,
                                   err_msg=name)


@pytest.mark.parametrize("law_name", list(_laws(ROBOT, NOMINAL, REFS["sinusoid"])))
def test_every_law_agrees_with_numpy_2r(law_name):
    law = _laws(ROBOT, NOMINAL, REFS["sinusoid"])[law_name]
    a, b = _both(ROBOT, law, disturbance=[0.5, -0.3])
    _agree(a, b)
    assert np.ptp(a.q[:, 0]) > 1e-2  # the run moved


@pytest.mark.parametrize("ref_name", list(REFS))
def test_every_reference_agrees_with_numpy(ref_name):
    # (Constant: see test_reference_kernels_match_the_references; each reference kind
    # compiles its own loop)
    law = FeedbackLinearization(NOMINAL, Kp=100.0, Kd=20.0, reference=REFS[ref_name])
    _agree(*_both(ROBOT, law, t_final=0.8))


@pytest.mark.parametrize("law_name", ["FeedbackLinearization", "SlotineLi"])
def test_cartesian_robot_agrees_with_numpy(law_name):
    # M, S, g, F_v and the forward dynamics (FL), the regressor (Slotine–Li); PD and PID
    # call no kernel these do not
    robot = CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=2, fv=(0.5, 0.0, 0.2))
    nominal = robot.with_parameters(m=(1.5, 1.2, 0.4))
    ref = Sinusoid([0.1, 0.2, 0.3], 0.2, [1.0, 2.0, 3.0])
    law = _laws(robot, nominal, ref)[law_name]
    _agree(*_both(robot, law, q0=[0.0, 0.1, -0.1]))


def test_batched_gains_and_states_agree_and_match_single_runs():
    # members of a batch give the numbers of the same runs made one at a time
    Kp = np.linspace(50.0, 200.0, 8)[:, None, None] * np.eye(2)
    law = FeedbackLinearization(NOMINAL, Kp=Kp, Kd=20.0, reference=REFS["sinusoid"])
    q0 = Q0 + np.linspace(-0.2, 0.2, 8)[:, None] * [1.0, -0.5]
    a, b = _both(ROBOT, law, t_final=0.5, q0=q0)
    assert a.q.shape == (501, 8, 2)
    _agree(a, b)
    for k in (2, 7):
        single = FeedbackLinearization(NOMINAL, Kp=Kp[k], Kd=20.0, reference=REFS["sinusoid"])
        c = roboctrl.simulate(ROBOT, single, 0.5, q0[k], backend="compiled")
        np.testing.assert_array_equal(a.q[:, k], c.q)
        np.testing.assert_array_equal(a.tau[:, k], c.tau)


def test_task_frame_batch_matches_single_runs():
    kp = np.linspace(100.0, 300.0, 8)[:, None, None] * np.diag([1.0, 2.0])
    law = TaskFrameControl(NOMINAL, kp, [20.0, 40.0], ELLIPSE)
    a = roboctrl.simulate(ROBOT, law, 0.6, Q0_TASK, backend="compiled")
    single = TaskFrameControl(NOMINAL, kp[5], [20.0, 40.0], ELLIPSE)
    c = roboctrl.simulate(ROBOT, single, 0.6, Q0_TASK, backend="compiled")
    assert a.q.shape == (601, 8, 2)
    np.testing.assert_array_equal(a.q[:, 5], c.q)


def test_slotine_li_batch_of_gamma_and_a_hat_agrees():
    law = SlotineLi(NOMINAL, Kp=100.0, Kd=20.0, Gamma=np.array([0.2, 1.0, 3.0])[:, None, None]
                    * np.eye(7), reference=REFS["sinusoid"])
    a, b = _both(ROBOT, law, t_final=0.6)
    assert a.z.shape == (601, 3, 7)
    _agree(a, b)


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
    assert res.backend == "compiled"  # chosen automatically
    assert res.final_error() < 1e-4


# ------------------------------------------------------------------------ model kernels --
@pytest.mark.parametrize("robot", [ROBOT, Planar2R(l=(0.7, 0.4), m=(2.0, 1.5), dc=(0.3, 0.2)),
                                   CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1,
                                                  fv=(0.4, 0.1))])
def test_model_kernels_match_the_model_methods(robot, rng):
    ker, p = kernels.model_kernels(robot)
    n = robot.n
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
            "forward_dynamics": ((q, dq, tau), robot.forward_dynamics(q, dq, tau)),
        }
        for name, (args, want) in checks.items():
            out = np.full(np.shape(want), np.nan)
            ker[name](*args, p, out)
            np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-13, err_msg=name)
        # and the jitted versions (what the loop calls) agree with the plain ones
        out = np.empty((n, n))
        getattr(kernels, ("r2_" if n == 2 and isinstance(robot, Planar2R) else "cart_")
                + "inertia")(q, p, out)
        np.testing.assert_allclose(out, robot.inertia(q), rtol=1e-13)


@pytest.mark.parametrize("ref", [Constant([0.6, 0.2]), REFS["nonic"], REFS["sinusoid"],
                                 Ellipse([1.0, 0.5], 0.3, 0.2, 1.0, phase=0.3,
                                                        tilt=0.4, omega_final=3.0,
                                                        ramp_time=0.5),
                                 Segment([1.0, 0.8], [0.6, 1.2], T=0.5, t0=0.1)],
                         ids=["constant", "nonic", "sinusoid", "ellipse", "segment"])
def test_reference_kernels_match_the_references(ref):
    # the compiled kernel against the reference's own evaluation, inside and outside its
    # time span (up to the jerk for the ellipse, which the task frame needs)
    code, rp = compiled._reference_params(ref, ref.n)
    fn = getattr(kernels, kernels.REF_KERNELS[code])
    W = np.full((kernels.W_ROWS, 2), np.nan)
    rows = (kernels.R_R, kernels.R_DR, kernels.R_DDR, kernels.R_J)
    order = 3 if code == kernels.REF_ELLIPSE else 2
    for t in (-0.3, 0.0, 0.13, 0.37, 0.6, 2.5):
        fn(rp, ref.n, t, W)
        want = ref.derivatives(np.asarray(t), order)
        for k in range(order + 1):
            np.testing.assert_allclose(W[rows[k], : ref.n], want[k], rtol=1e-13, atol=1e-13)


def test_regressor_kernel_times_parameters_is_inverse_dynamics(rng):
    ker, p = kernels.model_kernels(ROBOT)
    q, dq, ddq = rng.uniform(-2, 2, (3, 2))
    Y = np.empty((2, 7))
    ker["regressor"](q, dq, dq, ddq, p, Y)
    np.testing.assert_allclose(Y @ ROBOT.parameters, ROBOT.inverse_dynamics(q, dq, ddq),
                               rtol=1e-12)


# ----------------------------------------------------------------------------- failures --
def _fail(robot, law, backend, t_final=3.0, q0=Q0, **kw):
    with pytest.raises(SimulationError, match="simulation diverged at t = ") as info:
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
    # a huge step makes RK4 blow up to non-finite numbers
    law = PD(Kp=1e6, Kd=1e3, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", t_final=5.0, dt=0.05, state_bound=float("inf"))
    with np.errstate(all="ignore"):
        eb = _fail(ROBOT, law, "numpy", t_final=5.0, dt=0.05, state_bound=float("inf"))
    assert "non-finite" in str(ea)
    assert ea.time == eb.time and str(ea) == str(eb)


def test_one_diverging_member_stops_the_batch_at_its_time():
    Kp = np.array([50.0, 400.0, 100.0])[:, None, None] * np.eye(2)
    law = PD(Kp=Kp, Kd=5.0, q_d=[1.0, 0.5])
    ea = _fail(ROBOT, law, "compiled", torque_bound=200.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=200.0)
    assert str(ea) == str(eb)


# -------------------------------------------------------------------- the 2R lane loop --
def test_lane_sincos_matches_libm(rng):
    # the vectorisable sine and cosine of the lane loop against libm, to a few ulp, over
    # the whole range it serves, near the multiples of π/2 (where the reduction matters)
    # and at small angles
    k = np.concatenate([np.arange(-40, 41), rng.integers(-10**6, 10**6, 2000)])
    x = np.concatenate([
        rng.uniform(-kernels.LANE_ANGLE_MAX, kernels.LANE_ANGLE_MAX, 20000),
        rng.uniform(-10.0, 10.0, 20000), k * (np.pi / 2),
        k * (np.pi / 2) + rng.uniform(-1e-6, 1e-6, k.size), [0.0, -0.0, 1e-300, 1e-9]])
    x = x[np.abs(x) < kernels.LANE_ANGLE_MAX]
    f = kernels.lane_sincos.py_func
    s, c = np.array([f(v) for v in x]).T
    scale = np.spacing(np.maximum(np.abs(np.sin(x)), 1e-300))
    assert np.max(np.abs(s - np.sin(x)) / scale) <= 4
    scale = np.spacing(np.maximum(np.abs(np.cos(x)), 1e-300))
    assert np.max(np.abs(c - np.cos(x)) / scale) <= 4
    # and compiled, as the loop runs it
    from numba import njit

    @njit
    def both(x):
        s, c = np.empty_like(x), np.empty_like(x)
        for i in range(x.size):
            s[i], c[i] = kernels.lane_sincos(x[i])
        return s, c

    sj, cj = both(x)
    np.testing.assert_array_equal(sj, s)
    np.testing.assert_array_equal(cj, c)


@pytest.fixture
def which_loop(monkeypatch):
    """The compiled loops the runs of a test went through ("lanes" or "members")."""
    seen = []
    lanes, members = compiled._run_lanes, compiled._run

    def spy(name, fn):
        def run(*a, **k):
            seen.append(name)
            return fn(*a, **k)
        return run

    monkeypatch.setattr(compiled, "_run_lanes", spy("lanes", lanes))
    monkeypatch.setattr(compiled, "_run", spy("members", members))
    return seen


@pytest.mark.parametrize("B", [1, 5, 33])
def test_lane_loop_blocks_of_any_size_agree_with_numpy_and_single_runs(B, which_loop):
    # a block with spare lanes (1, 5), and a full block plus one member (33): every member
    # as the numpy path has it, and bit-identical to the same run alone (its lane does not
    # matter); per-member gain matrices, initial states and disturbances
    s = np.linspace(0.0, 1.0, B)
    Kp = (60.0 + 80.0 * s)[:, None, None] * np.eye(2) + 5.0 * s[:, None, None]
    Kd = (10.0 + 5.0 * s)[:, None, None] * np.array([[1.0, 0.2], [0.2, 0.8]])
    dist = np.stack([0.5 * s, -0.3 * s], axis=-1)
    law = PDGravityCompensation(NOMINAL, Kp=Kp, Kd=Kd, q_d=[0.6, 0.2])
    q0 = Q0 + s[:, None] * [0.1, -0.2]
    a, b = _both(ROBOT, law, t_final=0.4, q0=q0, disturbance=dist)
    assert which_loop == ["lanes"]
    _agree(a, b)
    for k in {0, B // 2, B - 1}:
        one = PDGravityCompensation(NOMINAL, Kp=Kp[k], Kd=Kd[k], q_d=[0.6, 0.2])
        c = roboctrl.simulate(ROBOT, one, 0.4, q0[k], backend="compiled", disturbance=dist[k])
        np.testing.assert_array_equal(a.q[:, k], c.q)
        np.testing.assert_array_equal(a.tau[:, k], c.tau)


def test_lane_loop_serves_the_2r_joint_laws_and_the_member_loop_the_rest(which_loop):
    ref = REFS["sinusoid"]
    laws = _laws(ROBOT, NOMINAL, ref)
    for name in ("PD", "PID", "FeedbackLinearization"):
        roboctrl.simulate(ROBOT, laws[name], 0.05, Q0, backend="compiled")
    # Slotine–Li (its adaptive state), a state bound beyond the exact range of the lane
    # sine, and a law on another robot run member by member
    roboctrl.simulate(ROBOT, laws["SlotineLi"], 0.05, Q0, backend="compiled")
    roboctrl.simulate(ROBOT, laws["PD"], 0.05, Q0, backend="compiled", state_bound=1e9)
    assert which_loop == ["lanes"] * 3 + ["members"] * 2


def test_a_member_failing_in_the_second_lane_block_stops_the_batch_like_numpy(which_loop):
    # 37 members: one block of 32 and one of 5; member 34 winds its integral up and leaves
    # the torque bound first; then every member but one diverges to huge states (state
    # bound, lane loop)
    Ki = np.full(37, 20.0)
    Ki[34] = 200.0
    law = PID(Kp=50.0, Ki=Ki[:, None, None] * np.eye(2), Kd=5.0, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", torque_bound=80.0)
    eb = _fail(ROBOT, law, "numpy", torque_bound=80.0)
    assert str(ea) == str(eb) and ea.time == eb.time > 0
    assert ea.result.q.shape == eb.result.q.shape and ea.result.q.shape[1] == 37
    np.testing.assert_allclose(ea.result.q, eb.result.q, rtol=0, atol=TOL)
    Kp = np.full(37, 1e6)
    Kp[3] = 50.0
    law = PD(Kp=Kp[:, None, None] * np.eye(2), Kd=1e3, q_d=[1.0, 1.0])
    ea = _fail(ROBOT, law, "compiled", t_final=5.0, dt=0.05)
    with np.errstate(all="ignore"):
        eb = _fail(ROBOT, law, "numpy", t_final=5.0, dt=0.05)
    assert "state_bound" in str(ea) and str(ea) == str(eb) and ea.time == eb.time
    assert which_loop == ["lanes", "lanes"]


# ------------------------------------------------------------------------ fallback plans --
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


@pytest.mark.parametrize("case, match", [
    (dict(method="adaptive"), "method='adaptive'"),
    (dict(disturbance=lambda t, q, dq: np.zeros(2)), "callable disturbance"),
    (dict(environment=_Env()), "environment"),
    (dict(law=_MyLaw()), "_MyLaw has no compiled kernel"),
    (dict(law=FeedbackLinearization(ROBOT, 50.0, 10.0,
                                    Waypoints([0, 1, 2], [[0, 0], [1, 1], [0, 1]]))),
     "Waypoints with more than two points"),
])
def test_unsupported_parts_are_named_and_fall_back(case, match):
    law = case.pop("law", PD(Kp=50.0, Kd=10.0, q_d=[0.5, 0.5]))
    method = case.pop("method", "rk4")
    p = compiled.plan(ROBOT, law, method=method, **case)
    assert not p.ok and match in p.reason
    with pytest.raises(ModelError, match="backend='compiled': .*" + match.replace("(", r"\(")):
        roboctrl.simulate(ROBOT, law, 0.01, Q0, backend="compiled", method=method, **case)
    res = roboctrl.simulate(ROBOT, law, 0.01, Q0, method=method, **case)
    assert res.backend == "numpy"


def test_unsupported_robot_model_is_named():
    class Other(Planar2R):
        pass

    p = compiled.plan(Other(), PD(Kp=50.0, Kd=10.0, q_d=[0.5, 0.5]))
    assert not p.ok and "robot model Other has no compiled kernels" in p.reason


# ------------------------------------------------------------------ generated models --
@pytest.fixture(scope="module")
def planar3():
    from roboctrl.models.symbolic import derive_robot

    return derive_robot("planar_3r").numeric()


def test_generated_model_every_law_agrees_with_numpy(planar3):
    robot = planar3
    nominal = robot.with_parameters(m2=1.3, m3=0.7, cx3=-0.4)
    q0 = np.array([0.3, -0.4, 0.2])
    ref = Sinusoid(q0, [0.5, 0.3, 0.2], [1.5, 2.0, 1.0])
    laws = [
        FeedbackLinearization(robot, Kp=100.0, Kd=20.0, reference=ref),  # exact model
        FeedbackLinearization(nominal, Kp=100.0, Kd=20.0, reference=ref),
        SlotineLi(nominal, Kp=100.0, Kd=20.0, Gamma=0.5, reference=ref),
    ]  # (the other laws call the same model kernels; each compiles its own loop)
    for law in laws:
        _agree(*_both(robot, law, t_final=0.4, q0=q0))


def test_generated_model_and_builtin_nominal_do_not_mix(planar3):
    law = PDGravityCancellation(Planar2R(), Kp=50.0, Kd=10.0, q_d=[0.2, 0.1])
    p = compiled.plan(Planar2R(), law)
    assert p.ok
    law = FeedbackLinearization(planar3, Kp=50.0, Kd=10.0, reference=[0.2, 0.1, 0.0])
    p = compiled.plan(CartesianRobot(m=(1.0, 1.0, 1.0)), law)
    assert not p.ok and "different structures" in p.reason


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
ELLIPSE = Ellipse([1.0, 0.5], 0.3, 0.2, 1.0, phase=0.3, tilt=0.4, omega_final=3.0,
                  ramp_time=0.5)
CIRCLE = Circle([1.0, 0.5], 0.3, 2.0)
SEGMENT = Segment([1.0, 0.8], [0.6, 1.2], T=0.5, t0=0.1)


def _cartesian_laws():
    # (a Segment is the Polynomial kernel of the joint references; the task frame of a
    # segment is its own branch, so TaskFrameControl runs one)
    kp = np.array([60.0, 100.0, 150.0])[:, None, None] * np.eye(2)  # a batch of gains
    return {
        "cfl-circle-batch": CartesianFeedbackLinearization(NOMINAL, kp, 20.0, CIRCLE),
        "cfl-ellipse-manipulability": CartesianFeedbackLinearization(
            NOMINAL, 100.0, 20.0, ELLIPSE, measure="manipulability"),
        "tfc-ellipse": TaskFrameControl(NOMINAL, [100.0, 400.0], [20.0, 40.0], ELLIPSE),
        "tfc-segment": TaskFrameControl(NOMINAL, [100.0, 400.0], [20.0, 40.0], SEGMENT),
        "tfc-circle-no-rotating-terms": TaskFrameControl(NOMINAL, [100.0, 400.0],
                                                         [20.0, 40.0], CIRCLE,
                                                         rotating_terms=False),
    }


@pytest.mark.parametrize("name", list(_cartesian_laws()))
def test_cartesian_laws_agree_with_numpy(name):
    law = _cartesian_laws()[name]
    a, b = _both(ROBOT, law, t_final=0.6, q0=Q0_TASK, disturbance=[0.5, -0.3])
    _agree(a, b)
    assert np.ptp(a.q[:, ..., 0]) > 1e-2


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


def test_cartesian_feedback_linearization_error_is_the_analytic_solution():
    # independent route: with an exact model e = p_d − p solves ë + Kd ė + Kp e = 0
    kp, kd = 100.0, 15.0
    law = CartesianFeedbackLinearization(ROBOT, kp, kd, ELLIPSE)
    res = roboctrl.simulate(ROBOT, law, 1.0, Q0_TASK, backend="compiled")
    p = ROBOT.forward_kinematics(res.q)
    dp = np.einsum("tij,tj->ti", ROBOT.jacobian(res.q), res.dq)
    pd, dpd, _ = ELLIPSE.evaluate(res.t)
    e, de = pd - p, dpd - dp
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    for i in range(2):
        for k in (100, 400, 1000):
            np.testing.assert_allclose(e[k, i], (expm(A * res.t[k]) @ [e[0, i], de[0, i]])[0],
                                       atol=1e-9)


def test_cartesian_law_null_space_damping_on_a_redundant_robot():
    robot = CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=1, fv=(0.5, 0.0, 0.2))
    law = CartesianFeedbackLinearization(robot, 100.0, 20.0, Circle([0.1, 0.2], 0.3, 2.0),
                                         null_space=JointDamping(3.0))
    q0, dq0 = [0.0, 0.1, -0.1], [0.0, 0.0, 1.0]
    a = roboctrl.simulate(robot, law, 1.0, q0, dq0, backend="compiled")
    b = roboctrl.simulate(robot, law, 1.0, q0, dq0, backend="numpy")
    _agree(a, b)
    # independent route: J = [I 0], so the null-space joint obeys q̈3 = −K0 q̇3 exactly
    np.testing.assert_allclose(a.dq[:, 2], np.exp(-3.0 * a.t), atol=1e-9)


def test_cartesian_parts_without_kernels_fall_back(planar3):
    cases = [
        (CartesianFeedbackLinearization(planar3, 100.0, 20.0, CIRCLE), planar3,
         "closed-form models"),
        (CartesianFeedbackLinearization(
            CartesianRobot(m=(1.0, 1.0, 1.0)), 100.0, 20.0, CIRCLE,
            null_space=lambda t, q, dq: -np.asarray(dq)), CartesianRobot(m=(1.0, 1.0, 1.0)),
         "null-space term"),
        (TaskFrameControl(ROBOT, 100.0, 20.0, Ellipse([1.0, 0.5], 0.3, 0.2, 1.0,
                                                      omega_final=-1.0, ramp_time=1.0)),
         ROBOT, "phase speed may vanish"),
    ]
    for law, robot, match in cases:
        p = compiled.plan(robot, law)
        assert not p.ok and match in p.reason


# ---------------------------------------------------------------------------- PlanarArm --
ARM = PlanarArm(l=(1.0, 0.8, 0.5), m=(2.0, 1.5, 1.0), fv=(0.3, 0.2, 0.1))


def test_planar_arm_kernels_match_the_model_methods(rng):
    ker, p = kernels.model_kernels(ARM)
    for _ in range(5):
        q, dq, tau = rng.uniform(-2, 2, (3, 3))
        checks = {
            "inertia": ((q,), ARM.inertia(q)),
            "coriolis_matrix": ((q, dq), ARM.coriolis_matrix(q, dq)),
            "gravity": ((q,), ARM.gravity(q)),
            "friction": ((dq,), ARM.friction(dq)),
            "forward_kinematics": ((q,), ARM.forward_kinematics(q)),
            "jacobian": ((q,), ARM.jacobian(q)),
            "jacobian_dot": ((q, dq), ARM.jacobian_dot(q, dq)),
            "forward_dynamics": ((q, dq, tau), ARM.forward_dynamics(q, dq, tau)),
        }
        for name, (args, want) in checks.items():
            out = np.full(np.shape(want), np.nan)
            ker[name](*args, p, out)
            np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-13, err_msg=name)


def test_planar_arm_joint_law_agrees_with_numpy():
    nominal = ARM.with_parameters(m=(2.2, 1.3, 1.1))
    q0 = np.array([0.3, 0.6, -0.4])
    law = FeedbackLinearization(nominal, 100.0, 20.0, Sinusoid(q0, 0.3, 1.5))
    _agree(*_both(ARM, law, t_final=0.5, q0=q0))
    p = compiled.plan(ARM, SlotineLi(nominal, 100.0, 20.0, 0.5, Sinusoid(q0, 0.3, 1.5)))
    assert not p.ok and "no compiled regressor kernel" in p.reason


def test_redundant_planar_arm_cartesian_law_with_null_space():
    kp, kd = 100.0, 20.0
    ref = Circle([1.2, 0.6], 0.3, 2.0)
    law = CartesianFeedbackLinearization(ARM, kp, kd, ref, null_space=JointDamping(2.0))
    q0, dq0 = [0.3, 0.6, -0.4], [0.0, 0.0, 0.5]
    a = roboctrl.simulate(ARM, law, 0.6, q0, dq0, backend="compiled")
    b = roboctrl.simulate(ARM, law, 0.6, q0, dq0, backend="numpy")
    _agree(a, b)
    assert np.ptp(a.q[:, 2]) > 1e-2 and not a.warnings
    # independent route: the null-space term does not reach the task (J P = 0), so with
    # the exact model e = p_d − p solves ë + Kd ė + Kp e = 0
    p = ARM.forward_kinematics(a.q)
    dp = np.einsum("tij,tj->ti", ARM.jacobian(a.q), a.dq)
    pd, dpd, _ = ref.evaluate(a.t)
    e, de = pd - p, dpd - dp
    A = np.array([[0.0, 1.0], [-kp, -kd]])
    for i in range(2):
        for k in (100, 300, 600):
            np.testing.assert_allclose(e[k, i], (expm(A * a.t[k]) @ [e[0, i], de[0, i]])[0],
                                       atol=1e-9)
