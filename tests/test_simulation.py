"""The closed loop: integration accuracy, energy, stateful laws, batches, failures, references."""

import numpy as np
import pytest
import scipy.linalg

from roboctrl import SimulationResult, simulate
from roboctrl.control import PD, PID
from roboctrl.errors import DimensionError, GainError, ModelError, ParameterError, SimulationError
from roboctrl.models import CartesianRobot, Planar2R
from roboctrl.plot import plot_result
from roboctrl.trajectory import Constant, Cubic, Polynomial, Quintic, Sinusoid, Waypoints


class ZeroTorque:
    """A user-written law with only the four protocol members."""

    state_size = 0

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        return np.zeros_like(q)

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


class IntegralLaw:
    """Test-only law with state: u = -kp q - kd dq - ki z, ż = q (batched by its gains)."""

    def __init__(self, kp, kd, ki):
        self.kp, self.kd, self.ki = (np.asarray(x, float)[..., None] for x in (kp, kd, ki))
        self.state_size = 2
        self.batch_shape = self.kp.shape[:-1]

    def initial_state(self):
        return np.zeros(self.batch_shape + (2,))

    def torque(self, t, q, dq, z):
        return -self.kp * q - self.kd * dq - self.ki * z

    def state_derivative(self, t, q, dq, z):
        return q + 0 * z


def linear_exact(m, kp, kd, x0, v0, t):
    """x(t) of m ẍ + kd ẋ + kp x = 0 per axis (matrix exponential)."""
    out = []
    for mi, p0, v in zip(m, x0, v0):
        A = np.array([[0, 1], [-kp / mi, -kd / mi]])
        out.append((scipy.linalg.expm(A * t) @ [p0, v])[0])
    return np.array(out)


def test_rk4_fourth_order_on_linear_system():
    robot = CartesianRobot(m=(1.0, 2.0))  # μ = (3, 2): decoupled masses
    law = PD(Kp=40.0, Kd=3.0, q_d=[0.0, 0.0])
    x0, v0 = np.array([1.0, -0.5]), np.array([0.0, 2.0])
    exact = linear_exact((3.0, 2.0), 40.0, 3.0, x0, v0, 2.0)
    dts = [0.04, 0.02, 0.01, 0.005]
    errs = [np.abs(simulate(robot, law, 2.0, x0, v0, dt=dt, backend="numpy").q[-1] - exact).max()
            for dt in dts]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 3.8) & (orders < 4.2)), orders


@pytest.mark.parametrize("rtol", [1e-6, 1e-9])
def test_adaptive_meets_tolerance(rtol):
    robot = CartesianRobot(m=(1.0, 2.0))
    law = PD(Kp=40.0, Kd=3.0, q_d=[0.0, 0.0])
    x0, v0 = np.array([1.0, -0.5]), np.array([0.0, 2.0])
    res = simulate(robot, law, 2.0, x0, v0, dt=0.05, method="adaptive", rtol=rtol, atol=rtol * 1e-2)
    exact = np.stack([linear_exact((3.0, 2.0), 40.0, 3.0, x0, v0, t) for t in res.t])
    err = np.abs(res.q - exact).max()
    assert err < 50 * rtol  # global error stays within a small multiple of the local tolerance
    assert res.method == "adaptive" and res.t.shape == (41,)


def test_free_2r_conserves_energy():
    robot = Planar2R()
    res = simulate(robot, ZeroTorque(), 2.0, q0=[0.3, -0.4], dq0=[1.0, -2.0], dt=1e-3,
                   backend="numpy")
    E = robot.total_energy(res.q, res.dq)
    assert np.abs(E - E[0]).max() / abs(E[0]) < 1e-9
    assert np.ptp(res.q[:, 1]) > 1.0  # the arm really moved


