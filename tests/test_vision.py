"""Image-based visual servoing (issue 10; formulary §17, corrections §17)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import scipy.linalg

from roboctrl.errors import DimensionError, ModelError, ParameterError, SimulationError
from roboctrl.models.frames import dh_chain
from roboctrl.models.robots import planar_2r, ur5
from roboctrl.vision import (
    IBVS,
    DHKinematics,
    FeatureVisibilityError,
    PinholeCamera,
    camera_jacobian,
    interaction_matrix,
    look_at,
    points_in_camera,
    project,
    simulate_camera,
    simulate_eye_in_hand,
)
from roboctrl.vision.geometry import pose, rot_x, rot_y, rot_z, skew
from roboctrl.vision.tour import square_target

CAM = PinholeCamera(800.0)
Z_D = 1.0
SQUARE = square_target([0.0, 0.0, 0.0], 0.2)  # in the world plane z = 0
T_GOAL = look_at([0.0, 0.0, Z_D], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
S_D = CAM.project(points_in_camera(T_GOAL, SQUARE)).reshape(-1)


def _hat(xi):
    """se(3) matrix of a twist (V, Ω)."""
    X = np.zeros((4, 4))
    X[:3, :3] = skew(xi[3:])
    X[:3, 3] = xi[:3]
    return X


def _formulary_matrix(u, v, Z, lam):
    """The interaction matrix as printed in the formulary (two wrong entries in row 2)."""
    return np.array([[-lam / Z, 0, u / Z, u * v / lam, -(lam + u * u / lam), v],
                     [0, -lam / Z, v / Z, lam + u * u / lam, -u * v / lam, u]])


# -- interaction matrix --------------------------------------------------------------------
def _random_cases(rng, n):
    for _ in range(n):
        lam = rng.uniform(0.5, 1000.0)
        P = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.5, 3.0)])
        xi = rng.normal(size=6)
        yield lam, P, xi


def test_interaction_matrix_matches_fd_of_point_motion():
    """ṡ from a central difference of the projection along Ṗ = −V − Ω × P (1e-6 relative)."""
    rng = np.random.default_rng(10)
    for lam, P, xi in _random_cases(rng, 50):
        u, v = project(P, lam)
        L = interaction_matrix(u, v, P[2], lam)
        dP = -xi[:3] - np.cross(xi[3:], P)
        h = 1e-5
        fd = (project(P + h * dP, lam) - project(P - h * dP, lam)) / (2 * h)
        np.testing.assert_allclose(L @ xi, fd, rtol=1e-6, atol=1e-9 * lam)


def test_interaction_matrix_matches_fd_of_camera_motion_on_se3():
    """A second route: move the camera by exp(h[ξ]^) (scipy expm) and re-project."""
    rng = np.random.default_rng(11)
    for lam, P, xi in _random_cases(rng, 30):
        T0 = pose(rot_z(rng.uniform(-3, 3)) @ rot_x(rng.uniform(-1, 1)), rng.normal(size=3))
        Pw = T0[:3, :3] @ P + T0[:3, 3]  # the same point, static in the world
        h = 1e-5

        def seen(tau, T0=T0, xi=xi, Pw=Pw, lam=lam):
            return project(points_in_camera(T0 @ scipy.linalg.expm(tau * _hat(xi)), Pw[None]),
                           lam)[0]

        fd = (seen(h) - seen(-h)) / (2 * h)
        u, v = seen(0.0)
        np.testing.assert_allclose(interaction_matrix(u, v, P[2], lam) @ xi, fd, rtol=1e-6,
                                   atol=1e-9 * lam)


def test_formulary_matrix_fails_the_same_check():
    """The FD check discriminates: the formulary's printed row 2 is wrong (corrections §17)."""
    rng = np.random.default_rng(12)
    lam, P, xi = next(_random_cases(rng, 1))
    u, v = project(P, lam)
    dP = -xi[:3] - np.cross(xi[3:], P)
    h = 1e-5
    fd = (project(P + h * dP, lam) - project(P - h * dP, lam)) / (2 * h)
    wrong = _formulary_matrix(u, v, P[2], lam) @ xi
    assert abs(wrong[1] - fd[1]) > 1e-3 * abs(fd).max()
    np.testing.assert_allclose(wrong[0], fd[0], rtol=1e-6)  # row 1 is right


