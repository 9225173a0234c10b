"""Regulation analyses: the gravity-gradient bound α, PD equilibria, condition reports."""

from __future__ import annotations

import numpy as np
import pytest

from roboctrl.analysis import (
    ConditionReport,
    GravityBound,
    check_regulation,
    closed_loop_jacobian,
    gravity_gradient_bound,
    pd_equilibrium,
)
from roboctrl.control import (
    PD,
    PID,
    IterativeLearning,
    PDGravityCancellation,
    PDGravityCompensation,
)
from roboctrl.errors import DimensionError, GainError, ModelError, ParameterError
from roboctrl.models import CartesianRobot, Planar2R


def _random_2r(rng):
    return Planar2R(l=tuple(rng.uniform(0.3, 1.5, 2)), m=tuple(rng.uniform(0.2, 5.0, 2)),
                    dc=tuple(rng.uniform(0.05, 0.3, 2)), I=tuple(rng.uniform(0.0, 0.2, 2)),
                    g0=9.81)


# --- test models of the protocol (only what the analyses need) -----------------------------
class Pendulum:
    """1-DOF pendulum: U = c sin q, g = c cos q, ∂g/∂q = −c sin q, so α = c."""

    n = 1
    joint_types = ("R",)

    def __init__(self, c):
        self.c = c

    def gravity(self, q):
        return self.c * np.cos(np.asarray(q, float))


class RPArm:
    """Revolute base + radial prismatic link: U = c q2 sin q1 (∂g/∂q grows with q2)."""

    n = 2
    joint_types = ("R", "P")
    c = 9.81 * 2.0

    def gravity(self, q):
        q = np.asarray(q, float)
        q1, q2 = q[..., 0], q[..., 1]
        return np.stack([self.c * q2 * np.cos(q1), self.c * np.sin(q1)], -1)


# --- α -------------------------------------------------------------------------------------
def test_2r_closed_form_equals_numerical_maximisation():
    rng = np.random.default_rng(11)
    for robot in [Planar2R()] + [_random_2r(rng) for _ in range(4)]:
        b = gravity_gradient_bound(robot)
        assert isinstance(b, GravityBound)
        # independent closed form from the coefficients
        a = robot.coefficients
        a4, a5 = a["a4"], a["a5"]
        closed = 0.5 * (a4 + 2 * a5 + np.sqrt(a4**2 + 4 * a5**2))
        assert b.closed_form == pytest.approx(closed, rel=1e-12)
        assert abs(b.alpha - closed) < 1e-9
        # the reported maximiser attains α (q1 = ±π/2, q2 = 0)
        G = robot.gravity_jacobian(b.maximiser)
        assert np.abs(np.linalg.eigvalsh(G)).max() == pytest.approx(b.alpha, abs=1e-9)
        assert abs(abs(b.maximiser[0]) - np.pi / 2) < 1e-4
        assert abs(b.maximiser[1]) < 1e-4


def test_multistart_sample_is_a_shifted_halton_sequence():
    """The search's starts: coordinate j is the radical inverse in the j-th prime base,
    shifted modulo 1 by a seeded vector, so b^m consecutive points put one in each of the
    b^m equal intervals (checked per coordinate against the digits written out)."""
    from roboctrl.analysis.gravity import _low_discrepancy

    def radical_inverse(k, b):
        x, f = 0.0, 1.0 / b
        while k:
            k, digit = divmod(k, b)
            x += digit * f
            f /= b
        return x

    u = _low_discrepancy(729, 6, seed=7)
    shift = (u[0] - 0.0) % 1.0  # u_0 is the shift itself (the radical inverse of 0 is 0)
    for j, b in enumerate((2, 3, 5, 7, 11, 13)):
        want = np.array([(radical_inverse(k, b) + shift[j]) % 1.0 for k in range(729)])
        np.testing.assert_allclose(u[:, j], want, rtol=0, atol=1e-12)
        m = int(np.floor(np.log(729) / np.log(b)))
        cells = ((u[: b**m, j] - shift[j]) % 1.0 * b**m + 1e-9).astype(int)
        assert sorted(cells) == list(range(b**m)), b
    assert np.all((u >= 0) & (u < 1))
    assert np.array_equal(u, _low_discrepancy(729, 6, seed=7))
    assert not np.array_equal(u, _low_discrepancy(729, 6, seed=8))


