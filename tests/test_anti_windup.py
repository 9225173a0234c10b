"""Saturation and anti-windup of the PID integrator and of the learned term of iterative
learning: the plain integrator winds up, clamping and back-calculation keep it bounded and
the overshoot smaller; numpy and compiled agree; the default law is unchanged."""

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import PID, IterativeLearning
from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import CartesianRobot, Planar2R

ROBOT = CartesianRobot(m=(1.0,))
LIMIT = 10.0
CASES = [(None, None), ("clamping", None), ("back-calculation", 0.5)]


def _step(anti_windup, k_aw, backend):
    law = PID(Kp=100.0, Ki=400.0, Kd=20.0, q_d=[1.0], torque_limit=LIMIT,
              anti_windup=anti_windup, k_aw=k_aw)
    return simulate(ROBOT, law, 3.0, [0.0], dt=2e-3, backend=backend)


@pytest.fixture(scope="module")
def runs():
    return {aw: (_step(aw, k, "numpy"), _step(aw, k, "compiled")) for aw, k in CASES}


def test_saturated_step_winds_up_without_anti_windup(runs):
    plain = runs[None][0]
    for aw, _ in CASES:
        assert np.abs(runs[aw][0].tau).max() <= LIMIT  # |τ| ≤ τ_max at every stored step
    # the plain integrator winds up (to > 3 rad s) and the loop falls into a limit cycle
    # of saturated swings; with anti-windup the integrator stays small and the joint settles
    z_plain = np.abs(plain.z).max()
    assert z_plain > 3.0 and np.abs(plain.q[-250:, 0] - 1.0).max() > 1.0
    for aw in ("clamping", "back-calculation"):
        a = runs[aw][0]
        assert np.abs(a.z).max() < 0.1 * z_plain, aw
        assert a.q.max() - 1.0 < 0.25 * (plain.q.max() - 1.0), aw  # smaller overshoot
        assert np.abs(a.q[-250:, 0] - 1.0).max() < 3e-3, aw
    # the clamped integrator does not move while saturated with e·v > 0 (from t = 0)
    clamp = runs["clamping"][0]
    sat = np.abs(clamp.tau[:, 0]) >= LIMIT
    first_free = np.argmin(sat)
    assert first_free > 10 and np.all(clamp.z[:first_free, 0] == 0.0)


def test_numpy_and_compiled_agree(runs):
    for aw, _ in CASES:
        a, b = runs[aw]
        assert b.backend == "compiled", b.backend_reason
        np.testing.assert_allclose(b.q, a.q, atol=1e-10, rtol=0)
        np.testing.assert_allclose(b.z, a.z, atol=1e-10, rtol=0)
        np.testing.assert_allclose(b.tau, a.tau, atol=1e-10, rtol=0)


def test_back_calculation_is_the_stated_derivative():
    law = PID(Kp=[100.0, 50.0], Ki=[10.0, 5.0], Kd=1.0, q_d=[1.0, -1.0], torque_limit=[20.0, 80.0],
              anti_windup="back-calculation", k_aw=[0.5, 0.25])
    q, dq, z = np.zeros(2), np.array([0.0, 1.0]), np.array([0.3, -0.2])
    v = np.array([100.0 + 3.0, -50.0 - 1.0 - 1.0])  # Kp e + Ki z - Kd dq by hand
    np.testing.assert_allclose(law.torque(0.0, q, dq, z), [20.0, -52.0])
    np.testing.assert_allclose(law.state_derivative(0.0, q, dq, z),
                               [1.0 + 0.5 * (20.0 - v[0]), -1.0 + 0.0])
    clamp = PID(Kp=[100.0, 50.0], Ki=[10.0, 5.0], Kd=1.0, q_d=[1.0, -1.0],
                torque_limit=[20.0, 80.0], anti_windup="clamping")
    np.testing.assert_array_equal(clamp.state_derivative(0.0, q, dq, z), [0.0, -1.0])
    # saturated but the error pulls back (e·v < 0): integrate
    np.testing.assert_array_equal(clamp.state_derivative(0.0, [2.0, -1.0], [-300.0, 0.0], z),
                                  [-1.0, 0.0])


def test_default_is_unchanged_bit_for_bit():
    """A limit nothing reaches gives the very numbers of the law without one (numpy), and
    the default keeps its lane form (the 2R SIMD loop)."""
    robot = Planar2R(g0=0.0)
    kw = dict(Kp=50.0, Ki=20.0, Kd=10.0, q_d=[0.5, -0.3])
    plain = PID(**kw)
    assert plain.torque_limit is None and plain.kernel(2).lane is not None
    a = simulate(robot, plain, 1.0, [0.0, 0.0], backend="numpy")
    for aw, k in CASES:
        b = simulate(robot, PID(**kw, torque_limit=1e30, anti_windup=aw, k_aw=k), 1.0,
                     [0.0, 0.0], backend="numpy")
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.z, b.z)


