"""3-D figures of a serial arm: links, joints, frames, the end-effector path of a run.

Any model whose every link has a frame (:func:`roboctrl.models.frames.joint_frames`: URDF
robots, the planar 2R and nR in the plane :math:`z = 0`, symbolic DH chains) is drawn as the
polyline through the origins of its frames :math:`{}^0T_i(q)`, a marker on each joint, the
axes of each frame (x red, y green, z blue) and, for a URDF with ``<visual>`` geometry, its
meshes and primitives placed at :math:`{}^0T_{link}(q)\\,T_{origin}` (trimesh, an optional
extra: without it the links alone are drawn). Axes are in metres with equal scaling.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from ..models.frames import joint_frames
from ..models.visuals import link_poses, urdf_visuals
from ..simulation.viewer import member_series, pad3

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.result import SimulationResult

__all__ = ["plot_robot_3d", "plot_run_3d", "draw_arm", "equal_limits"]

#: colours of the frame axes x, y, z
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")


def _draw_meshes(ax, robot, q, max_faces: int = 4000) -> list:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    vis = urdf_visuals(robot)
    if not vis:
        return []
    poses = link_poses(robot, q, {v[0] for v in vis})
    out = []
    for name, T0, V, Fc in vis:
        if name not in poses:
            continue
        T = poses[name] @ T0
        W = V @ T[:3, :3].T + T[:3, 3]
        step = max(1, len(Fc) // max_faces)
        coll = Poly3DCollection(W[Fc[::step]], facecolor="0.7", edgecolor="none", alpha=0.6)
        coll.set_gid(f"mesh:{name}")
        ax.add_collection3d(coll)
        out.append(W)
    return out


def _axes3d(ax, figsize=(6.0, 6.0)):
    if ax is not None:
        if getattr(ax, "name", "") != "3d":
            raise ParameterError("ax: expected 3-D axes (projection='3d'), got "
                                 f"{type(ax).__name__}")
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot(projection="3d")


def equal_limits(ax: Any, points: np.ndarray, pad: float = 0.08) -> None:
    """Equal scaling: a cube around ``points`` ``(k, 3)``, box aspect 1:1:1, labels in m."""
    P = np.asarray(points, dtype=float).reshape(-1, 3)
    P = P[np.all(np.isfinite(P), -1)]
    lo, hi = (P.min(0), P.max(0)) if len(P) else (-np.ones(3), np.ones(3))
    c, r = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * (1 + pad) + 1e-3
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def draw_arm(ax: Any, F: np.ndarray, *, frames: bool = True, frame_scale: float | None = None,
             colour: str = "tab:orange") -> list:
    """Draw the chain of frames ``F`` ``(m, 4, 4)`` on 3-D axes: the links (gid ``links``,
    the end effector is its last point), the joints (gid ``joints``) and each frame's
    axes (gid ``frame:i:x|y|z``). Returns the artists."""
    o = F[:, :3, 3]
    (links,) = ax.plot(o[:, 0], o[:, 1], o[:, 2], "-", color=colour, lw=4, solid_capstyle="round")
    links.set_gid("links")
    (joints,) = ax.plot(o[:-1, 0], o[:-1, 1], o[:-1, 2], "o", color="k", ms=6)
    joints.set_gid("joints")
    (tip,) = ax.plot(o[-1:, 0], o[-1:, 1], o[-1:, 2], "s", color=colour, ms=7)
    tip.set_gid("end_effector")
    out = [links, joints, tip]
    if frames:
        span = float(np.ptp(o, axis=0).max()) if len(o) > 1 else 1.0
        L = frame_scale if frame_scale is not None else 0.08 * (span or 1.0)
        for i, T in enumerate(F):
            for k, col in enumerate(AXIS_COLOURS):
                e = T[:3, 3] + L * T[:3, k]
                (a,) = ax.plot([T[0, 3], e[0]], [T[1, 3], e[1]], [T[2, 3], e[2]], color=col,
                               lw=1.0)
                a.set_gid(f"frame:{i}:{'xyz'[k]}")
                out.append(a)
    return out


def plot_robot_3d(robot: Any, q: ArrayLike, *, ax: Axes | None = None,
                  path: ArrayLike | None = None, frames: bool = True,
                  frame_scale: float | None = None, meshes: bool = True,
                  title: str | None = None, **values: float) -> Figure:
    """The arm at the configuration ``q`` ``(n,)`` in 3-D (links, joints, frames, URDF
    visuals), with an optional end-effector ``path`` ``(T, 2 or 3)``; equal axis scaling
    in metres. ``values`` fill the parameters of a symbolic DH model without defaults."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 1:
        raise ParameterError(f"q: expected one configuration (n,), got shape {q.shape}")
    fig, ax = _axes3d(ax)
    F = joint_frames(robot, q, **values)
    pts = [F[:, :3, 3]]
    if meshes:
        pts += _draw_meshes(ax, robot, q) if hasattr(robot, "pinocchio_model") else []
    draw_arm(ax, F, frames=frames, frame_scale=frame_scale)
    if path is not None:
        P = pad3(path)
        (ln,) = ax.plot(P[:, 0], P[:, 1], P[:, 2], color="tab:blue", lw=1.0, alpha=0.8,
                        label="end-effector path")
        ln.set_gid("path")
        pts.append(P)
    equal_limits(ax, np.concatenate([p.reshape(-1, 3) for p in pts]))
    ax.set_title(title if title is not None else f"{type(robot).__name__} at q = ["
                 + ", ".join(f"{x:.3g}" for x in np.ravel(q)) + "]", fontsize=9)
    return fig


def plot_run_3d(result: SimulationResult, *, ax: Axes | None = None,
                member: int | tuple[int, ...] | None = None, at: int = -1,
                model: Any = None, **kw: Any) -> Figure:
    """The arm of a run at sample ``at`` (default the last) with the end-effector path
    over the whole run; ``model`` draws another description of the same arm (a
    :class:`~roboctrl.models.symbolic.SymbolicModel` for a generated model)."""
    robot = model if model is not None else result.robot
    q = member_series(result, result.q, member)
    F = joint_frames(robot, q)
    i = int(np.arange(len(result.t))[at])
    return plot_robot_3d(robot, q[i], ax=ax, path=F[:, -1, :3, 3],
                         title=kw.pop("title", f"t = {result.t[i]:.3f} s"), **kw)
