"""Contact environment, impedance control and PD with contact-force cancellation (§15).

Independent routes: the static balance K_d(p − p_d) = F_c at rest in contact, the target
impedance ODE integrated separately (scipy) and driven by the recorded contact force, the
virtual work Jᵀ F_c by finite differences of the contact potential.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

import roboctrl
from roboctrl.control import ImpedanceControl, PDContactForceCancellation
from roboctrl.errors import GainError, ModelError, ParameterError
from roboctrl.models import Planar2R
from roboctrl.simulation.environment import CompliantSurface
from roboctrl.trajectory import Sinusoid

ROBOT = Planar2R()
WALL = CompliantSurface(point=[1.3, 0.0], normal=[-1.0, 0.0], stiffness=3000.0, damping=20.0)


def ik(p, elbow=-1.0):
    x, y = p
    c2 = (x * x + y * y - 2.0) / 2.0
    q2 = elbow * np.arccos(c2)
    q1 = np.arctan2(y, x) - np.arctan2(np.sin(q2), 1.0 + np.cos(q2))
    return np.array([q1, q2])


# -- environment ---------------------------------------------------------------------------
def test_surface_force_penetration_and_virtual_work():
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, (50, 2))
    dq = rng.normal(size=(50, 2))
    spring = CompliantSurface([1.3, 0.0], [-1.0, 0.0], stiffness=3000.0, unilateral=True)
    p = ROBOT.forward_kinematics(q)
    delta = spring.penetration(ROBOT, q)
    assert np.allclose(delta, p[:, 0] - 1.3)
    F = spring.contact_force(ROBOT, q, dq)
    assert np.all(F[:, 0] <= 0) and np.allclose(F[:, 1], 0)
    assert np.allclose(F[:, 0], -3000.0 * np.maximum(delta, 0.0))
    # Jᵀ F_c = −∂U/∂q with U = ½ k max(δ, 0)² (no damping)
    U = lambda x: 0.5 * 3000.0 * np.maximum(spring.penetration(ROBOT, x), 0.0) ** 2
    eps = 1e-6
    grad = np.stack([(U(q + eps * e) - U(q - eps * e)) / (2 * eps) for e in np.eye(2)], -1)
    inside = delta > 1e-3
    assert inside.sum() > 5
    assert np.allclose(spring.generalized_force(ROBOT, q, dq)[inside], -grad[inside], atol=1e-4)
    # unilateral: a fast retreat cannot make the damper pull
    damped = CompliantSurface([1.3, 0.0], [-1.0, 0.0], stiffness=10.0, damping=1e4)
    assert np.all(damped.normal_force(ROBOT, q, dq) >= 0.0)


def test_surface_validation_messages():
    with pytest.raises(ParameterError, match="normal: expected a non-zero vector"):
        CompliantSurface([1.0, 0.0], [0.0, 0.0], stiffness=10.0)
    with pytest.raises(ParameterError, match="stiffness: expected positive"):
        CompliantSurface([1.0, 0.0], [1.0, 0.0], stiffness=-1.0)


def test_simulate_records_contact_signals():
    law = PDContactForceCancellation(ROBOT, Kp=50.0, Kd=10.0, q_d=ik([1.4, 0.3]), environment=WALL)
    res = roboctrl.simulate(ROBOT, law, 0.5, ik([1.25, 0.3]), environment=WALL, dt=2e-3)
    assert res.extras["contact_force"].shape == (len(res.t), 2)
    assert res.extras["penetration"].shape == (len(res.t),)
    assert res.extras["penetration"].max() > 0.05


# -- impedance --------------------------------------------------------------------------------
P_D = np.array([1.4, 0.4])  # the impedance's rest point lies 10 cm inside the wall


@pytest.mark.parametrize("Md", [np.diag([2.0, 1.0]), "robot"])
def test_at_rest_in_contact_the_deflection_is_Kd_inverse_Fc(Md):
    Kd = np.array([[400.0, 50.0], [50.0, 300.0]])
    law = ImpedanceControl(ROBOT, Md=Md, Dd=60.0, Kd=Kd, p_d=P_D, environment=WALL)
    res = roboctrl.simulate(ROBOT, law, 3.0, ik([1.2, 0.4]), environment=WALL, dt=2e-3)
    p = ROBOT.forward_kinematics(res.q[-1])
    Fc = res.extras["contact_force"][-1]
    assert np.linalg.norm(res.dq[-1]) < 1e-6  # at rest
    assert abs(Fc[0]) > 20.0  # really in contact
    assert np.allclose(p - P_D, np.linalg.solve(Kd, Fc), atol=1e-7)
    # the balance with the wall: p_x = 1.3 + |F|/k
    assert p[0] == pytest.approx(1.3 + abs(Fc[0]) / 3000.0, abs=1e-9)


def test_closed_loop_follows_the_target_impedance_driven_by_the_recorded_force():
    Md, Dd, Kd = np.diag([1.5, 1.0]), np.diag([30.0, 25.0]), np.diag([250.0, 200.0])
    ref = Sinusoid(offset=[1.35, 0.3], amplitude=[0.08, 0.1], omega=3.0)
    # an undamped wall: the contact force is continuous (a damped one jumps at the touch,
    # which no interpolation of the recorded samples would follow)
    wall = CompliantSurface(point=[1.3, 0.0], normal=[-1.0, 0.0], stiffness=3000.0)
    law = ImpedanceControl(ROBOT, Md=Md, Dd=Dd, Kd=Kd, p_d=ref, environment=wall)
    q0 = ik([1.2, 0.25])
    res = roboctrl.simulate(ROBOT, law, 1.5, q0, environment=wall, dt=1e-3)
    assert res.extras["penetration"].max() > 0.01 and res.extras["penetration"].min() < 0
    Fc = CubicSpline(res.t, res.extras["contact_force"])

    def target(t, y):
        p, dp = y[:2], y[2:]
        pd, dpd, ddpd = ref.evaluate(t)
        ddp = ddpd + np.linalg.solve(Md, Dd @ (dpd - dp) + Kd @ (pd - p) + Fc(t))
        return np.concatenate([dp, ddp])

    p0 = ROBOT.forward_kinematics(q0)
    sol = solve_ivp(target, (0, 1.5), np.concatenate([p0, [0.0, 0.0]]), t_eval=res.t,
                    rtol=1e-10, atol=1e-12, max_step=1e-3)
    p_sim = ROBOT.forward_kinematics(res.q)
    assert np.abs(sol.y[:2].T - p_sim).max() < 2e-5
    assert res.p is not None and np.allclose(res.p, p_sim)  # recorded as a task reference


def test_without_the_force_term_the_target_is_not_met():
    """Dropping Jᵀ(M_p M_d⁻¹ − I)F_c with M_d ≠ M_p changes the motion (the term matters)."""
    Md, Dd, Kd = np.diag([8.0, 8.0]), 60.0, 300.0
    law = ImpedanceControl(ROBOT, Md=Md, Dd=Dd, Kd=Kd, p_d=P_D, environment=WALL)
    blind = CompliantSurface([5.0, 0.0], [-1.0, 0.0], stiffness=3000.0)  # senses no contact
    wrong = ImpedanceControl(ROBOT, Md=Md, Dd=Dd, Kd=Kd, p_d=P_D, environment=blind)
    q0 = ik([1.25, 0.4])
    a = roboctrl.simulate(ROBOT, law, 0.6, q0, environment=WALL, dt=2e-3)
    b = roboctrl.simulate(ROBOT, wrong, 0.6, q0, environment=WALL, dt=2e-3)
    assert np.abs(a.p - b.p).max() > 5e-3


def test_impedance_validation():
    with pytest.raises(ModelError, match="force-sensor model"):
        ImpedanceControl(ROBOT, Md=1.0, Dd=1.0, Kd=1.0, p_d=P_D)
    with pytest.raises(GainError, match="Kd: expected a symmetric positive definite"):
        ImpedanceControl(ROBOT, Md=1.0, Dd=1.0, Kd=[[1.0, 0.0], [0.0, -2.0]], p_d=P_D,
                         environment=WALL)
    with pytest.raises(ModelError, match="'robot'"):
        ImpedanceControl(ROBOT, Md="apparent", Dd=1.0, Kd=1.0, p_d=P_D)


def test_impedance_batched_gains_match_single_runs():
    Kd = np.stack([200.0 * np.eye(2), 500.0 * np.eye(2)])
    law = ImpedanceControl(ROBOT, Md="robot", Dd=40.0, Kd=Kd, p_d=P_D, environment=WALL)
    q0 = ik([1.2, 0.4])
    res = roboctrl.simulate(ROBOT, law, 0.3, q0, environment=WALL, dt=2e-3)
    one = ImpedanceControl(ROBOT, Md="robot", Dd=40.0, Kd=500.0, p_d=P_D)
    r1 = roboctrl.simulate(ROBOT, one, 0.3, q0, environment=WALL, dt=2e-3)
    assert np.allclose(res.q[:, 1], r1.q, atol=1e-12)


# -- PD with contact-force cancellation ---------------------------------------------------
def test_pd_contact_force_cancellation_settles_at_qd_despite_the_contact():
    q_d = ik([1.4, 0.3])  # 10 cm inside the wall
    law = PDContactForceCancellation(ROBOT, Kp=80.0, Kd=15.0, q_d=q_d, environment=WALL)
    res = roboctrl.simulate(ROBOT, law, 2.5, ik([1.2, 0.2]), environment=WALL, dt=2e-3)
    assert np.allclose(res.q[-1], q_d, atol=1e-6)  # the contact force is cancelled exactly
    assert abs(res.extras["contact_force"][-1, 0]) == pytest.approx(0.1 * 3000.0, rel=1e-4)
    # while the same PD without the cancellation is pushed back by the wall
    from roboctrl.control import PDGravityCancellation

    plain = PDGravityCancellation(ROBOT, Kp=80.0, Kd=15.0, q_d=q_d)
    r2 = roboctrl.simulate(ROBOT, plain, 1.0, ik([1.2, 0.2]), environment=WALL, dt=2e-3)
    assert np.linalg.norm(r2.q[-1] - q_d) > 1e-2


def test_contact_plot_returns_a_figure():
    from matplotlib.figure import Figure

    from roboctrl.plot.interaction import plot_contact

    law = PDContactForceCancellation(ROBOT, Kp=50.0, Kd=10.0, q_d=ik([1.4, 0.3]), environment=WALL)
    res = roboctrl.simulate(ROBOT, law, 0.2, ik([1.25, 0.3]), environment=WALL, dt=2e-3)
    fig = plot_contact(res)
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert np.allclose(fig.axes[0].lines[0].get_ydata(), res.extras["contact_force"][:, 0])


def test_surface_damping_acts_on_the_penetration_rate():
    """f = K δ + B δ̇ with δ̇ by a finite difference of δ along the motion (bilateral)."""
    rng = np.random.default_rng(3)
    q, dq = rng.uniform(-1.0, 1.0, (20, 2)), rng.normal(size=(20, 2))
    wall = CompliantSurface([1.3, 0.2], [-0.6, 0.8], stiffness=500.0, damping=40.0,
                            unilateral=False)
    h = 1e-6
    ddelta = (wall.penetration(ROBOT, q + h * dq) - wall.penetration(ROBOT, q - h * dq)) / (2 * h)
    f = wall.normal_force(ROBOT, q, dq)
    assert np.allclose(f, 500.0 * wall.penetration(ROBOT, q) + 40.0 * ddelta, atol=1e-6)
    # and the joint torque is Jᵀ n̂ f, the same force through the same Jacobian
    assert np.allclose(wall.generalized_force(ROBOT, q, dq),
                       np.einsum("tji,tj->ti", ROBOT.jacobian(q), f[:, None] * wall.normal))


def test_contact_plot_of_a_run_without_contact_names_the_problem():
    from roboctrl.control import PD
    from roboctrl.plot.interaction import plot_contact

    res = roboctrl.simulate(ROBOT, PD(10.0, 2.0, [0.0, 0.0]), 0.01, [0.0, 0.0])
    with pytest.raises(ParameterError, match="plot_contact: expected a run with contact signals"):
        plot_contact(res)


@pytest.mark.parametrize("Md", [np.array([[2.0, 0.3], [0.3, 1.0]]), "robot"])
def test_impedance_law_imposes_the_target_impedance_at_random_states(Md):
    """Forward dynamics of τ + Jᵀ F_c give M_d(p̈ − p̈_d) + D_d(ṗ − ṗ_d) + K_d(p − p_d) = F_c
    at each state (M_d = M_p(q) = J⁻ᵀMJ⁻¹ for "robot"), wall in contact or not."""
    rng = np.random.default_rng(7)
    Dd, Kd = np.array([[30.0, 4.0], [4.0, 20.0]]), np.array([[300.0, 20.0], [20.0, 200.0]])
    ref = Sinusoid(offset=[1.35, 0.3], amplitude=[0.08, 0.1], omega=3.0)
    law = ImpedanceControl(ROBOT, Md=Md, Dd=Dd, Kd=Kd, p_d=ref, environment=WALL)
    touched = 0
    for _ in range(12):
        q = ik([rng.uniform(1.15, 1.4), rng.uniform(0.0, 0.5)])
        dq, t = rng.normal(size=2), rng.uniform(0, 2)
        tau = law.torque(t, q, dq, None)
        Fc = WALL.contact_force(ROBOT, q, dq)
        touched += bool(np.any(Fc != 0))
        ddq = ROBOT.forward_dynamics(q, dq, tau + WALL.generalized_force(ROBOT, q, dq))
        J = ROBOT.jacobian(q)
        p, dp = ROBOT.forward_kinematics(q), J @ dq
        ddp = J @ ddq + ROBOT.jacobian_dot_dq(q, dq)
        pd, dpd, ddpd = ref.evaluate(t)
        Mdq = (np.linalg.inv(J).T @ ROBOT.inertia(q) @ np.linalg.inv(J)) if isinstance(Md, str) \
            else Md
        np.testing.assert_allclose(Mdq @ (ddp - ddpd) + Dd @ (dp - dpd) + Kd @ (p - pd), Fc,
                                   atol=1e-8 * max(1.0, np.abs(Fc).max()))
    assert touched >= 3


def test_pd_contact_force_cancellation_refuses_a_moving_set_point():
    from roboctrl.trajectory import Circle, Constant

    with pytest.raises(ParameterError, match="q_d: expected a constant set-point for "
                                             "PDContactForceCancellation"):
        PDContactForceCancellation(ROBOT, 10.0, 2.0, Sinusoid([0.0, 0.2], 0.1, 1.0), WALL)
    with pytest.raises(ParameterError, match="q_d: expected a joint-space reference"):
        PDContactForceCancellation(ROBOT, 10.0, 2.0, Circle([1.0, 0.0], 0.3, 1.0), WALL)
    law = PDContactForceCancellation(ROBOT, 10.0, 2.0, Constant([0.0, 0.2]), WALL)
    assert np.allclose(law.q_d, [0.0, 0.2])


def test_singular_start_is_reported_by_name():
    from roboctrl.control import HybridForceMotion
    from roboctrl.errors import InfeasibleError
    from roboctrl.simulation.environment import CompliantSurface

    wall = CompliantSurface(point=[1.2, 0.0], normal=[-1.0, 0.0], stiffness=5000.0)
    law = HybridForceMotion(Planar2R(), wall, f_d=10.0, s_d=0.0)
    with pytest.raises(InfeasibleError, match=r"q: the task Jacobian .* is singular"):
        law.torque(0.0, np.array([0.0, 0.0]), np.zeros(2), np.zeros(1))