def test_iterative_learning_term_stays_in_the_box():
    kw = dict(Kp=10.0, Kd=5.0, gamma=2.0, q_d=[1.0])
    laws = {aw: IterativeLearning(**kw, torque_limit=5.0, anti_windup=aw, k_aw=k)
            for aw, k in CASES}
    u = {aw: [] for aw in laws}
    for aw, law in laws.items():
        for _ in range(6):  # a rest point the limit keeps far from q_d
            law = IterativeLearning(**kw, u_prev=law.update([0.0]), iteration=law.iteration + 1,
                                    torque_limit=5.0, anti_windup=law.anti_windup,
                                    k_aw=law.k_aw)
            u[aw].append(float(law.u_prev[0]))
    np.testing.assert_allclose(u[None], 20.0 * np.arange(1, 7))  # winds up: u_i = i γ K_P
    assert u["clamping"] == [5.0] * 6
    # back-calculation with k_aw = ½: u_i = (u_{i-1} + 20 + 5)/2 → 25, bounded
    assert max(u["back-calculation"]) < 25.0 and u["back-calculation"][-1] > 24.0
    # a simulated trial: |τ| ≤ limit on both paths, which agree
    law = IterativeLearning(**kw, u_prev=[30.0], torque_limit=5.0, anti_windup="clamping")
    a = simulate(ROBOT, law, 1.0, [0.0], backend="numpy")
    b = simulate(ROBOT, law, 1.0, [0.0], backend="compiled")
    assert b.backend == "compiled" and np.abs(a.tau).max() <= 5.0
    np.testing.assert_allclose(b.q, a.q, atol=1e-10, rtol=0)
    nxt = law.next_trial(a)
    assert nxt.anti_windup == "clamping" and np.all(np.abs(nxt.u_prev) <= 5.0)


def test_bad_input():
    kw = dict(Kp=1.0, Ki=1.0, Kd=1.0, q_d=[0.0, 0.0])
    with pytest.raises(ParameterError, match="anti_windup: 'clamping' needs torque_limit"):
        PID(**kw, anti_windup="clamping")
    with pytest.raises(ParameterError, match="anti_windup: expected None, 'clamping' or"):
        PID(**kw, torque_limit=1.0, anti_windup="clip")
    with pytest.raises(ParameterError, match="anti_windup: expected None, 'clamping' or"):
        PID(**kw, anti_windup="clip")  # the value first, whatever else is missing
    with pytest.raises(ParameterError, match="anti_windup: expected None, 'clamping' or"):
        PID(**kw, torque_limit=1.0, anti_windup=["clamping"])
    with pytest.raises(ParameterError, match="k_aw: only back-calculation has a gain"):
        PID(**kw, k_aw=0.1)  # not silently dropped
    with pytest.raises(ParameterError, match="k_aw: back-calculation needs"):
        PID(**kw, torque_limit=1.0, anti_windup="back-calculation")
    with pytest.raises(ParameterError, match="torque_limit: expected positive"):
        PID(**kw, torque_limit=-1.0)
    with pytest.raises(DimensionError, match="torque_limit: expected a scalar or 2 values"):
        PID(**kw, torque_limit=[1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match=r"k_aw: expected a fraction in \(0, 1\]"):
        IterativeLearning(Kp=1.0, Kd=1.0, gamma=2.0, q_d=[0.0], torque_limit=1.0,
                          anti_windup="back-calculation", k_aw=2.0)


def test_sampled_anti_windup_numpy_equals_compiled():
    """Under the digital controller (the law's state advanced by Euler at the samples)."""
    from roboctrl.simulation import Actuator

    law = PID(Kp=100.0, Ki=400.0, Kd=20.0, q_d=[1.0], torque_limit=LIMIT,
              anti_windup="back-calculation", k_aw=0.5)
    kw = dict(control_period=2e-3, actuator=Actuator(torque_limit=LIMIT))
    a = simulate(ROBOT, law, 2.0, [0.0], backend="numpy", **kw)
    b = simulate(ROBOT, law, 2.0, [0.0], backend="compiled", **kw)
    assert b.backend == "compiled", b.backend_reason
    np.testing.assert_allclose(b.q, a.q, atol=1e-10, rtol=0)
    np.testing.assert_allclose(b.z, a.z, atol=1e-10, rtol=0)
    assert np.abs(a.tau).max() <= LIMIT and abs(a.q[-1, 0] - 1.0) < 1e-2
