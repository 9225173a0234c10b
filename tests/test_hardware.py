"""The digital controller and the imperfect robot (roboctrl.simulation.hardware): each
feature checked against an independent route (scipy's ZOH and Tustin discretisations, the
noise streams drawn again, the equilibrium of a stop), and the compiled path against the
numpy one."""

import numpy as np
import pytest
from scipy.signal import bilinear, cont2discrete, lfilter

from roboctrl import Actuator, JointLimits, Sensor, simulate
from roboctrl.control import PD, PID, PDGravityCompensation
from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import CartesianRobot, Planar2R

M, C, KP, KD, QD = 2.0, 0.5, 40.0, 6.0, 1.0


def _axis():
    return CartesianRobot(m=(M,), fv=(C,)), PD(Kp=KP, Kd=KD, q_d=[QD])


def _zoh_closed_loop(period, samples, delay, x0=(0.0, 0.0)):
    """x_{k+1} = Φ x_k + Γ u_{k-d}, u_k = K_P(q_d - q_k) - K_D q̇_k, from scipy's ZOH."""
    A = np.array([[0.0, 1.0], [0.0, -C / M]])
    B = np.array([[0.0], [1.0 / M]])
    Phi, Gam, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), period, method="zoh")
    x, us, out = np.array(x0, float), [0.0] * delay, []
    for _ in range(samples):
        out.append(x.copy())
        us.append(KP * (QD - x[0]) - KD * x[1])
        x = Phi @ x + Gam[:, 0] * us.pop(0)
    return np.array(out)


@pytest.mark.parametrize("delay", [0, 1])
def test_zoh_matches_the_discrete_closed_loop(delay):
    robot, law = _axis()
    period, dt, t_final = 0.05, 1e-3, 2.0
    res = simulate(robot, law, t_final, [0.2], control_period=period, control_delay=delay,
                   dt=dt, backend="numpy")
    m = round(period / dt)
    ref = _zoh_closed_loop(period, len(res.t[::m]), delay, (0.2, 0.0))
    assert np.abs(res.q[::m, 0] - ref[:, 0]).max() < 1e-9
    assert np.abs(res.dq[::m, 0] - ref[:, 1]).max() < 1e-9
    # the held torque is the law at the last sample (delayed by d samples)
    u = KP * (QD - ref[:, 0]) - KD * ref[:, 1]
    applied = np.concatenate([np.zeros(delay), u[:len(u) - delay]])
    assert np.allclose(res.tau[::m, 0], applied, atol=1e-9, rtol=0)
    assert np.all(res.tau[1:m, 0] == res.tau[0, 0])
    if delay == 0:  # the continuous law is far from this at T_c = 50 ms
        cont = simulate(robot, law, t_final, [0.2], dt=dt, backend="numpy")
        assert np.abs(cont.q[::m, 0] - ref[:, 0]).max() > 1e-3


def test_zoh_with_the_adaptive_plant_integration():
    robot, law = _axis()
    period = 0.05
    res = simulate(robot, law, 1.0, [0.2], control_period=period, control_delay=1, dt=1e-2,
                   method="adaptive", rtol=1e-12, atol=1e-14)
    assert res.method == "adaptive" and res.backend == "numpy"
    ref = _zoh_closed_loop(period, len(res.t[::5]), 1, (0.2, 0.0))
    assert np.abs(res.q[::5, 0] - ref[:, 0]).max() < 1e-9
    assert np.abs(res.dq[::5, 0] - ref[:, 1]).max() < 1e-9
    assert np.abs(res.tau[1:5, 0] - res.tau[0, 0]).max() == 0


