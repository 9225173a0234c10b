"""Constrained and reduced dynamics (formulary §14, corrections §14).

Independent routes: the KKT system solved directly, the constraint identities
A q̈ + Ȧ q̇ = 0 and M q̈ + n = u + Aᵀλ, finite differences of F along the motion, and the
SymPy pipeline against the numeric one. The formulary's uncorrected formulas are coded
here (only here) and shown to fail the same checks.
"""

import numpy as np
import pytest
import sympy as sp

from roboctrl.analysis.constrained import (
    Constraint,
    ReducedDynamics,
    SymbolicReducedDynamics,
    constrained_dynamics,
    planar2r_symbolic,
    simulate_reduced,
)
from roboctrl.control import PD
from roboctrl.errors import DimensionError, InfeasibleError, SimulationError
from roboctrl.models import Planar2R
from roboctrl.simulation.environment import simulate_constrained

ROBOT = Planar2R(fv=(0.1, 0.05))
X_LINE = 1.2


def mv(A, x):
    return np.einsum("...ij,...j->...i", A, x)


def line_fd():
    """End effector on the vertical line x = 1.2, numeric h only (finite differences)."""
    return Constraint(lambda q: ROBOT.forward_kinematics(q)[..., :1] - X_LINE, 2)


def line_exact():
    return Constraint(
        lambda q: ROBOT.forward_kinematics(q)[..., :1] - X_LINE, 2,
        jacobian=lambda q: ROBOT.jacobian(q)[..., :1, :],
        jacobian_dot=lambda q, dq: ROBOT.jacobian_dot(q, dq)[..., :1, :],
    )


def line_sympy():
    q1, q2 = sp.symbols("q1 q2")
    return Constraint.from_sympy([sp.cos(q1) + sp.cos(q1 + q2) - sp.Rational(6, 5)], [q1, q2])


def states(k=20, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (k, 2))
    q[:, 1] = np.sign(q[:, 1]) * np.clip(np.abs(q[:, 1]), 0.3, None)  # away from A = 0
    return q, rng.normal(size=(k, 2)), rng.normal(scale=5.0, size=(k, 2))


# -- constraints ---------------------------------------------------------------------------
def test_finite_difference_and_sympy_constraints_match_the_analytic_one():
    q, dq, _ = states()
    ex, fd, sy = line_exact(), line_fd(), line_sympy()
    assert np.allclose(fd.jacobian(q), ex.jacobian(q), atol=1e-8)
    assert np.allclose(fd.jacobian_dot(q, dq), ex.jacobian_dot(q, dq), atol=1e-6)
    assert np.allclose(sy.jacobian(q), ex.jacobian(q), atol=1e-13)
    assert np.allclose(sy.jacobian_dot(q, dq), ex.jacobian_dot(q, dq), atol=1e-13)
    assert np.allclose(sy(q), ex(q), atol=1e-14)


def test_constraint_rejects_too_many_constraints():
    with pytest.raises(DimensionError, match="fewer constraints than joints"):
        Constraint(lambda q: q, 2)


# -- constrained dynamics --------------------------------------------------------------------
@pytest.mark.parametrize("make", [line_exact, line_fd, line_sympy])
def test_constrained_dynamics_identities_at_random_states(make):
    c = make()
    q, dq, tau = states()
    ddq, lam = constrained_dynamics(ROBOT, c, q, dq, tau)
    A = line_exact().jacobian(q)
    Adq = line_exact().jacobian_dot_dq(q, dq)
    tol = 1e-9 if make is not line_fd else 1e-5
    assert np.allclose(mv(A, ddq) + Adq, 0.0, atol=tol)
    # M q̈ + n = u + Aᵀλ
    lhs = ROBOT.inverse_dynamics(q, dq, ddq)
    assert np.allclose(lhs, tau + mv(np.swapaxes(A, -1, -2), lam), atol=100 * tol)


