"""The HTML animation of a run: one offline file, opened in headless Chromium.

The page must load with no console error and no request but its own file; its last frame
puts the end effector (read from the three.js scene after seeking to the end, and from the
page's JSON block) where the model's forward kinematics puts it at the run's last sample;
an interaction run shows the contact force as an arrow along F_c.
"""

import json
import pathlib
import shutil

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.cli.main import main
from roboctrl.control import PDGravityCompensation
from roboctrl.errors import ParameterError
from roboctrl.models import Planar2R
from roboctrl.simulation.viewer import animation_html

pytest.importorskip("meshcat")
pytest.importorskip("pinocchio")
from roboctrl.models.urdf import URDFRobot  # noqa: E402

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"

SEEK = """(time) => {
    const a = viewer.animator;
    a.pause();
    a.seek(time === null ? a.duration : time);
    const node = (name) => viewer.scene_tree.find(["meshcat", "roboctrl", name]).object;
    const f = node("force");
    let force = null;
    if (f.children.length) {  // the arrow's +y axis turned by its quaternion: q e_y q*
        const {x, y, z, w} = f.quaternion;
        force = {scale: f.scale.toArray(),
                 up: [2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)]};
    }
    return {duration: a.duration, ee: node("ee").position.toArray(), force: force,
            run: JSON.parse(document.getElementById("roboctrl-run").textContent),
            controls: document.body.innerText};
}"""


@pytest.fixture(scope="module")
def ur5_run():
    robot = URDFRobot.builtin("ur5")
    qd = np.array([0.5, -1.0, 1.2, -0.5, 0.8, 0.1])
    m = np.diag(robot.inertia(qd))
    law = PDGravityCompensation(robot, Kp=np.diag(100 * m), Kd=np.diag(20 * m), q_d=qd)
    return simulate(robot, law, 0.6, q0=np.zeros(6), dt=2e-3, backend="numpy")


def _open(browser_page, path, times=(None,)):
    requests = []
    browser_page.page.on("request", lambda r: requests.append(r.url))
    browser_page.goto(path)
    browser_page.page.wait_for_function("window.viewer && viewer.animator.duration > 0")
    out = [browser_page.page.evaluate(SEEK, t) for t in times]
    browser_page.assert_clean()
    assert requests == [path.resolve().as_uri()]  # nothing but the file itself
    return out if len(times) > 1 else out[0]


def test_ur5_animation_ends_where_the_run_ends(ur5_run, browser_page, tmp_path):
    path = ur5_run.animate(tmp_path / "run.html")
    page = _open(browser_page, path)
    final = ur5_run.robot.forward_kinematics(ur5_run.q[-1])
    np.testing.assert_allclose(page["ee"], final, rtol=0, atol=1e-6)  # float32 in three.js
    np.testing.assert_allclose(page["run"]["final_ee"], final, rtol=0, atol=1e-12)
    np.testing.assert_allclose(page["run"]["ee"][-1], final, rtol=0, atol=1e-12)
    assert page["duration"] == pytest.approx(ur5_run.t[-1])
    assert page["run"]["t"][-1] == ur5_run.t[-1]
    for control in ("play", "pause", "time"):  # meshcat's animation panel
        assert control in page["controls"]
    assert page["force"] is None


def test_contact_force_is_an_arrow_along_the_force(browser_page, tmp_path):
    shutil.copy(EXAMPLES / "impedance_wall.toml", tmp_path / "wall.toml")
    assert main(["simulate", str(tmp_path / "wall.toml"), "--animate"]) == 0
    data = json.loads((tmp_path / "wall.html").read_text().split(
        'id="roboctrl-run">', 1)[1].split("</script>", 1)[0])
    F = np.array(data["contact_force"])
    lengths = np.linalg.norm(F, axis=-1)
    k = int(np.argmax(lengths > 0.5 * lengths[-1]))  # a frame in contact with a smaller force
    assert 0 < k < len(F) - 1 and lengths[-1] > 1.0  # the arm presses on the wall at the end
    mid, end = _open(browser_page, tmp_path / "wall.html", times=(data["t"][k], None))
    u = F[-1] / lengths[-1]
    np.testing.assert_allclose(end["force"]["up"], u, atol=1e-5)
    np.testing.assert_allclose(mid["force"]["up"], F[k] / lengths[k], atol=1e-5)
    # the arrow's length is proportional to |F_c|
    assert mid["force"]["scale"][1] / lengths[k] == pytest.approx(
        end["force"]["scale"][1] / lengths[-1], rel=1e-5)
    np.testing.assert_allclose(end["ee"], data["final_ee"], atol=1e-6)