def test_zoh_of_pid_advances_its_state_by_forward_euler():
    robot = CartesianRobot(m=(M,), fv=(C,))
    law = PID(Kp=KP, Ki=5.0, Kd=KD, q_d=[QD])
    period = 0.02
    res = simulate(robot, law, 1.0, [0.0], control_period=period, dt=1e-3, backend="numpy")
    m = round(period / 1e-3)
    z, q = res.z[::m, 0], res.q[::m, 0]
    # z_{k+1} = z_k + T_c (q_d - q_k)
    assert np.allclose(np.diff(z), period * (QD - q[:-1]), atol=1e-12)


def _two_r(**kw):
    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=400.0, Kd=40.0, q_d=[0.8, -0.5])
    return robot, law


def test_saturation_clips_and_reports_the_time():
    robot, law = _two_r()
    lim = np.array([30.0, 8.0])
    res = simulate(robot, law, 1.0, [0.0, 0.0], control_period=0.004,
                   actuator=Actuator(torque_limit=lim), backend="numpy")
    assert np.all(np.abs(res.tau) <= lim)
    assert np.array_equal(res.tau, np.clip(res.tau_commanded, -lim, lim))
    over = np.abs(res.tau_commanded[:-1]) > lim
    assert over.any(axis=0).all()  # both joints saturate at some time
    assert np.allclose(res.saturated_time, over.sum(axis=0) * res.dt, rtol=0, atol=1e-12)
    free = simulate(robot, law, 1.0, [0.0, 0.0], control_period=0.004, backend="numpy")
    assert np.abs(free.tau).max() > 2 * lim.max()
    assert np.all(free.saturated_time == 0)


def test_rate_limit_bounds_the_change_per_sample():
    robot, law = _two_r()
    rate, period = 500.0, 0.002
    res = simulate(robot, law, 0.5, [0.0, 0.0], control_period=period,
                   actuator=Actuator(torque_limit=50.0, rate_limit=rate), backend="numpy")
    m = round(period / res.dt)
    tau = res.tau[::m]
    assert np.all(np.abs(np.diff(tau, axis=0)) <= rate * period * (1 + 1e-12))
    assert np.all(np.abs(tau[0]) <= rate * period)  # from τ_{-1} = 0
    assert np.all(np.abs(res.tau) <= 50.0)


def test_quantisation_noise_and_seeds():
    robot, law = _two_r()
    rho = 2 * np.pi / 2048
    sensor = Sensor(counts_per_rev=2048, noise_std=2e-3, seed=7)
    q0 = np.zeros((3, 2))
    run = lambda s: simulate(robot, law, 0.3, q0, control_period=0.002, sensor=s,  # noqa: E731
                             backend="numpy")
    a, b = run(sensor), run(Sensor(counts_per_rev=2048, noise_std=2e-3, seed=7))
    counts = a.q_measured / rho
    assert np.abs(counts - np.round(counts)).max() < 1e-9
    assert np.array_equal(a.q_measured, rho * np.round(counts))  # exactly ρ k
    assert np.abs(a.q_measured - a.q).max() > rho  # the noise moves q̂ by counts
    assert np.array_equal(a.q_measured, b.q_measured) and np.array_equal(a.q, b.q)
    # members with the same initial state see different noise, so their runs differ
    assert not np.array_equal(a.q_measured[:, 0], a.q_measured[:, 1])
    c = run(Sensor(counts_per_rev=2048, noise_std=2e-3, seed=8))
    assert not np.array_equal(a.q_measured, c.q_measured)


def test_noise_is_the_spawned_stream_of_each_member():
    robot, law = _two_r()
    period, sigma, B = 0.005, 1e-3, 4
    res = simulate(robot, law, 1.0, np.zeros((B, 2)), control_period=period,
                   sensor=Sensor(noise_std=sigma, seed=11), backend="numpy")
    m = round(period / res.dt)
    seen = (res.q_measured - res.q)[::m]  # no quantisation: q̂ - q = ν at the samples
    for b, child in enumerate(np.random.SeedSequence(11).spawn(B)):
        nu = sigma * np.random.Generator(np.random.PCG64(child)).standard_normal(seen[:, b].shape)
        assert np.allclose(seen[:, b], nu, rtol=0, atol=1e-15)
    flat = seen.reshape(len(seen), -1)
    corr = np.corrcoef(flat.T)
    assert np.abs(corr[~np.eye(len(corr), dtype=bool)]).max() < 0.2  # independent members
    single = simulate(robot, law, 1.0, [0.0, 0.0], control_period=period,
                      sensor=Sensor(noise_std=sigma, seed=11), backend="numpy")
    assert np.array_equal(single.q_measured, res.q_measured[:, 0])


