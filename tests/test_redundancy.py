"""Redundancy tools (issue 14, part 3) on planar 3R/4R arms, checked by independent routes."""

import numpy as np
import pytest

from roboctrl.analysis import (
    damped_least_squares,
    manipulability,
    null_space_projector,
    pseudo_inverse,
    task_priority_acceleration,
    task_priority_velocity,
)
from roboctrl.control.cartesian import _damped_solve
from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import PlanarArm

ARM3 = PlanarArm(l=(1.0, 0.8, 0.6))
ARM4 = PlanarArm(l=(0.6, 0.5, 0.4, 0.3))
ORIENT3 = np.ones((1, 3))  # Jacobian of φ = q1 + q2 + q3


def test_pseudo_inverse_and_projector(rng):
    q = rng.uniform(-np.pi, np.pi, (8, 4))
    J = ARM4.jacobian(q)
    Jp = pseudo_inverse(J)
    np.testing.assert_allclose(Jp, np.swapaxes(J, -1, -2) @ np.linalg.inv(J @ np.swapaxes(J, -1, -2)),
                               atol=1e-10)
    P = null_space_projector(J)
    np.testing.assert_allclose(J @ P, 0, atol=1e-12)
    np.testing.assert_allclose(P @ P, P, atol=1e-12)
    np.testing.assert_allclose(P, np.swapaxes(P, -1, -2), atol=1e-12)
    np.testing.assert_allclose(np.trace(P, axis1=-2, axis2=-1), 2.0, atol=1e-12)  # n − m
    # minimum norm: any other solution J(Jp x + P z) = x is longer
    x, z = rng.normal(size=(8, 2)), rng.normal(size=(8, 4))
    v0 = np.einsum("...ij,...j", Jp, x)
    v1 = v0 + np.einsum("...ij,...j", P, z)
    np.testing.assert_allclose(np.einsum("...ij,...j", J, v1), x, atol=1e-12)
    assert np.all(np.linalg.norm(v0, axis=-1) <= np.linalg.norm(v1, axis=-1) + 1e-14)
    # weighted: minimises vᵀWv among solutions (check by Lagrange multipliers)
    W = np.diag([1.0, 4.0, 9.0, 2.0])
    JW = pseudo_inverse(J[0], weight=W)
    Winv = np.linalg.inv(W)
    np.testing.assert_allclose(JW, Winv @ J[0].T @ np.linalg.inv(J[0] @ Winv @ J[0].T),
                               atol=1e-12)


def test_manipulability_equals_sqrt_det(rng):
    J = ARM3.jacobian(rng.uniform(-3, 3, (6, 3)))
    np.testing.assert_allclose(manipulability(J),
                               np.sqrt(np.linalg.det(J @ np.swapaxes(J, -1, -2))), rtol=1e-12)


def test_damped_inverse_stays_bounded_through_a_singularity():
    """Sweep the 3R through its stretched singularity (q2 = q3 = 0, crossing at q2 = 0)."""
    lam = 0.05
    q2 = np.linspace(-0.2, 0.2, 401)  # contains 0
    q = np.stack([np.full_like(q2, 0.3), q2, np.zeros_like(q2)], -1)
    J = ARM3.jacobian(q)
    D = damped_least_squares(J, lam)
    # independent route: Jᵀ(JJᵀ + λ²I)⁻¹
    JT = np.swapaxes(J, -1, -2)
    np.testing.assert_allclose(D, JT @ np.linalg.inv(J @ JT + lam**2 * np.eye(2)), atol=1e-9)
    gain = np.linalg.norm(D, ord=2, axis=(-2, -1))
    assert np.all(np.isfinite(D)) and gain.max() <= 1 / (2 * lam) + 1e-9
    # ... while the plain pseudo-inverse gain grows like 1/σ_min near q2 = 0
    near = np.abs(q2) > 0
    pinv_gain = np.linalg.norm(pseudo_inverse(J[near]), ord=2, axis=(-2, -1))
    assert pinv_gain.max() > 20 * gain.max()
    # the damped solution of a radial task velocity stays bounded, continuous
    dx = np.array([1.0, 0.0])
    v = np.einsum("...ij,j", D, dx)
    assert np.abs(np.diff(v, axis=0)).max() < 0.5 and np.abs(v).max() < 1 / (2 * lam)
    # variable damping: exact away from the singularity, damped near it
    Dv = damped_least_squares(J, lam, threshold=0.05)
    smin = np.linalg.svd(J, compute_uv=False)[:, -1]
    far = smin > 0.05
    np.testing.assert_allclose(Dv[far], pseudo_inverse(J[far]), atol=1e-10)
    # σ/(σ² + λ²(σ)) with λ² = λ_max²(1 − σ²/ε²) peaks at σ = ε: gain ≤ max(1/ε, 1/(2λ_max))
    assert np.linalg.norm(Dv, ord=2, axis=(-2, -1)).max() <= 1 / 0.05 + 1e-9


