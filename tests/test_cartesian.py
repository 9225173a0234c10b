"""Cartesian references and laws (formulary §13, corrections §13).

Each closed-loop check compares the simulated error with the analytic solution of the
imposed linear error dynamics (matrix exponential), an independent route to the law.
"""

import re

import numpy as np
import pytest
from scipy.linalg import expm

from roboctrl import simulate
from roboctrl.control import CartesianFeedbackLinearization, TaskFrameControl
from roboctrl.control.cartesian import JointDamping
from roboctrl.errors import DimensionError, GainError, ParameterError, SimulationError
from roboctrl.models import Planar2R, PlanarArm, matvec
from roboctrl.trajectory import Circle, Ellipse, Quintic, Segment, path_frame, task_frame_errors

ROBOT = Planar2R()


def fd_t(fn, t, h=1e-5):
    return (fn(t + h) - fn(t - h)) / (2 * h)


def second_order(Kp, Kd, x0, t):
    """Solution of ë + K_D ė + K_P e = 0 from x0 = (e0, ė0): rows (e, ė) at the times t."""
    m = Kp.shape[0]
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-Kp, -Kd]])
    return np.array([expm(A * tk) @ x0 for tk in t])


def ik_2r(p, elbow=1.0):
    x, y = p
    c2 = (x * x + y * y - 2.0) / 2.0
    q2 = elbow * np.arccos(c2)
    return np.array([np.arctan2(y, x) - np.arctan2(np.sin(q2), 1 + np.cos(q2)), q2])


# ---------------------------------------------------------------- references
REFS = [
    Segment([0.2, 0.1], [1.0, -0.5], T=2.0, t0=0.3, degree=3),
    Segment([0.2, 0.1, 0.0], [1.0, -0.5, 0.4], T=2.0, degree=5),
    Segment([0.2, 0.1], [1.0, -0.5], T=1.5, degree=7),
    Circle([1.0, 0.5], 0.3, omega=-2.0, phase=0.4),
    Ellipse([1.0, 0.3], 0.5, 0.2, omega=1.0, phase=0.2, tilt=0.6),
    Ellipse([1.0, 0.3], 0.5, 0.2, omega=0.5, tilt=-0.3, omega_final=2.5, ramp_time=1.2),
]
# times away from the ends of segments and ramps (where the next derivative jumps)
TIMES = np.array([-0.4, 0.17, 0.55, 0.9, 1.31, 1.77, 2.9])


@pytest.mark.parametrize("ref", REFS, ids=repr)
def test_reference_derivatives_by_finite_differences(ref):
    d = ref.derivatives(TIMES, 3)
    assert ref.space == "task" and len(d) == 4 and d[0].shape == (len(TIMES), ref.n)
    for k in range(3):
        fd = fd_t(lambda t, k=k: ref.derivatives(t, 3)[k], TIMES)
        np.testing.assert_allclose(fd, d[k + 1], atol=1e-6 * max(1.0, np.abs(d[k + 1]).max()))
    single = ref.derivatives(TIMES[2], 3)
    for k in range(4):
        np.testing.assert_allclose(single[k], d[k][2], atol=1e-15)


def test_reference_geometry():
    c = Circle([1.0, 0.5], 0.3, omega=2.0)
    p = c.evaluate(np.linspace(0, 3, 50))[0]
    np.testing.assert_allclose(np.linalg.norm(p - [1.0, 0.5], axis=-1), 0.3, rtol=1e-14)
    e = Ellipse([0.0, 0.0], 0.5, 0.2, omega=1.0, tilt=0.7)
    p = e.evaluate(np.linspace(0, 7, 60))[0]
    R = np.array([[np.cos(0.7), -np.sin(0.7)], [np.sin(0.7), np.cos(0.7)]])
    loc = p @ R  # Rᵀ p, row-wise
    np.testing.assert_allclose((loc[:, 0] / 0.5) ** 2 + (loc[:, 1] / 0.2) ** 2, 1.0, rtol=1e-13)
    # a segment is the joint quintic on each coordinate, and ends where it should
    s = Segment([0.0, 1.0], [2.0, -1.0], T=2.0)
    q = Quintic([0.0, 1.0], [2.0, -1.0], T=2.0)
    for a, b in zip(s.derivatives(TIMES, 3), q.derivatives(TIMES, 3)):
        np.testing.assert_allclose(a, b)
    np.testing.assert_allclose(s.evaluate(5.0)[0], [2.0, -1.0])
    # the ramped ellipse reaches the final angular speed: phase rate from FD of the phase
    r = Ellipse([0, 0], 1.0, 1.0, omega=0.5, omega_final=2.5, ramp_time=1.2)
    np.testing.assert_allclose(fd_t(lambda t: r.phase_derivatives(t)[0], np.array([-1.0, 3.0])),
                               [0.5, 2.5], rtol=1e-8)