def test_alpha_is_an_upper_bound_on_a_dense_random_sample():
    robot = _random_2r(np.random.default_rng(3))
    b = gravity_gradient_bound(robot)
    q = np.random.default_rng(4).uniform(-10, 10, (20000, 2))
    norms = np.linalg.norm(robot.gravity_jacobian(q), ord=2, axis=(-2, -1))
    assert norms.max() <= b.alpha + 1e-12
    assert norms.max() > 0.99 * b.alpha


def test_2r_companion_bounds_match_their_closed_forms():
    robot = Planar2R(m=(2.0, 1.5), dc=(0.4, 0.3))
    b = gravity_gradient_bound(robot)
    a = robot.coefficients
    a4, a5 = a["a4"], a["a5"]
    # ∂g/∂q = −[[A+B, B], [B, B]], A = a4 s1, B = a5 s12 over a box: corners
    assert b.frobenius == pytest.approx(np.sqrt((a4 + a5) ** 2 + 3 * a5**2), rel=1e-9)
    assert b.triangle == pytest.approx(a4 + 4 * a5, rel=1e-6)
    assert b.entrywise == pytest.approx(b.alpha, rel=1e-6)  # tight for the 2R
    assert b.alpha <= b.entrywise + 1e-9 <= b.frobenius + 1e-9 <= b.triangle + 1e-9
    text = b.to_text()
    assert "closed form" in text and "Frobenius" in text and "[-π, π)" in text


def test_generic_model_without_gravity_jacobian_pendulum():
    b = gravity_gradient_bound(Pendulum(7.5))
    assert b.closed_form is None
    assert b.alpha == pytest.approx(7.5, rel=1e-8)
    assert abs(abs(b.maximiser[0]) - np.pi / 2) < 1e-3


def test_prismatic_constant_gravity_needs_no_bounds():
    robot = CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1)
    b = gravity_gradient_bound(robot)
    assert b.alpha == 0.0
    assert any("prismatic" in s for s in b.assumptions)


def test_prismatic_gradient_depending_on_q_requires_bounds():
    with pytest.raises(ParameterError, match=r"bounds: .*depends on the prismatic .*\[2\]"):
        gravity_gradient_bound(RPArm())
    L = 1.5
    b = gravity_gradient_bound(RPArm(), bounds=[None, (0.0, L)])
    # brute force on a grid, an independent route
    q1, q2 = np.meshgrid(np.linspace(-np.pi, np.pi, 721), np.linspace(0.0, L, 301))
    c = RPArm.c
    H = np.empty(q1.shape + (2, 2))
    H[..., 0, 0] = -c * q2 * np.sin(q1)
    H[..., 0, 1] = H[..., 1, 0] = c * np.cos(q1)
    H[..., 1, 1] = 0.0
    brute = np.abs(np.linalg.eigvalsh(H)).max()
    assert brute <= b.alpha + 1e-9
    assert b.alpha == pytest.approx(brute, rel=1e-4)
    assert 0.0 <= b.maximiser[1] <= L


def test_bound_argument_errors():
    with pytest.raises(DimensionError, match="bounds: expected 2 pairs"):
        gravity_gradient_bound(Planar2R(), bounds=[(0, 1)])
    with pytest.raises(ParameterError, match=r"bounds\[1\]: expected a pair lo < hi"):
        gravity_gradient_bound(Planar2R(), bounds=[None, (1.0, 0.0)])
    with pytest.raises(ModelError, match="gravity"):
        gravity_gradient_bound(type("M", (), {"n": 1, "joint_types": ("R",)})())


