"""URDF robots: inertial data checked on load, and one-joint arms.

A URDF's ``<inertial>`` block must describe a rigid body (mass finite and positive, inertia
symmetric, positive semi-definite, triangle inequality on the principal moments); the error
names the file, the link and the value. A one-joint arm (a pendulum) works through the
whole protocol: its M and g against Pinocchio called directly and against the closed form
:math:`M = I_c + m d^2`, :math:`g = m g_0 d \\cos q`, and PD / feedback linearisation runs.
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from roboctrl import simulate  # noqa: E402
from roboctrl.control import PD, FeedbackLinearization  # noqa: E402
from roboctrl.errors import ModelError, ParameterError  # noqa: E402
from roboctrl.models import URDFRobot  # noqa: E402
from roboctrl.models.inertial import check_rigid_body  # noqa: E402

M1, D1, IC = 1.5, 0.4, 0.02  # the pendulum: mass, joint–CoM distance, inertia about the CoM


def pendulum_urdf(mass="1.5", inertia=(IC, 0.0, 0.0, IC, 0.0, IC), rpy="0 0 0",
                  joint="revolute", axis="0 0 1"):
    """One link on one joint (axis z), CoM at x = D1, a tool frame "ee" at x = 2 D1."""
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return f"""<?xml version="1.0"?>
<robot name="pendulum">
  <link name="base"/>
  <joint name="j1" type="{joint}">
    <parent link="base"/><child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="{axis}"/>
    <limit lower="-10" upper="10" effort="100" velocity="10"/>
  </joint>
  <link name="arm">
    <inertial>
      <origin xyz="{D1} 0 0" rpy="{rpy}"/>
      <mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>
    </inertial>
  </link>
  <joint name="tool" type="fixed">
    <parent link="arm"/><child link="ee"/><origin xyz="{2 * D1} 0 0"/>
  </joint>
  <link name="ee"/>
