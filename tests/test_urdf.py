"""URDF robots through Pinocchio (issue 7): the shipped 2R/3R/UR5 and the protocol.

Every check goes by an independent route: the closed-form Planar2R, a plain-numpy DH
chain, finite differences, the Christoffel symbols of a finite-difference ∂M/∂q, energy
conservation of the free robot.
"""

from __future__ import annotations

import pickle
import subprocess
import sys

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from roboctrl import simulate  # noqa: E402
from roboctrl.errors import DimensionError, ModelError, ParameterError  # noqa: E402
from roboctrl.models import Planar2R, URDFRobot, builtin_urdf  # noqa: E402
from roboctrl.models.robots import CATALOG, planar_2r, planar_3r, ur5  # noqa: E402
from roboctrl.models.urdf import BUILTIN_ROBOTS, urdf_from_robot_data  # noqa: E402

ROBOTS = {name: URDFRobot.builtin(name) for name in ("2r", "3r", "ur5")}


def _states(rng, n, k=4):
    return [(rng.uniform(-np.pi, np.pi, n), rng.normal(size=n), rng.normal(size=n),
             rng.normal(size=n)) for _ in range(k)]


# -- the shipped files -----------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(BUILTIN_ROBOTS))
def test_shipped_file_is_the_generator_output(name):
    """The committed file is exactly what the generator writes from the published table."""
    text = builtin_urdf(name).read_text(encoding="utf-8")
    assert text == urdf_from_robot_data(CATALOG[BUILTIN_ROBOTS[name]]())


def _dh_chain(data, q):
    """Plain-numpy standard DH product F_n(q) (independent of the URDF writer)."""
    T = np.eye(4)
    for row, qi in zip(data.dh, q):
        th = row.theta + (qi if row.joint_type == "R" else 0.0)
        d = row.d + (qi if row.joint_type == "P" else 0.0)
        ct, st, ca, sa = np.cos(th), np.sin(th), np.cos(row.alpha), np.sin(row.alpha)
        T = T @ np.array([[ct, -st * ca, st * sa, row.a * ct],
                          [st, ct * ca, -ct * sa, row.a * st],
                          [0.0, sa, ca, row.d if row.joint_type == "R" else d],
                          [0.0, 0.0, 0.0, 1.0]])
    return T


@pytest.mark.parametrize("name, data", [("3r", planar_3r()), ("ur5", ur5())])
def test_pose_is_the_dh_chain(rng, name, data):
    robot = ROBOTS[name]
    for q, *_ in _states(rng, robot.n):
        np.testing.assert_allclose(robot.pose(q), _dh_chain(data, q), atol=1e-12)


def test_ur5_centre_of_mass_and_mass_match_the_table(rng):
    """Whole-body CoM from the URDF = Σ m_i F_i com_i / Σ m_i from the DH table."""
    robot, data = ROBOTS["ur5"], ur5()
    m = robot.pinocchio_model
    d = m.createData()
    q = rng.uniform(-np.pi, np.pi, 6)
    com = pin.centerOfMass(m, d, q)
    acc, T = np.zeros(3), np.eye(4)
    for i in range(6):
        T = _dh_chain(type(data)(data.name, data.dh[: i + 1], data.links[: i + 1],
                                 data.gravity), q[: i + 1])
        acc += data.links[i].mass * (T[:3, :3] @ np.array(data.links[i].com) + T[:3, 3])
    masses = np.array([link.mass for link in data.links])
    np.testing.assert_allclose(com, acc / masses.sum(), atol=1e-12)
    np.testing.assert_allclose(robot.masses, masses)