def test_constrained_dynamics_equals_the_kkt_solution_and_batches():
    c = line_exact()
    q, dq, tau = states(8, seed=3)
    ddq, lam = constrained_dynamics(ROBOT, c, q, dq, tau)
    for i in range(len(q)):
        M, nv = ROBOT.inertia(q[i]), ROBOT.bias(q[i], dq[i])
        A = c.jacobian(q[i])
        K = np.block([[M, -A.T], [A, np.zeros((1, 1))]])
        sol = np.linalg.solve(K, np.concatenate([tau[i] - nv, -c.jacobian_dot_dq(q[i], dq[i])]))
        assert np.allclose(ddq[i], sol[:2], atol=1e-10)
        assert np.allclose(lam[i], sol[2:], atol=1e-10)
        single = constrained_dynamics(ROBOT, c, q[i], dq[i], tau[i])
        assert np.allclose(single[0], ddq[i]) and np.allclose(single[1], lam[i])


def test_constrained_dynamics_equals_the_corrected_projector_form_and_broadcasts():
    """The corrected §14 projector form, written out (Baumgarte terms included), gives the
    same q̈ and λ as the one-factorisation solve; a torque batch over one state, and one
    torque over a batch of states, broadcast."""
    c = line_exact()
    q, dq, tau = states(6, seed=4)
    alpha, beta = 3.0, 5.0
    ddq, lam = constrained_dynamics(ROBOT, c, q, dq, tau, stabilization=(alpha, beta))
    for i in range(len(q)):
        M, nv, A = ROBOT.inertia(q[i]), ROBOT.bias(q[i], dq[i]), c.jacobian(q[i])
        gamma = c.jacobian_dot_dq(q[i], dq[i]) + 2 * alpha * A @ dq[i] + beta**2 * c(q[i])
        Mi = np.linalg.inv(M)
        AMA_inv = np.linalg.inv(A @ Mi @ A.T)
        AMp = Mi @ A.T @ AMA_inv
        P = np.eye(2) - A.T @ AMp.T
        want_ddq = Mi @ (P @ (tau[i] - nv) - M @ AMp @ gamma)
        want_lam = AMp.T @ (nv - tau[i]) - AMA_inv @ gamma
        assert np.allclose(ddq[i], want_ddq, rtol=1e-12, atol=1e-12)
        assert np.allclose(lam[i], want_lam, rtol=1e-12, atol=1e-12)
    many_tau = constrained_dynamics(ROBOT, c, q[0], dq[0], tau)
    assert many_tau[0].shape == (6, 2) and many_tau[1].shape == (6, 1)
    for i in range(len(q)):
        one = constrained_dynamics(ROBOT, c, q[0], dq[0], tau[i])
        assert np.allclose(many_tau[0][i], one[0], rtol=1e-13, atol=1e-13)
    one_tau = constrained_dynamics(ROBOT, c, q, dq, tau[0])
    assert np.allclose(one_tau[0][2], constrained_dynamics(ROBOT, c, q[2], dq[2], tau[0])[0])


def _formulary_constrained(q, dq, tau, c):
    """The formulary's §14 formulas, uncorrected: Ȧq̇ inside the projector, λ sign."""
    M, nv, A = ROBOT.inertia(q), ROBOT.bias(q, dq), c.jacobian(q)
    Mi = np.linalg.inv(M)
    AMA_inv = np.linalg.inv(A @ Mi @ A.T)
    AMp = Mi @ A.T @ AMA_inv
    P = np.eye(2) - A.T @ AMp.T
    ddq = Mi @ P @ (tau - nv - M @ AMp @ c.jacobian_dot_dq(q, dq))
    lam = AMp.T @ (nv - tau) + AMA_inv @ c.jacobian_dot_dq(q, dq)
    return ddq, lam


def test_the_formulary_uncorrected_constrained_formulas_fail():
    c = line_exact()
    q, dq, tau = states(10, seed=5)
    worst_acc = worst_lam = 0.0
    for i in range(len(q)):
        ddq, lam = _formulary_constrained(q[i], dq[i], tau[i], c)
        A = c.jacobian(q[i])
        worst_acc = max(worst_acc, abs((A @ ddq + c.jacobian_dot_dq(q[i], dq[i]))[0]))
        worst_lam = max(worst_lam, abs(lam - constrained_dynamics(ROBOT, c, q[i], dq[i], tau[i])[1])[0])
    assert worst_acc > 1e-2  # the constraint acceleration is violated
    assert worst_lam > 1e-2