def test_interaction_matrix_stacks_and_batches():
    rng = np.random.default_rng(13)
    u, v, Z = rng.normal(size=(3, 5, 4))
    Z = np.abs(Z) + 0.5
    L = interaction_matrix(u, v, Z, 2.0)
    assert L.shape == (5, 8, 6)
    for b in range(5):
        for i in range(4):
            np.testing.assert_array_equal(L[b, 2 * i:2 * i + 2],
                                          interaction_matrix(u[b, i], v[b, i], Z[b, i], 2.0))
    assert interaction_matrix(0.1, 0.2, 1.0, 1.0).shape == (2, 6)
    # the camera's convenience takes a stacked feature vector
    s = np.stack([u[0], v[0]], -1).reshape(-1)
    np.testing.assert_array_equal(PinholeCamera(2.0).interaction_matrix(s, Z[0]), L[0])


def test_interaction_matrix_errors():
    with pytest.raises(ParameterError, match=r"Z: expected positive depths, got \[ 1\., -1\.\]"):
        interaction_matrix([0.0, 0.0], [0.0, 0.0], [1.0, -1.0], 1.0)
    with pytest.raises(ParameterError, match="focal: expected positive values, got -1"):
        interaction_matrix(0.0, 0.0, 1.0, -1.0)
    with pytest.raises(DimensionError, match=r"u, v, Z: expected broadcastable shapes"):
        interaction_matrix(np.zeros(3), np.zeros(2), 1.0, 1.0)
    with pytest.raises(DimensionError, match="v: expected finite values"):
        interaction_matrix(0.0, np.nan, 1.0, 1.0)


# -- camera and poses ----------------------------------------------------------------------
def test_projection_pixels_and_image_bounds():
    cam = PinholeCamera(500.0, image_size=(400, 300), principal_point=(210, 140))
    P = np.array([[0.2, -0.1, 2.0], [1.0, 0.0, 1.0]])
    uv = cam.project(P)
    np.testing.assert_allclose(uv, [[50.0, -25.0], [500.0, 0.0]])
    np.testing.assert_allclose(cam.to_pixels(uv), [[260.0, 115.0], [710.0, 140.0]])
    np.testing.assert_allclose(cam.from_pixels(cam.to_pixels(uv)), uv)
    assert cam.in_image(uv).tolist() == [True, False]
    with pytest.raises(ParameterError, match=r"P: expected points in front of the camera"):
        cam.project([[0.0, 0.0, -1.0]])
    with pytest.raises(DimensionError, match=r"image_size: expected shape \(2,\)"):
        PinholeCamera(500.0, image_size=(1, 2, 3))


def test_look_at_points_the_optical_axis_at_the_target():
    rng = np.random.default_rng(14)
    for _ in range(10):
        eye, target = rng.normal(size=(2, 3))
        T = look_at(eye, target, roll=rng.uniform(-3, 3))
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        Pc = points_in_camera(T, target[None])[0]
        np.testing.assert_allclose(Pc[:2], 0.0, atol=1e-12)
        assert Pc[2] == pytest.approx(np.linalg.norm(target - eye))
    with pytest.raises(ParameterError, match="up: expected a direction not parallel"):
        look_at([0, 0, 0], [0, 0, 1], up=[0, 0, 1])


# -- the law ------------------------------------------------------------------------------
def test_law_validation():
    with pytest.raises(ParameterError, match=r"interaction: expected one of \('current'"):
        IBVS(CAM, S_D, interaction="middle")
    with pytest.raises(ParameterError, match=r"depth: expected one of"):
        IBVS(CAM, S_D, depth="guess")
    with pytest.raises(ParameterError, match=r"Z_d: expected the desired depths .* got None"):
        IBVS(CAM, S_D, interaction="mean")
    with pytest.raises(DimensionError, match=r"s_d: expected k image points .* got shape \(3,\)"):
        IBVS(CAM, [1.0, 2.0, 3.0])
    with pytest.raises(ParameterError, match="k: expected positive values, got -1"):
        IBVS(CAM, S_D, k=-1.0)
    with pytest.raises(ModelError, match="camera: expected a PinholeCamera"):
        IBVS(800.0, S_D)
    law = IBVS(CAM, S_D)
    with pytest.raises(AttributeError, match="immutable"):
        law.k = 2.0
    with pytest.raises(ParameterError, match="Z: depth='true' needs the measured depths"):
        law.twist(S_D)
    with pytest.raises(ModelError, match="kinematic law"):
        law.torque(0.0, None, None, None)