@pytest.mark.parametrize("ref", [r for r in REFS if r.n == 2], ids=repr)
def test_path_frame_by_finite_differences(ref):
    fr = path_frame(ref, TIMES)
    v = ref.evaluate(TIMES)[1]
    if isinstance(ref, Segment):
        d = ref.pf - ref.p0
        np.testing.assert_allclose(fr.theta, np.arctan2(d[1], d[0]))
        np.testing.assert_allclose(fr.dtheta, 0.0)
    else:
        # t̂ is the unit velocity, n̂ its left normal
        np.testing.assert_allclose(fr.R[..., :, 0], v / np.linalg.norm(v, axis=-1)[:, None],
                                   atol=1e-14)
        np.testing.assert_allclose(fr.R[..., :, 1], v[:, ::-1] * [-1, 1]
                                   / np.linalg.norm(v, axis=-1)[:, None], atol=1e-14)
    th = lambda t: np.unwrap(path_frame(ref, t).theta)
    np.testing.assert_allclose(fd_t(th, TIMES), fr.dtheta, atol=1e-7)
    np.testing.assert_allclose(fd_t(lambda t: path_frame(ref, t).dtheta, TIMES), fr.ddtheta,
                               atol=1e-6)
    np.testing.assert_allclose(fd_t(lambda t: path_frame(ref, t).R, TIMES), fr.dR, atol=1e-8)
    np.testing.assert_allclose(fd_t(lambda t: path_frame(ref, t).dR, TIMES), fr.ddR, atol=1e-6)


def test_circle_frame_rate_is_the_angular_speed():
    fr = path_frame(Circle([0.0, 0.0], 0.7, omega=-1.3), TIMES)
    np.testing.assert_allclose(fr.dtheta, -1.3, rtol=1e-13)
    np.testing.assert_allclose(fr.ddtheta, 0.0, atol=1e-12)


def test_task_frame_errors_derivative(rng):
    ref = REFS[4]
    a, w = rng.normal(size=2), rng.normal(size=2)
    e = lambda t: a * np.sin(np.multiply.outer(t, w))
    de = lambda t: a * w * np.cos(np.multiply.outer(t, w))
    et = lambda t: task_frame_errors(path_frame(ref, t), e(t), de(t))
    e_t, de_t = et(TIMES)
    np.testing.assert_allclose(fd_t(lambda t: et(t)[0], TIMES), de_t, atol=1e-8)
    np.testing.assert_allclose(np.linalg.norm(e_t, axis=-1), np.linalg.norm(e(TIMES), axis=-1))


def test_reference_errors():
    ramp_from_rest = Ellipse([1.0, 0.0], 0.3, 0.3, omega=0.0, omega_final=1.0, ramp_time=1.0)
    with pytest.raises(ParameterError, match=r"undefined where ṗ_d = 0.*t = 0 s"):
        path_frame(ramp_from_rest, [0.0, 0.5])
    with pytest.raises(ParameterError, match=r"order: expected an integer in \[0, 3\]"):
        Circle([0, 0], 1.0, 1.0).derivatives(np.array(0.0), 4)
    with pytest.raises(DimensionError, match=r"center: expected shape \(2,\), got shape \(3,\)"):
        Circle([0, 0, 0], 1.0, 1.0)
    with pytest.raises(ParameterError, match="a: expected positive values"):
        Ellipse([0, 0], -1.0, 1.0, 1.0)
    with pytest.raises(ParameterError, match="omega_final, ramp_time: expected both"):
        Ellipse([0, 0], 1.0, 1.0, 1.0, omega_final=2.0)
    with pytest.raises(ParameterError, match="pf: expected a point different from p0"):
        Segment([1, 1], [1, 1], T=1.0)
    with pytest.raises(DimensionError, match="planar"):
        path_frame(REFS[1], 0.0)