@pytest.mark.parametrize("mode", ["difference", "filtered"])
def test_velocity_estimates(mode):
    robot, law = _two_r()
    period, fc = 0.002, 40.0
    sensor = Sensor(resolution=1e-3, velocity=mode, cutoff=fc if mode == "filtered" else None)
    res = simulate(robot, law, 0.5, [0.1, 0.0], control_period=period, sensor=sensor,
                   backend="numpy")
    m = round(period / res.dt)
    qm, v = res.q_measured[::m], res.dq_measured[::m]
    if mode == "difference":
        want = np.vstack([np.zeros((1, 2)), np.diff(qm, axis=0) / period])
    else:  # Tustin's rule of ω s / (s + ω), by scipy, on q̂ - q̂_0 from rest
        w = 2 * np.pi * fc
        bz, az = bilinear([w, 0.0], [1.0, w], fs=1.0 / period)
        want = lfilter(bz, az, qm - qm[0], axis=0)
    assert np.allclose(v, want, rtol=1e-9, atol=1e-9)
    exact = simulate(robot, law, 0.5, [0.1, 0.0], control_period=period,
                     sensor=Sensor(resolution=1e-3), backend="numpy")
    assert np.array_equal(exact.dq_measured[::m], exact.dq[::m])  # held in between


def test_joint_stop_balances_the_drive():
    robot = CartesianRobot(m=(1.0,))
    law = PD(Kp=100.0, Kd=20.0, q_d=[1.0])
    k, up = 1e5, 0.5
    res = simulate(robot, law, 1.5, [0.0], joint_limits=JointLimits(-1.0, up, stiffness=k,
                                                                    damping=500.0),
                   backend="numpy")
    q_eq = up + 100.0 * (1.0 - up) / (k + 100.0)  # K_P (q_d - q) = k (q - u)
    assert abs(res.q[-1, 0] - q_eq) < 1e-6 and abs(res.dq[-1, 0]) < 1e-6
    assert abs(res.limit_torque[-1, 0] + res.tau[-1, 0]) < 1e-4
    assert res.limit_torque[-1, 0] == pytest.approx(-k * (q_eq - up), rel=1e-5)
    assert np.all(res.limit_torque[res.q[:, 0] <= up] == 0)
    free = simulate(robot, law, 1.5, [0.0], backend="numpy")
    assert free.q[-1, 0] > 0.99 and free.limit_torque is None


# -- compiled = numpy --------------------------------------------------------------------
CASES = {
    "zoh": dict(control_period=0.01),
    "delay+saturation+rate": dict(control_period=0.005, control_delay=1,
                                  actuator=Actuator(torque_limit=[20.0, 5.0],
                                                    rate_limit=2000.0)),
    "everything": dict(control_period=0.002, actuator=Actuator(torque_limit=20.0),
                       sensor=Sensor(counts_per_rev=4096, noise_std=1e-4, seed=1,
                                     velocity="filtered", cutoff=30.0),
                       joint_limits=JointLimits([-1.0, -0.45], 0.45)),
    "stops only": dict(joint_limits=JointLimits(-1.0, 0.45)),
    "sensor, difference": dict(sensor=Sensor(resolution=1e-3, velocity="difference")),
}
SIGNALS = ("q", "dq", "z", "tau", "q_measured", "dq_measured", "tau_commanded",
           "limit_torque", "saturated_time")