def test_twist_is_the_least_squares_solution_and_batches():
    """v = −k L⁺e: L v = −k e for e in the range of L, and v minimises ‖Lv + ke‖ otherwise."""
    rng = np.random.default_rng(15)
    Z = rng.uniform(0.8, 1.5, size=4)
    s = S_D + rng.normal(scale=20.0, size=8)
    law = IBVS(CAM, S_D, k=0.7)
    v = law.twist(s, Z)
    L = CAM.interaction_matrix(s, Z)
    r = L @ v + 0.7 * (s - S_D)
    np.testing.assert_allclose(L.T @ r, 0.0, atol=1e-8 * np.abs(L).max() ** 2)  # normal eqs
    xi = rng.normal(size=6)
    exact = IBVS(CAM, s + L @ xi / 0.7, k=0.7)  # a goal that the twist xi reaches from s
    np.testing.assert_allclose(exact.twist(s, Z), xi, rtol=1e-9, atol=1e-12)
    # batch of features and a batch of gains
    S = S_D + rng.normal(scale=20.0, size=(3, 8))
    VB = IBVS(CAM, S_D, k=[0.5, 1.0, 2.0]).twist(S, np.broadcast_to(Z, (3, 4)))
    for b, kb in enumerate([0.5, 1.0, 2.0]):
        np.testing.assert_allclose(VB[b], IBVS(CAM, S_D, k=kb).twist(S[b], Z), rtol=1e-12)


def test_depth_estimate_exact_for_a_fronto_parallel_target():
    """Ẑ = Z*σ(s*)/σ(s) is the true depth when the target plane is parallel to the image."""
    law = IBVS(CAM, S_D, depth="estimated", Z_d=Z_D)
    for Zc, roll, dx in [(1.7, 0.4, 0.05), (0.6, -1.0, -0.03), (2.5, 3.0, 0.2)]:
        T = look_at([dx, 0.0, Zc], [dx, 0.0, 0.0], up=[0.0, 1.0, 0.0], roll=roll)
        Pc = points_in_camera(T, SQUARE)
        s = CAM.project(Pc).reshape(-1)
        np.testing.assert_allclose(law.depth_estimate(s), Pc[:, 2], rtol=1e-12)
    const = IBVS(CAM, S_D, depth="constant", Z_d=Z_D, Z_const=2.0)
    np.testing.assert_array_equal(const.depth_estimate(S_D), np.full(4, 2.0))


# -- free-flying camera --------------------------------------------------------------------
def _start(dx=0.0, dy=0.0, dz=0.0, roll=0.0, tilt=0.0):
    T = look_at([dx, dy, Z_D + dz], [dx, dy, 0.0], up=[0.0, 1.0, 0.0], roll=roll)
    T[:3, :3] = T[:3, :3] @ rot_y(tilt)
    return T


STARTS = [
    dict(dx=0.1, dy=-0.05, dz=0.3, roll=0.5),
    dict(dx=-0.1, dy=0.08, dz=-0.1, roll=-0.6, tilt=0.08),
    dict(dz=0.8, roll=1.2),
    dict(dx=0.05, dy=0.05, dz=0.0, roll=-0.3, tilt=-0.15),
]


@pytest.mark.parametrize("start", STARTS)
def test_ibvs_converges_with_the_current_interaction_matrix(start):
    """L̂ = L(s, Z): ‖e‖ never increases (LL⁺ is an orthogonal projector) and → 0; the
    camera reaches the goal pose (four points fix it)."""
    law = IBVS(CAM, S_D, k=1.0)
    res = simulate_camera(law, SQUARE, _start(**start), 9.0, 0.02)
    en = res.error_norm()
    assert np.all(np.diff(en) <= 1e-9 * en[0])
    assert en[-1] < 1e-3 * en[0]
    np.testing.assert_allclose(res.pose[-1], T_GOAL, atol=1e-3)


