"""Issue 2 cross-check: the closed-form Planar2R against Pinocchio on a URDF of the same arm.

The URDF is written here by hand (not by roboctrl's generator), for a 2R with parameters
different from the defaults; Pinocchio evaluates it directly and through URDFRobot.
"""

from __future__ import annotations

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

from roboctrl.models import Planar2R, URDFRobot  # noqa: E402

L, MASS, DC, IZZ, G0, FV = (0.8, 0.6), (2.5, 1.3), (0.35, 0.25), (0.07, 0.03), 9.7, (0.2, 0.1)

LINK = """  <link name="{name}">
    <inertial>
      <origin xyz="{dc} 0 0" rpy="0 0 0"/>
      <mass value="{m}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>
    </inertial>
  </link>
"""
JOINT = """  <joint name="{name}" type="revolute">
    <parent link="{parent}"/>
    <child link="{child}"/>
    <origin xyz="{x} 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-10" upper="10" effort="100" velocity="100"/>
    <dynamics damping="{fv}"/>
  </joint>
"""


def _write_urdf(path):
    # out-of-plane inertias (ixx, iyy) must not change planar dynamics (chosen physical: the
    # triangle inequality ixx + iyy ≥ izz holds, as URDFRobot checks on load)
    text = '<?xml version="1.0"?>\n<robot name="two_link">\n  <link name="base"/>\n'
    text += JOINT.format(name="shoulder", parent="base", child="upper", x=0.0, fv=FV[0])
    text += LINK.format(name="upper", dc=DC[0], m=MASS[0], ixx=0.011, iyy=0.06, izz=IZZ[0])
    text += JOINT.format(name="elbow", parent="upper", child="fore", x=L[0], fv=FV[1])
    text += LINK.format(name="fore", dc=DC[1], m=MASS[1], ixx=0.004, iyy=0.03, izz=IZZ[1])
    text += ('  <joint name="tip_joint" type="fixed"><parent link="fore"/><child link="tip"/>'
             f'<origin xyz="{L[1]} 0 0" rpy="0 0 0"/></joint>\n  <link name="tip"/>\n</robot>\n')
    path.write_text(text)
    return path


@pytest.fixture
def pair(tmp_path):
    ref = Planar2R(l=L, m=MASS, dc=DC, I=IZZ, g0=G0, fv=FV)
    path = _write_urdf(tmp_path / "two_link.urdf")
    return ref, path


def _states(n=8):
    rng = np.random.default_rng(2024)
    return [(rng.uniform(-np.pi, np.pi, 2), rng.normal(scale=2.0, size=2), rng.normal(size=2),
             rng.normal(size=2)) for _ in range(n)]


def test_raw_pinocchio_gives_planar2r_M_c_g(pair):
    ref, path = pair
    model = pin.buildModelFromUrdf(str(path))
    model.gravity = pin.Motion(np.array([0.0, -G0, 0.0, 0.0, 0.0, 0.0]))
    data = model.createData()
    np.testing.assert_allclose(model.damping, FV)
    for q, dq, ddq, _ in _states():
        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        np.testing.assert_allclose(M, ref.inertia(q), atol=1e-12)
        g = pin.computeGeneralizedGravity(model, data, q)
        np.testing.assert_allclose(g, ref.gravity(q), atol=1e-12)
        c = pin.nonLinearEffects(model, data, q, dq) - g
        np.testing.assert_allclose(c, ref.coriolis(q, dq), atol=1e-12)
        tau = pin.rnea(model, data, q, dq, ddq) + np.asarray(FV) * dq
        np.testing.assert_allclose(tau, ref.inverse_dynamics(q, dq, ddq), atol=1e-12)
        np.testing.assert_allclose(pin.computeCoriolisMatrix(model, data, q, dq),
                                   ref.coriolis_matrix(q, dq), atol=1e-12)


def test_urdfrobot_gives_planar2r_protocol(pair):
    ref, path = pair
    robot = URDFRobot.from_file(path, end_effector="tip", gravity=(0.0, -G0, 0.0))
    assert robot.task_dims == (0, 1)
    np.testing.assert_allclose(robot.fv, FV)
    for q, dq, a, b in _states():
        for meth, args in [("inertia", (q,)), ("coriolis_matrix", (q, dq)), ("gravity", (q,)),
                           ("gravity_jacobian", (q,)), ("friction", (dq,)),
                           ("forward_kinematics", (q,)), ("jacobian", (q,)),
                           ("jacobian_dot", (q, dq)), ("potential_energy", (q,)),
                           ("kinetic_energy", (q, dq)), ("forward_dynamics", (q, dq, a))]:
            np.testing.assert_allclose(getattr(robot, meth)(*args), getattr(ref, meth)(*args),
                                       atol=1e-11, err_msg=meth)
        # the two regressors differ in parameters but give the same torque
        np.testing.assert_allclose(robot.regressor(q, dq, a, b) @ robot.parameters,
                                   ref.regressor(q, dq, a, b) @ ref.parameters, atol=1e-11)