def test_singular_constraint_jacobian_is_reported():
    c = line_exact()
    with pytest.raises(InfeasibleError, match=r"A M⁻¹ Aᵀ is singular .* at q ="):
        constrained_dynamics(ROBOT, c, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])  # A = 0 at q = 0


# -- reduced dynamics ------------------------------------------------------------------------
def varying_D():
    """A configuration-dependent D(q) (its Ḋ by the default central difference)."""
    return ReducedDynamics(ROBOT, line_exact(),
                           D=lambda q: np.stack([1.0 + 0.3 * np.sin(q[..., 1]),
                                                 0.2 * np.cos(q[..., 0])], -1)[..., None, :])


def test_Fdot_matches_a_finite_difference_and_the_formulary_step7_does_not():
    q, _, tau = states(10, seed=7)
    rng = np.random.default_rng(8)
    for red in (ReducedDynamics(ROBOT, line_exact(), q_ref=[0.5, 0.5]), varying_D()):
        v = rng.normal(size=(10, 1))
        st = red.evaluate(q, v, tau)
        eps = 1e-6
        Fp = red.matrices(q + eps * st.dq)[4]
        Fm = red.matrices(q - eps * st.dq)[4]
        Fdot_fd = (Fp - Fm) / (2 * eps)
        assert np.allclose(st.Fdot, Fdot_fd, atol=1e-6)
        wrong = (st.E @ st.Adot + st.F @ st.Ddot) @ st.F  # formulary step 7: sign lost
        assert np.abs(wrong - Fdot_fd).max() > 1e-1


def test_reduced_model_reproduces_the_constrained_dynamics():
    q, _, tau = states(10, seed=9)
    v = np.random.default_rng(10).normal(size=(10, 1))
    for red in (ReducedDynamics(ROBOT, line_exact(), q_ref=[0.5, 0.5]), varying_D()):
        st = red.evaluate(q, v, tau)
        ddq, lam = constrained_dynamics(ROBOT, line_exact(), q, st.dq, tau)
        assert np.allclose(st.ddq, ddq, atol=1e-9)
        assert np.allclose(st.lam, lam, atol=1e-8)
        assert np.allclose(st.Mr, np.swapaxes(st.F, -1, -2) @ st.M @ st.F)
        # formulary step 9 (+MḞv) and step 10 (−MḞv): both wrong
        MFv = mv(st.M @ st.Fdot, v)
        Ft = np.swapaxes(st.F, -1, -2)
        dv9 = np.linalg.solve(st.Mr, mv(Ft, tau - st.nvec + MFv)[..., None])[..., 0]
        assert np.abs(mv(st.F, dv9) + mv(st.Fdot, v) - ddq).max() > 1e-2
        lam10 = mv(np.swapaxes(st.E, -1, -2), mv(st.M @ st.F, st.dv) - MFv + st.nvec - tau)
        assert np.abs(lam10 - lam).max() > 1e-2


def test_automatic_D_and_singular_AD_are_reported():
    red = ReducedDynamics(ROBOT, line_exact(), q_ref=[0.5, 0.5])
    A0 = line_exact().jacobian([0.5, 0.5])[0]
    # the joint kept as pseudo-velocity is the one whose A column is weaker
    assert np.array_equal(red.D_constant, np.eye(2)[[int(np.argmin(np.abs(A0)))]])
    red1 = ReducedDynamics(ROBOT, line_exact(), D=[[1.0, 0.0]])  # det[A; D] = sin(q1 + q2)
    with pytest.raises(InfeasibleError, match=r"\[A; D\] is singular .* at q = \[ ?0.3, -0.3\]"):
        red1.matrices([0.3, -0.3])
    with pytest.raises(InfeasibleError, match="q_ref"):
        ReducedDynamics(ROBOT, line_exact())  # A(0) = 0: no D completes it
    with pytest.raises(DimensionError, match=r"D: expected shape \(1, 2\)"):
        ReducedDynamics(ROBOT, line_exact(), D=np.eye(2))


