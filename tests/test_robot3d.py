"""3-D figures of an arm: the drawn chain is the model's kinematics, read back from the artists.

Independent routes: the end effector against ``forward_kinematics`` (Pinocchio's frame for a
URDF, closed form for the 2R), the joint frames of a symbolic DH chain against its generated
``pose``, a URDF visual placed by the closed-form kinematics of the 2R.
"""

import io

import numpy as np
import pytest
from PIL import Image

from roboctrl import simulate
from roboctrl.control import PDGravityCompensation
from roboctrl.errors import ModelError
from roboctrl.models import Planar2R
from roboctrl.models.frames import dh_frames, joint_frames
from roboctrl.plot.animation import arm_gif
from roboctrl.plot.robot3d import plot_robot_3d, plot_run_3d

pytest.importorskip("pinocchio")
from roboctrl.models.urdf import URDFRobot  # noqa: E402

Q_UR5 = np.array([0.3, -1.1, 1.4, -0.6, 0.9, 0.2])


def _line(ax, gid):
    (ln,) = [a for a in ax.lines if a.get_gid() == gid]
    return np.column_stack(ln.get_data_3d())


@pytest.fixture(scope="module")
def ur5():
    return URDFRobot.builtin("ur5")


def test_ur5_figure_puts_the_end_effector_where_forward_kinematics_says(ur5):
    fig = plot_robot_3d(ur5, Q_UR5)
    (ax,) = fig.axes
    links = _line(ax, "links")
    np.testing.assert_allclose(links[-1], ur5.forward_kinematics(Q_UR5), rtol=0, atol=1e-9)
    np.testing.assert_allclose(_line(ax, "end_effector")[0], ur5.forward_kinematics(Q_UR5),
                               rtol=0, atol=1e-9)
    # every joint on the axis of its Pinocchio joint frame; the frame axes drawn per frame
    F = ur5.joint_frames(Q_UR5)
    np.testing.assert_allclose(_line(ax, "joints"), F[:-1, :3, 3], atol=1e-12)
    z = _line(ax, "frame:3:z")
    assert np.allclose(np.cross(z[1] - z[0], F[3, :3, 2]), 0.0, atol=1e-12)
    # equal scaling, metres
    spans = [np.ptp(lim) for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
    assert np.allclose(spans, spans[0])
    assert (ax.get_xlabel(), ax.get_ylabel(), ax.get_zlabel()) == ("x [m]", "y [m]", "z [m]")


def test_planar_arm_is_drawn_in_its_plane_with_absolute_link_angles():
    arm = Planar2R()
    q = np.array([0.4, -1.3])
    F = joint_frames(arm, q)
    assert F.shape == (3, 4, 4)
    np.testing.assert_allclose(F[-1, :2, 3], arm.forward_kinematics(q), atol=1e-14)
    phi = np.cumsum(q)  # φ_i = q_1 + … + q_i
    np.testing.assert_allclose(F[1:, :2, 0], np.column_stack([np.cos(phi), np.sin(phi)]),
                               atol=1e-14)
    (ax,) = plot_robot_3d(arm, q).axes
    np.testing.assert_allclose(_line(ax, "links")[-1], [*arm.forward_kinematics(q), 0.0],
                               atol=1e-14)


def test_symbolic_dh_frames_end_at_the_generated_pose():
    from roboctrl.models.symbolic import planar

    sym = planar(3)
    values = {str(p): 1.0 for p in sym.parameters}
    gen = sym.numeric(**values)
    q = np.array([[0.2, -0.7, 1.1], [1.0, 0.3, -0.4]])
    F = dh_frames(sym, q, **values)
    assert F.shape == (2, 4, 4, 4)
    np.testing.assert_allclose(F[:, -1], gen.pose(q), atol=1e-12)
    np.testing.assert_allclose(joint_frames(gen, q), F, atol=1e-15)  # found by its key
    (ax,) = plot_robot_3d(sym, q[0], **values).axes
    np.testing.assert_allclose(_line(ax, "links")[-1, :2], gen.forward_kinematics(q[0]),
                               atol=1e-12)
    with pytest.raises(ModelError, match=r"values: give numbers for \['l1'\]"):
        dh_frames(sym, q)


def test_a_run_draws_its_end_effector_path(ur5):
    qd = np.array([0.5, -1.0, 1.2, -0.5, 0.8, 0.1])
    m = np.diag(ur5.inertia(qd))
    law = PDGravityCompensation(ur5, Kp=np.diag(100 * m), Kd=np.diag(20 * m), q_d=qd)
    res = simulate(ur5, law, 0.2, q0=np.zeros(6), dt=2e-3, backend="numpy")
    (ax,) = plot_run_3d(res).axes
    np.testing.assert_allclose(_line(ax, "path"), ur5.forward_kinematics(res.q), atol=1e-12)
    np.testing.assert_allclose(_line(ax, "links")[-1], ur5.forward_kinematics(res.q[-1]),
                               atol=1e-12)
    gif = Image.open(io.BytesIO(arm_gif(res, frames=3)))
    assert gif.size == (480, 480) and gif.n_frames == 3


def test_planar_gif_is_480_px_with_axes():
    arm = Planar2R()
    law = PDGravityCompensation(arm, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    res = simulate(arm, law, 0.1, q0=[0.0, 0.0], dt=2e-3, backend="numpy")
    gif = Image.open(io.BytesIO(arm_gif(res, frames=2)))
    assert gif.size[0] >= 480 and gif.size[1] >= 480


def test_a_model_without_link_frames_is_refused():
    with pytest.raises(ModelError, match=r"robot: expected a model with the frames of every link"):
        joint_frames(object(), [0.0])


URDF_VISUALS = """
    <visual><origin xyz="0.5 0 0" rpy="0 0 0"/><geometry><box size="1.0 0.1 0.1"/></geometry>
    </visual>"""


def test_urdf_visuals_are_drawn_where_the_links_are(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    from importlib.resources import files

    text = (files("roboctrl") / "data" / "urdf" / "2r.urdf").read_text()
    trimesh.creation.box(extents=[0.2, 0.2, 0.2]).export(tmp_path / "tool.stl")
    mesh = ('<visual><origin xyz="1.0 0 0" rpy="0 0 0"/><geometry>'
            '<mesh filename="tool.stl" scale="1 1 1"/></geometry></visual>')
    text = text.replace('<link name="link1">', '<link name="link1">' + URDF_VISUALS, 1)
    text = text.replace('<link name="link2">', '<link name="link2">' + mesh, 1)
    (tmp_path / "arm.urdf").write_text(text)
    robot = URDFRobot.from_file(tmp_path / "arm.urdf", gravity=[0.0, -9.81, 0.0])
    q = np.array([0.6, -0.9])
    (ax,) = plot_robot_3d(robot, q).axes
    meshes = {c.get_gid(): c for c in ax.collections if str(c.get_gid()).startswith("mesh:")}
    assert set(meshes) == {"mesh:link1", "mesh:link2"}
    # closed form of the 2R: link1 at the base rotated by q1, link2 at the elbow by q1 + q2
    c1, s1 = np.cos(q[0]), np.sin(q[0])
    centre1 = 0.5 * np.array([c1, s1, 0.0])
    centre2 = np.array([c1, s1, 0.0]) + np.array([np.cos(q.sum()), np.sin(q.sum()), 0.0])
    for gid, centre in (("mesh:link1", centre1), ("mesh:link2", centre2)):
        c = meshes[gid]  # the polygons' 3-D vertices (matplotlib keeps them as _faces)
        verts = np.asarray(c._faces).reshape(-1, 3) if hasattr(c, "_faces") else \
            np.asarray(c._vec[:3]).T
        # both shapes are centrally symmetric: the centre of their bounding box is theirs
        np.testing.assert_allclose(0.5 * (verts.min(0) + verts.max(0)), centre, atol=1e-9)


def test_the_default_title_lists_q_as_numbers():
    """Not numpy's array print ("[ 0.3 -1.   1.2]", its padding and trailing dots)."""
    from roboctrl.models import Planar2R
    from roboctrl.plot import plot_robot_3d

    fig = plot_robot_3d(Planar2R(), [0.3, -1.0])
    assert fig.axes[0].get_title() == "Planar2R at q = [0.3, -1]"