# --- equilibria of PD under gravity ---------------------------------------------------------
def test_pd_equilibrium_solves_the_balance_and_is_unique():
    robot = Planar2R()
    Kp = np.array([[45.0, 5.0], [5.0, 30.0]])
    q_d = np.array([0.3, 0.2])
    eq = pd_equilibrium(robot, Kp, q_d)
    assert eq.unique
    # independent check of the balance K_P (q_d − q) = g(q)
    np.testing.assert_allclose(Kp @ (q_d - eq.q), robot.gravity(eq.q), atol=1e-10)
    np.testing.assert_allclose(eq.error, q_d - eq.q)
    assert eq.error_norm == pytest.approx(np.linalg.norm(q_d - eq.q))
    # the fixed-point map q ↦ q_d − Kp⁻¹ g(q) is a contraction; iterate it from far away
    q = np.array([2.5, -2.0])
    for _ in range(400):
        q = q_d - np.linalg.solve(Kp, robot.gravity(q))
    np.testing.assert_allclose(q, eq.q, atol=1e-10)


def test_pd_equilibrium_batch_equals_single():
    robot = Planar2R()
    rng = np.random.default_rng(5)
    Kp = np.stack([np.diag(rng.uniform(25, 80, 2)) for _ in range(4)])
    q_d = rng.uniform(-1, 1, (4, 2))
    eq = pd_equilibrium(robot, Kp, q_d)
    for k in range(4):
        single = pd_equilibrium(robot, Kp[k], q_d[k])
        np.testing.assert_allclose(eq.q[k], single.q, atol=1e-11)


def test_pd_equilibrium_at_gravity_free_set_point_is_the_set_point():
    robot = Planar2R()
    q_d = [np.pi / 2, 0.0]  # upright: g(q_d) = 0
    eq = pd_equilibrium(robot, 30.0, q_d)
    assert eq.error_norm < 1e-12


def test_pd_equilibrium_low_gain_not_unique():
    robot = Planar2R()
    eq = pd_equilibrium(robot, 5.0, [0.0, 0.0])  # 5 < α ≈ 21.1
    assert not eq.unique
    np.testing.assert_allclose(5.0 * (0.0 - eq.q), robot.gravity(eq.q), atol=1e-9)


def test_pd_equilibrium_bad_gain():
    with pytest.raises(GainError, match=r"Kp: expected a symmetric 2×2 matrix"):
        pd_equilibrium(Planar2R(), [[30.0, 1.0], [0.0, 30.0]], [0.0, 0.0])
    with pytest.raises(GainError, match=r"Kp: .*positive definite.*eigenvalues"):
        pd_equilibrium(Planar2R(), [[30.0, 0.0], [0.0, -1.0]], [0.0, 0.0])
    with pytest.raises(DimensionError, match=r"q_d: expected shape \(\.\.\., 2\)"):
        pd_equilibrium(Planar2R(), 30.0, [0.0, 0.0, 0.0])


# --- condition reports ----------------------------------------------------------------------
def test_pd_report_gravity_free_set_point_and_gain_threshold():
    robot = Planar2R()
    alpha = robot.gravity_gradient_bound()
    up = [np.pi / 2, 0.0]
    good = check_regulation(PD(alpha * 1.01, 10.0, up), robot)
    assert isinstance(good, ConditionReport) and good.satisfied and bool(good)
    assert good["g(q_d) = 0"].satisfied
    assert good["λ_min(Kp) > α"].value == pytest.approx(alpha * 1.01)
    assert good["λ_min(Kp) > α"].threshold == pytest.approx(alpha)
    low = check_regulation(PD(alpha * 0.99, 10.0, up), robot)
    assert not low.satisfied and not low["λ_min(Kp) > α"].satisfied
    off = check_regulation(PD(100.0, 10.0, [0.3, 0.0]), robot)
    assert not off.satisfied and not off["g(q_d) = 0"].satisfied
    assert off["g(q_d) = 0"].value == pytest.approx(np.linalg.norm(robot.gravity([0.3, 0.0])))
    assert any("settles at the unique q_eq" in s for s in off.notes)


def test_pd_report_uses_lambda_min_of_a_full_matrix():
    robot = Planar2R()
    Kp = np.array([[40.0, 15.0], [15.0, 30.0]])
    rep = check_regulation(PD(Kp, 5.0, [np.pi / 2, 0.0]), robot)
    assert rep["λ_min(Kp) > α"].value == pytest.approx(np.linalg.eigvalsh(Kp).min())
    assert rep.satisfied == (np.linalg.eigvalsh(Kp).min() > robot.gravity_gradient_bound())