def _agree(a, b, scale):
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert np.allclose(x, y, rtol=0, atol=1e-10 * scale.get(name, 1.0),
                               equal_nan=True), name


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("law", ["pd+g", "pid"])
def test_compiled_agrees_with_numpy(case, law):
    robot = Planar2R()
    ctrl = (PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5]) if law == "pd+g"
            else PID(Kp=100.0, Ki=10.0, Kd=20.0, q_d=[0.5, 0.5]))
    q0 = [[0.0, 0.0], [0.2, 0.1]]
    a = simulate(robot, ctrl, 1.0, q0, backend="numpy", **CASES[case])
    b = simulate(robot, ctrl, 1.0, q0, backend="compiled", **CASES[case])
    assert b.backend == "compiled" and "lane loop" in b.backend_reason
    # a torque of tens of N·m, a stop torque of k·δ with k = 1e4: relative agreement
    _agree(a, b, {"tau": 100.0, "tau_commanded": 100.0, "limit_torque": 1e4 * 100.0})


def test_compiled_summary_and_batched_torque_limit():
    robot, law = _two_r()
    act = Actuator(torque_limit=np.array([[30.0, 8.0], [60.0, 20.0], [200.0, 100.0]]))
    kw = dict(control_period=0.004, actuator=act)
    a = simulate(robot, law, 0.5, [0.0, 0.0], backend="numpy", **kw)
    b = simulate(robot, law, 0.5, [0.0, 0.0], backend="compiled", **kw)
    s = simulate(robot, law, 0.5, [0.0, 0.0], backend="compiled", summary_only=True, **kw)
    assert a.batch_shape == (3,)
    assert np.all(np.abs(a.tau) <= act.torque_limit)
    _agree(a, b, {"tau": 100.0, "tau_commanded": 100.0})
    assert np.allclose(s.saturated_time, a.saturated_time, rtol=0, atol=1e-12)
    assert a.saturated_time[0].min() > a.saturated_time[2].max()
    assert np.array_equal(a.member(1).saturated_time, a.saturated_time[1])


def test_without_the_new_keywords_nothing_changes():
    robot, law = _two_r()
    a = simulate(robot, law, 0.2, [0.0, 0.0], backend="numpy")
    assert a.q_measured is None and a.tau_commanded is None and a.limit_torque is None
    assert np.all(a.saturated_time == 0)
    # an actuator without limits samples the law at every step: T_c = dt
    b = simulate(robot, law, 0.2, [0.0, 0.0], backend="numpy", actuator=Actuator())
    c = simulate(robot, law, 0.2, [0.0, 0.0], backend="numpy", control_period=1e-3)
    assert np.array_equal(b.q, c.q) and not np.array_equal(a.q, b.q)


# -- bad input ---------------------------------------------------------------------------
BAD = [
    (dict(control_period=0.0025), ParameterError, r"control_period: expected a positive "
     r"integer multiple of dt"),
    (dict(control_period=-0.01), ParameterError, "control_period: expected a positive"),
    (dict(control_period=0.01, control_delay=-1), ParameterError, "control_delay"),
    (dict(control_delay=1), ParameterError, "control_delay: needs a sampled"),
    (dict(actuator="20"), ParameterError, "actuator: expected a roboctrl.simulation.Actuator"),
    (dict(actuator=Actuator(torque_limit=[1.0, 2.0, 3.0])), DimensionError,
     r"actuator.torque_limit: expected a scalar or shape \(\.\.\., 2\)"),
    (dict(sensor=Sensor(resolution=[1e-3, 1e-3, 1e-3])), DimensionError,
     "sensor.resolution"),
    (dict(joint_limits=JointLimits([-1, -1, -1], 1.0)), DimensionError, "joint_limits.lower"),
    (dict(control_period=0.01, sensor=Sensor(velocity="filtered", cutoff=60.0)),
     ParameterError, "sensor.cutoff: expected below the Nyquist frequency"),
]