def test_controller_kernel_agrees_with_the_analysis_tools(rng):
    J = ARM4.jacobian(rng.uniform(-3, 3, (5, 4)))
    b = rng.normal(size=(5, 2))
    x, P, lam2, _ = _damped_solve(J, b, 0.0, 0.0, "singular_value")
    np.testing.assert_allclose(x, np.einsum("...ij,...j", pseudo_inverse(J), b), atol=1e-12)
    np.testing.assert_allclose(P, null_space_projector(J), atol=1e-12)
    x, _, _, _ = _damped_solve(J, b, 10.0, 0.3, "singular_value")  # always damped
    smin = np.linalg.svd(J, compute_uv=False)[:, -1]
    for k in range(5):
        lam = 0.3 * np.sqrt(1 - (smin[k] / 10.0) ** 2)
        np.testing.assert_allclose(x[k], damped_least_squares(J[k], lam) @ b[k], atol=1e-12)


# ------------------------------------------------------------------ task priority
def test_velocity_priority_feasible_3r(rng):
    """Position (2) + orientation (1) on a 3R: both met exactly, equal to J_aug⁻¹ [ẋ1; ẋ2]."""
    for _ in range(5):
        q = rng.uniform(-2, 2, 3)
        q[1] = rng.uniform(0.3, 2.5)  # away from singularities
        J1 = ARM3.jacobian(q)
        dx1, dx2 = rng.normal(size=2), rng.normal(size=1)
        res = task_priority_velocity(J1, dx1, ORIENT3, dx2)
        assert res.primary_residual < 1e-10 and res.secondary_residual < 1e-10
        assert bool(res.secondary_feasible)
        np.testing.assert_allclose(res.solution, np.linalg.solve(np.vstack([J1, ORIENT3]),
                                                                 np.r_[dx1, dx2]), atol=1e-10)


def test_velocity_priority_conflicting_tasks_keep_the_primary(rng):
    """Tip position (primary) vs elbow position (secondary, 2 more rows) on a 3R: the
    primary is exact; the secondary is the least-squares best within the primary's
    null space (checked by an independent parametrisation of that null space)."""
    for _ in range(5):
        q = rng.uniform(-2, 2, 3)
        q[1] = rng.uniform(0.3, 2.5)
        J1, J2 = ARM3.jacobian(q), ARM3.point_jacobian(q, 2)
        dx1, dx2 = rng.normal(size=2), rng.normal(size=2)
        res = task_priority_velocity(J1, dx1, J2, dx2)
        assert res.primary_residual < 1e-10
        assert not bool(res.secondary_feasible) and res.secondary_residual > 1e-6
        # all solutions of J1 v = dx1: v = v_p + N z, N a basis of ker J1 (from QR of J1ᵀ)
        Q, _ = np.linalg.qr(J1.T, mode="complete")
        N = Q[:, 2:]
        v_p = np.linalg.lstsq(J1, dx1, rcond=None)[0]
        z = np.linalg.lstsq(J2 @ N, dx2 - J2 @ v_p, rcond=None)[0]
        best = np.linalg.norm(J2 @ (v_p + N @ z) - dx2)
        assert res.secondary_residual == pytest.approx(best, abs=1e-10)
        # a damped secondary inverse never disturbs the primary either
        resd = task_priority_velocity(J1, dx1, J2, dx2, damping=0.1)
        assert resd.primary_residual < 1e-10


def test_velocity_priority_4r_two_planar_tasks(rng):
    """4R: tip position (primary) and link-2 end position (secondary): 2 + 2 = 4 rows."""
    q = np.array([0.4, 0.9, -0.7, 1.1])
    J1, J2 = ARM4.jacobian(q), ARM4.point_jacobian(q, 2)
    dx1, dx2 = rng.normal(size=2), rng.normal(size=2)
    res = task_priority_velocity(J1, dx1, J2, dx2)
    assert res.primary_residual < 1e-10 and res.secondary_residual < 1e-10
    # batched problems equal single ones
    qs = q + rng.normal(0, 0.2, (3, 4))
    b = task_priority_velocity(ARM4.jacobian(qs), dx1, ARM4.point_jacobian(qs, 2), dx2)
    for k in range(3):
        s = task_priority_velocity(ARM4.jacobian(qs[k]), dx1, ARM4.point_jacobian(qs[k], 2), dx2)
        np.testing.assert_allclose(b.solution[k], s.solution, atol=1e-12)
    assert np.all(b.primary_residual < 1e-10)