def test_error_decays_at_rate_k_near_convergence():
    """Near the goal ė = −kLL⁺e = −ke: log‖e‖ has slope −k, e(t) = e(t₀)exp(−k(t−t₀))."""
    k = 0.8
    res = simulate_camera(IBVS(CAM, S_D, k=k), SQUARE, _start(dx=0.01, dz=0.02, roll=0.05),
                          6.0, 0.02)
    en = res.error_norm()
    slope = np.polyfit(res.t[100:], np.log(en[100:]), 1)[0]
    assert slope == pytest.approx(-k, rel=1e-3)
    i0 = 100
    expected = res.e[i0] * np.exp(-k * (res.t[i0:] - res.t[i0]))[:, None]
    np.testing.assert_allclose(res.e[i0:], expected, atol=1e-3 * np.abs(res.e[i0]).max())


@pytest.mark.parametrize("depth", ["constant", "estimated"])
def test_ibvs_converges_with_approximate_depths(depth):
    law = IBVS(CAM, S_D, k=1.0, depth=depth, Z_d=Z_D)
    res = simulate_camera(law, SQUARE, _start(**STARTS[0]), 9.0, 0.02)
    assert res.final_error() < 1e-3 * res.error_norm()[0]


class _ConstantTwist:
    """A stand-in law that commands a constant twist (to check the pose integration)."""

    def __init__(self, xi):
        self.xi, self.s_d, self.k, self.model = np.asarray(xi, float), S_D, 1.0, CAM

    def twist(self, s, Z=None):
        return self.xi


def test_free_flying_pose_integration_matches_the_exponential_map():
    """With a constant body twist ξ the pose is T(t) = T₀ exp(t[ξ]^) (scipy expm)."""
    xi = np.array([0.03, -0.02, 0.05, 0.2, -0.1, 0.6])
    T0 = _start(dx=0.02, roll=0.3)
    res = simulate_camera(_ConstantTwist(xi), SQUARE, T0, 1.0, 0.02,
                          camera=PinholeCamera(800.0, image_size=(1e4, 1e4)))
    for i in (10, 25, 50):
        np.testing.assert_allclose(res.pose[i], T0 @ scipy.linalg.expm(res.t[i] * _hat(xi)),
                                   atol=1e-9)
    np.testing.assert_allclose(res.s[30], CAM.project(points_in_camera(res.pose[30], SQUARE))
                               .reshape(-1))


# -- the hard case: a large rotation about the optical axis ---------------------------------
ROLL = np.deg2rad(160.0)


def test_hard_case_current_retreats_along_the_optical_axis_then_converges():
    res = simulate_camera(IBVS(CAM, S_D, k=1.0), SQUARE, _start(roll=ROLL), 10.0, 0.02)
    z = res.position[:, 2]
    assert z.max() - Z_D > 4.0 * Z_D  # measured 4.76 Z*: a large retreat
    np.testing.assert_allclose(res.position[:, :2], 0.0, atol=1e-9)  # along the axis only
    assert res.final_error() < 1e-3 * res.error_norm()[0]
    # at exactly 180° the command is a pure retreat (no rotation at all)
    s = CAM.project(points_in_camera(_start(roll=np.pi), SQUARE)).reshape(-1)
    v = IBVS(CAM, S_D).twist(s, np.full(4, Z_D))
    assert v[2] < 0 and np.abs(v[[0, 1, 3, 4, 5]]).max() < 1e-9 * abs(v[2])


def test_hard_case_desired_advances_and_loses_the_features():
    law = IBVS(CAM, S_D, k=1.0, interaction="desired", Z_d=Z_D)
    with pytest.raises(FeatureVisibilityError, match=r"feature \d left the image at t = ") as ex:
        simulate_camera(law, SQUARE, _start(roll=ROLL), 10.0, 0.02)
    err = ex.value
    assert err.reason == "image" and 0 < err.time < 1.0
    part = err.result
    assert part.position[-1, 2] < 0.6 * Z_D  # it moved towards the target
    assert np.all(np.diff(part.position[:, 2]) < 0)
    # the features spread out instead of turning: the error grows
    assert part.error_norm()[-1] > part.error_norm()[0]