# ---------------------------------------------------------------- laws on the 2R
def test_feedback_linearization_error_follows_the_analytic_solution():
    ref = Circle([1.0, 0.4], 0.3, omega=2.0)
    Kp = np.array([[40.0, 5.0], [5.0, 20.0]])  # coupled gains: the solution couples too
    Kd = np.array([[12.0, 1.0], [1.0, 9.0]])
    law = CartesianFeedbackLinearization(ROBOT, Kp, Kd, ref)
    res = simulate(ROBOT, law, 1.0, [0.2, 1.3], [0.5, -0.3], dt=1e-3)
    x = second_order(Kp, Kd, np.r_[res.e[0], res.de[0]], res.t)
    assert np.abs(res.e[0]).max() > 0.1  # a real transient
    np.testing.assert_allclose(res.e, x[:, :2], atol=1e-8)
    np.testing.assert_allclose(res.de, x[:, 2:], atol=1e-8)
    assert res.warnings == []
    np.testing.assert_allclose(res.p, ROBOT.forward_kinematics(res.q))


def test_feedback_linearization_wrong_model_breaks_it():
    """A nominal model that differs from the plant does not give the linear error law."""
    ref = Circle([1.0, 0.4], 0.3, omega=2.0)
    law = CartesianFeedbackLinearization(ROBOT.with_parameters(m=(1.5, 1.4)), 40.0, 12.0, ref)
    res = simulate(ROBOT, law, 1.0, [0.2, 1.3], dt=2e-3)
    x = second_order(40.0 * np.eye(2), 12.0 * np.eye(2), np.r_[res.e[0], res.de[0]], res.t)
    assert np.abs(res.e - x[:, :2]).max() > 1e-3


def test_batched_gains_equal_single_laws(rng):
    ref = Ellipse([1.0, 0.3], 0.4, 0.2, 1.5)
    Kps = np.stack([np.diag([30.0, 10.0]), np.diag([5.0, 50.0]), 20 * np.eye(2)])
    q, dq = rng.normal(size=2), rng.normal(size=2)
    batch = CartesianFeedbackLinearization(ROBOT, Kps, 8.0, ref)
    assert batch.batch_shape == (3,)
    u = batch.torque(0.3, q, dq, None)
    for i in range(3):
        single = CartesianFeedbackLinearization(ROBOT, Kps[i], 8.0, ref)
        np.testing.assert_allclose(u[i], single.torque(0.3, q, dq, None), atol=1e-12)


def test_law_imposes_the_commanded_acceleration(rng):
    """Forward dynamics of u give p̈ = J q̈ + J̇ q̇ = p̈_cmd (exact model, one state)."""
    ref = Ellipse([1.0, 0.3], 0.4, 0.2, 1.5)
    law = CartesianFeedbackLinearization(ROBOT, [30.0, 10.0], [9.0, 4.0], ref)
    q, dq = np.array([0.3, 1.1]), rng.normal(size=2)
    ddq = ROBOT.forward_dynamics(q, dq, law.torque(0.4, q, dq, None))
    p_dd = matvec(ROBOT.jacobian(q), ddq) + ROBOT.jacobian_dot_dq(q, dq)
    p, dp = ROBOT.forward_kinematics(q), ROBOT.jacobian(q) @ dq
    pd, dpd, ddpd = ref.evaluate(0.4)
    np.testing.assert_allclose(p_dd, ddpd + [9.0, 4.0] * (dpd - dp) + [30.0, 10.0] * (pd - p),
                               atol=1e-10)


TF_KP, TF_KD = np.array([40.0, 10.0]), np.array([14.0, 5.0])