def _odd_robot():
    """A 3-joint arm with DH offsets, a prismatic joint and full inertia tensors."""
    from roboctrl.models.robots import DHRow, Link, RobotData

    dh = (DHRow("R", 0.3, 0.4, 0.2, 0.7), DHRow("P", 0.1, -1.1, 0.5, 0.3),
          DHRow("R", 0.2, 2.0, 0.1, -0.4))
    inertia = lambda a, b, c: ((a, 0.01, -0.02), (0.01, b, 0.005), (-0.02, 0.005, c))
    links = (Link(1.5, (0.1, -0.05, 0.02), inertia(0.1, 0.12, 0.08)),
             Link(0.8, (-0.03, 0.04, 0.1), inertia(0.05, 0.07, 0.06)),
             Link(0.5, (0.02, 0.01, -0.05), inertia(0.04, 0.05, 0.05)))
    return RobotData("odd", dh, links, (0.0, 0.0, -9.81))


def test_generator_with_offsets_prismatic_joints_and_full_inertias(rng):
    """Pose from the DH chain; M = Σ m J_cᵀJ_c + J_ωᵀ R I Rᵀ J_ω by finite differences."""
    data = _odd_robot()
    robot = URDFRobot.from_xml(urdf_from_robot_data(data), gravity=data.gravity)
    assert robot.joint_types == ("R", "P", "R") and robot.task_dims == (0, 1, 2)
    h = 1e-6
    for q, *_ in _states(rng, 3, 3):
        np.testing.assert_allclose(robot.pose(q), _dh_chain(data, q), atol=1e-12)

        def frame(i, x):
            sub = type(data)(data.name, data.dh[: i + 1], data.links[: i + 1], data.gravity)
            return _dh_chain(sub, x[: i + 1])

        M = np.zeros((3, 3))
        U = 0.0
        for i, link in enumerate(data.links):
            com = lambda x, i=i, link=link: frame(i, x)[:3, :3] @ link.com + frame(i, x)[:3, 3]
            Jc = np.stack([(com(q + h * e) - com(q - h * e)) / (2 * h) for e in np.eye(3)], -1)
            R = frame(i, q)[:3, :3]
            Jw = []
            for e in np.eye(3):
                W = (frame(i, q + h * e)[:3, :3] - frame(i, q - h * e)[:3, :3]) / (2 * h) @ R.T
                Jw.append([W[2, 1], W[0, 2], W[1, 0]])
            Jw = np.array(Jw).T
            M += link.mass * Jc.T @ Jc + Jw.T @ R @ np.array(link.inertia) @ R.T @ Jw
            U += link.mass * 9.81 * com(q)[2]
        np.testing.assert_allclose(robot.inertia(q), M, atol=1e-8)
        np.testing.assert_allclose(robot.potential_energy(q), U, atol=1e-12)


# -- the 2R against the closed form --------------------------------------------------------------
def test_2r_equals_planar2r(rng):
    urdf, ref = ROBOTS["2r"], Planar2R()
    for q, dq, a, b in _states(rng, 2, 6):
        np.testing.assert_allclose(urdf.inertia(q), ref.inertia(q), atol=1e-12)
        np.testing.assert_allclose(urdf.coriolis_matrix(q, dq), ref.coriolis_matrix(q, dq),
                                   atol=1e-12)
        np.testing.assert_allclose(urdf.coriolis(q, dq), ref.coriolis(q, dq), atol=1e-12)
        np.testing.assert_allclose(urdf.gravity(q), ref.gravity(q), atol=1e-12)
        np.testing.assert_allclose(urdf.gravity_jacobian(q), ref.gravity_jacobian(q),
                                   atol=1e-12)
        np.testing.assert_allclose(urdf.potential_energy(q), ref.potential_energy(q),
                                   atol=1e-12)
        np.testing.assert_allclose(urdf.forward_kinematics(q), ref.forward_kinematics(q),
                                   atol=1e-12)
        np.testing.assert_allclose(urdf.jacobian(q), ref.jacobian(q), atol=1e-12)
        np.testing.assert_allclose(urdf.jacobian_dot(q, dq), ref.jacobian_dot(q, dq),
                                   atol=1e-12)
        np.testing.assert_allclose(urdf.forward_dynamics(q, dq, a), ref.forward_dynamics(q, dq, a),
                                   atol=1e-10)
        np.testing.assert_allclose(urdf.regressor(q, dq, a, b) @ urdf.parameters,
                                   ref.regressor(q, dq, a, b) @ ref.parameters, atol=1e-11)