def _consistent_start(q1):
    """q on the line x = 1.2 (elbow down) with joint 1 at q1."""
    # l1 cos q1 + l2 cos(q1 + q2) = 1.2
    q12 = -np.arccos(X_LINE - np.cos(q1))
    return np.array([q1, q12 - q1])


def test_reduced_and_constrained_simulations_agree_in_motion_and_lambda():
    q0 = _consistent_start(0.9)
    law = PD(Kp=[20.0, 10.0], Kd=[4.0, 2.0], q_d=[0.2, -0.5])
    red = ReducedDynamics(ROBOT, line_exact(), D=[[1.0, 0.0]])  # v = q̇1
    a = simulate_reduced(red, law, 1.0, q0, v0=[0.5], dt=1e-3)
    dq0 = a.dq[0]
    b = simulate_constrained(ROBOT, line_exact(), law, 1.0, q0, dq0, dt=1e-3)
    assert np.allclose(a.q, b.q, atol=1e-6)
    assert np.allclose(a.extras["lambda"], b.extras["lambda"], atol=1e-4)
    assert np.abs(a.extras["lambda"]).max() > 1.0  # the constraint actually works
    assert a.extras["constraint_violation"].max() < 1e-8
    assert b.extras["constraint_violation"].max() < 1e-8
    # and the tip stays on the line while it moves along it
    p = ROBOT.forward_kinematics(b.q)
    assert np.abs(p[:, 0] - X_LINE).max() < 1e-8 and np.ptp(p[:, 1]) > 0.1


def test_baumgarte_removes_an_initial_violation_and_no_correction_keeps_it():
    q0 = _consistent_start(0.9) + np.array([0.0, 0.02])
    law = PD(Kp=5.0, Kd=1.0, q_d=[0.9, -1.0])
    on = simulate_constrained(ROBOT, line_exact(), law, 1.5, q0, dt=2e-3, baumgarte=(10, 10))
    off = simulate_constrained(ROBOT, line_exact(), law, 1.5, q0, dt=2e-3, baumgarte=(0, 0))
    h0 = on.extras["constraint_violation"][0]
    assert h0 > 1e-2
    assert on.extras["constraint_violation"][-1] < 1e-4 * h0
    assert off.extras["constraint_violation"][-1] > 0.5 * h0


def test_joint_space_constraint_sum_of_angles_held():
    c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 0.4, 2)
    law = PD(Kp=2.0, Kd=1.0, q_d=[1.0, 0.0])
    red = ReducedDynamics(ROBOT, c, D=[[1.0, 0.0]])
    a = simulate_reduced(red, law, 0.8, [0.1, 0.3], dt=2e-3)
    b = simulate_constrained(ROBOT, c, law, 0.8, [0.1, 0.3], dt=2e-3)
    assert np.allclose(a.q, b.q, atol=1e-6)
    assert np.allclose(a.extras["lambda"], b.extras["lambda"], atol=1e-4)
    assert np.abs(a.q.sum(-1) - 0.4).max() < 1e-9


# -- symbolic --------------------------------------------------------------------------------
def test_symbolic_pipeline_matches_the_numeric_one_and_prints_ten_steps():
    robot = Planar2R()  # unit links: h is exact in rationals
    M, n, q, dq = planar2r_symbolic(robot)
    h = [sp.cos(q[0]) + sp.cos(q[0] + q[1]) - sp.Rational(6, 5)]
    sym = SymbolicReducedDynamics(M, n, h, q, dq, sp.Matrix([[1, 0]]))
    f = sym.lambdify()
    c = Constraint(lambda x: robot.forward_kinematics(x)[..., :1] - X_LINE, 2,
                   jacobian=lambda x: robot.jacobian(x)[..., :1, :],
                   jacobian_dot=lambda x, v: robot.jacobian_dot(x, v)[..., :1, :])
    num = ReducedDynamics(robot, c, D=[[1.0, 0.0]])
    rng = np.random.default_rng(11)
    for _ in range(5):
        qq = rng.uniform(-1.2, 1.2, 2) + np.array([0.0, 1.6])
        v, u = rng.normal(size=1), rng.normal(size=2)
        st = num.evaluate(qq, v, u)
        assert np.allclose(np.asarray(f["F"](qq), float), st.F)
        assert np.allclose(np.asarray(f["E"](qq), float), st.E)
        assert np.allclose(np.asarray(f["Fdot"](qq, st.dq), float), st.Fdot)
        assert np.allclose(np.asarray(f["Mr"](qq), float), st.Mr)
        assert np.allclose(np.asarray(f["dv"](qq, v, u), float).ravel(), st.dv)
        assert np.allclose(np.asarray(f["lam"](qq, v, st.dv, u), float).ravel(), st.lam)
    md = sym.to_markdown()
    assert md.count("**Step") == 10 and "Step 10. Multipliers" in md
    assert sym.to_latex().count(r"\item") == 10
    # det[A; D] = sin(q1 + q2): singular where q1 + q2 = 0 or π
    assert sp.simplify(sym.det_AD - sp.sin(q[0] + q[1])) == 0
    sols = sym.singular_configurations()
    assert sols and all(sp.simplify(sym.det_AD.subs(sol)) == 0 for sol in sols)
    assert {sp.simplify(sol[q[0]] + q[1]) for sol in sols} == {0, sp.pi}