</robot>"""


GRAVITY = (0.0, -9.81, 0.0)


# -- the checker ----------------------------------------------------------------------------
@pytest.mark.parametrize("mass, inertia, match", [
    (float("nan"), np.eye(3), r"body needs a positive mass \(finite, > 0\), got nan"),
    (-1.0, np.eye(3), r"body needs a positive mass .*got -1\.0"),
    (0.0, np.eye(3), r"needs a positive mass .*got 0\.0"),
    (1.0, [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "inertia matrix that is not symmetric"),
    (1.0, np.diag([1.0, -0.5, 1.0]), "not positive semi-definite"),
    (1.0, np.diag([0.1, 0.1, 0.3]), r"violate the triangle inequality \(0\.3 > 0\.1 \+ 0\.1"),
    (1.0, np.full((3, 3), np.inf), "expected a finite 3×3 inertia matrix"),
])
def test_checker_rejects(mass, inertia, match):
    with pytest.raises(ParameterError, match=match):
        check_rigid_body("body", mass, inertia)


def test_checker_accepts_physical_bodies_in_any_orientation(rng):
    # a box (a, b, c): the triangle inequality holds; rotated, every test still passes
    a, b, c = 0.3, 0.2, 0.05
    m = 2.0
    I = m / 12 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    check_rigid_body("box", m, Q @ I @ Q.T)
    check_rigid_body("rod", m, np.diag([0.1, 0.1, 0.0]))  # the limit: equality
    check_rigid_body("point", m, np.zeros((3, 3)))
    # within the relative tolerance of the largest moment
    check_rigid_body("rod", m, np.diag([0.1, 0.1, -1e-12]))
    check_rigid_body("rod", m, np.diag([0.05, 0.05, 0.1 + 1e-12]))


# -- on load ------------------------------------------------------------------------------------
@pytest.mark.parametrize("mass, inertia, match", [
    ("nan", None, r"link 'arm' needs a positive mass \(finite, > 0\), got nan"),
    ("-1", None, r"link 'arm' needs a positive mass .*got -1\.0"),
    ("0", None, r"link 'arm' needs a positive mass .*got 0\.0"),
    ("heavy", None, r"link 'arm': <mass value='heavy'> is not a number"),
    ("1", (0.1, 0.0, 0.0, -0.1, 0.0, 0.1), "link 'arm' has a rotational inertia .*not positive "
                                           "semi-definite"),
    ("1", (0.1, 0.0, 0.0, 0.1, 0.0, 0.3), "link 'arm' has principal moments of inertia .*"
                                          "triangle inequality"),
    ("1", (0.1, 0.2, 0.0, 0.1, 0.0, 0.1), "link 'arm' has a rotational inertia .*not positive "
                                          "semi-definite"),
    ("1", ("nan", 0, 0, 0.1, 0, 0.1), "link 'arm': expected a finite 3×3 inertia matrix"),
])
def test_bad_inertial_data_is_refused_on_load(tmp_path, mass, inertia, match):
    text = pendulum_urdf(mass=mass, **({} if inertia is None else {"inertia": inertia}))
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=match) as info:
        URDFRobot.from_file(path, gravity=GRAVITY)
    message = str(info.value)
    assert message.startswith(f"{path}: link 'arm'")
    assert "\n" not in message and len(message) <= 300
    with pytest.raises(ModelError, match=match):
        URDFRobot.from_xml(text, gravity=GRAVITY)


def test_a_rotated_inertial_frame_and_a_massless_link_are_accepted():
    # principal moments (0.05, 0.05, 0.09) in a tilted <inertial> frame: physical
    robot = URDFRobot.from_xml(pendulum_urdf(inertia=(0.05, 0, 0, 0.05, 0, 0.09),
                                             rpy="0.3 -0.7 1.1"), gravity=GRAVITY)
    assert robot.n == 1
    # a link without <inertial> is massless; the moving body keeps its mass elsewhere
    text = pendulum_urdf().replace('<link name="base"/>', '<link name="base"/>'
                                   '<link name="spare"/><joint name="fix" type="fixed">'
                                   '<parent link="base"/><child link="spare"/></joint>')
    assert URDFRobot.from_xml(text, gravity=GRAVITY).n == 1


def test_a_pinocchio_model_with_a_negative_mass_is_refused():
    model = URDFRobot.from_xml(pendulum_urdf(), gravity=GRAVITY).pinocchio_model
    model.inertias[1] = pin.Inertia(-1.0, np.zeros(3), np.eye(3))
    with pytest.raises(ModelError, match=r"bodies: body 'j1' needs a positive mass .*-1\.0"):
        URDFRobot(model, source="bodies")


def test_with_parameters_uses_the_same_checks():
    robot = URDFRobot.from_xml(pendulum_urdf(), gravity=GRAVITY)
    a = robot.parameters.copy()
    a[0] = np.nan
    with pytest.raises(Exception, match="expected finite values"):
        robot.with_parameters(parameters=a)
    a = robot.parameters.copy()
    a[9] += 10.0  # Izz about the origin far beyond Ixx + Iyy
    with pytest.raises(ParameterError, match=r"parameters: body 'j1' has principal moments .*"
                                             r"triangle inequality"):
        robot.with_parameters(parameters=a)


# -- a one-joint arm --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pendulum():
    return URDFRobot.from_xml(pendulum_urdf(), gravity=GRAVITY)


def test_one_joint_arm_matches_pinocchio_and_the_closed_form(pendulum, rng):
    robot = pendulum
    model = robot.pinocchio_model
    data = model.createData()
    assert robot.n == 1 and robot.task_dims == (0, 1)
    for q in rng.uniform(-np.pi, np.pi, (5, 1)):
        M = robot.inertia(q)
        np.testing.assert_allclose(M, pin.crba(model, data, q), atol=1e-14)
        np.testing.assert_allclose(M, [[IC + M1 * D1 ** 2]], atol=1e-14)
        g = robot.gravity(q)
        np.testing.assert_allclose(g, pin.computeGeneralizedGravity(model, data, q), atol=1e-14)
        np.testing.assert_allclose(g, [M1 * 9.81 * D1 * np.cos(q[0])], atol=1e-13)
        np.testing.assert_allclose(robot.forward_kinematics(q),
                                   2 * D1 * np.array([np.cos(q[0]), np.sin(q[0])]), atol=1e-14)
        np.testing.assert_allclose(robot.jacobian(q),
                                   2 * D1 * np.array([[-np.sin(q[0])], [np.cos(q[0])]]),
                                   atol=1e-14)
        np.testing.assert_allclose(robot.coriolis_matrix(q, [0.7]), [[0.0]], atol=1e-14)
    # every method, single and batched, has the protocol's shapes
    q = rng.normal(size=(4, 1))
    assert robot.inertia(q).shape == (4, 1, 1) and robot.gravity(q).shape == (4, 1)
    assert robot.jacobian(q).shape == (4, 2, 1) and robot.geometric_jacobian(q).shape == (4, 6, 1)
    assert robot.jacobian_dot(q, q).shape == (4, 2, 1)
    assert robot.regressor(q, q, q, q).shape == (4, 1, 10)
    np.testing.assert_allclose(robot.regressor(q, q, q, q) @ robot.parameters,
                               robot.inverse_dynamics(q, q, q), atol=1e-12)


def test_one_joint_arm_under_pd_settles_at_the_gravity_equilibrium(pendulum):
    law = PD(Kp=40.0, Kd=6.0, q_d=[0.5])
    res = simulate(pendulum, law, 8.0, [0.0], dt=1e-3)
    q = res.q[-1, 0]
    # K_P (q_d - q) = g(q) at rest
    assert abs(40.0 * (0.5 - q) - M1 * 9.81 * D1 * np.cos(q)) < 1e-6
    assert abs(res.dq[-1, 0]) < 1e-6


def test_one_joint_arm_under_feedback_linearisation_has_the_linear_error(pendulum):
    law = FeedbackLinearization(pendulum, Kp=100.0, Kd=20.0, reference=[0.5])
    res = simulate(pendulum, law, 1.0, [0.3], dt=1e-3)
    t, e0 = res.t, 0.2
    # ë + 20 ė + 100 e = 0, e(0) = 0.2, ė(0) = 0: e = e0 (1 + 10 t) exp(-10 t)
    np.testing.assert_allclose(0.5 - res.q[:, 0], e0 * (1 + 10 * t) * np.exp(-10 * t),
                               atol=1e-8)