def test_3r_equals_the_closed_form_planar_arm(rng):
    """The shipped 3R (uniform rods) against the closed-form planar nR (M = LᵀHL)."""
    from roboctrl.models.planar import PlanarArm

    urdf, ref = ROBOTS["3r"], PlanarArm(l=(1.0, 1.0, 1.0))
    for q, dq, *_ in _states(rng, 3, 4):
        for meth, args in [("inertia", (q,)), ("coriolis_matrix", (q, dq)), ("gravity", (q,)),
                           ("forward_kinematics", (q,)), ("jacobian", (q,)),
                           ("jacobian_dot", (q, dq))]:
            np.testing.assert_allclose(getattr(urdf, meth)(*args), getattr(ref, meth)(*args),
                                       atol=1e-11, err_msg=meth)


def test_ur5_equals_the_symbolic_model(rng):
    """The 6-joint arm: Pinocchio on the shipped URDF == SymPy derivation from the DH table."""
    symbolic = pytest.importorskip("roboctrl.models.symbolic")
    sym, urdf = symbolic.derive(ur5()).numeric(), ROBOTS["ur5"]
    for q, dq, a, b in _states(rng, 6, 3):
        for meth, args in [("inertia", (q,)), ("coriolis_matrix", (q, dq)), ("gravity", (q,)),
                           ("potential_energy", (q,)), ("forward_kinematics", (q,)),
                           ("jacobian", (q,)), ("jacobian_dot", (q, dq))]:
            np.testing.assert_allclose(getattr(urdf, meth)(*args), getattr(sym, meth)(*args),
                                       atol=1e-11, err_msg=meth)
        np.testing.assert_allclose(urdf.regressor(q, dq, a, b) @ urdf.parameters,
                                   sym.regressor(q, dq, a, b) @ sym.parameters, atol=1e-10)


# -- structure on every shipped robot ----------------------------------------------------------------
def _dM(robot, q, h=1e-6):
    """∂M/∂q_k by central differences, shape (n, n, n) with k last."""
    return np.stack([(robot.inertia(q + h * e) - robot.inertia(q - h * e)) / (2 * h)
                     for e in np.eye(robot.n)], axis=-1)


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_inertia_spd_and_symmetric(rng, name):
    robot = ROBOTS[name]
    for q, *_ in _states(rng, robot.n):
        M = robot.inertia(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_coriolis_is_the_christoffel_factorisation(rng, name):
    """S from Pinocchio = Christoffel symbols of a finite-difference ∂M/∂q; Ṁ − 2S skew."""
    robot = ROBOTS[name]
    for q, dq, w, _ in _states(rng, robot.n, 3):
        D = _dM(robot, q)  # D[i, j, k] = ∂M_ij/∂q_k
        S_chr = 0.5 * (np.einsum("ijk,k->ij", D, dq) + np.einsum("ikj,k->ij", D, dq)
                       - np.einsum("jki,k->ij", D, dq))
        S = robot.coriolis_matrix(q, dq)
        np.testing.assert_allclose(S, S_chr, atol=1e-7)
        Mdot = np.einsum("ijk,k->ij", D, dq)
        N = Mdot - 2 * S
        np.testing.assert_allclose(N, -N.T, atol=1e-7)
        np.testing.assert_allclose(S @ dq, robot.coriolis(q, dq), atol=1e-11)
        np.testing.assert_allclose(S @ w, robot.coriolis_matrix(q, w) @ dq, atol=1e-11)


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_gravity_and_its_jacobian_by_finite_differences(rng, name):
    robot, h = ROBOTS[name], 1e-6
    for q, *_ in _states(rng, robot.n, 3):
        E = np.eye(robot.n)
        dU = np.array([(robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e))
                       / (2 * h) for e in E])
        np.testing.assert_allclose(robot.gravity(q), dU, atol=1e-6)
        dg = np.stack([(robot.gravity(q + h * e) - robot.gravity(q - h * e)) / (2 * h)
                       for e in E], -1)
        np.testing.assert_allclose(robot.gravity_jacobian(q), dg, atol=1e-6)