def test_constraint_plot():
    from roboctrl.plot.interaction import plot_constraint

    c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 0.4, 2)
    res = simulate_constrained(ROBOT, c, PD(Kp=2.0, Kd=1.0, q_d=[1.0, 0.0]), 0.1, [0.1, 0.3],
                               dt=5e-3)
    fig = plot_constraint(res)
    assert len(fig.axes) == 2
    assert np.allclose(fig.axes[1].lines[0].get_ydata(), res.extras["lambda"][:, 0])


def test_reduced_simulation_reports_crossing_a_singular_D():
    c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 0.4, 2)
    # [A; D] = [[1, 1], [cos q1, 1]]: det = 1 − cos q1 vanishes at q1 = 0
    red = ReducedDynamics(ROBOT, c, D=lambda q: np.stack([np.cos(q[..., 0]),
                                                          np.ones_like(q[..., 0])], -1)[..., None, :])
    law = PD(Kp=30.0, Kd=5.0, q_d=[-0.6, 1.0])
    with pytest.raises(SimulationError, match=r"\[A; D\] .*singular"):
        simulate_reduced(red, law, 1.0, [0.5, -0.1], v0=[0.0], dt=2e-3)


def test_constrained_simulation_batches():
    c = line_exact()
    q0 = np.stack([_consistent_start(0.9), _consistent_start(0.6)])
    law = PD(Kp=5.0, Kd=1.0, q_d=[0.2, -0.5])
    both = simulate_constrained(ROBOT, c, law, 0.2, q0, dt=2e-3)
    one = simulate_constrained(ROBOT, c, law, 0.2, q0[1], dt=2e-3)
    assert both.q.shape == (101, 2, 2) and both.extras["lambda"].shape == (101, 2, 1)
    assert np.allclose(both.q[:, 1], one.q, atol=1e-12)
    assert np.allclose(both.extras["lambda"][:, 1], one.extras["lambda"], atol=1e-9)


def test_symbolic_reduced_model_from_the_derived_symbolic_2r():
    """The DH-derived symbolic 2R (models.symbolic) gives the closed-form reduced model."""
    from roboctrl.models.symbolic import planar

    sym_model = planar(2)
    q1, q2 = sym_model.q
    red = SymbolicReducedDynamics.from_model(sym_model, [q1 + q2], sp.Matrix([[1, 0]]))
    M, n, q, dq = planar2r_symbolic()
    ren = {sp.Symbol(f"a_{k}"): sp.Symbol(f"a{k}", positive=True) for k in range(1, 6)}
    ren.update({q1: q[0], q2: q[1]})
    ref = SymbolicReducedDynamics(M, n, [q[0] + q[1]], q, dq, sp.Matrix([[1, 0]]))
    assert sp.simplify(red.Mr.xreplace(ren) - ref.Mr) == sp.zeros(1, 1)
    assert red.F == ref.F  # constant for a joint-space constraint: [1, -1]ᵀ
    # FᵀMF = a1 + 2a2 c2 − 2(a3 + a2 c2) + a3 = a1 − a3 (the rigid-body inertia about joint 1)
    a1, a3 = sp.Symbol("a1", positive=True), sp.Symbol("a3", positive=True)
    assert sp.simplify(ref.Mr[0, 0] - (a1 - a3)) == 0