def test_hard_case_mean_is_a_near_pure_rotation():
    law = IBVS(CAM, S_D, k=1.0, interaction="mean", Z_d=Z_D)
    res = simulate_camera(law, SQUARE, _start(roll=ROLL), 10.0, 0.02)
    assert res.final_error() < 1e-3 * res.error_norm()[0]
    assert np.abs(res.position - res.position[0]).max() < 1e-9
    w = res.twist
    assert np.abs(w[:, :5]).max() < 1e-9 * np.abs(w[:, 5]).max()
    # the roll angle decreases monotonically to 0 (the camera turns the short way)
    R = res.pose[:, :3, :3]
    rel = np.einsum("ji,tjk->tik", T_GOAL[:3, :3], R)
    angle = np.abs(np.arctan2(rel[:, 1, 0], rel[:, 0, 0]))
    assert angle[0] == pytest.approx(ROLL)
    assert np.all(np.diff(angle) <= 1e-12) and angle[-1] < 1e-3
    # at exactly 180° the error is orthogonal to the range of the mean matrix: no motion
    s = CAM.project(points_in_camera(_start(roll=np.pi), SQUARE)).reshape(-1)
    assert np.abs(law.twist(s, np.full(4, Z_D))).max() < 1e-9


def test_mean_beats_current_off_axis():
    """A less symmetric hard case (offset start, 150°): the mean's translation stays a small
    fraction of the current law's retreat."""
    start = _start(dx=0.03, dy=-0.02, roll=np.deg2rad(150.0))
    cur = simulate_camera(IBVS(CAM, S_D, k=1.0), SQUARE, start, 10.0, 0.02)
    mean = simulate_camera(IBVS(CAM, S_D, k=1.0, interaction="mean", Z_d=Z_D), SQUARE, start,
                           10.0, 0.02)
    for r in (cur, mean):
        assert r.final_error() < 1e-2 * r.error_norm()[0]
    travel = [np.linalg.norm(r.position - r.position[0], axis=1).max() for r in (cur, mean)]
    assert travel[1] < 0.1 * travel[0]


# -- visibility ---------------------------------------------------------------------------
def test_feature_leaving_the_image_stops_the_run():
    small = PinholeCamera(800.0, image_size=(200, 150))
    law = IBVS(small, S_D, k=1.0)
    with pytest.raises(FeatureVisibilityError, match=r"feature \d left the image at t = 0 s: "
                                                     r"pixel \(.*\) outside \[0, 200\] × \[0, 150\]"):
        simulate_camera(law, SQUARE, T_GOAL, 1.0)
    assert issubclass(FeatureVisibilityError, SimulationError)


def test_point_behind_the_camera_stops_the_run():
    law = IBVS(CAM, S_D)
    behind = look_at([0.0, 0.0, -1.0], [0.0, 0.0, -2.0], up=[0.0, 1.0, 0.0])
    with pytest.raises(FeatureVisibilityError, match=r"feature 0 has depth Z = -1 ≤ 0 at t = 0 s"):
        simulate_camera(law, SQUARE, behind, 1.0)


def test_depth_reaching_zero_mid_run_stops_the_run():
    """With L̂ = L* at 180° the camera rushes into the target plane (Ż = −kZ*(1 + Z*/Z)):
    with a huge image the depth check fires first."""
    huge = PinholeCamera(800.0, image_size=(1e9, 1e9))
    law = IBVS(huge, S_D, k=1.0, interaction="desired", Z_d=Z_D)
    with pytest.raises(FeatureVisibilityError, match=r"depth Z = .* ≤ 0 at t = ") as ex:
        simulate_camera(law, SQUARE, _start(roll=np.pi), 5.0, 0.01)
    assert ex.value.reason == "depth" and ex.value.time > 0.1
    # Ż = −kZ*(1 + Z*/Z) reaches Z = 0 at t = ∫₀^Z* Z dZ / (kZ*(Z + Z*)) = (1 − ln 2)/k
    assert ex.value.time == pytest.approx(1.0 - np.log(2.0), abs=0.02)


# -- eye-in-hand ---------------------------------------------------------------------------
def test_dh_kinematics_jacobian_by_finite_differences_and_against_closed_form():
    arm = DHKinematics(ur5())
    rng = np.random.default_rng(16)
    q = rng.normal(size=6)
    J = arm.geometric_jacobian(q)
    T = arm.pose(q)
    h = 1e-6
    for i in range(6):
        d = np.zeros(6)
        d[i] = h
        Tp, Tm = arm.pose(q + d), arm.pose(q - d)
        np.testing.assert_allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * h), J[:3, i], atol=1e-8)
        W = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T[:3, :3].T
        np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, i], atol=1e-8)
    qb = rng.normal(size=(3, 2, 6))
    np.testing.assert_allclose(arm.geometric_jacobian(qb)[1, 0], arm.geometric_jacobian(qb[1, 0]))
    two = DHKinematics(planar_2r())
    q2 = np.array([0.3, -0.7])
    np.testing.assert_allclose(two.pose(q2)[:2, 3],
                               [np.cos(0.3) + np.cos(-0.4), np.sin(0.3) + np.sin(-0.4)])