@pytest.mark.parametrize("kw, exc, match", BAD)
def test_bad_simulate_arguments(kw, exc, match):
    robot, law = _two_r()
    with pytest.raises(exc, match=match):
        simulate(robot, law, 0.1, [0.0, 0.0], backend="numpy", **kw)


@pytest.mark.parametrize("make, match", [
    (lambda: Actuator(torque_limit=-1.0), "actuator.torque_limit: expected positive"),
    (lambda: Actuator(torque_limit=0.0), "actuator.torque_limit: expected positive"),
    (lambda: Actuator(rate_limit=np.nan), "actuator.rate_limit: expected finite"),
    (lambda: Sensor(resolution=0.0), "sensor.resolution: expected positive"),
    (lambda: Sensor(noise_std=-1e-3), "sensor.noise_std: expected non-negative"),
    (lambda: Sensor(velocity="kalman"), "sensor.velocity: expected one of"),
    (lambda: Sensor(velocity="filtered"), "sensor.cutoff: expected the cut-off"),
    (lambda: Sensor(cutoff=10.0), "sensor.cutoff: applies to velocity='filtered' only"),
    (lambda: Sensor(resolution=1e-3, counts_per_rev=100), "not both"),
    (lambda: Sensor(counts_per_rev=10.5), "sensor.counts_per_rev: expected whole counts"),
    (lambda: Sensor(seed=-3), "sensor.seed"),
    (lambda: JointLimits(1.0, -1.0), "joint_limits.lower: expected below upper"),
    (lambda: JointLimits(-1.0, 1.0, stiffness=0.0), "joint_limits.stiffness"),
    (lambda: JointLimits(-1.0, 1.0, damping=-1.0), "joint_limits.damping"),
])
def test_bad_parts(make, match):
    with pytest.raises((ParameterError, DimensionError), match=match):
        make()


def test_a_diverging_member_stops_alone_on_both_paths():
    robot = CartesianRobot(m=(M,), fv=(C,))
    # K_P T_c² / M beyond the sampled loop's stability: member 1 diverges, member 0 not
    law = PD(Kp=np.array([10.0, 4000.0])[:, None, None], Kd=1.0, q_d=[QD])
    kw = dict(control_period=0.05, state_bound=1e3, on_failure="keep")
    a = simulate(robot, law, 3.0, [0.0], backend="numpy", **kw)
    b = simulate(robot, law, 3.0, [0.0], backend="compiled", **kw)
    assert a.diverged.tolist() == b.diverged.tolist() == [False, True]
    assert a.t_diverged[1] == b.t_diverged[1]
    for r in (a, b):  # the failed member's samples from its failure on are NaN, all signals
        assert np.isnan(r.tau_commanded[-1, 1]).all() and np.isnan(r.q[-1, 1]).all()
    assert np.isfinite(a.q[:, 0]).all()
    _agree(a.member(0), b.member(0), {"tau": 100.0, "tau_commanded": 100.0})


def _head(res, k):
    """The signals of ``res`` over its first ``k`` samples."""
    from types import SimpleNamespace

    return SimpleNamespace(**{name: None if getattr(res, name) is None else
                              getattr(res, name)[:k] for name in SIGNALS if name !=
                              "saturated_time"}, saturated_time=None)