def test_symbolic_D_that_never_completes_A_is_refused():
    M, n, q, dq = planar2r_symbolic()
    with pytest.raises(InfeasibleError, match=r"\[A; D\] is singular for every q"):
        SymbolicReducedDynamics(M, n, [q[0] + q[1]], q, dq, sp.Matrix([[2, 2]]))


def test_simulation_arguments_are_validated():
    from roboctrl.errors import ModelError, ParameterError

    c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 0.4, 2)
    law = PD(Kp=2.0, Kd=1.0, q_d=[1.0, 0.0])
    red = ReducedDynamics(ROBOT, c, D=[[1.0, 0.0]])
    with pytest.raises(ParameterError, match="method: expected 'rk4' or 'adaptive', got 'euler'"):
        simulate_reduced(red, law, 0.1, [0.1, 0.3], method="euler")
    with pytest.raises(ParameterError, match="dt: expected positive values, got -0.01"):
        simulate_reduced(red, law, 0.1, [0.1, 0.3], dt=-0.01)  # was one step of length t_final
    with pytest.raises(ParameterError, match="t_final: expected positive"):
        simulate_reduced(red, law, 0.0, [0.1, 0.3])
    with pytest.raises(ModelError, match="reduced: expected a ReducedDynamics"):
        simulate_reduced(c, law, 0.1, [0.1, 0.3])
    with pytest.raises(ParameterError, match="method: expected 'rk4' or 'adaptive'"):
        simulate_constrained(ROBOT, c, law, 0.1, [0.1, 0.3], method="euler")
    with pytest.raises(ParameterError, match="dt: expected positive"):
        simulate_constrained(ROBOT, c, law, 0.1, [0.1, 0.3], dt=0.0)
    with pytest.raises(ParameterError, match=r"baumgarte: expected non-negative finite \(alpha, "
                                             r"beta\), got \(10.0, -1.0\)"):
        simulate_constrained(ROBOT, c, law, 0.1, [0.1, 0.3], baumgarte=(10.0, -1.0))
    with pytest.raises(ParameterError, match="baumgarte: expected"):
        simulate_constrained(ROBOT, c, law, 0.1, [0.1, 0.3], baumgarte=(10.0,))
    # the adaptive integrator is reachable and agrees with RK4
    a = simulate_reduced(red, law, 0.3, [0.1, 0.3], dt=1e-2, method="adaptive")
    b = simulate_reduced(red, law, 0.3, [0.1, 0.3], dt=1e-3)
    assert np.allclose(a.q[-1], b.q[-1], atol=1e-7)


def test_reduced_model_arguments_are_validated():
    from roboctrl.errors import ParameterError

    c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 0.4, 2)
    bad = ReducedDynamics(ROBOT, c, D=lambda q: np.ones(np.shape(q)[:-1] + (2, 2)))
    with pytest.raises(DimensionError, match=r"D: expected D\(q\) of shape \(1, 2\) .* got shape "
                                             r"\(2, 2\)"):
        bad.matrices([0.1, 0.2])
    with pytest.raises(ParameterError, match="cond_limit: expected positive values"):
        ReducedDynamics(ROBOT, c, D=[[1.0, 0.0]], cond_limit=-1.0)


def test_a_non_finite_model_term_is_named_not_taken_for_a_rank_loss():
    from roboctrl.errors import InfeasibleError
    from roboctrl.models import Planar2R
    from roboctrl.models.constrained import Constraint, constrained_dynamics

    class Broken(Planar2R):
        def inertia(self, q):
            return np.full(np.shape(q)[:-1] + (2, 2), np.nan)

    c = Constraint(lambda q: q[..., :1] + q[..., 1:], 2)
    with pytest.raises(InfeasibleError, match=r"A M⁻¹ Aᵀ is not finite at q"):
        constrained_dynamics(Broken(), c, [0.1, -0.1], [0.0, 0.0], [0.0, 0.0])
