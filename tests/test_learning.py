"""Iterative learning of gravity compensation (formulary §9, corrections §9)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from matplotlib.figure import Figure

from roboctrl import simulate
from roboctrl.analysis import ILCResult, check_regulation, run_iterative_learning
from roboctrl.control import IterativeLearning
from roboctrl.errors import DimensionError, GainError, ParameterError
from roboctrl.models import Planar2R
from roboctrl.plot import plot_ilc
from roboctrl.trajectory import Quintic

ROBOT = Planar2R()
ALPHA = ROBOT.gravity_gradient_bound()
Q_D = np.array([0.8, 0.3])
KP, KD, GAMMA = 40.0, [25.0, 8.0], 2.0
RUN = dict(settle_time=2.0, dt=5e-3)


@pytest.fixture(scope="module")
def ilc():
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=GAMMA, q_d=Q_D)
    return run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=25, tol=1e-7,
                                  keep_results=True, **RUN)


def test_measured_contraction_never_exceeds_rho(ilc):
    assert isinstance(ilc, ILCResult)
    assert ilc.rho == pytest.approx(ALPHA / (GAMMA * KP - ALPHA))
    assert ilc.rho < 1 and ilc.report.satisfied
    assert ilc.converged and ilc.errors[-1] <= 1e-7 < ilc.errors[-2]
    assert np.all(ilc.ratios <= ilc.rho)
    np.testing.assert_allclose(ilc.ratios, ilc.errors[1:] / ilc.errors[:-1])
    assert np.all(ilc.errors <= ilc.bound_curve() * (1 + 1e-12))


def test_late_contraction_matches_the_linearised_learning_map(ilc):
    # γK_P e_i = g(q_i) − g(q_{i−1}) ≈ G (e_{i−1} − e_i)  ⇒  e_i = (γK_P + G)⁻¹ G e_{i−1}
    G = ROBOT.gravity_jacobian(Q_D)
    T = np.linalg.solve(GAMMA * KP * np.eye(2) + G, G)
    radius = np.abs(np.linalg.eigvals(T)).max()
    assert ilc.ratios[-1] == pytest.approx(radius, rel=5e-3)
    assert radius < ilc.rho  # the a-priori bound is an inequality, not the rate


def test_iteration_bound_is_respected(ilc):
    e1 = ilc.errors[0]
    bound = 1 + math.log(1e-7 / e1) / math.log(ilc.rho)
    assert ilc.iteration_bound == pytest.approx(bound)
    assert ilc.trials <= math.ceil(bound)


def test_feedforward_learns_gravity(ilc):
    u = ilc.feedforward
    assert u.shape == (ilc.trials + 1, 2)
    np.testing.assert_array_equal(u[0], 0.0)
    # u_i → g(q_d); the distance is ≤ α ‖e_k‖ + γK_P ‖e_k‖ at the last rest point
    np.testing.assert_allclose(u[-1], ROBOT.gravity(Q_D), atol=(ALPHA + GAMMA * KP) * 1e-7)
    # at each rest point u_i = g(q_i) (the update needs only the measured q_i)
    rest = ilc.residual_speed < 1e-7
    assert rest.sum() >= ilc.trials // 2
    np.testing.assert_allclose(u[1:][rest], ROBOT.gravity(ilc.rest_points[rest]), atol=1e-6)
    assert np.all(ilc.residual_speed < 1e-3)


def test_trials_are_simulations_of_the_successive_laws(ilc):
    assert len(ilc.results) == ilc.trials
    for i, res in enumerate(ilc.results):
        law = res.controller
        assert law.iteration == i + 1
        np.testing.assert_allclose(law.u_prev, ilc.feedforward[i])
        np.testing.assert_allclose(res.q[-1], ilc.rest_points[i])
    # restart="continue": each trial starts where the previous one rested
    np.testing.assert_allclose(ilc.results[1].q[0], ilc.results[0].q[-1])
    assert ilc.law.iteration == ilc.trials + 1


def test_next_trial_returns_a_new_law_and_applies_the_update():
    law = IterativeLearning(Kp=[[40.0, 5.0], [5.0, 30.0]], Kd=10.0, gamma=2.5, q_d=Q_D,
                            u_prev=[1.0, -2.0], iteration=3)
    res = simulate(ROBOT, law, 0.2, [0.1, 0.2], dt=5e-3)
    new = law.next_trial(res)
    assert new is not law and new.iteration == 4 and law.iteration == 3
    q_i = res.q[-1]
    expected = 2.5 * np.array([[40.0, 5.0], [5.0, 30.0]]) @ (Q_D - q_i) + np.array([1.0, -2.0])
    np.testing.assert_allclose(new.u_prev, expected)
    np.testing.assert_allclose(law.u_prev, [1.0, -2.0])  # the old law is unchanged
    with pytest.raises(AttributeError, match="immutable"):
        law.u_prev = np.zeros(2)
    # the torque of the law: γK_P(q_d − q) − K_D q̇ + u_{i−1}
    q, dq = np.array([0.2, -0.1]), np.array([0.5, 1.0])
    np.testing.assert_allclose(law.torque(0.0, q, dq, None),
                               2.5 * law.Kp @ (Q_D - q) - 10.0 * dq + [1.0, -2.0])


def test_gain_set_violating_the_contraction_is_not_guaranteed():
    law = IterativeLearning(Kp=0.9 * ALPHA, Kd=KD, gamma=2.0, q_d=Q_D)  # γλ_min = 1.8α < 2α
    rep = check_regulation(law, ROBOT)
    assert not rep.satisfied
    assert not rep["contraction γλ_min(Kp) > 2α"].satisfied
    assert "NOT guaranteed" in rep.to_text()
    res = run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=2, tol=1e-6, **RUN)
    assert not res.report.satisfied
    assert res.rho > 1 and math.isinf(res.iteration_bound)


def test_stop_rule_by_tolerance():
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=GAMMA, q_d=Q_D)
    res = run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=25, tol=5e-3, **RUN)
    assert res.converged and res.trials < 25
    assert res.errors[-1] <= 5e-3 < res.errors[-2]
    short = run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=2, tol=1e-12, **RUN)
    assert short.trials == 2 and not short.converged


def test_ilc_learns_gravity_plus_an_unknown_constant_disturbance():
    d = np.array([2.0, -1.0])
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=3.0, q_d=Q_D)
    res = run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=25, tol=1e-6, disturbance=d,
                                 **RUN)
    assert res.converged
    np.testing.assert_allclose(res.feedforward[-1], ROBOT.gravity(Q_D) - d, atol=2e-4)


def test_restart_from_the_initial_configuration():
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=GAMMA, q_d=Q_D)
    res = run_iterative_learning(ROBOT, law, [0.1, -0.2], trials=2, tol=1e-12,
                                 restart="initial", keep_results=True, settle_time=0.5, dt=5e-3)
    np.testing.assert_allclose(res.results[1].q[0], [0.1, -0.2])
    # a trial too short to settle: the update would not be u_i = g(q_i), and the result says so
    assert np.all(res.residual_speed > 1e-3)
    assert any("still moving" in w for w in res.warnings)


def test_plot_log_scale_with_bound(ilc):
    fig = plot_ilc(ilc)
    assert isinstance(fig, Figure)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    labels = [line.get_label() for line in ax.get_lines()]
    assert any("bound" in s for s in labels) and any("tol" in s for s in labels)
    measured = ax.get_lines()[0]
    np.testing.assert_allclose(measured.get_ydata(), ilc.errors)
    fig2, axes = Figure(), None
    axes = fig2.subplots()
    assert plot_ilc(ilc, ax=axes) is fig2


def test_bad_arguments():
    with pytest.raises(GainError, match=r"gamma: expected a positive learning gain"):
        IterativeLearning(KP, KD, 0.0, Q_D)
    with pytest.raises(GainError, match=r"Kp: expected a symmetric 2×2 matrix"):
        IterativeLearning([[40.0, 1.0], [0.0, 40.0]], KD, 2.0, Q_D)
    with pytest.raises(ParameterError, match="q_d: expected a constant set-point"):
        IterativeLearning(KP, KD, 2.0, Quintic([0.0, 0.0], [1.0, 1.0], 2.0))
    with pytest.raises(DimensionError, match=r"u_prev: expected shape \(\.\.\., 2\)"):
        IterativeLearning(KP, KD, 2.0, Q_D, u_prev=[1.0])
    with pytest.raises(ParameterError, match="iteration: expected an integer ≥ 1"):
        IterativeLearning(KP, KD, 2.0, Q_D, iteration=0)
    law = IterativeLearning(KP, KD, 2.0, Q_D)
    with pytest.raises(ParameterError, match="trials: expected an integer ≥ 1"):
        run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=0)
    with pytest.raises(ParameterError, match="law: expected an IterativeLearning law"):
        run_iterative_learning(ROBOT, object(), [0.0, 0.0])
    with pytest.raises(ParameterError, match="restart: expected 'continue' or 'initial'"):
        run_iterative_learning(ROBOT, law, [0.0, 0.0], restart="again")
    with pytest.raises(ParameterError, match="settle_time: expected positive"):
        run_iterative_learning(ROBOT, law, [0.0, 0.0], settle_time=-1.0)
    with pytest.raises(ParameterError, match="result: expected a SimulationResult"):
        law.next_trial(object())


def test_unsettled_trial_is_reported_in_warnings():
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=GAMMA, q_d=Q_D)
    res = simulate(ROBOT, law, 0.1, [0.0, 0.0], dt=5e-3)
    assert any("still moving" in w for w in res.warnings)


def test_batch_of_learning_gains_equals_single_runs():
    law = IterativeLearning(Kp=KP, Kd=KD, gamma=[2.0, 3.0], q_d=Q_D)
    assert law.batch_shape == (2,)
    res = run_iterative_learning(ROBOT, law, [0.0, 0.0], trials=4, tol=1e-12, **RUN)
    assert res.errors.shape == (4, 2) and res.feedforward.shape == (5, 2, 2)
    assert res.rho == pytest.approx(ALPHA / (2.0 * KP - ALPHA))  # the worst member
    single = run_iterative_learning(ROBOT, IterativeLearning(KP, KD, 3.0, Q_D), [0.0, 0.0],
                                    trials=4, tol=1e-12, **RUN)
    np.testing.assert_allclose(res.errors[:, 1], single.errors, rtol=1e-9)
    np.testing.assert_allclose(res.feedforward[:, 1], single.feedforward, rtol=1e-9)
    assert np.all(res.ratios[1:, 1] <= ALPHA / (3.0 * KP - ALPHA))


def test_iteration_bound_without_gravity_is_one():
    from roboctrl.analysis.learning import _iteration_bound

    assert _iteration_bound(0.5, 0.0, 1e-6) == 1.0  # ρ = 0: the limit of the bound
    assert _iteration_bound(0.5, 0.5, 0.5 * 0.5**3) == pytest.approx(4.0)  # e1 ρ^(i−1) = tol
