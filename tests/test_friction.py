"""Coulomb/Stribeck/viscous friction (roboctrl.models.friction): the model protocol holds for
the wrapped models, a joint below the static level only creeps (at the velocity the
smoothing predicts), above it accelerates at (τ − F_c)/I, and numpy and compiled agree."""

import importlib.util
import inspect
import pathlib

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import PD, FeedbackLinearization
from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import CartesianRobot, Friction, FrictionModel, Planar2R, with_friction
from roboctrl.models.friction import friction_torque
from roboctrl.trajectory import Sinusoid

_spec = importlib.util.spec_from_file_location(
    "_model_protocol_checks", pathlib.Path(__file__).with_name("test_models.py"))
tm = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tm)

WRAPPED = [
    with_friction(Planar2R(), coulomb=(1.0, 0.5), stribeck=0.3, viscous=0.1, smoothing=0.05),
    with_friction(Planar2R(fv=(0.4, 0.2)), Friction(coulomb=0.7, smoothing=0.02)),
    with_friction(CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=2),
                  coulomb=(0.5, 0.2, 0.1), smoothing=0.1),
]
_IDS = ["2R+stribeck", "2R+fv+coulomb", "cartesian3"]



@pytest.mark.parametrize("name", [m for m in dir(tm.TestProtocol) if m.startswith("test_")])
@pytest.mark.parametrize("robot", WRAPPED, ids=_IDS)
def test_model_protocol(robot, name, rng):
    """The generic protocol checks of tests/test_models.py on the wrapped models."""
    method = getattr(tm.TestProtocol(), name)
    if name == "test_regressor_identity":
        # the added friction is not in the regressor (documented): Y a is the base's
        q, dq, dqr, ddqr = rng.normal(size=(4, 5, robot.n))
        np.testing.assert_array_equal(robot.regressor(q, dq, dqr, ddqr),
                                      robot.base.regressor(q, dq, dqr, ddqr))
        robot = robot.base
    params = [p for p in inspect.signature(method).parameters]
    method(*({"robot": robot, "rng": rng}[p] for p in params))


@pytest.mark.parametrize("method, nargs", tm._METHODS, ids=[m for m, _ in tm._METHODS])
def test_batch_and_validation(method, nargs):
    robot = WRAPPED[0]
    tm.test_broadcast_batch_equals_per_sample(robot, method, nargs)
    tm.test_every_argument_is_validated(robot, method, nargs)


def test_friction_is_the_stated_law():
    """τ_f against the formula written out by hand, and the dynamics around it."""
    robot = WRAPPED[0]
    dq = np.array([0.04, -0.3])
    fc, fs, fv, vs, eps = np.array([1.0, 0.5]), 0.3, 0.1, 0.1, 0.05
    expected = fv * dq + (fc + fs * np.exp(-(dq / vs) ** 2)) * np.tanh(dq / eps)
    np.testing.assert_allclose(robot.added_friction(dq), expected, rtol=1e-14)
    np.testing.assert_allclose(robot.friction(dq), expected, rtol=1e-14)  # base fv = 0
    q, tau = np.array([0.3, -0.4]), np.array([2.0, -1.0])
    base = robot.base
    np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau),
                               base.forward_dynamics(q, dq, tau - expected), rtol=1e-13)
    np.testing.assert_allclose(robot.inverse_dynamics(q, dq, np.zeros(2)),
                               base.gravity(q) + base.coriolis(q, dq) + expected, rtol=1e-13)
    # the static level and the regressor/parameters of the base
    np.testing.assert_allclose(robot.law.static_level(2), [1.3, 0.8])
    assert robot.parameter_names == base.parameter_names
    assert robot.coefficients == base.coefficients  # reached through the wrapper


def _push(tau, friction, t_final, backend="numpy", dt=1e-3):
    """A 1-DOF unit mass under a constant torque (the disturbance) with a negligible PD."""
    robot = with_friction(CartesianRobot(m=(1.0,)), friction)
    law = PD(Kp=1e-12, Kd=1e-12, q_d=[0.0])
    return simulate(robot, law, t_final, [0.0], dt=dt, disturbance=[tau], backend=backend)


def test_below_the_static_level_the_joint_creeps_at_the_predicted_velocity():
    fr = Friction(coulomb=1.0, stribeck=0.5, stribeck_velocity=0.2, smoothing=1e-3)
    for tau in (0.5, 1.2, -1.4):
        res = _push(tau, fr, 0.5)
        v = res.dq[-1, 0]
        # v = ε atanh(τ / F_s(v)) with F_s(v) = F_c + F_s e^{-(v/v_s)^2}: solve by iteration
        pred = 0.0
        for _ in range(50):
            pred = 1e-3 * np.arctanh(tau / (1.0 + 0.5 * np.exp(-(pred / 0.2) ** 2)))
        assert abs(v - pred) < 1e-6 * max(1.0, abs(pred) * 1e3), (tau, v, pred)
        assert abs(v) < 3e-3 and abs(res.q[-1, 0]) < 2e-3  # it does not move


