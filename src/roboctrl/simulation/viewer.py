"""An interactive animation of a run as one self-contained HTML file (meshcat's viewer).

The page embeds meshcat's JavaScript viewer bundle (``meshcat/viewer/dist/main.min.js``,
three.js inside, from the ``meshcat`` package: nothing is fetched from a network) and the
scene as msgpack-encoded meshcat commands (``set_object``, ``set_transform``,
``set_animation``), decoded in the page; meshcat's control panel gives play, pause, reset
and a time slider. The arm is the chain of frames :math:`{}^0T_i(q(t))` of
:func:`roboctrl.models.frames.joint_frames`: a cylinder per link (from origin :math:`o_i`
to :math:`o_{i+1}`), a sphere per joint, the axes of each frame, the end effector; the
end-effector trace and the reference path are drawn whole; for an interaction run the
contact force :math:`F_c(t)` is an arrow at the end effector, of length
:math:`\\ell\\,\\|F_c\\|/\\max_t\\|F_c\\|`. The run's data (sample times, end-effector positions
of the frames shown) is a JSON block ``<script type="application/json"
id="roboctrl-run">``.
"""

from __future__ import annotations

import base64
import html
import json
import os
import pathlib
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._optional import require
from ..errors import ParameterError
from ..models.frames import joint_frames

if TYPE_CHECKING:
    from .result import SimulationResult

__all__ = ["animation_html", "write_animation", "member_series"]

#: the meshcat path of the arm's nodes
ROOT = ("meshcat", "roboctrl")


def member_series(result: SimulationResult, x: np.ndarray | None,
                  member: int | tuple[int, ...] | None) -> np.ndarray | None:
    """The series ``(T, k)`` of one run of a batch (``x`` of shape ``(T, *batch, k)``); a
    run without a batch as is; ``member`` an index into the batch."""
    if x is None or x.ndim == 2:
        return x
    if member is None:
        raise ParameterError(f"member: expected the index of one run of the batch "
                             f"{result.q.shape[1:-1]} to draw, got None")
    try:
        out = x[(slice(None),) + np.index_exp[member]]
    except (IndexError, TypeError):
        out = None
    if out is None or out.ndim != 2:
        raise ParameterError(f"member: expected the index of one run of the batch "
                             f"{result.q.shape[1:-1]} (one arm is drawn), got {member!r}")
    return out


def _quat_y_to(d: np.ndarray) -> np.ndarray:
    """Quaternions ``(x, y, z, w)`` turning the +y axis onto the unit vectors ``d`` ``(k, 3)``
    (three.js order; the half-way quaternion :math:`(e_y \\times d,\\ 1 + e_y\\cdot d)`
    normalised, a half turn about x for :math:`d = -e_y`)."""
    ey = np.array([0.0, 1.0, 0.0])
    q = np.concatenate([np.cross(ey, d), 1.0 + d @ ey[:, None]], -1)
    flip = q[:, 3] < 1e-12
    q[flip] = [1.0, 0.0, 0.0, 0.0]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _quat_of(R: np.ndarray) -> np.ndarray:
    """Quaternions ``(x, y, z, w)`` of rotation matrices ``(k, 3, 3)`` (three.js order;
    meshcat's ``quaternion_from_matrix`` returns ``(w, x, y, z)``)."""
    from meshcat.transformations import quaternion_from_matrix

    T = np.zeros((len(R), 4, 4))
    T[:, :3, :3], T[:, 3, 3] = R, 1.0
    return np.array([np.roll(quaternion_from_matrix(Tk), -1) for Tk in T])


def pad3(P: ArrayLike) -> np.ndarray:
    """Points ``(..., k)`` as 3-D points ``(..., 3)``: a planar path gets z = 0."""
    P = np.asarray(P, dtype=float)
    return np.concatenate([P, np.zeros(P.shape[:-1] + (3 - P.shape[-1],))], -1) \
        if P.shape[-1] < 3 else P[..., :3]