@pytest.mark.parametrize("ref", [
    Circle([1.0, 0.4], 0.3, omega=2.0),
    Ellipse([1.0, 0.3], 0.4, 0.2, omega=1.5, tilt=0.4, omega_final=2.5, ramp_time=1.0),
], ids=["circle", "ellipse"])
def test_task_frame_errors_are_decoupled(ref):
    errs = {}
    fr0 = path_frame(ref, 0.0)
    q0 = ik_2r(ref.evaluate(0.0)[0] - fr0.R @ [-0.1, 0.15])  # e_t(0) = (−0.1, 0.15)
    for rot in (True, False):
        law = TaskFrameControl(ROBOT, TF_KP, TF_KD, ref, rotating_terms=rot)
        res = simulate(ROBOT, law, 1.2, q0, dt=2e-3)
        e_t, de_t = task_frame_errors(path_frame(ref, res.t), res.e, res.de)
        err = []
        for i in range(2):  # tangential, normal: each its own 2nd-order solution
            x = second_order(np.array([[TF_KP[i]]]), np.array([[TF_KD[i]]]),
                             np.array([e_t[0, i], de_t[0, i]]), res.t)
            err.append(max(np.abs(x[:, 0] - e_t[:, i]).max(), np.abs(x[:, 1] - de_t[:, i]).max()))
        errs[rot] = err
        np.testing.assert_allclose(e_t[0], [-0.1, 0.15], atol=1e-12)
    assert max(errs[True]) < 1e-8
    assert min(errs[False]) > 1e-2  # without 2Ṙᵀė + R̈ᵀe the components couple


def test_task_frame_law_formula(rng):
    """p̈_cmd against the corrections' formula built by hand from θ_t (FD of the frame)."""
    ref = Ellipse([1.0, 0.3], 0.4, 0.2, omega=1.5, tilt=0.4)
    law = TaskFrameControl(ROBOT, np.diag(TF_KP), np.diag(TF_KD), ref)
    p, dp, t = rng.normal(size=2), rng.normal(size=2), 0.7
    pd, dpd, ddpd = ref.evaluate(t)
    th = lambda s: np.arctan2(ref.evaluate(s)[1][..., 1], ref.evaluate(s)[1][..., 0])
    R = lambda s: np.array([[np.cos(th(s)), -np.sin(th(s))], [np.sin(th(s)), np.cos(th(s))]])
    h = 1e-4
    dR, ddR = (R(t + h) - R(t - h)) / (2 * h), (R(t + h) - 2 * R(t) + R(t - h)) / h**2
    e, de = pd - p, dpd - dp
    et, det = R(t).T @ e, R(t).T @ de + dR.T @ e
    want = ddpd + R(t) @ (TF_KD * det + TF_KP * et + 2 * dR.T @ de + ddR.T @ e)
    np.testing.assert_allclose(law.commanded_acceleration(t, p, dp), want, atol=1e-6)


# ---------------------------------------------------------------- redundant 3R
ARM3 = PlanarArm(l=(1.0, 0.8, 0.6))
CIRCLE3 = Circle([1.2, 0.5], 0.4, omega=2.0)


def test_redundant_3r_tracks_and_null_space_damping_bounds_joint_speeds():
    q0, dq0 = np.array([0.3, 0.6, 0.8]), np.array([0.5, -1.0, 0.5])
    peaks = {}
    for K0 in (None, 10.0):
        law = CartesianFeedbackLinearization(ARM3, 25.0, 10.0, CIRCLE3, null_space=K0)
        res = simulate(ARM3, law, 8.0, q0, dq0, dt=5e-3)
        # the null-space term does not disturb the task: the analytic error law holds
        # (to the RK4 error of the coarse 5 ms step)
        x = second_order(25.0 * np.eye(2), 10.0 * np.eye(2), np.r_[res.e[0], res.de[0]], res.t)
        np.testing.assert_allclose(res.e, x[:, :2], atol=1e-7)
        assert res.error_norm()[-1] < 1e-6
        peaks[K0] = np.abs(res.dq[res.t >= 2.0]).max()
        if K0 is not None:
            # the joint speeds stay of the order of the minimum-norm solution J# ṗ_d
            J = ARM3.jacobian(res.q)
            dq_min = np.einsum("tij,tj->ti", np.linalg.pinv(J), res.dp_d)
            assert peaks[K0] < 2.0 * np.abs(dq_min).max()
    assert peaks[10.0] < 1.5
    assert peaks[None] > 3 * peaks[10.0]  # without it the self-motion wanders off