def test_null_space_extra_term_moves_nothing_that_is_prescribed(rng):
    q = np.array([0.4, 0.9, -0.7, 1.1])
    J1, J2 = ARM4.jacobian(q), np.ones((1, 4))
    dx1, dx2 = rng.normal(size=2), rng.normal(size=1)
    a = task_priority_velocity(J1, dx1, J2, dx2)
    b = task_priority_velocity(J1, dx1, J2, dx2, dq0=rng.normal(size=4))
    assert b.primary_residual < 1e-10 and b.secondary_residual < 1e-10
    assert np.linalg.norm(b.solution - a.solution) > 1e-3  # it did move the arm


def test_acceleration_priority_by_finite_differences(rng):
    """Integrate nothing: J_i q̈ + J̇_i q̇ = ẍ_i with J̇_i from finite differences of J_i."""
    q, dq = np.array([0.3, 1.0, -0.6]), rng.normal(size=3)
    h = 1e-6
    J1 = ARM3.jacobian(q)
    dJ1 = (ARM3.jacobian(q + h * dq) - ARM3.jacobian(q - h * dq)) / (2 * h)
    ddx1, ddx2 = rng.normal(size=2), rng.normal(size=1)
    res = task_priority_acceleration(J1, ARM3.jacobian_dot_dq(q, dq), ddx1, ORIENT3,
                                     np.zeros(1), ddx2, ddq0=-3.0 * dq)
    ddq = res.solution
    np.testing.assert_allclose(J1 @ ddq + dJ1 @ dq, ddx1, atol=1e-8)
    np.testing.assert_allclose(ORIENT3 @ ddq, ddx2, atol=1e-10)
    assert res.primary_residual < 1e-10
    # conflicting secondary (elbow point): primary still exact
    J2 = ARM3.point_jacobian(q, 2)
    res2 = task_priority_acceleration(J1, ARM3.jacobian_dot_dq(q, dq), ddx1, J2,
                                      ARM3.point_jacobian_dot(q, dq, 2) @ dq, rng.normal(size=2))
    np.testing.assert_allclose(J1 @ res2.solution + dJ1 @ dq, ddx1, atol=1e-8)


def test_point_jacobian_fd(rng):
    q, dq = rng.normal(size=(4, 4)), rng.normal(size=(4, 4))
    h = 1e-6
    for k in (1, 2, 3, 4):
        fd = np.stack([(ARM4.point_position(q + h * e, k) - ARM4.point_position(q - h * e, k))
                       / (2 * h) for e in np.eye(4)], -1)
        np.testing.assert_allclose(ARM4.point_jacobian(q, k), fd, atol=1e-8)
        Jd = (ARM4.point_jacobian(q + h * dq, k) - ARM4.point_jacobian(q - h * dq, k)) / (2 * h)
        np.testing.assert_allclose(ARM4.point_jacobian_dot(q, dq, k), Jd, atol=1e-7)
    np.testing.assert_allclose(ARM4.point_position(q, 2), ARM4.link_points(q)[..., 2, :])
    with pytest.raises(ParameterError, match="k: expected a link index in 1 … 4"):
        ARM4.point_jacobian(q, 0)


def test_markdown_worked_solution():
    q = np.array([0.3, 0.6, 0.9])
    res = task_priority_velocity(ARM3.jacobian(q), [0.1, 0.0], ORIENT3, [0.2])
    md = res.to_markdown()
    assert md.startswith("## Task-priority redundancy resolution (velocity level)")
    for token in ("J_1^{\\#} = J_1^T(J_1J_1^T)^{-1}", "P_1 = I - J_1^{\\#}J_1",
                  "\\tilde J_2 = J_2P_1", "primary residual", "\\begin{bmatrix}"):
        assert token in md
    # the printed solution is the computed one
    assert f"{res.solution[0]:.4g}" in md and "not of full row rank" not in md
    bad = task_priority_velocity(ARM3.jacobian(q), [0.1, 0.0], ARM3.point_jacobian(q, 2),
                                 [0.2, 0.1])
    assert "not of full row rank" in bad.to_markdown()
    acc = task_priority_acceleration(ARM3.jacobian(q), [0, 0], [1, 0], ORIENT3, [0], [0])
    assert "\\ddot q" in acc.to_markdown()
    with pytest.raises(DimensionError, match="to_markdown: expected a single problem"):
        task_priority_velocity(ARM3.jacobian(np.stack([q, q])), [0.1, 0.0], ORIENT3,
                               [0.2]).to_markdown()