def animation_html(result: SimulationResult, *, member: int | tuple[int, ...] | None = None,
                   frames: int = 300, model: Any = None, title: str | None = None) -> str:
    """The HTML text of the animation of ``result`` (see the module's description):
    ``frames`` instants at most (the first and the last sample always among them);
    ``model`` draws another description of the same arm (a SymbolicModel for a generated
    model)."""
    with warnings.catch_warnings():  # meshcat's server module imports zmq.eventloop (deprecated)
        warnings.simplefilter("ignore", DeprecationWarning)
        require("meshcat", "animation_html")
    import meshcat
    import meshcat.geometry as g
    import umsgpack
    from meshcat.animation import Animation
    from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
    from meshcat.path import Path

    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 2:
        raise ParameterError(f"frames: expected an integer of at least 2, got {frames!r}")
    robot = model if model is not None else result.robot
    q = member_series(result, result.q, member)
    t = np.asarray(result.t, dtype=float)
    F_all = joint_frames(robot, q)  # (T, m, 4, 4)
    ee = F_all[:, -1, :3, 3]
    idx = np.unique(np.linspace(0, len(t) - 1, min(frames, len(t))).round().astype(int))
    F = F_all[idx]
    o = F[:, :, :3, 3]
    reach = float(np.ptp(F_all[:, :, :3, 3].reshape(-1, 3), axis=0).max()) or 1.0
    r = 0.02 * reach
    cmds = []
    path = lambda *p: Path(ROOT + p)

    def obj(geometry, colour, *p, opacity=1.0):
        mat = g.MeshLambertMaterial(color=colour, opacity=opacity, transparent=opacity < 1)
        cmds.append(SetObject(geometry, mat, path(*p)))

    def line(points, colour, *p):
        geo = g.PointsGeometry(np.ascontiguousarray(pad3(points).T, dtype=np.float32))
        cmds.append(SetObject(g.Line(geo, g.LineBasicMaterial(color=colour, linewidth=2)),
                              path=path(*p)))

    anim = Animation(default_framerate=1)  # key times in seconds
    m = o.shape[1]
    for i in range(m - 1):  # links: a unit cylinder along y, placed, turned and stretched
        obj(g.Cylinder(1.0, r), 0xF28C28, f"link{i}")
        d = o[:, i + 1] - o[:, i]
        L = np.linalg.norm(d, axis=-1)
        u = np.where(L[:, None] > 1e-12, d / np.maximum(L, 1e-300)[:, None], [0.0, 1.0, 0.0])
        _track(anim, path(f"link{i}"), t[idx], position=0.5 * (o[:, i] + o[:, i + 1]),
               quaternion=_quat_y_to(u), scale=np.column_stack(
                   [np.ones_like(L), np.maximum(L, 1e-9), np.ones_like(L)]))
    for i in range(m):  # joints and frames: a sphere and the frame's axes
        if i < m - 1:
            obj(g.Sphere(1.6 * r), 0x333333, f"frame{i}", "joint")
        cmds.append(SetObject(g.triad(0.08 * reach), path=path(f"frame{i}", "axes")))
        _track(anim, path(f"frame{i}"), t[idx], position=o[:, i],
               quaternion=_quat_of(F[:, i, :3, :3]))
    _visuals(cmds, anim, robot, q[idx], t[idx], path)
    obj(g.Sphere(2.0 * r), 0x1F77B4, "ee")
    _track(anim, path("ee"), t[idx], position=o[:, -1])
    line(ee, 0x1F77B4, "trace")
    ref = None
    p_d, q_d = member_series(result, result.p_d, member), member_series(result, result.q_d,
                                                                        member)
    if p_d is not None:
        ref = pad3(p_d)
    elif q_d is not None:
        ref = joint_frames(robot, q_d)[:, -1, :3, 3]
    if ref is not None:
        line(ref, 0x888888, "reference")
    force = None
    if "contact_force" in result.extras:
        fc = pad3(member_series(result, np.asarray(result.extras["contact_force"]), member))
        force = fc[idx]
        mag = np.linalg.norm(force, axis=-1)
        top = float(mag.max()) or 1.0
        ell = 0.3 * reach * mag / top
        u = np.where(mag[:, None] > 0, force / np.maximum(mag, 1e-300)[:, None], [0.0, 1.0, 0.0])
        obj(g.Cylinder(1.0, 0.6 * r), 0xD62728, "force", "shaft")
        cmds.append(SetTransform(_translate_y(0.5), path("force", "shaft")))
        obj(g.Cylinder(0.12, 0.0, radiusTop=0.0, radiusBottom=1.5 * r), 0xD62728,
            "force", "head")
        cmds.append(SetTransform(_translate_y(1.0), path("force", "head")))
        _track(anim, path("force"), t[idx], position=o[:, -1], quaternion=_quat_y_to(u),
               scale=np.column_stack([np.ones_like(ell), np.maximum(ell, 1e-9),
                                      np.ones_like(ell)]))
    # the camera (three.js is y-up under meshcat's z-up scene: (x, y, z) → (x, z, −y))
    pts = F_all[:, :, :3, 3].reshape(-1, 3)
    eye = 0.5 * (pts.min(0) + pts.max(0)) + reach * np.array([1.4, -1.4, 0.9])
    cmds.append(SetProperty("position", [float(eye[0]), float(eye[2]), float(-eye[1])],
                            Path(("Cameras", "default", "rotated", "<object>"))))
    cmds.append(SetAnimation(anim, play=True, repetitions=1))
    blobs = [base64.b64encode(umsgpack.packb(c.lower())).decode("ascii") for c in cmds]
    data = {"robot": type(robot).__name__, "t": t[idx].tolist(), "ee": o[:, -1].tolist(),
            "final_ee": ee[-1].tolist(), "t_final": float(t[-1]),
            "contact_force": None if force is None else force.tolist()}
    bundle = (pathlib.Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js")
    js = bundle.read_text(encoding="utf-8")
    name = html.escape(title or f"{type(robot).__name__}: {len(t)} samples, "
                       f"t = {t[0]:g} … {t[-1]:g} s")
    return _PAGE.format(title=name, bundle=js.replace("</script", "<\\/script"),
                        data=json.dumps(data).replace("</", "<\\/"),
                        commands=json.dumps(blobs))


def _visuals(cmds, anim, robot, q, times, path) -> None:
    """The URDF's visual geometry (:func:`roboctrl.models.visuals.urdf_visuals`), each
    element a mesh in its link's frame, moved with the link."""
    if not hasattr(robot, "pinocchio_model"):
        return
    import meshcat.geometry as g
    from meshcat.commands import SetObject, SetTransform

    from ..models.visuals import link_poses, urdf_visuals

    vis = urdf_visuals(robot)
    if not vis:
        return
    names = {v[0] for v in vis}
    poses = [link_poses(robot, qk, names) for qk in q]
    for j, (name, T0, V, Fc) in enumerate(vis):
        if name not in poses[0]:
            continue
        mat = g.MeshLambertMaterial(color=0xB0B0B0, opacity=0.6, transparent=True)
        cmds.append(SetObject(g.TriangularMeshGeometry(V, Fc), mat, path(f"visual{j}", "mesh")))
        cmds.append(SetTransform(T0, path(f"visual{j}", "mesh")))
        T = np.stack([pk[name] for pk in poses])
        _track(anim, path(f"visual{j}"), times, position=T[:, :3, 3],
               quaternion=_quat_of(T[:, :3, :3]))


def _translate_y(y: float) -> np.ndarray:
    T = np.eye(4)
    T[1, 3] = y
    return T


def _track(anim, p, times, *, position, quaternion=None, scale=None) -> None:
    """Keyframes of one node: position, quaternion ``(x, y, z, w)``, scale at ``times``."""
    from meshcat.animation import AnimationClip

    clip = anim.clips.setdefault(p, AnimationClip(fps=anim.default_framerate))
    for name, jstype, values in (("position", "vector3", position),
                                 ("quaternion", "quaternion", quaternion),
                                 ("scale", "vector3", scale)):
        if values is None:
            continue
        for k, tk in enumerate(times):
            clip.set_property(float(tk), name, jstype, [float(v) for v in values[k]])


def write_animation(result: SimulationResult, path: str | os.PathLike[str],
                    **kw: Any) -> pathlib.Path:
    """Write :func:`animation_html` of ``result`` to ``path`` (its folder made when missing);
    returns the path. A folder as ``path``, or a file that cannot be written, is refused
    before the page is built."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise ParameterError(f"path: {str(path)[:120]!r} is a folder; expected the HTML file "
                             f"to write, e.g. {str(path / 'run.html')[:120]!r}")
    blocked = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
    if blocked is not None:
        raise ParameterError(f"path: {str(blocked)[:120]!r} is a file, not a folder to write "
                             f"{path.name[:60]!r} into")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ParameterError(f"path: cannot make the folder of {str(path)[:120]!r}: "
                             f"{exc.strerror or exc}") from None
    text = animation_html(result, **kw)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"path: cannot write {str(path)[:120]!r}: "
                             f"{exc.strerror or exc}") from None
    return path


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{title}</title>
<style>body{{margin:0}}#meshcat-pane{{width:100vw;height:100vh;overflow:hidden}}
#roboctrl-caption{{position:fixed;left:8px;bottom:6px;font:13px system-ui,sans-serif;
color:#333;background:rgba(255,255,255,.7);padding:2px 6px}}</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="roboctrl-caption">{title}</div>
<script type="application/json" id="roboctrl-run">{data}</script>
<script>{bundle}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
viewer.gui.open();
(function () {{
  var commands = {commands};
  for (var i = 0; i < commands.length; i++) {{
    var bin = atob(commands[i]), bytes = new Uint8Array(bin.length);
    for (var k = 0; k < bin.length; k++) bytes[k] = bin.charCodeAt(k);
    viewer.handle_command_bytearray(bytes);
  }}
}})();
</script>
</body>
</html>
"""