@pytest.mark.slow
@pytest.mark.parametrize("law", ["feedback_linearization", "slotine_li", "pd", "paden_panja"])
def test_compiled_agrees_with_numpy_for_more_laws(law):
    from roboctrl.control import FeedbackLinearization, PadenPanja, SlotineLi
    from roboctrl.trajectory import Sinusoid

    robot = Planar2R()
    ref = Sinusoid(offset=[0.0, 0.5], amplitude=0.4, omega=[1.0, 2.0])
    wrong = robot.with_parameters(m=(1.4, 0.6))
    ctrl = {"feedback_linearization": lambda: FeedbackLinearization(wrong, Kp=100.0, Kd=20.0,
                                                                    reference=ref),
            "slotine_li": lambda: SlotineLi(wrong, Kp=100.0, Kd=20.0, Gamma=2.0, reference=ref),
            "pd": lambda: PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2]),
            "paden_panja": lambda: PadenPanja(wrong, Kp=100.0, Kd=20.0, reference=ref)}[law]()
    for kw in CASES.values():  # a run may diverge (a rough estimate, a slow sample rate)
        a = simulate(robot, ctrl, 1.0, [0.0, 0.5], backend="numpy", on_failure="keep", **kw)
        b = simulate(robot, ctrl, 1.0, [0.0, 0.5], backend="compiled", on_failure="keep",
                     **kw)
        assert a.diverged == b.diverged
        if a.diverged:  # the growth amplifies rounding: compare the first half of the run
            assert abs(a.t_diverged - b.t_diverged) < 0.01
            half = len(a.t[a.t < a.t_diverged / 2])
            a, b = (_head(r, half) for r in (a, b))
        _agree(a, b, {"tau": 100.0, "tau_commanded": 100.0, "limit_torque": 1e6})


@pytest.mark.slow
def test_compiled_agrees_with_numpy_with_a_contact_and_stops():
    from roboctrl.simulation.environment import CompliantSurface

    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=200.0, Kd=30.0, q_d=[0.3, 0.9])
    wall = CompliantSurface(point=[1.2, 0.0], normal=[-1.0, 0.0], stiffness=2000.0)
    kw = dict(environment=wall, joint_limits=JointLimits(-1.0, 0.8), control_period=0.004,
              actuator=Actuator(torque_limit=60.0), disturbance=[0.5, -0.2])
    a = simulate(robot, law, 1.0, [0.0, 0.0], backend="numpy", **kw)
    b = simulate(robot, law, 1.0, [0.0, 0.0], backend="compiled", **kw)
    assert b.backend == "compiled"
    _agree(a, b, {"tau": 100.0, "tau_commanded": 100.0, "limit_torque": 1e6})
    assert np.allclose(a.extras["contact_force"], b.extras["contact_force"], atol=1e-6)


def test_a_torque_limit_per_member_as_a_sweep_axis():
    robot, law = _two_r()
    limits = np.array([5.0, 50.0])[:, None]  # (B, 1): one limit for both joints of a member
    res = simulate(robot, law, 0.2, [0.0, 0.0], control_period=0.002,
                   actuator=Actuator(torque_limit=limits), backend="numpy")
    assert res.batch_shape == (2,)
    assert np.abs(res.tau[:, 0]).max() == 5.0 and np.abs(res.tau[:, 1]).max() <= 50.0
    assert np.all(res.saturated_time[0] >= res.saturated_time[1])
    assert res.saturated_time[0, 1] > res.saturated_time[1, 1]


def test_a_law_saturating_itself_at_the_actuator_limit_counts_as_saturated():
    """PID(torque_limit=τ_max) commands exactly ±τ_max; the actuator then never clips, but
    the joint is saturated: saturated_time = the time |τ| sits at the limit, both paths."""
    robot = Planar2R()
    law = PID(Kp=400.0, Ki=200.0, Kd=40.0, q_d=[1.2, -0.6], torque_limit=15.0)
    runs = [simulate(robot, law, 1.0, [0.0, 0.0], dt=1e-3, control_period=1e-3,
                     actuator=Actuator(torque_limit=15.0), backend=b)
            for b in ("numpy", "compiled")]
    for res in runs:
        at_limit = np.abs(res.tau[:-1]) >= 15.0
        assert at_limit.any()
        np.testing.assert_allclose(res.saturated_time, 1e-3 * at_limit.sum(axis=0), atol=1e-12)
    np.testing.assert_allclose(runs[0].saturated_time, runs[1].saturated_time, atol=1e-12)