@pytest.mark.parametrize("name", ["2r", "3r", "ur5"])
def test_kinematics_by_finite_differences(rng, name):
    robot, h = ROBOTS[name], 1e-6
    for q, dq, *_ in _states(rng, robot.n, 3):
        E = np.eye(robot.n)
        J = np.stack([(robot.forward_kinematics(q + h * e) - robot.forward_kinematics(q - h * e))
                      / (2 * h) for e in E], -1)
        np.testing.assert_allclose(robot.jacobian(q), J, atol=1e-8)
        Jdot = (robot.jacobian(q + h * dq) - robot.jacobian(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(robot.jacobian_dot(q, dq), Jdot, atol=1e-7)
        # angular rows: skew(ω) = Ṙ Rᵀ
        R = lambda x: robot.pose(x)[:3, :3]
        W = (R(q + h * dq) - R(q - h * dq)) / (2 * h) @ R(q).T
        omega = np.array([W[2, 1], W[0, 2], W[1, 0]])
        Jg = robot.geometric_jacobian(q)
        np.testing.assert_allclose(Jg[3:] @ dq, omega, atol=1e-8)
        Jg_dot = (robot.geometric_jacobian(q + h * dq) - robot.geometric_jacobian(q - h * dq)) \
            / (2 * h)
        np.testing.assert_allclose(robot.geometric_jacobian_dot(q, dq), Jg_dot, atol=1e-7)


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_regressor_identity(rng, name):
    robot = ROBOTS[name]
    assert robot.parameters.shape == (10 * robot.n,)
    for q, dq, dq_r, ddq_r in _states(rng, robot.n):
        lhs = robot.regressor(q, dq, dq_r, ddq_r) @ robot.parameters
        rhs = (robot.inertia(q) @ ddq_r + robot.coriolis_matrix(q, dq) @ dq_r
               + robot.gravity(q))
        np.testing.assert_allclose(lhs, rhs, atol=1e-10)


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_inverse_and_forward_dynamics_agree_with_the_parts(rng, name):
    robot = ROBOTS[name]
    for q, dq, ddq, _ in _states(rng, robot.n):
        tau = robot.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(
            tau, robot.inertia(q) @ ddq + robot.coriolis(q, dq) + robot.gravity(q), atol=1e-10)
        np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), ddq, atol=1e-9)


@pytest.mark.parametrize("name", ["2r", "ur5"])
def test_batch_equals_per_sample(rng, name):
    robot = ROBOTS[name]
    n = robot.n
    q, dq, a, b = (rng.normal(size=(2, 3, n)) for _ in range(4))
    cases = {
        "inertia": (q,), "coriolis_matrix": (q, dq), "coriolis": (q, dq), "gravity": (q,),
        "gravity_jacobian": (q,), "potential_energy": (q,), "kinetic_energy": (q, dq),
        "forward_kinematics": (q,), "jacobian": (q,), "jacobian_dot": (q, dq), "pose": (q,),
        "geometric_jacobian": (q,), "regressor": (q, dq, a, b),
        "inverse_dynamics": (q, dq, a), "forward_dynamics": (q, dq, a),
    }
    for meth, args in cases.items():
        batched = getattr(robot, meth)(*args)
        for i in range(2):
            for j in range(3):
                single = getattr(robot, meth)(*(x[i, j] for x in args))
                # forward dynamics of the light UR5 wrist is ill-conditioned (|ddq| ~ 1e4):
                # the C++ batch loop and the single call differ in the last digits
                np.testing.assert_allclose(batched[i, j], single, rtol=1e-11, atol=1e-11,
                                           err_msg=meth)
    # broadcasting a single state against a batch
    assert robot.regressor(q[0, 0], dq, a[0, 0], b[0, 0]).shape == (2, 3, n, 10 * n)