def test_the_file_is_self_contained(ur5_run):
    text = animation_html(ur5_run, frames=5)
    assert "<script src" not in text and "<link" not in text
    assert "MeshCat.Viewer" in text and 'id="roboctrl-run"' in text
    data = json.loads(text.split('id="roboctrl-run">', 1)[1].split("</script>", 1)[0])
    assert len(data["t"]) == 5 and data["t"][0] == ur5_run.t[0]


def test_unwritable_paths_are_refused(tmp_path, capsys):
    """A folder, or a file as a folder, is refused with the argument named (the API: path;
    simulate --animate: the flag, before the run)."""
    robot = Planar2R()
    run = simulate(robot, PDGravityCompensation(robot, 30.0, 10.0, [0.5, 0.0]), 0.05,
                   [0.0, 0.0], backend="numpy")
    (tmp_path / "afile").write_text("")
    with pytest.raises(ParameterError, match=r"^path: '.*' is a folder; expected the HTML"):
        run.animate(tmp_path)
    with pytest.raises(ParameterError, match=r"^path: '.*afile' is a file, not a folder"):
        run.animate(tmp_path / "afile" / "run.html")
    assert run.animate(tmp_path / "new" / "run.html").is_file()  # a missing folder is made
    scenario = tmp_path / "pd.toml"
    shutil.copy(pathlib.Path(__file__).parent.parent / "examples" / "pd.toml", scenario)
    for target, message in ((tmp_path, "is a folder; expected a file path"),
                            (tmp_path / "afile" / "x.html", "is a file, not a folder")):
        assert main(["simulate", str(scenario), "--animate", str(target)]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1
        assert err.startswith("roboctrl simulate: error: --animate: ") and message in err


def test_bad_frames_are_refused(ur5_run):
    with pytest.raises(ParameterError, match=r"frames: expected an integer of at least 2"):
        animation_html(ur5_run, frames=1)


@pytest.mark.slow
def test_the_ur5_tour_embeds_the_animation(browser_page, tmp_path):
    """The tour's 3-D section on the UR5: the report carries the run's animation inline
    (an iframe's srcdoc, no request), ending where the run ends."""
    from roboctrl.report.document import Report
    from roboctrl.report.tour_animation import section_animation
    from roboctrl.report.tour_context import Context

    robot = URDFRobot.builtin("ur5")
    report = Report("tour")
    ctx = Context(robot, "ur5", report, tmp_path)
    section_animation(ctx, report.section("3-D"))
    assert [k for k, _ in report.sections[0].blocks].count("page") == 1
    paths = report.write(tmp_path / "report")
    requests = []
    browser_page.page.on("request", lambda r: requests.append(r.url))
    browser_page.goto(paths["html"])
    (frame,) = [f for f in browser_page.page.frames if f != browser_page.page.main_frame]
    frame.wait_for_function("window.viewer && viewer.animator.duration > 0")
    page = frame.evaluate(SEEK, None)
    browser_page.assert_clean()
    assert requests == [paths["html"].resolve().as_uri()]
    np.testing.assert_allclose(page["ee"], page["run"]["final_ee"], atol=1e-6)
    assert page["run"]["t_final"] == pytest.approx(2.0)


def test_urdf_visuals_move_with_their_links(browser_page, tmp_path):
    pytest.importorskip("trimesh")
    from importlib.resources import files

    from roboctrl.control import PD

    text = (files("roboctrl") / "data" / "urdf" / "2r.urdf").read_text()
    box = ('<visual><origin xyz="0.5 0 0" rpy="0 0 0"/><geometry><box size="1.0 0.1 0.1"/>'
           '</geometry></visual>')
    text = text.replace('<link name="link2">', '<link name="link2">' + box, 1)
    (tmp_path / "arm.urdf").write_text(text)
    robot = URDFRobot.from_file(tmp_path / "arm.urdf", gravity=[0.0, 0.0, 0.0])
    res = simulate(robot, PD(20.0, 5.0, [0.7, -0.9]), 0.3, q0=[0.0, 0.0], dt=2e-3,
                   backend="numpy")
    page = tmp_path / "arm.html"
    res.animate(page)
    browser_page.goto(page)
    browser_page.page.wait_for_function("window.viewer && viewer.animator.duration > 0")
    got = browser_page.page.evaluate("""() => {
        const a = viewer.animator; a.pause(); a.seek(a.duration);
        const o = viewer.scene_tree.find(["meshcat", "roboctrl", "visual0"]).object;
        return [o.position.toArray(), o.quaternion.toArray()];
    }""")
    browser_page.assert_clean()
    q1, q12 = res.q[-1, 0], res.q[-1].sum()
    # link2's frame: at the elbow, turned by q1 + q2 about z (closed form of the 2R)
    np.testing.assert_allclose(got[0], [np.cos(q1), np.sin(q1), 0.0], atol=1e-6)
    np.testing.assert_allclose(np.abs(got[1]), np.abs([0, 0, np.sin(q12 / 2), np.cos(q12 / 2)]),
                               atol=1e-6)
