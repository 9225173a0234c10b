"""Regulation laws (formulary §8, corrections §8): convergence, equilibria, tightness, PID."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from roboctrl import simulate as _simulate
from roboctrl.analysis import check_regulation, pd_equilibrium
from roboctrl.control import (
    PD,
    PID,
    IterativeLearning,
    PDGravityCancellation,
    PDGravityCompensation,
)
from roboctrl.errors import DimensionError, GainError, ModelError, SimulationError
from roboctrl.models import CartesianRobot, Planar2R
from roboctrl.simulation import closed_loop_dynamics

ROBOT = Planar2R()


def simulate(*args, **kw):
    """The numpy reference path: these tests are about the laws, not the compiled backend."""
    return _simulate(*args, backend="numpy", **kw)


ALPHA = ROBOT.gravity_gradient_bound()
UP = np.array([np.pi / 2, 0.0])  # upright: g = 0, and ∂g/∂q has the eigenvalue −α


def fd_jacobian(robot, law, x0, step=1e-6, disturbance=None):
    """Central differences of the simulator's own closed-loop vector field."""
    f = closed_loop_dynamics(robot, law, disturbance=disturbance)
    cols = []
    for j in range(x0.size):
        d = np.zeros(x0.size)
        d[j] = step
        cols.append((f(0.0, x0 + d)[0] - f(0.0, x0 - d)[0]) / (2 * step))
    return np.stack(cols, -1)


# --- PD + g(q_d) -----------------------------------------------------------------------------
def test_pd_gravity_compensation_converges_from_random_starts():
    q_d = np.array([0.7, -0.4])
    law = PDGravityCompensation(ROBOT, Kp=1.3 * ALPHA, Kd=[12.0, 4.0], q_d=q_d)
    assert check_regulation(law).satisfied
    q0 = np.random.default_rng(7).uniform(-np.pi, np.pi, (6, 2))
    res = simulate(ROBOT, law, 6.0, q0, dt=2e-3)
    assert res.q.shape == (3001, 6, 2)
    assert np.all(res.final_error() < 1e-4)
    assert np.all(np.linalg.norm(res.dq[-1], axis=-1) < 1e-3)


def _energy_balance(law, V):
    """V(T) − V(0) = −∫ q̇ᵀ K_D q̇ dt along a simulated run (the Lyapunov identity)."""
    res = simulate(ROBOT, law, 2.0, [-0.5, 1.0], [1.0, -1.0], dt=1e-3)
    Vt = V(res.q, res.dq)
    Kd = law.Kd
    diss = np.einsum("ti,ij,tj->t", res.dq, Kd, res.dq)
    np.testing.assert_allclose(Vt[1:] - Vt[0], -cumulative_simpson(diss, x=res.t),
                               atol=1e-6 * Vt[0])
    return res


def test_gravity_compensation_lyapunov_identity():
    q_d = np.array([0.6, 0.3])
    Kp = np.array([[30.0, 4.0], [4.0, 25.0]])
    law = PDGravityCompensation(ROBOT, Kp=Kp, Kd=[3.0, 1.0], q_d=q_d)
    g_d = ROBOT.gravity(q_d)

    def V(q, dq):
        e = q_d - q
        return (ROBOT.kinetic_energy(q, dq) + 0.5 * np.einsum("ti,ij,tj->t", e, Kp, e)
                + ROBOT.potential_energy(q) - ROBOT.potential_energy(q_d) + e @ g_d)

    _energy_balance(law, V)


def test_gravity_cancellation_lyapunov_identity_and_small_gains():
    q_d = np.array([0.6, 0.3])
    law = PDGravityCancellation(ROBOT, Kp=4.0, Kd=4.0, q_d=q_d)  # λ_min(Kp) ≪ α: still GAS
    assert check_regulation(law).satisfied

    def V(q, dq):
        e = q_d - q
        return ROBOT.kinetic_energy(q, dq) + 0.5 * 4.0 * np.sum(e**2, -1)

    _energy_balance(law, V)
    res = simulate(ROBOT, law, 8.0, [-2.0, 2.5], dt=4e-3)
    assert res.final_error() < 1e-2