def test_stateful_law_batched_equals_one_by_one():
    robot = Planar2R(g0=0.0)
    kps, kds, kis = np.array([20.0, 50.0, 80.0]), np.array([5.0, 8.0, 12.0]), np.array([1.0, 3.0, 9.0])
    q0 = np.array([[0.2, -0.1], [0.5, 0.3], [-0.4, 0.8]])
    batch = simulate(robot, IntegralLaw(kps, kds, kis), 1.0, q0, dt=2e-3, backend="numpy")
    assert batch.q.shape == (501, 3, 2) and batch.z.shape == (501, 3, 2)
    for i in range(3):
        one = simulate(robot, IntegralLaw(kps[i], kds[i], kis[i]), 1.0, q0[i], dt=2e-3,
                       backend="numpy")
        np.testing.assert_allclose(batch.q[:, i], one.q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(batch.z[:, i], one.z, rtol=0, atol=1e-13)
        np.testing.assert_allclose(batch.member(i).tau, one.tau, rtol=0, atol=1e-12)
    # the integral state is the time integral of q (trapezoid check)
    zi = np.concatenate([[0], np.cumsum(0.5 * (batch.q[1:, 0, 0] + batch.q[:-1, 0, 0]) * 2e-3)])
    np.testing.assert_allclose(batch.z[:, 0, 0], zi, atol=1e-6)


def test_batch_of_gain_sets_and_initial_states():
    robot = Planar2R()
    Kp = np.stack([np.eye(2) * k for k in (50.0, 100.0)])
    law = PID(Kp=Kp, Ki=10.0, Kd=20.0, q_d=[0.5, 0.2])
    res = simulate(robot, law, 0.5, q0=[0.0, 0.0], backend="numpy")
    assert res.q.shape == (501, 2, 2) and res.e.shape == (501, 2, 2)
    single = simulate(robot, PID(100.0, 10.0, 20.0, [0.5, 0.2]), 0.5, [0.0, 0.0], backend="numpy")
    np.testing.assert_allclose(res.q[:, 1], single.q, atol=1e-13)


def test_unstable_loop_raises_with_time_and_partial_result():
    robot = Planar2R()
    # the formulary's sign error: -K_I makes the integral loop unstable
    class WrongSignPID(PID):
        def torque(self, t, q, dq, z):
            return super().torque(t, q, dq, -2 * np.asarray(z)) + 0.0

    law = WrongSignPID(Kp=100.0, Ki=500.0, Kd=20.0, q_d=[0.5, 0.5])
    with pytest.raises(SimulationError, match=r"diverged at t = [0-9.]+ s") as info:
        simulate(robot, law, 20.0, q0=[0.0, 0.0], dt=2e-3, state_bound=1e3, backend="numpy")
    err = info.value
    assert 0 < err.time < 20.0
    assert isinstance(err.result, SimulationResult)
    assert err.result.t[-1] < err.time and np.all(np.isfinite(err.result.q))
    assert np.abs(err.state[:4]).max() > 1e3  # q or dq beyond the bound


def test_torque_bound_stops_the_run():
    robot = Planar2R()
    with pytest.raises(SimulationError, match=r"torque_bound = 50"):
        simulate(robot, PD(500.0, 20.0, [1.0, 1.0]), 1.0, [0.0, 0.0], torque_bound=50.0,
                 backend="numpy")


def test_adaptive_divergence_raises():
    robot = CartesianRobot(m=(1.0,))
    class Unstable:
        state_size = 0
        def initial_state(self):
            return np.zeros(0)
        def torque(self, t, q, dq, z):
            return 50.0 * q
        def state_derivative(self, t, q, dq, z):
            return np.zeros(np.shape(q)[:-1] + (0,))
    with pytest.raises(SimulationError, match="diverged at t"):
        simulate(robot, Unstable(), 10.0, [1.0], method="adaptive", state_bound=1e4)


def test_disturbance_and_result_views():
    robot = Planar2R()
    law = PD(100.0, 20.0, [0.0, 0.0])
    res = simulate(robot, law, 1.0, [0.1, 0.1], disturbance=lambda t, q, dq: np.array([1.0, 0.0]),
                   backend="numpy")
    res2 = simulate(robot, law, 1.0, [0.1, 0.1], disturbance=[1.0, 0.0], backend="numpy")
    np.testing.assert_allclose(res.q, res2.q)
    fig = plot_result(res)
    assert len(fig.axes) == 3
    df = res.to_dataframe()
    assert {"t", "q1", "q2", "tau1", "e1"} <= set(df.columns) and len(df) == 1001
    s = res.summary()
    assert s["final_error"] == pytest.approx(float(res.final_error()))
    assert res.peak_torque().shape == (2,)


def test_bad_arguments():
    robot = Planar2R()
    law = PD(10.0, 2.0, [0.0, 0.0])
    with pytest.raises(DimensionError, match=r"q0: expected shape \(\.\.\., 2\)"):
        simulate(robot, law, 1.0, [0.0])
    with pytest.raises(ParameterError, match=r"method: expected one of"):
        simulate(robot, law, 1.0, [0.0, 0.0], method="euler")
    with pytest.raises(ParameterError, match=r"t_final: expected positive values"):
        simulate(robot, law, -1.0, [0.0, 0.0])
    with pytest.raises(ModelError, match=r"has no torque\(\)"):
        simulate(robot, object(), 1.0, [0.0, 0.0])
    with pytest.raises(GainError, match=r"Kp: expected a symmetric positive definite .*eigenvalues"):
        PD([[1.0, 0.0], [0.0, -2.0]], 1.0, [0.0, 0.0])
    with pytest.raises(GainError, match=r"Kd: expected a symmetric 2×2 matrix"):
        PD(1.0, [[1.0, 2.0], [0.0, 1.0]], [0.0, 0.0])
    with pytest.raises(DimensionError, match=r"Kp: expected a scalar, a vector of 2"):
        PD(np.eye(3), 1.0, [0.0, 0.0])
    with pytest.raises(AttributeError, match="immutable"):
        law.Kp = np.eye(2)


REFERENCES = [
    Constant([0.3, -0.2]),
    Cubic([0.0, 1.0], [1.0, -1.0], T=1.5, t0=0.2),
    Quintic([0.0, 1.0], [1.0, -1.0], T=1.5),
    Polynomial([0.0], [2.0], T=1.0, degree=7),
    Sinusoid(offset=[0.1, 0.2], amplitude=[0.5, 0.3], omega=[1.0, 2.5], phase=[0.0, 0.4]),
    Waypoints([0.0, 0.5, 1.2, 2.0], [[0.0, 0.0], [0.5, -0.3], [0.2, 0.4], [1.0, 1.0]]),
]


@pytest.mark.parametrize("ref", REFERENCES, ids=lambda r: type(r).__name__)
def test_reference_derivatives_by_finite_differences(ref):
    t = np.linspace(0.05, 1.95, 40)
    h = 1e-5
    d = ref.derivatives(t, 3)
    for k in range(3):
        fd = (ref.derivatives(t + h, 3)[k] - ref.derivatives(t - h, 3)[k]) / (2 * h)
        np.testing.assert_allclose(d[k + 1], fd, atol=2e-5 * max(1.0, np.abs(d[k + 1]).max()))
    q, dq, ddq = ref.evaluate(0.7)
    assert q.shape == dq.shape == ddq.shape == (ref.n,)
    assert ref.evaluate(t)[0].shape == (40, ref.n) and ref.jerk(t).shape == (40, ref.n)


def test_rest_to_rest_boundaries_and_peaks():
    for deg in (3, 5, 7):
        r = Polynomial([0.0, 0.0], [1.0, -2.0], T=2.0, degree=deg)
        q, dq, _ = r.evaluate(np.array([0.0, 2.0]))
        np.testing.assert_allclose(q, [[0, 0], [1, -2]], atol=1e-14)
        np.testing.assert_allclose(dq, 0, atol=1e-14)
        t = np.linspace(0, 2, 20001)
        d = r.derivatives(t, 3)
        peaks = r.peaks()
        for k, name in ((1, "velocity"), (2, "acceleration"), (3, "jerk")):
            np.testing.assert_allclose(np.abs(d[k]).max(0), peaks[name], rtol=1e-3)
    np.testing.assert_allclose(Quintic([0.0], [1.0], 1.0).peaks()["velocity"], [1.875])


def test_reference_errors():
    with pytest.raises(ParameterError, match="times: expected strictly increasing"):
        Waypoints([0.0, 0.0, 1.0], [[0.0], [1.0], [2.0]])
    with pytest.raises(DimensionError, match=r"qf: expected shape \(2,\)"):
        Cubic([0.0, 0.0], [1.0], 1.0)
    with pytest.raises(ParameterError, match="T: expected positive"):
        Quintic([0.0], [1.0], 0.0)
    with pytest.raises(DimensionError, match=r"t: expected a scalar or an array of shape \(T,\)"):
        Constant([0.0]).evaluate(np.zeros((2, 2)))


@pytest.mark.parametrize("ref", REFERENCES + [
    Polynomial([0.0, 1.0], [1.0, 3.0], T=1.5, t0=0.2, degree=9),
    __import__("roboctrl.trajectory", fromlist=["x"]).ExpressionReference(
        ["0.5*sin(2*t) + t**3", "exp(-t)*cos(3*t)"]),
], ids=lambda r: type(r).__name__)
def test_higher_derivatives_by_finite_differences(ref):
    """Orders 4 and 5 (snap, crackle) are the derivatives of orders 3 and 4 (the polynomial
    references once returned zeros above order 3, the expression reference raised)."""
    t = np.linspace(0.25, 1.6, 30)
    h = 1e-4
    d = ref.derivatives(t, 5)
    assert len(d) == 6 and all(x.shape == (30, ref.n) for x in d)
    for k in (3, 4):
        fd = (ref.derivatives(t + h, 5)[k] - ref.derivatives(t - h, 5)[k]) / (2 * h)
        np.testing.assert_allclose(d[k + 1], fd, atol=1e-5 * max(1.0, np.abs(d[k + 1]).max()))
    if isinstance(ref, Polynomial) and ref.degree >= 5:
        assert np.abs(d[4]).max() > 1.0  # a real snap, not zeros


def test_expression_reference_checks():
    from roboctrl.trajectory import ExpressionReference

    with pytest.raises(ParameterError, match="space: expected 'joint' or 'task', got 'cartesian'"):
        ExpressionReference(["t"], space="cartesian")
    with pytest.raises(ParameterError, match="order: expected an integer ≥ 0, got -1"):
        ExpressionReference(["t"]).derivatives(np.zeros(2), -1)


def test_bounds_tolerances_law_size_and_disturbance_shape_are_checked():
    robot, law = Planar2R(), PD(10.0, 2.0, [0.0, 0.0])
    for kw, what in ((dict(state_bound=-1.0), "state_bound: expected a positive scalar"),
                     (dict(torque_bound=np.nan), "torque_bound: expected a positive scalar or None"),
                     (dict(method="adaptive", rtol=0.0), "rtol: expected a positive scalar"),
                     (dict(method="adaptive", atol=-1e-9), "atol: expected a positive scalar")):
        with pytest.raises(ParameterError, match=what):
            simulate(robot, law, 0.01, [0.0, 0.0], **kw)
    with pytest.raises(DimensionError, match="controller: expected a law for the robot's 2 "
                                             "joints, got a PD for n = 3"):
        simulate(robot, PD(10.0, 2.0, [0.0, 0.0, 0.0]), 0.01, [0.0, 0.0])
    with pytest.raises(DimensionError, match=r"disturbance: expected a callable returning "
                                             r"shape \(\.\.\., 2\), got shape \(3,\)"):
        simulate(robot, law, 0.01, [0.0, 0.0], disturbance=lambda t, q, dq: np.ones(3),
                 backend="numpy")
    # no bound at all is allowed
    assert simulate(robot, law, 0.01, [0.1, 0.0], state_bound=np.inf).q.shape == (11, 2)


@pytest.mark.parametrize("ref", REFERENCES, ids=lambda r: type(r).__name__)
def test_derivative_order_is_checked(ref):
    """A negative order once returned an empty list."""
    for bad in (-1, 1.5, True):
        with pytest.raises(ParameterError, match=r"order: expected an integer ≥ 0, got"):
            ref.derivatives(np.zeros(3), bad)


def test_scalar_parameters_of_references_and_models():
    with pytest.raises(DimensionError, match=r"t0: expected a scalar start time, got shape \(2,\)"):
        Polynomial([0.0], [1.0], 1.0, t0=[0.0, 1.0])
    for axis in (1.5, True):
        with pytest.raises(ParameterError, match=r"gravity_axis: expected an index in 0…1"):
            CartesianRobot(m=(1.0, 1.0), g0=9.81, gravity_axis=axis)


def test_result_views_raise_named_errors():
    robot = Planar2R()
    free = simulate(robot, ZeroTorque(), 0.01, [0.1, 0.0])
    with pytest.raises(ParameterError, match=r"result: expected a run of a law with a "
                                             r"reference .*got one without \(ZeroTorque\)"):
        free.error_norm()
    batch = simulate(robot, PD(10.0, 2.0, [0.0, 0.0]), 0.01, [[0.1, 0.0], [0.2, 0.0]])
    assert batch.to_dataframe().shape[0] == 22  # a batch: one row per sample and member
    assert batch.member(1).to_dataframe().shape[0] == 11