def test_gravity_cancellation_needs_exact_model_only():
    robot = Planar2R()
    law = PDGravityCancellation(robot, 1.0, 1.0, [0.4, 0.1])  # tiny gains are fine
    rep = check_regulation(law)
    assert rep.satisfied
    assert any("exact gravity model" in s for s in rep.notes)
    wrong = PDGravityCancellation(robot.with_parameters(m=(1.3, 1.0)), 50.0, 10.0, [0.4, 0.1])
    rep = check_regulation(wrong, robot)
    assert not rep.satisfied and not rep["exact gravity"].satisfied


def test_gravity_compensation_threshold_and_model_mismatch():
    robot = Planar2R()
    alpha = robot.gravity_gradient_bound()
    assert check_regulation(PDGravityCompensation(robot, alpha + 0.1, 5.0, [0.5, 0.5])).satisfied
    assert not check_regulation(PDGravityCompensation(robot, alpha - 0.1, 5.0, [0.5, 0.5])).satisfied
    law = PDGravityCompensation(robot.with_parameters(m=(1.0, 1.4)), 50.0, 5.0, [0.5, 0.5])
    rep = check_regulation(law, robot)
    assert not rep["exact g(q_d)"].satisfied and not rep.satisfied


def test_alpha_override_and_source():
    robot = Planar2R()
    law = PDGravityCompensation(robot, 30.0, 5.0, [0.5, 0.5])
    rep = check_regulation(law, robot, alpha=35.0)
    assert rep.alpha == 35.0 and rep.alpha_source == "given" and not rep.satisfied
    rep = check_regulation(law, robot, alpha=gravity_gradient_bound(robot))
    assert rep.satisfied
    assert check_regulation(law, robot).alpha_source == "closed form"
    with pytest.raises(ParameterError, match="alpha: expected a non-negative"):
        check_regulation(law, robot, alpha=-1.0)


def test_ilc_report_contraction_condition():
    robot = Planar2R()
    alpha = robot.gravity_gradient_bound()
    ok = check_regulation(IterativeLearning(1.2 * alpha, 10.0, 2.0, [0.5, 0.5]), robot)
    assert ok.satisfied
    c = ok["contraction γλ_min(Kp) > 2α"]
    assert c.value == pytest.approx(2.4 * alpha) and c.threshold == pytest.approx(2 * alpha)
    # γλ_min(Kp) = 1.8α < 2α: not guaranteed, although (a) λ_min > α holds
    bad = check_regulation(IterativeLearning(0.9 * alpha, 10.0, 2.0, [0.5, 0.5]), robot)
    assert not bad.satisfied and not bad["contraction γλ_min(Kp) > 2α"].satisfied
    bad = check_regulation(IterativeLearning(1.1 * alpha, 10.0, 1.5, [0.5, 0.5]), robot)
    assert not bad.satisfied and not bad["(b) γ ≥ 2"].satisfied
    assert bad["(a) λ_min(Kp) > α"].satisfied
    # (a) and (b) fail but the contraction holds: the contraction alone decides
    weak = check_regulation(IterativeLearning(0.8 * alpha, 10.0, 3.0, [0.5, 0.5]), robot)
    assert weak.satisfied and not weak["(a) λ_min(Kp) > α"].satisfied


def test_pid_report_matches_the_finite_difference_linearisation():
    robot = Planar2R()
    q_d = np.array([0.4, 0.3])
    for Ki, stable in ((20.0, True), (900.0, False)):
        law = PID(Kp=60.0, Ki=Ki, Kd=12.0, q_d=q_d)
        rep = check_regulation(law, robot)
        # independent route: FD of the simulator's closed-loop vector field at the equilibrium
        z_eq = np.linalg.solve(law.Ki, robot.gravity(q_d))
        A = closed_loop_jacobian(robot, law, q_d, z=z_eq)
        re = np.linalg.eigvals(A).real.max()
        assert rep["linearisation Hurwitz"].value == pytest.approx(re, abs=1e-5)
        assert rep.satisfied is stable
        assert bool(re < 0) is stable