# --- PD alone --------------------------------------------------------------------------------
def test_pd_alone_settles_exactly_at_pd_equilibrium():
    Kp = np.array([[45.0, 5.0], [5.0, 30.0]])
    q_d = np.array([0.3, 0.2])
    law = PD(Kp, [12.0, 4.0], q_d)
    eq = pd_equilibrium(ROBOT, Kp, q_d)
    assert eq.unique and eq.error_norm > 0.3  # PD leaves a large error under gravity
    res = simulate(ROBOT, law, 8.0, [0.0, 0.0], dt=2e-3)
    np.testing.assert_allclose(res.q[-1], eq.q, atol=1e-7)
    np.testing.assert_allclose(res.e[-1], eq.error, atol=1e-7)
    rep = check_regulation(law, ROBOT)
    assert not rep.satisfied and not rep["g(q_d) = 0"].satisfied


def test_pd_upright_set_point_is_reached():
    law = PD(2.0 * ALPHA, [10.0, 3.0], UP)
    assert check_regulation(law, ROBOT).satisfied
    res = simulate(ROBOT, law, 6.0, [0.9, 0.6], dt=2e-3)
    assert res.final_error() < 1e-4


# --- tightness of λ_min(K_P) > α at the upright pose ------------------------------------------
@pytest.mark.parametrize("factor", [0.999, 1.001])
def test_upright_linearisation_is_tight_at_alpha(factor):
    k = factor * ALPHA
    law = PD(k, [10.0, 3.0], UP)
    A = fd_jacobian(ROBOT, law, np.concatenate([UP, [0.0, 0.0]]))
    re = np.linalg.eigvals(A).real.max()
    # analytic: the stiffness of the linearisation is Kp + ∂g/∂q(q_d), with λ_min = k − α
    stiff = k * np.eye(2) + ROBOT.gravity_jacobian(UP)
    assert np.linalg.eigvalsh(stiff).min() == pytest.approx(k - ALPHA, abs=1e-9)
    if factor < 1:
        assert re > 0
        assert not check_regulation(law, ROBOT).satisfied
    else:
        assert re < 0
        assert check_regulation(law, ROBOT).satisfied


def test_upright_below_alpha_falls_away_above_returns():
    x_pert = UP + np.array([1e-3, -1e-3])
    below = simulate(ROBOT, PD(0.5 * ALPHA, [2.0, 1.0], UP), 4.0, x_pert, dt=2e-3)
    above = simulate(ROBOT, PD(1.5 * ALPHA, [8.0, 3.0], UP), 4.0, x_pert, dt=2e-3)
    e0 = np.linalg.norm(x_pert - UP)
    assert below.final_error() > 50 * e0
    assert above.final_error() < 1e-2 * e0


# --- PID -------------------------------------------------------------------------------------
PID_GAINS = dict(Kp=[200.0, 60.0], Ki=[400.0, 100.0], Kd=[40.0, 10.0])


def test_pid_removes_the_steady_state_error_that_pd_leaves():
    q_d = np.array([0.5, 0.3])
    d = np.array([3.0, -2.0])  # constant disturbance torque, unknown to the laws
    Kp = np.diag(PID_GAINS["Kp"])
    pd = PDGravityCancellation(ROBOT, Kp=Kp, Kd=PID_GAINS["Kd"], q_d=q_d)
    res_pd = simulate(ROBOT, pd, 5.0, [0.4, 0.2], dt=2e-3, disturbance=d)
    # analytic rest point of PD + g(q): K_P e + d = 0
    np.testing.assert_allclose(res_pd.e[-1], -np.linalg.solve(Kp, d), atol=1e-6)
    pid = PID(q_d=q_d, **PID_GAINS)  # no gravity model at all
    assert check_regulation(pid, ROBOT).satisfied
    res = simulate(ROBOT, pid, 5.0, [0.4, 0.2], dt=2e-3, disturbance=d)
    assert res.final_error() < 1e-5 < 1e-3 * np.linalg.norm(res_pd.e[-1])
    # the integral has learnt gravity and the disturbance: K_I z = g(q_d) − d
    np.testing.assert_allclose(pid.Ki @ res.z[-1], ROBOT.gravity(q_d) - d, atol=1e-3)