def test_above_the_static_level_the_acceleration_is_tau_minus_coulomb():
    fr = Friction(coulomb=1.0, stribeck=0.5, stribeck_velocity=0.05, smoothing=1e-3)
    res = _push(3.0, fr, 1.0)
    # once sliding (v ≫ v_s, ε) the acceleration is (τ − F_c)/m = 2
    k = np.searchsorted(res.t, 0.5)
    acc = np.gradient(res.dq[:, 0], res.t)
    np.testing.assert_allclose(acc[k:-2], 2.0, rtol=1e-9)
    res_neg = _push(-3.0, fr, 1.0)
    np.testing.assert_allclose(res_neg.dq, -res.dq, atol=1e-12)


def test_numpy_and_compiled_agree():
    """The plant with friction and a nominal model with it too (feedback linearisation
    cancels it through the nominal kernel's friction); 1e-10."""
    robot = WRAPPED[0]
    ref = Sinusoid(offset=[0.2, -0.1], amplitude=[0.5, 0.3], omega=3.0)
    for nominal in (robot, robot.base):
        law = FeedbackLinearization(nominal, Kp=25.0, Kd=10.0, reference=ref)
        a = simulate(robot, law, 0.5, [0.0, 0.0], dt=2e-3, backend="numpy")
        b = simulate(robot, law, 0.5, [0.0, 0.0], dt=2e-3, backend="compiled")
        assert b.backend == "compiled"
        np.testing.assert_allclose(b.q, a.q, atol=1e-10, rtol=0)
        np.testing.assert_allclose(b.dq, a.dq, atol=1e-10, rtol=0)
    # with the exact nominal model the tracking is exact (friction cancelled)
    err = np.abs(a.q - ref.evaluate(a.t)[0]).max()
    law = FeedbackLinearization(robot, Kp=25.0, Kd=10.0, reference=ref)
    exact = simulate(robot, law, 0.5, ref.evaluate(0.0)[0], ref.evaluate(0.0)[1], dt=2e-3)
    assert np.abs(exact.q - ref.evaluate(exact.t)[0]).max() < 1e-6 < err


def test_kernel_functions_match_numpy(rng):
    robot = WRAPPED[1]
    k = robot.kernel()
    assert not k.lane and not k.reuses_dynamics
    w = np.empty(max(k.work, 1))
    for _ in range(5):
        q, dq, tau = rng.normal(size=(3, 2))
        f, ddq = np.empty(2), np.empty(2)
        k.friction(dq, k.p, f)
        k.forward_dynamics(q, dq, tau, k.p, ddq, w, False)
        np.testing.assert_allclose(f, robot.friction(dq), rtol=1e-13)
        np.testing.assert_allclose(ddq, robot.forward_dynamics(q, dq, tau), rtol=1e-12)


def test_bad_input():
    with pytest.raises(ParameterError, match="friction.coulomb: expected non-negative"):
        Friction(coulomb=-1.0)
    with pytest.raises(ParameterError, match="friction.smoothing: expected positive"):
        Friction(smoothing=0.0)
    with pytest.raises(DimensionError, match=r"friction.coulomb: expected a scalar or 2 values"):
        with_friction(Planar2R(), coulomb=(1.0, 2.0, 3.0))
    with pytest.raises(ParameterError, match="not both"):
        with_friction(Planar2R(), Friction(), coulomb=1.0)
    assert isinstance(with_friction(WRAPPED[0], coulomb=2.0).base, Planar2R)  # replaced
    assert isinstance(WRAPPED[0].with_parameters(m=(2.0, 1.0)), FrictionModel)
    assert float(friction_torque(0.0, 1.0, 1.0, 1.0, 1.0, 1.0)) == 0.0


def test_friction_under_the_sampled_controller_numpy_equals_compiled():
    """The friction kernel inside the sampled loop (ZOH at 100 Hz, saturation, encoder)."""
    from roboctrl.control import PDGravityCompensation
    from roboctrl.simulation import Actuator, Sensor

    robot = WRAPPED[0]
    law = PDGravityCompensation(robot.base, 100.0, 20.0, [0.7, 0.4])
    kw = dict(control_period=1e-2, actuator=Actuator(torque_limit=[40.0, 15.0]),
              sensor=Sensor(counts_per_rev=4096, velocity="difference"))
    a = simulate(robot, law, 1.0, [0.0, 0.0], backend="numpy", **kw)
    b = simulate(robot, law, 1.0, [0.0, 0.0], backend="compiled", **kw)
    assert b.backend == "compiled", b.backend_reason
    np.testing.assert_allclose(b.q, a.q, atol=1e-10, rtol=0)
    np.testing.assert_allclose(b.tau, a.tau, atol=1e-10, rtol=0)