def test_null_space_term_enters_through_the_projector(rng):
    law0 = CartesianFeedbackLinearization(ARM3, 25.0, 10.0, CIRCLE3)
    law = CartesianFeedbackLinearization(ARM3, 25.0, 10.0, CIRCLE3, null_space=JointDamping(4.0))
    q, dq = np.array([0.3, 0.6, 0.8]), rng.normal(size=3)
    a0, a = law0.joint_acceleration(0.2, q, dq), law.joint_acceleration(0.2, q, dq)
    J = ARM3.jacobian(q)
    np.testing.assert_allclose(J @ (a - a0), 0.0, atol=1e-12)  # invisible to the task
    Jp = J.T @ np.linalg.inv(J @ J.T)
    np.testing.assert_allclose(a - a0, (np.eye(3) - Jp @ J) @ (-4.0 * dq), atol=1e-12)
    np.testing.assert_allclose(a0, Jp @ (J @ a0), atol=1e-12)  # minimum norm: in range(Jᵀ)


# ---------------------------------------------------------------- singularities
def test_singularity_is_reported_with_its_time_not_nans():
    ref = Circle([1.3, 0.0], 0.8, omega=1.5, phase=np.pi)  # reaches ‖p_d‖ = 2.1 > l1 + l2
    q0 = ik_2r(ref.evaluate(0.0)[0])
    dq0 = np.linalg.solve(ROBOT.jacobian(q0), ref.evaluate(0.0)[1])
    eps = 0.1
    law = CartesianFeedbackLinearization(ROBOT, 100.0, 20.0, ref, damping_threshold=eps,
                                         damping=0.1)
    res = simulate(ROBOT, law, 3.5, q0, dq0, dt=2e-3)
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))
    assert res.warnings, "passing the singularity must be reported"
    sigma = np.linalg.svd(ROBOT.jacobian(res.q), compute_uv=False)[:, -1]
    inside = np.flatnonzero(sigma < eps)
    t_in = float(re.search(r"entered the damped region .*? at t = ([0-9.]+) s",
                           res.warnings[0]).group(1))
    t_out = float(re.findall(r"left it at t = ([0-9.]+) s", res.warnings[-1])[-1])
    assert t_in == pytest.approx(res.t[inside[0]], abs=1e-3)
    assert t_out == pytest.approx(res.t[inside[-1] + 1], abs=1e-3)
    # ‖p_d‖ = 2 (the workspace boundary) first where cos(1.5t + π) = (4 − 1.3² − 0.8²)/2.08
    t_reach = (np.pi - np.arccos((4 - 1.69 - 0.64) / 2.08)) / 1.5
    assert t_reach - 0.3 < t_in < t_reach  # damping starts as the path leaves the workspace
    assert all("σ_min(J) < 0.1" in w for w in res.warnings)
    assert res.error_norm()[-1] < 1e-5  # back on the path once reachable
    with pytest.raises(SimulationError):  # the plain inverse blows up on the same run
        simulate(ROBOT, CartesianFeedbackLinearization(ROBOT, 100.0, 20.0, ref,
                                                       damping_threshold=0.0),
                 3.5, q0, dq0, dt=2e-3)


def test_damped_inverse_at_the_singularity(rng):
    """At q2 = 0 (stretched arm) the law is finite and equals Jᵀ(JJᵀ + λ²I)⁻¹ b."""
    ref = Circle([1.0, 0.4], 0.3, omega=2.0)
    for measure in ("singular_value", "manipulability"):
        law = CartesianFeedbackLinearization(ROBOT, 10.0, 5.0, ref, damping_threshold=0.2,
                                             damping=0.3, measure=measure)
        for q in ([0.4, 0.0], [0.4, 0.05], [0.4, 1.5]):
            q, dq = np.array(q), rng.normal(size=2)
            J = ROBOT.jacobian(q)
            s = np.linalg.svd(J, compute_uv=False)
            mu = s[-1] if measure == "singular_value" else np.sqrt(np.linalg.det(J @ J.T))
            lam2 = 0.09 * (1 - (mu / 0.2) ** 2) if mu < 0.2 else 0.0
            p, dp = ROBOT.forward_kinematics(q), J @ dq
            b = law.commanded_acceleration(0.1, p, dp) - ROBOT.jacobian_dot_dq(q, dq)
            want = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(2), b)
            a = law.joint_acceleration(0.1, q, dq)
            np.testing.assert_allclose(a, want, atol=1e-10)
            assert np.all(np.isfinite(law.torque(0.1, q, dq, None)))