def test_pid_state_derivative_is_the_error():
    pid = PID(q_d=[0.5, 0.3], **PID_GAINS)
    q, dq, z = np.array([0.1, 0.2]), np.array([0.3, -0.4]), np.array([0.01, 0.02])
    np.testing.assert_allclose(pid.state_derivative(0.0, q, dq, z), [0.4, 0.1])
    u = pid.torque(0.0, q, dq, z)
    np.testing.assert_allclose(u, np.diag(PID_GAINS["Kp"]) @ [0.4, 0.1]
                               + np.diag(PID_GAINS["Ki"]) @ z - np.diag(PID_GAINS["Kd"]) @ dq)


class FlippedPID:
    """The formulary's typo: u = K_P e − K_I ∫e − K_D q̇ (a user-written law)."""

    def __init__(self, pid):
        self.pid, self.state_size, self.reference = pid, pid.state_size, pid.reference

    def initial_state(self):
        return self.pid.initial_state()

    def torque(self, t, q, dq, z):
        return self.pid.torque(t, q, dq, z) - 2 * (np.asarray(z) @ self.pid.Ki)

    def state_derivative(self, t, q, dq, z):
        return self.pid.state_derivative(t, q, dq, z)


@pytest.mark.parametrize("ki", [1.0, 10.0, 35.0])  # the corrected PID is stable below 40
def test_flipped_sign_pid_is_unstable_for_every_ki(ki):
    # 1 DOF, no gravity: m s³ + k_D s² + k_P s − k_I has p(0) < 0 < p(∞): a positive root
    robot = CartesianRobot(m=(2.0,))
    pid = PID(Kp=20.0, Ki=ki, Kd=4.0, q_d=[0.0])
    flipped = FlippedPID(pid)
    re = np.linalg.eigvals(fd_jacobian(robot, flipped, np.zeros(3))).real.max()
    assert re > 0
    assert np.linalg.eigvals(fd_jacobian(robot, pid, np.zeros(3))).real.max() < 0


def test_flipped_sign_pid_diverges_on_the_2r():
    q_d = np.array([0.5, 0.3])
    pid = PID(q_d=q_d, **PID_GAINS)
    flipped = FlippedPID(pid)
    with pytest.raises(SimulationError, match="diverged"):
        simulate(ROBOT, flipped, 20.0, [0.4, 0.2], dt=2e-3, state_bound=50.0)
    assert simulate(ROBOT, pid, 1.0, [0.4, 0.2], dt=2e-3).final_error() < 0.1


@pytest.mark.parametrize("factor", [0.99, 1.01])
def test_pid_routh_condition_is_tight_on_one_dof(factor):
    m, kp, kd = 2.0, 20.0, 4.0
    robot = CartesianRobot(m=(m,), g0=9.81, gravity_axis=0)  # constant gravity, ∂g/∂q = 0
    ki = factor * kd * kp / m  # Routh: k_D k_P > m k_I
    pid = PID(Kp=kp, Ki=ki, Kd=kd, q_d=[0.3])
    rep = check_regulation(pid, robot)
    z_eq = np.array([robot.gravity([0.3])[0] / ki])
    re = np.linalg.eigvals(fd_jacobian(robot, pid, np.array([0.3, 0.0, z_eq[0]]))).real.max()
    assert rep["Routh per joint"].value == pytest.approx(kd * kp - m * ki)
    assert rep["Routh per joint"].required
    assert rep.satisfied is (factor < 1)
    assert bool(re < 0) is (factor < 1)