class _ZeroTorque:
    state_size = 0

    def __init__(self, n):
        self.n = n

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        return np.zeros(np.shape(q))

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_free_robot_conserves_energy(name):
    robot = ROBOTS[name]
    rng = np.random.default_rng(7)
    q0, dq0 = rng.uniform(-1, 1, robot.n), rng.uniform(-1, 1, robot.n)
    res = simulate(robot, _ZeroTorque(robot.n), 1.0, q0, dq0, dt=1e-3, backend="numpy")
    E = robot.total_energy(res.q, res.dq)
    moved = np.abs(res.q[-1] - q0).max()
    assert moved > 0.1  # the robot did swing
    assert np.abs(E - E[0]).max() < 1e-7 * max(1.0, abs(E[0]))


# -- friction, parameters, copies -------------------------------------------------------------------
def _damped_3r():
    data = planar_3r()
    links = tuple(type(link)(link.mass, link.com, link.inertia, damping=0.3 + 0.1 * i)
                  for i, link in enumerate(data.links))
    return type(data)(data.name, data.dh, links, data.gravity)


def test_damping_gives_friction_and_regressor_columns(rng):
    robot = URDFRobot.from_xml(urdf_from_robot_data(_damped_3r()), gravity=(0, -9.81, 0))
    np.testing.assert_allclose(robot.fv, [0.3, 0.4, 0.5])
    assert robot.regress_friction and robot.parameters.shape == (33,)
    q, dq, dq_r, ddq_r = _states(rng, 3, 1)[0]
    np.testing.assert_allclose(robot.friction(dq), np.array([0.3, 0.4, 0.5]) * dq)
    lhs = robot.regressor(q, dq, dq_r, ddq_r) @ robot.parameters
    rhs = (robot.inertia(q) @ ddq_r + robot.coriolis_matrix(q, dq) @ dq_r + robot.gravity(q)
           + robot.friction(dq_r))
    np.testing.assert_allclose(lhs, rhs, atol=1e-10)
    ddq = robot.forward_dynamics(q, dq, np.zeros(3))
    np.testing.assert_allclose(robot.inverse_dynamics(q, dq, ddq), 0.0, atol=1e-10)
    # the damping is in the 3R's friction, nowhere else: same M, S, g as the undamped robot
    plain = ROBOTS["3r"]
    np.testing.assert_allclose(robot.inertia(q), plain.inertia(q), atol=1e-14)


def test_rotor_armature_is_in_M_and_in_the_regressor(rng):
    """A Pinocchio model with rotor armature (as example-robot-data loads them)."""
    plain = ROBOTS["3r"]
    model = plain.pinocchio_model
    model.armature = np.array([0.5, 0.2, 0.1])
    robot = URDFRobot(model, source="armature test")
    assert robot.parameters.shape == (33,) and robot.parameter_names[-1] == "joint3.armature"
    q, dq, dq_r, ddq_r = _states(rng, 3, 1)[0]
    np.testing.assert_allclose(robot.inertia(q), plain.inertia(q) + np.diag([0.5, 0.2, 0.1]),
                               atol=1e-12)
    lhs = robot.regressor(q, dq, dq_r, ddq_r) @ robot.parameters
    rhs = robot.inertia(q) @ ddq_r + robot.coriolis_matrix(q, dq) @ dq_r + robot.gravity(q)
    np.testing.assert_allclose(lhs, rhs, atol=1e-10)
    tau = robot.inverse_dynamics(q, dq, ddq_r)
    np.testing.assert_allclose(tau, robot.inertia(q) @ ddq_r + robot.coriolis(q, dq)
                               + robot.gravity(q), atol=1e-10)
    np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), ddq_r, atol=1e-10)
    changed = robot.with_parameters(parameters=np.concatenate([plain.parameters, [1, 1, 1]]))
    np.testing.assert_allclose(changed.inertia(q), plain.inertia(q) + np.eye(3), atol=1e-12)