def test_diagnose_reports_entry_and_exit_per_batch_member():
    law = CartesianFeedbackLinearization(ROBOT, 10.0, 5.0, Circle([1.0, 0.4], 0.3, 2.0),
                                         damping_threshold=0.1)

    class R:  # a stand-in result: member 0 passes q2 = 0 during [0.3, 0.5), member 1 never
        t = np.linspace(0, 1, 11)
        q = np.stack([np.stack([np.zeros(11), np.where((t >= 0.3) & (t < 0.55), 0.0, 1.0)], -1),
                      np.ones((11, 2))], 1)

    msgs = law.diagnose(R())
    assert len(msgs) == 1
    assert "batch member (0,)" in msgs[0] and "at t = 0.3 s" in msgs[0]
    assert "left it at t = 0.6 s" in msgs[0]


# ---------------------------------------------------------------- validation
def test_law_errors():
    circ = Circle([1.0, 0.4], 0.3, 2.0)
    with pytest.raises(GainError, match=r"Kp: expected a symmetric positive definite 2×2"):
        CartesianFeedbackLinearization(ROBOT, [[1.0, 0.0], [0.0, -1.0]], 1.0, circ)
    with pytest.raises(DimensionError, match=r"Kd: expected a scalar, a vector of 2"):
        CartesianFeedbackLinearization(ROBOT, 1.0, [1.0, 2.0, 3.0], circ)
    with pytest.raises(ParameterError, match="reference: expected a task-space reference"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, Quintic([0, 0], [1, 1], 1.0))
    with pytest.raises(DimensionError, match="reference: expected dimension ≤ 2"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, Segment([0, 0, 0], [1, 1, 1], 1.0))
    with pytest.raises(ParameterError, match="null_space: the arm has 2 joints for a 2-D task"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, circ, null_space=1.0)
    with pytest.raises(ParameterError, match="damping: expected a positive value"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, circ, damping=0.0)
    with pytest.raises(ParameterError, match="measure: expected one of"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, circ, measure="cond")
    with pytest.raises(ParameterError, match="damping_threshold: expected non-negative"):
        CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, circ, damping_threshold=-1.0)
    with pytest.raises(GainError, match="Kp_t: expected a symmetric positive definite"):
        TaskFrameControl(ROBOT, [1.0, -2.0], 1.0, circ)
    ramp = Ellipse([1.0, 0.0], 0.3, 0.3, omega=0.0, omega_final=1.0, ramp_time=1.0)
    with pytest.raises(ParameterError, match="undefined where ṗ_d = 0"):
        TaskFrameControl(ROBOT, 1.0, 1.0, ramp)
    with pytest.raises(DimensionError, match=r"K0: expected a scalar, a vector of 3"):
        CartesianFeedbackLinearization(ARM3, 1.0, 1.0, circ, null_space=[1.0, 2.0])
    law = CartesianFeedbackLinearization(ROBOT, 1.0, 1.0, circ)
    with pytest.raises(AttributeError, match="immutable"):
        law.Kp = 3.0
    assert law.EQUATION.startswith("u = M(q)J^{\\#}") and law.reference is circ