def test_pid_analytic_linearisation_matches_simulator_on_2r():
    q_d = np.array([0.5, 0.3])
    pid = PID(q_d=q_d, **PID_GAINS)
    z_eq = np.linalg.solve(pid.Ki, ROBOT.gravity(q_d))
    A_fd = fd_jacobian(ROBOT, pid, np.concatenate([q_d, [0, 0], z_eq]))
    rep = check_regulation(pid, ROBOT)
    assert rep["linearisation Hurwitz"].value == pytest.approx(
        np.linalg.eigvals(A_fd).real.max(), abs=1e-5)


# --- batches, immutability -------------------------------------------------------------------
def test_batch_of_gain_sets_matches_single_runs():
    q_d = [0.4, -0.2]
    Kp = np.stack([np.eye(2) * k for k in (30.0, 50.0, 80.0)])
    law = PDGravityCompensation(ROBOT, Kp=Kp, Kd=8.0, q_d=q_d)
    assert law.batch_shape == (3,)
    res = simulate(ROBOT, law, 0.5, [0.0, 0.0], dt=2e-3)
    for k in range(3):
        single = simulate(ROBOT, PDGravityCompensation(ROBOT, Kp=Kp[k], Kd=8.0, q_d=q_d), 0.5,
                          [0.0, 0.0], dt=2e-3)
        np.testing.assert_allclose(res.q[:, k], single.q, atol=1e-12)


def test_laws_are_immutable():
    law = PD(30.0, 5.0, [0.0, 0.0])
    with pytest.raises(AttributeError, match="immutable"):
        law.Kp = np.eye(2)
    with pytest.raises(ValueError):
        law.Kp[0, 0] = 1.0
    pid = PID(Kp=30.0, Ki=1.0, Kd=5.0, q_d=[0.0, 0.0])
    with pytest.raises(AttributeError, match="immutable"):
        pid.Ki = 0.0


# --- bad gains -------------------------------------------------------------------------------
NONSYM = [[30.0, 2.0], [0.0, 30.0]]
INDEF = [[30.0, 0.0], [0.0, -3.0]]


def _builders():
    return {
        "PD": lambda **g: PD(g.get("Kp", 30.0), g.get("Kd", 5.0), [0.0, 0.0]),
        "PDGravityCancellation": lambda **g: PDGravityCancellation(
            ROBOT, g.get("Kp", 30.0), g.get("Kd", 5.0), [0.0, 0.0]),
        "PDGravityCompensation": lambda **g: PDGravityCompensation(
            ROBOT, g.get("Kp", 30.0), g.get("Kd", 5.0), [0.0, 0.0]),
        "PID": lambda **g: PID(g.get("Kp", 30.0), g.get("Ki", 1.0), g.get("Kd", 5.0), [0.0, 0.0]),
        "IterativeLearning": lambda **g: IterativeLearning(g.get("Kp", 30.0), g.get("Kd", 5.0),
                                                           2.0, [0.0, 0.0]),
    }


@pytest.mark.parametrize("law", list(_builders()))
@pytest.mark.parametrize("gain", ["Kp", "Kd"])
def test_bad_gains_give_clear_errors(law, gain):
    build = _builders()[law]
    with pytest.raises(GainError, match=rf"{gain}: expected a symmetric 2×2 matrix, got"):
        build(**{gain: NONSYM})
    with pytest.raises(GainError, match=rf"{gain}: expected a symmetric positive definite 2×2 "
                                        r"matrix, got .* with eigenvalues \[-3\., 30\.\]"):
        build(**{gain: INDEF})
    with pytest.raises(DimensionError, match=rf"{gain}: expected a scalar, a vector of 2 "
                                             r"diagonal entries .* got shape \(3,\)"):
        build(**{gain: [1.0, 2.0, 3.0]})
    with pytest.raises(DimensionError, match=rf"{gain}: expected .* got shape \(3, 3\)"):
        build(**{gain: np.eye(3)})
    with pytest.raises(GainError, match=rf"{gain}: expected a symmetric positive definite"):
        build(**{gain: 0.0})