def test_with_parameters(rng):
    robot = ROBOTS["ur5"]
    q, dq, a, b = _states(rng, 6, 1)[0]
    heavy = robot.with_parameters(scale=1.5)
    np.testing.assert_allclose(heavy.inertia(q), 1.5 * robot.inertia(q), atol=1e-12)
    np.testing.assert_allclose(heavy.gravity(q), 1.5 * robot.gravity(q), atol=1e-12)
    # the same copy through the parameter vector
    same = robot.with_parameters(parameters=1.5 * robot.parameters)
    np.testing.assert_allclose(same.parameters, heavy.parameters, atol=1e-14)
    np.testing.assert_allclose(same.coriolis_matrix(q, dq), 1.5 * robot.coriolis_matrix(q, dq),
                               atol=1e-12)
    np.testing.assert_allclose(same.regressor(q, dq, a, b) @ same.parameters,
                               same.inertia(q) @ b + same.coriolis_matrix(q, dq) @ a
                               + same.gravity(q), atol=1e-10)
    masses = robot.masses * np.linspace(0.8, 1.2, 6)
    m2 = robot.with_parameters(masses=masses)
    np.testing.assert_allclose(m2.masses, masses)
    # gravity torque is linear in each body's m·c, so scaling masses alone scales per body
    np.testing.assert_allclose(m2.regressor(q, 0 * q, 0 * q, 0 * q) @ robot.parameters,
                               robot.gravity(q), atol=1e-12)  # regressor does not depend on a
    assert not np.allclose(m2.gravity(q), robot.gravity(q))
    damped = robot.with_parameters(fv=np.full(6, 0.2))
    assert damped.regress_friction and damped.parameters.shape == (66,)
    np.testing.assert_allclose(damped.friction(dq), 0.2 * dq)
    flipped = ROBOTS["2r"].with_parameters(gravity=(0, 9.81, 0))
    np.testing.assert_allclose(flipped.gravity([0.3, 0.2]), -ROBOTS["2r"].gravity([0.3, 0.2]))
    # the original is untouched
    np.testing.assert_allclose(robot.inertia(q), ROBOTS["ur5"].inertia(q))


def test_with_parameters_rejects_bad_input():
    robot = ROBOTS["3r"]
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass'\]"):
        robot.with_parameters(mass=1.0)
    with pytest.raises(DimensionError, match=r"parameters: expected shape \(30,\) \(inertial "):
        robot.with_parameters(parameters=np.ones(7))
    bad = robot.parameters.copy()
    bad[0] = -1.0
    with pytest.raises(ParameterError, match="body 'joint1' needs a positive mass"):
        robot.with_parameters(parameters=bad)
    bad = robot.parameters.copy()
    bad[4:10] = 0.0  # zero inertia about the origin with an offset CoM: not physical
    with pytest.raises(ParameterError, match="not positive semi-definite"):
        robot.with_parameters(parameters=bad)
    with pytest.raises(ParameterError, match="scale: expected positive values"):
        robot.with_parameters(scale=-1.0)


def test_immutable_picklable_and_repr():
    robot = ROBOTS["ur5"]
    with pytest.raises(AttributeError, match="immutable"):
        robot.n = 3
    copy = pickle.loads(pickle.dumps(robot))
    q = np.linspace(-1, 1, 6)
    np.testing.assert_array_equal(copy.inertia(q), robot.inertia(q))
    assert copy.end_effector == "ee" and copy.task_dims == (0, 1, 2)
    assert "ur5" in repr(robot)


