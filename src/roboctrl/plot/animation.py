"""Animated GIF of an arm along a simulated run, planar or in 3-D (matplotlib Agg + Pillow)."""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ModelError, ParameterError

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

__all__ = ["arm_gif"]


def arm_gif(
    result: SimulationResult, *, frames: int = 40, size: tuple[float, float] = (5.0, 5.0),
    dpi: int = 96, duration_ms: float | None = None, member: int | tuple[int, ...] | None = None,
) -> bytes:
    """GIF bytes of the arm drawn at ``frames`` instants of ``result`` (480 × 480 px by
    default: ``size`` inches at ``dpi``), each frame with axes in metres and its time.

    A planar arm (``link_points(q)``, shape ``(..., k, 2)``) is drawn in its plane, with
    the end-effector path so far and the reference; any other robot with the frames of
    every link (:func:`roboctrl.models.frames.joint_frames`: a URDF robot) in 3-D with
    equal axes (:func:`roboctrl.plot.robot3d.draw_arm`). ``member`` selects one run of a
    batch.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..models.frames import joint_frames
    from .robot3d import draw_arm, equal_limits, member_series

    robot = result.robot
    planar = callable(getattr(robot, "link_points", None))
    if not planar and not callable(getattr(robot, "joint_frames", None)):
        raise ModelError(f"arm_gif: expected a planar arm with link_points(q) or a robot with "
                         f"the frames of every link (joint_frames(q)) to draw, got "
                         f"{type(robot).__name__}, which has neither")
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 1:
        raise ParameterError(f"frames: expected a positive integer, got {frames!r}")
    if duration_ms is not None and (isinstance(duration_ms, bool) or not isinstance(
            duration_ms, int | float | np.number) or not duration_ms > 0):
        raise ParameterError(f"duration_ms: expected a positive number of milliseconds or "
                             f"None, got {duration_ms!r}")
    q = member_series(result, result.q, member)
    one = lambda x: member_series(result, x, member)
    idx = np.linspace(0, len(result.t) - 1, frames).round().astype(int)
    if planar:
        pts = robot.link_points(q[idx])
        reach = float(np.abs(robot.link_points(q)).max()) * 1.1 + 1e-9
        tip_path = robot.link_points(q)[:, -1]
    else:
        F_all = joint_frames(robot, q)
        tip_path = F_all[:, -1, :3, 3]
    goal = None
    p_d, q_d = one(result.p_d), one(result.q_d)
    if p_d is not None and p_d.ndim == 2:
        goal = p_d if not planar else p_d[:, :2]
    elif q_d is not None and q_d.ndim == 2:
        goal = robot.link_points(q_d)[:, -1] if planar else joint_frames(robot, q_d)[:, -1, :3, 3]
    images = []

    def grab(canvas):  # the canvas as it is drawn, packed: 0xBBGGRR per pixel (opaque)
        rgba = np.ascontiguousarray(canvas.buffer_rgba())
        images.append((rgba.view("<u4")[..., 0] & 0xFFFFFF, rgba.shape[1::-1]))

    if planar:  # one figure: each frame moves the arm, extends the path and restamps the
        # time over a copy of the still parts (the pixels of a full draw, at a third of its cost)
        fig = Figure(figsize=size, dpi=dpi)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.14, 0.11, 0.82, 0.80))
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
        (path,) = ax.plot([], [], color="tab:blue", lw=0.8, alpha=0.6, animated=True)
        moving = [path]  # drawn in this order over the still parts (the order of plotting)
        if goal is not None:
            moving += ax.plot(goal[:, 0], goal[:, 1], "--", color="0.5", lw=0.8, animated=True)
        (arm,) = ax.plot([], [], "-o", color="tab:orange", lw=3, ms=5, animated=True)
        title = ax.set_title("", fontsize=10, animated=True)
        moving += [arm, title]
        canvas.draw()  # the still parts (axes, grid, labels) once: every frame is its lines
        still = canvas.copy_from_bbox(fig.bbox)  # and its time drawn over a copy of them
        for k, i in enumerate(idx):
            canvas.restore_region(still)
            path.set_data(tip_path[: i + 1, 0], tip_path[: i + 1, 1])
            arm.set_data(pts[k, :, 0], pts[k, :, 1])
            title.set_text(f"t = {result.t[i]:.2f} s")
            for artist in moving:
                fig.draw_artist(artist)
            grab(canvas)
    else:
        for i in idx:
            fig = Figure(figsize=size, dpi=dpi)
            canvas = FigureCanvasAgg(fig)
            ax = fig.add_axes((0.04, 0.06, 0.88, 0.86), projection="3d")
            draw_arm(ax, F_all[i], frames=True)
            ax.plot(*tip_path[: i + 1].T, color="tab:blue", lw=0.8, alpha=0.7)
            if goal is not None and goal.shape[-1] == 3:
                ax.plot(*goal.T, "--", color="0.5", lw=0.8)
            equal_limits(ax, np.concatenate([F_all[:, :, :3, 3].reshape(-1, 3), tip_path]))
            ax.set_title(f"t = {result.t[i]:.2f} s", fontsize=10)
            canvas.draw()
            grab(canvas)
    buf = io.BytesIO()
    span = float(result.t[-1] - result.t[0])
    duration = duration_ms or max(40, int(1000 * span / frames))
    images = _palette_frames(images)
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=duration, loop=0)
    return buf.getvalue()


_MISS = 255
"""The palette index left free: it marks a colour outside the palette."""


def _palette_frames(frames: list) -> list:
    """Palette images of the frames ``(packed, (width, height))`` (``packed``: 0xBBGGRR
    per pixel), sharing one palette: the 255 commonest colours of the first, middle and last
    frames, exactly, and for a pixel of any other colour the entry nearest to it (Euclidean
    in RGB). A plotted frame has a few hundred colours, most of them antialiased edges: the
    background, lines and text keep their colours exactly, as under a median cut of each
    frame, at a tenth of its cost."""
    from PIL import Image

    sample = np.concatenate([frames[k][0].ravel() for k in {0, len(frames) // 2,
                                                             len(frames) - 1}])
    colours, counts = np.unique(sample, return_counts=True)
    top = colours[np.argsort(-counts, kind="stable")[:_MISS]]
    rgb = np.stack([top & 255, (top >> 8) & 255, top >> 16], -1).astype(np.int64)
    lut = np.full(1 << 24, _MISS, dtype=np.uint8)  # packed colour → palette index
    lut[top] = np.arange(top.size, dtype=np.uint8)
    palette = rgb.astype(np.uint8).ravel().tolist()
    images = []
    for packed, size in frames:
        index = lut[packed]
        miss = index == _MISS
        if miss.any():  # each colour outside the palette once, to its nearest entry,
            # which the table then holds for the later frames
            other, where = np.unique(packed[miss], return_inverse=True)
            nearest = np.empty(other.size, dtype=np.uint8)
            for k in range(0, other.size, 4096):  # ≤ 4096 × 255 distances at a time
                o = other[k: k + 4096]
                c = np.stack([o & 255, (o >> 8) & 255, o >> 16], -1).astype(np.int64)
                nearest[k: k + 4096] = ((c[:, None, :] - rgb[None]) ** 2).sum(-1).argmin(1)
            lut[other] = nearest
            index[miss] = nearest[where.ravel()]
        im = Image.frombytes("P", size, np.ascontiguousarray(index).tobytes())
        im.putpalette(palette)
        images.append(im)
    return images