def test_pid_integral_gain_may_be_semi_definite_but_not_negative():
    PID(30.0, 0.0, 5.0, [0.0, 0.0])
    with pytest.raises(GainError, match=r"Ki: expected a symmetric positive semi-definite"):
        PID(30.0, -1.0, 5.0, [0.0, 0.0])


def test_bad_set_point_and_model():
    with pytest.raises(DimensionError, match=r"q_d: expected shape \(2,\), got shape \(3,\)"):
        PDGravityCompensation(ROBOT, 30.0, 5.0, [0.0, 0.0, 0.0])
    with pytest.raises(ModelError, match=r"does not provide \['gravity'\]"):
        PDGravityCancellation(object(), 30.0, 5.0, [0.0, 0.0])


@pytest.mark.parametrize("make", [
    lambda q_d: PD(30.0, 5.0, q_d),
    lambda q_d: PDGravityCancellation(ROBOT, 30.0, 5.0, q_d),
    lambda q_d: PDGravityCompensation(ROBOT, 30.0, 5.0, q_d),
    lambda q_d: IterativeLearning(30.0, 5.0, 2.0, q_d),
], ids=["PD", "PDGravityCancellation", "PDGravityCompensation", "IterativeLearning"])
def test_set_point_laws_refuse_a_moving_reference(make):
    """A set-point law given a trajectory once silently held q_d(0) (PD even misread its
    size); a moving reference is refused, a Constant accepted with its own dimension."""
    from roboctrl.errors import ParameterError
    from roboctrl.trajectory import Constant, Quintic, Sinusoid

    law = make(Constant([0.4, -0.2]))
    assert law.n == 2 and law.q_d.tolist() == [0.4, -0.2]
    # the motion of this quintic ends at t = 1 s, so ṗ_d(0) = ṗ_d(1) = ṗ_d(100) = 0
    for moving in (Quintic([0.0, 0.0], [1.0, 0.5], T=1.0), Sinusoid([0.0, 0.0], 0.1, 2.0)):
        with pytest.raises(ParameterError, match=r"q_d: expected a constant set-point .*"
                                                 r"got the moving reference"):
            make(moving)


def test_pid_takes_its_size_from_a_reference():
    from roboctrl.trajectory import Quintic

    pid = PID(30.0, 1.0, 5.0, Quintic([0.0, 0.0, 0.0], [1.0, 0.5, 0.2], T=1.0))
    assert pid.n == 3 and pid.state_size == 3


@pytest.mark.parametrize("factor", [0.99, 1.01])
def test_pid_routh_condition_counts_viscous_friction(factor):
    """m s³ + (k_D + f_v) s² + k_P s + k_I: friction adds to the damping. The margin once
    ignored f_v and called this stable loop (Hurwitz linearisation) not guaranteed."""
    m, kp, kd, fv = 2.0, 20.0, 4.0, 3.0
    robot = CartesianRobot(m=(m,), g0=9.81, gravity_axis=0, fv=(fv,))
    ki = factor * (kd + fv) * kp / m
    pid = PID(Kp=kp, Ki=ki, Kd=kd, q_d=[0.3])
    rep = check_regulation(pid, robot)
    z_eq = robot.gravity([0.3])[0] / ki
    re = np.linalg.eigvals(fd_jacobian(robot, pid, np.array([0.3, 0.0, z_eq]))).real.max()
    assert bool(re < 0) is (factor < 1)  # the simulator's own vector field decides
    assert rep["Routh per joint"].value == pytest.approx((kd + fv) * kp - m * ki)
    assert rep["Routh per joint"].satisfied is rep["linearisation Hurwitz"].satisfied
    assert rep.satisfied is (factor < 1)