def test_task_dims_rule_and_option():
    assert ROBOTS["2r"].task_dims == (0, 1) and ROBOTS["3r"].task_dims == (0, 1)
    assert ROBOTS["ur5"].task_dims == (0, 1, 2)
    xz = URDFRobot.builtin("ur5", task_dims=(0, 2))
    q = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(xz.forward_kinematics(q), ROBOTS["ur5"].pose(q)[[0, 2], 3])
    assert xz.jacobian(q).shape == (2, 6)
    with pytest.raises(ParameterError, match="task_dims: expected distinct indices"):
        URDFRobot.builtin("ur5", task_dims=(0, 3))
    wrist = URDFRobot.builtin("ur5", end_effector="link4")
    assert not np.allclose(wrist.forward_kinematics(q), ROBOTS["ur5"].forward_kinematics(q))


def test_default_frame_protocol_and_example_robot_data(monkeypatch):
    import types

    from roboctrl.models import RobotModel

    text = urdf_from_robot_data(planar_2r()).replace('"ee"', '"tool_tip"')
    robot = URDFRobot.from_xml(text, gravity=(0, -9.81, 0))
    assert robot.end_effector == "tool_tip"  # no "ee": the last frame
    assert isinstance(robot, RobotModel)
    # example-robot-data (not a dependency): a stand-in module with its load() API
    stub = types.ModuleType("example_robot_data")
    stub.load = lambda name: types.SimpleNamespace(model=ROBOTS["ur5"].pinocchio_model)
    monkeypatch.setitem(sys.modules, "example_robot_data", stub)
    erd = URDFRobot.builtin("ur5_like")
    assert erd.source == "example-robot-data:ur5_like"
    q = np.linspace(-1, 1, 6)
    np.testing.assert_allclose(erd.inertia(q), ROBOTS["ur5"].inertia(q))

    def fail(name):
        raise ValueError(f"{name} not found")

    stub.load = fail
    with pytest.raises(ModelError, match="neither a shipped robot .* nor loadable from "
                                         "example-robot-data"):
        URDFRobot.builtin("nonesuch")


# -- errors -----------------------------------------------------------------------------------------
def test_missing_file(tmp_path):
    path = tmp_path / "nope.urdf"
    with pytest.raises(FileNotFoundError, match=r"nope\.urdf: no such URDF file"):
        URDFRobot.from_file(path)


def test_malformed_xml(tmp_path):
    path = tmp_path / "broken.urdf"
    path.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(ModelError, match=r"broken\.urdf: malformed URDF, not well-formed XML"):
        URDFRobot.from_file(path)
    path.write_text("<sdf version='1.6'/>")
    with pytest.raises(ModelError, match=r"broken\.urdf: .*root element is <sdf>"):
        URDFRobot.from_file(path)


def test_invalid_urdf(tmp_path):
    path = tmp_path / "nolimits.urdf"
    path.write_text("<robot name='x'><link name='a'/><link name='b'/>"
                    "<joint name='j' type='revolute'><parent link='a'/><child link='b'/>"
                    "</joint></robot>")
    with pytest.raises(ModelError, match=r"nolimits\.urdf: malformed URDF, Pinocchio could not "
                                         r"build a model.*does not specify limits"):
        URDFRobot.from_file(path)


def test_missing_frame():
    with pytest.raises(ModelError, match=r"ur5\.urdf: end_effector: no frame named 'tool0'; "
                                         r"the frames are \[.*'ee'\]"):
        URDFRobot.from_file(builtin_urdf("ur5"), end_effector="tool0")


def test_continuous_joint_is_rejected(tmp_path):
    text = urdf_from_robot_data(planar_2r()).replace(
        '<joint name="joint2" type="revolute">', '<joint name="joint2" type="continuous">')
    path = tmp_path / "cont.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=r"cont\.urdf: joint 'joint2' .*nq=2, nv=1.*continuous"):
        URDFRobot.from_file(path)


def test_bad_arguments():
    with pytest.raises(DimensionError, match=r"gravity: expected shape \(3,\), got shape \(2,\)"):
        URDFRobot.builtin("2r", gravity=(0.0, -9.81))
    with pytest.raises(DimensionError, match=r"q: expected shape \(\.\.\., 6\), got shape \(3,\)"):
        ROBOTS["ur5"].inertia(np.zeros(3))
    with pytest.raises(ModelError, match=r"expected one of the shipped robots \['2r', '3r', "):
        builtin_urdf("panda")