def test_report_text_and_markdown():
    robot = Planar2R()
    rep = check_regulation(PD(30.0, 5.0, [0.3, 0.0]), robot)
    text = rep.to_text()
    assert text.startswith("PD: NOT guaranteed")
    assert "g(q_d) = 0" in text and "NO" in text and "21.1051" in text
    md = rep.to_markdown()
    assert "| condition | statement | value | threshold | holds |" in md
    assert md.count("\n|") == 2 + len(rep.conditions)
    assert str(rep) == text
    with pytest.raises(KeyError, match="no condition named"):
        rep["nope"]


def test_report_argument_errors():
    robot = Planar2R()
    with pytest.raises(ModelError, match="PD holds no model"):
        check_regulation(PD(30.0, 5.0, [0.0, 0.0]))
    with pytest.raises(ModelError, match="controller: expected one of"):
        check_regulation(object(), robot)
    with pytest.raises(DimensionError, match="expected a robot with 3 joints"):
        check_regulation(PD(30.0, 5.0, [0.0, 0.0, 0.0]), robot)


def test_batched_gains_report_worst_member():
    robot = Planar2R()
    alpha = robot.gravity_gradient_bound()
    Kp = np.stack([np.eye(2) * (alpha + 5), np.eye(2) * (alpha - 5)])
    rep = check_regulation(PDGravityCompensation(robot, Kp, 5.0, [0.5, 0.5]))
    assert not rep.satisfied
    assert rep["λ_min(Kp) > α"].value == pytest.approx(alpha - 5)
    assert any("batch" in s for s in rep.notes)


def test_planar_3r_search_matches_the_perron_frobenius_closed_form():
    # U = Σ_k β_k sin φ_k, φ_k = q_1 + … + q_k, β_k = g0 (m_k d_ck + l_k Σ_{j>k} m_j), so
    # ∂g/∂q = −Σ_k β_k sin φ_k E_k (E_k: ones on the leading k×k block). The sin φ_k range
    # independently over [−1, 1] and |∂g/∂q| ≤ Σ β_k E_k entrywise: α = λ_max(Σ β_k E_k).
    from roboctrl.models import PlanarArm

    l, m, dc, g0 = (1.0, 0.8, 0.5), (2.0, 1.5, 1.0), (0.4, 0.3, 0.2), 9.81
    arm = PlanarArm(l=l, m=m, dc=dc, g0=g0)
    E = np.zeros((3, 3))
    for k in range(3):
        beta = g0 * (m[k] * dc[k] + l[k] * sum(m[k + 1:]))
        E[: k + 1, : k + 1] += beta
    closed = np.linalg.eigvalsh(E).max()
    b = gravity_gradient_bound(arm)
    assert b.alpha == pytest.approx(closed, rel=1e-7)
    assert b.entrywise == pytest.approx(closed, rel=1e-6)
    # the maximiser is a stretched horizontal pose: sin φ_k all equal to ±1
    phi = np.cumsum(b.maximiser)
    np.testing.assert_allclose(np.abs(np.sin(phi)), 1.0, atol=1e-6)


def test_bound_is_reused_for_the_same_constant_model():
    robot = Planar2R(m=(1.7, 0.9))
    assert gravity_gradient_bound(robot) is gravity_gradient_bound(Planar2R(m=(1.7, 0.9)))
    other = gravity_gradient_bound(robot.with_parameters(m=(1.7, 1.9)))
    assert other.alpha > gravity_gradient_bound(robot).alpha


def test_pd_equilibrium_refuses_to_return_an_unconverged_point():
    """Newton stopped by max_iter once returned its last iterate as the equilibrium."""
    from roboctrl.errors import InfeasibleError

    with pytest.raises(InfeasibleError, match=r"did not solve K_P\(q_d − q\) = g\(q\) within "
                                              r"max_iter = 1 iterations.*got"):
        pd_equilibrium(Planar2R(), 30.0, [0.0, 0.0], max_iter=1)
    with pytest.raises(ParameterError, match="max_iter: expected an integer ≥ 1, got 0"):
        pd_equilibrium(Planar2R(), 30.0, [0.0, 0.0], max_iter=0)
    eq = pd_equilibrium(Planar2R(), 30.0, [0.0, 0.0])  # the default converges
    assert eq.residual <= 30.0 * 1e-12 and eq.iterations >= 2