def test_errors():
    with pytest.raises(DimensionError, match=r"J: expected a matrix of shape \(\.\.\., m, n\)"):
        pseudo_inverse([1.0, 2.0])
    with pytest.raises(DimensionError, match="weight: expected a symmetric positive definite"):
        pseudo_inverse(np.ones((2, 3)), weight=[1.0, -1.0, 1.0])
    with pytest.raises(DimensionError, match="J2: expected 3 columns like J1"):
        task_priority_velocity(np.ones((2, 3)), [0, 0], np.ones((1, 4)), [0])
    with pytest.raises(DimensionError, match=r"secondary target: expected shape \(\.\.\., 1\)"):
        task_priority_velocity(np.ones((2, 3)), [0, 0], np.ones((1, 3)), [0, 0])
    with pytest.raises(ParameterError, match="damping: expected non-negative"):
        damped_least_squares(np.ones((2, 3)), -0.1)


def test_named_tasks_and_the_exercise_file(tmp_path, rng):
    from roboctrl.analysis import solve_redundancy
    from roboctrl.scenario import ScenarioError, redundancy_file

    q, dq = np.array([0.3, 0.6, 0.9]), rng.normal(size=3)
    res = solve_redundancy(ARM3, q, {"task": "position", "target": [0.1, 0.0]},
                           {"task": "point", "link": 2, "target": [0.0, 0.2]})
    ref = task_priority_velocity(ARM3.jacobian(q), [0.1, 0.0], ARM3.point_jacobian(q, 2),
                                 [0.0, 0.2])
    np.testing.assert_allclose(res.solution, ref.solution, atol=1e-14)
    acc = solve_redundancy(ARM3, q, {"task": "position", "target": [1.0, 0.0]},
                           {"task": "orientation", "target": [0.5]}, level="acceleration", dq=dq)
    np.testing.assert_allclose(ARM3.jacobian(q) @ acc.solution + ARM3.jacobian_dot_dq(q, dq),
                               [1.0, 0.0], atol=1e-10)
    np.testing.assert_allclose(acc.solution.sum(), 0.5, atol=1e-10)
    f = tmp_path / "red.toml"
    f.write_text('[robot]\nl = [1.0, 0.8, 0.6]\n[redundancy]\nq = [0.3, 0.6, 0.9]\n'
                 'primary = { task = "position", target = [0.1, 0.0] }\n'
                 'secondary = { task = "point", link = 2, target = [0.0, 0.2] }\n')
    sol = redundancy_file(f)
    np.testing.assert_allclose(sol.solution, res.solution, atol=1e-14)
    assert "least squares" in sol.to_text() and "## Task-priority" in sol.to_markdown()
    f.write_text('[robot]\nl = [1.0, 0.8, 0.6]\n[redundancy]\nq = [0.3, 0.6, 0.9]\n'
                 'primary = { task = "tip", target = [0.1, 0.0] }\n'
                 'secondary = { task = "orientation", target = [0.0] }\n')
    with pytest.raises(ScenarioError, match="task: expected one of"):
        redundancy_file(f)
    with pytest.raises(ParameterError, match="dq: the acceleration level needs"):
        solve_redundancy(ARM3, q, {"task": "position", "target": [0, 0]},
                         {"task": "orientation", "target": [0]}, level="acceleration")


def test_weighted_pseudo_inverse_full_weight_and_non_symmetric_refused(rng):
    """A full SPD W: J W⁻¹-weighted inverse by the KKT system of min vᵀWv s.t. Jv = x."""
    J = ARM3.jacobian(rng.uniform(-2, 2, 3))
    B = rng.normal(size=(3, 3))
    W = B @ B.T + 3 * np.eye(3)
    JW = pseudo_inverse(J, weight=W)
    x = rng.normal(size=2)
    K = np.block([[W, J.T], [J, np.zeros((2, 2))]])
    v = np.linalg.solve(K, np.r_[np.zeros(3), x])[:3]
    np.testing.assert_allclose(JW @ x, v, atol=1e-12)
    Wn = W.copy()
    Wn[0, 2] += 1.0  # one triangle changed: Cholesky alone would not notice
    with pytest.raises(DimensionError, match=r"weight: expected a symmetric positive definite "
                                             r"matrix, got .* \(not symmetric\)"):
        pseudo_inverse(J, weight=Wn)


def test_planar_task_validates_the_state():
    from roboctrl.analysis.redundancy import planar_task

    with pytest.raises(DimensionError, match="q: expected finite values"):
        planar_task(ARM3, "orientation", [np.nan, 0.0, 0.0])
    with pytest.raises(DimensionError, match=r"dq: expected shape \(\.\.\., 3\) like q"):
        planar_task(ARM3, "position", [0.1, 0.2, 0.3], [0.0, 0.0])