# ---------------------------------------------------------------- views
def test_cartesian_views():
    from matplotlib.figure import Figure

    from roboctrl.plot.cartesian import (
        plot_cartesian,
        plot_manipulability,
        plot_path,
        plot_task_frame_errors,
        task_errors,
    )

    ref = Circle([1.3, 0.0], 0.8, omega=1.5, phase=-0.8)  # starts near the boundary
    q0 = ik_2r(ref.evaluate(0.0)[0])
    law = CartesianFeedbackLinearization(ROBOT, 100.0, 20.0, ref, damping_threshold=0.3,
                                         damping=0.1)
    res = simulate(ROBOT, law, 0.4, q0, dt=5e-3)
    fig = plot_path(res)
    assert isinstance(fig, Figure)
    line = fig.axes[0].lines[1]
    np.testing.assert_allclose(line.get_xydata(), res.p)
    fig = plot_task_frame_errors(res)
    e_t, _ = task_errors(res)
    np.testing.assert_allclose(fig.axes[1].lines[0].get_ydata(), e_t[:, 1])
    fig = plot_manipulability(res)
    w = np.abs(np.linalg.det(ROBOT.jacobian(res.q)))  # square J: √det(JJᵀ) = |det J|
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), w, rtol=1e-10)
    assert res.warnings and len(fig.axes[0].collections) == 1  # the damped interval is shaded
    fig = plot_cartesian(res)
    assert len(fig.axes) == 4
    with pytest.raises(ValueError, match="plot_path: expected a run with a task-space"):
        from roboctrl.control import PD

        plot_path(simulate(ROBOT, PD(10.0, 2.0, [0.0, 0.0]), 0.01, [0.0, 0.0]))


def test_task_frame_on_a_segment_is_feedback_linearization_with_rotated_gains(rng):
    """The segment's frame is constant (Ṙ = 0): K_P = R K_P,t Rᵀ, defined even at rest."""
    seg = Segment([0.6, 0.2], [1.2, 1.0], T=2.0)
    th = np.arctan2(0.8, 0.6)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    tf = TaskFrameControl(ROBOT, TF_KP, TF_KD, seg)
    fl = CartesianFeedbackLinearization(ROBOT, R @ np.diag(TF_KP) @ R.T,
                                        R @ np.diag(TF_KD) @ R.T, seg)
    for t in (0.0, 0.7, 2.5):  # at rest, moving, after the end
        q, dq = np.array([0.2, 1.4]) + rng.normal(0, 0.1, 2), rng.normal(size=2)
        np.testing.assert_allclose(tf.torque(t, q, dq, None), fl.torque(t, q, dq, None),
                                   atol=1e-10)


def test_redundant_task_frame_law_imposes_its_acceleration(rng):
    law = TaskFrameControl(ARM3, TF_KP, TF_KD, CIRCLE3, null_space=2.0)
    q, dq = np.array([0.3, 0.6, 0.8]), rng.normal(size=3)
    ddq = ARM3.forward_dynamics(q, dq, law.torque(0.5, q, dq, None))
    p, dp = ARM3.forward_kinematics(q), ARM3.jacobian(q) @ dq
    np.testing.assert_allclose(ARM3.jacobian(q) @ ddq + ARM3.jacobian_dot_dq(q, dq),
                               law.commanded_acceleration(0.5, p, dp), atol=1e-10)


def test_joint_damping_validates_its_gain():
    """a_0 = −K_0 q̇ must damp the self-motion: K_0 symmetric positive semi-definite."""
    with pytest.raises(ParameterError, match="K0: expected non-negative values, got -1"):
        JointDamping(-1.0)
    with pytest.raises(GainError, match=r"K0: expected a symmetric positive semi-definite 2×2 "
                                        r"matrix, got .* with eigenvalues"):
        JointDamping([1.0, -2.0])
    with pytest.raises(GainError, match="K0: expected a symmetric 2×2 matrix"):
        JointDamping([[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(DimensionError, match="K0: expected finite values"):
        JointDamping(np.nan)
    K0 = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 3.0]])
    dq = np.array([0.3, -1.0, 0.7])
    np.testing.assert_allclose(JointDamping(K0)(0.0, np.zeros(3), dq), -K0 @ dq)


def test_task_frame_errors_validate_shapes():
    fr = path_frame(Circle([1.0, 0.0], 0.3, 1.0), np.array([0.0, 0.5, 1.0]))
    with pytest.raises(DimensionError, match=r"e: expected shape \(\.\.\., 2\), got shape \(3, 3\)"):
        task_frame_errors(fr, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(DimensionError, match=r"de: expected the shape of e \(3, 2\)"):
        task_frame_errors(fr, np.zeros((3, 2)), np.zeros((2,)))
    with pytest.raises(DimensionError, match=r"e: expected leading axes \(3,\)"):
        task_frame_errors(fr, np.zeros((4, 2)), np.zeros((4, 2)))