def test_dh_kinematics_keeps_the_last_frames_without_sharing_them():
    # pose and Jacobian at one q share the frames of the last q asked for: a caller that
    # writes into a returned pose changes neither the kept frames nor the next answer
    arm = DHKinematics(ur5())
    q = np.array([0.1, -0.7, 0.4, 1.2, -0.3, 0.5])
    T = arm.pose(q)
    T0 = T.copy()
    T[:] = 0.0
    np.testing.assert_array_equal(arm.pose(q), T0)
    J = arm.geometric_jacobian(q)
    np.testing.assert_array_equal(arm.geometric_jacobian(q.copy()), J)
    assert not np.array_equal(arm.pose(q + 0.1), T0)  # a new q: new frames
    np.testing.assert_array_equal(arm.pose(q), T0)
    q[0] += 0.2  # the caller's array changed in place: new frames too
    assert not np.array_equal(arm.pose(q), T0)
    arm.pose(np.zeros((1000, 6)))  # a batch is not kept (nor pickled with the arm)
    assert arm._last[1].shape == (7, 4, 4)
    back = pickle.loads(pickle.dumps(arm))
    assert back == arm and back._last == (None, None)
    np.testing.assert_array_equal(back.pose(q), arm.pose(q))
    J = arm.geometric_jacobian(np.zeros((3, 6)))
    assert J.shape == (3, 6, 6) and J.flags.c_contiguous
    with pytest.raises(ModelError, match="q: expected 6 joint values"):
        dh_chain(arm._rows, np.zeros(5))


def test_dh_kinematics_agrees_with_pinocchio():
    URDFRobot = pytest.importorskip("roboctrl.models.urdf").URDFRobot
    pin_arm, dh_arm = URDFRobot.builtin("ur5"), DHKinematics(ur5())
    q = np.random.default_rng(17).normal(size=(4, 6))
    np.testing.assert_allclose(dh_arm.pose(q), pin_arm.pose(q), atol=1e-12)
    np.testing.assert_allclose(dh_arm.geometric_jacobian(q), pin_arm.geometric_jacobian(q),
                               atol=1e-12)


def test_camera_jacobian_gives_the_camera_twist():
    """J_c q̇ equals the body twist T⁻¹Ṫ of the camera pose, by finite differences."""
    arm = DHKinematics(ur5())
    rng = np.random.default_rng(18)
    Tec = pose(rot_x(0.3) @ rot_z(-0.5), [0.02, -0.05, 0.1])
    q, dq = rng.normal(size=(2, 6))
    h = 1e-6
    Tc = arm.pose(q) @ Tec
    dT = (arm.pose(q + h * dq) @ Tec - arm.pose(q - h * dq) @ Tec) / (2 * h)
    X = np.linalg.inv(Tc) @ dT
    body = np.concatenate([X[:3, 3], [X[2, 1], X[0, 2], X[1, 0]]])
    np.testing.assert_allclose(camera_jacobian(arm, q, Tec) @ dq, body, atol=1e-8)
    with pytest.raises(ModelError, match=r"arm: the model .* does not provide pose\(q\)"):
        camera_jacobian(object(), q)


def _eye_in_hand_case(arm):
    q_goal = np.array([0.0, -1.9, 1.7, -1.4, -1.57, 0.0])
    Tec = pose(rot_z(0.2), [0.0, 0.03, 0.05])
    T_goal = arm.pose(q_goal) @ Tec
    target = square_target(T_goal[:3, 3] + 0.5 * T_goal[:3, 2], 0.15, T_goal[:3, :3])
    s_d = CAM.project(points_in_camera(T_goal, target)).reshape(-1)
    q0 = q_goal + np.array([0.05, -0.04, 0.05, 0.05, -0.05, 0.5])
    return q_goal, Tec, T_goal, target, s_d, q0