def test_import_roboctrl_does_not_load_pinocchio():
    code = ("import sys, roboctrl, roboctrl.models, roboctrl.control; "
            "assert 'pinocchio' not in sys.modules, 'pinocchio loaded'")
    subprocess.run([sys.executable, "-c", code], check=True)


# -- the tracking laws on the 6-joint arm -------------------------------------------------------------
def _ur5_tracking_setup():
    from roboctrl.trajectory.joint import Sinusoid

    robot = ROBOTS["ur5"]
    ref = Sinusoid(offset=[0.0, -1.2, 1.0, -0.5, 0.8, 0.0], amplitude=0.4,
                   omega=[1.0, 1.3, 0.7, 1.1, 0.9, 1.5])
    q_d0, dq_d0, _ = ref.evaluate(0.0)
    e0 = np.array([0.1, -0.1, 0.15, 0.05, -0.1, 0.1])
    # torque gains scaled by the joint inertias (the wrist is ~10⁴ times lighter than the arm)
    D = np.diag(robot.inertia(q_d0))
    return robot, ref, q_d0 - e0, dq_d0, e0, D


def test_feedback_linearization_on_ur5_imposes_the_linear_error_dynamics():
    from roboctrl.control import FeedbackLinearization

    robot, ref, q0, dq0, e0, _ = _ur5_tracking_setup()
    law = FeedbackLinearization(robot, Kp=100.0, Kd=20.0, reference=ref)
    res = simulate(robot, law, 1.5, q0, dq0, dt=2e-3, backend="numpy")
    e = ref.evaluate(res.t)[0] - res.q
    # ë + 20 ė + 100 e = 0, ė(0) = 0: e(t) = e0 (1 + 10 t) exp(-10 t) (double pole at -10)
    t = res.t[:, None]
    np.testing.assert_allclose(e, e0 * (1 + 10 * t) * np.exp(-10 * t), atol=1e-7)


def test_paden_panja_on_ur5_converges_with_decreasing_lyapunov():
    from roboctrl.control import PadenPanja

    robot, ref, q0, dq0, e0, D = _ur5_tracking_setup()
    Kp, Kd = 100.0 * D, 20.0 * D
    res = simulate(robot, PadenPanja(robot, Kp=Kp, Kd=Kd, reference=ref), 3.0, q0, dq0,
                   dt=2e-3, backend="numpy")
    q_d, dq_d, _ = ref.evaluate(res.t)
    e, de = q_d - res.q, dq_d - res.dq
    V = 0.5 * np.einsum("ti,tij,tj->t", de, robot.inertia(res.q), de) \
        + 0.5 * np.einsum("ti,i,ti->t", e, Kp, e)
    assert np.diff(V).max() < 1e-9 * V[0]
    assert np.abs(e[-1]).max() < 1e-6


def test_slotine_li_on_ur5_converges_from_a_wrong_estimate():
    from roboctrl.control import SlotineLi

    robot, ref, q0, dq0, e0, D = _ur5_tracking_setup()
    law = SlotineLi(robot, Kp=100.0 * D, Kd=20.0 * D, Gamma=0.5, reference=ref,
                    a_hat0=0.6 * robot.parameters)
    res = simulate(robot, law, 3.0, q0, dq0, dt=2e-3, backend="numpy")
    V = law.lyapunov(res, robot)
    assert np.diff(V).max() < 1e-6 * V[0]  # V̇ = -sᵀ K_D s ≤ 0 (up to RK4 error)
    e = ref.evaluate(res.t)[0] - res.q
    assert np.abs(e[-1]).max() < 0.1 * np.abs(e0).max()
    assert np.sqrt(np.mean(e[-500:] ** 2)) < 0.01