def test_eye_in_hand_converges_to_the_goal_view():
    arm = DHKinematics(ur5())
    q_goal, Tec, T_goal, target, s_d, q0 = _eye_in_hand_case(arm)
    law = IBVS(CAM, s_d, k=1.5)
    res = simulate_eye_in_hand(law, arm, q0, target, 6.0, 0.02, hand_eye=Tec)
    en = res.error_norm()
    assert en[-1] < 1e-3 * en[0] and np.all(np.diff(en) <= 1e-9 * en[0])
    np.testing.assert_allclose(res.pose[-1], T_GOAL_OF(arm, res.q[-1], Tec), atol=1e-12)
    np.testing.assert_allclose(res.pose[-1], T_goal, atol=1e-3)
    # the recorded twist is what the joints produce: J_c(q) q̇ = v_c
    for i in (0, 50, 200):
        np.testing.assert_allclose(camera_jacobian(arm, res.q[i], Tec) @ res.dq[i], res.twist[i],
                                   atol=1e-9)
    with pytest.raises(DimensionError, match=r"q0: expected shape \(6,\) for this arm"):
        simulate_eye_in_hand(law, arm, q0[:5], target, 1.0, hand_eye=Tec)


def T_GOAL_OF(arm, q, Tec):
    return arm.pose(q) @ Tec


def test_eye_in_hand_on_the_pinocchio_ur5_matches_dh():
    URDFRobot = pytest.importorskip("roboctrl.models.urdf").URDFRobot
    arm = URDFRobot.builtin("ur5")
    q_goal, Tec, T_goal, target, s_d, q0 = _eye_in_hand_case(arm)
    law = IBVS(CAM, s_d, k=1.5)
    a = simulate_eye_in_hand(law, arm, q0, target, 1.0, 0.05, hand_eye=Tec)
    b = simulate_eye_in_hand(law, DHKinematics(ur5()), q0, target, 1.0, 0.05, hand_eye=Tec)
    np.testing.assert_allclose(a.q, b.q, atol=1e-9)


# -- plots and tour ------------------------------------------------------------------------
def test_plots_and_tour_section():
    from matplotlib.figure import Figure

    from roboctrl.plot.vision import plot_camera_path, plot_image_features, plot_servo_signals
    from roboctrl.report.vision import tour_section

    res, figs = tour_section(T=2.0, dt=0.05)
    assert set(figs) == {"image", "signals", "path"}
    assert all(isinstance(f, Figure) for f in figs.values())
    assert res.q.shape == (41, 6) and res.final_error() < 0.3 * res.error_norm()[0]
    fig = plot_image_features(res)
    ax = fig.axes[0]
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # v grows downwards
    traj = [ln for ln in ax.get_lines() if ln.get_label().startswith("point")]
    assert len(traj) == 4
    np.testing.assert_allclose(traj[0].get_xydata(), res.pixels()[:, 0])
    fig2 = plot_servo_signals(res)
    assert len(fig2.axes) == 2 and len(fig2.axes[1].get_lines()) == 6
    fig3 = plot_camera_path(res)
    assert fig3.axes[0].name == "3d"


def test_depths_and_camera_mounts_are_validated():
    law = IBVS(CAM, S_D)
    with pytest.raises(DimensionError, match=r"Z: expected the depths of the 4 points, shape "
                                             r"\(\.\.\., 4\) or a scalar, got shape \(3,\)"):
        law.twist(1.1 * S_D, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(law.twist(1.1 * S_D, 1.0), law.twist(1.1 * S_D, np.ones(4)))
    arm = DHKinematics(ur5())
    q = np.zeros(6)
    skewed = np.eye(4)
    skewed[:3, :3] = 2.0 * np.eye(3)  # not a rotation: the twist mapping would be wrong
    with pytest.raises(ParameterError, match="hand_eye: expected a rigid transform"):
        camera_jacobian(arm, q, skewed)
    with pytest.raises(ParameterError, match="hand_eye: expected a rigid transform"):
        simulate_eye_in_hand(law, arm, q, SQUARE, 0.1, hand_eye=skewed)
    mirrored = T_GOAL.copy()
    mirrored[:3, 0] *= -1.0  # det R = −1
    with pytest.raises(ParameterError, match="pose0: expected a rigid transform"):
        simulate_camera(law, SQUARE, mirrored, 0.1)
