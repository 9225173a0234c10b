"""Animated GIF of a planar arm along a simulated run (matplotlib Agg + Pillow)."""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ModelError, ParameterError

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

__all__ = ["arm_gif"]


def arm_gif(
    result: SimulationResult, *, frames: int = 40, size: tuple[float, float] = (3.2, 3.2),
    dpi: int = 72, duration_ms: float | None = None, member: int | tuple[int, ...] | None = None,
) -> bytes:
    """GIF bytes of the arm drawn at ``frames`` instants of ``result``.

    The robot must provide ``link_points(q)`` (shape ``(..., k, 2)``) — planar arms do.
    ``member`` selects one run of a batch.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    robot = result.robot
    if not callable(getattr(robot, "link_points", None)):
        raise ModelError(f"arm_gif: expected a planar arm with link_points(q) to draw, got "
                         f"{type(robot).__name__}, which has none")
    if isinstance(frames, bool) or not isinstance(frames, int | np.integer) or frames < 1:
        raise ParameterError(f"frames: expected a positive integer, got {frames!r}")
    if duration_ms is not None and (isinstance(duration_ms, bool) or not isinstance(
            duration_ms, int | float | np.number) or not duration_ms > 0):
        raise ParameterError(f"duration_ms: expected a positive number of milliseconds or "
                             f"None, got {duration_ms!r}")
    batch = result.q.shape[1:-1]

    def one(x):
        """The member's series of a (T, *batch, k) array (a shared (T, k) one as is)."""
        if x is None or member is None or x.ndim == 2:
            return x
        return x[(slice(None),) + np.index_exp[member]]

    try:
        q = one(result.q)
    except (IndexError, TypeError):
        q = None
    if q is None or q.ndim != 2:
        raise ParameterError(f"member: expected the index of one run of the batch {batch} "
                             f"(arm_gif draws one arm), got {member!r}")
    idx = np.linspace(0, len(result.t) - 1, frames).round().astype(int)
    pts = robot.link_points(q[idx])
    reach = float(np.abs(robot.link_points(q)).max()) * 1.1 + 1e-9
    tip_path = robot.link_points(q)[:, -1]
    goal = None
    p_d, q_d = one(result.p_d), one(result.q_d)
    if p_d is not None and p_d.ndim == 2:
        goal = p_d[:, :2]
    elif q_d is not None and q_d.ndim == 2:
        goal = robot.link_points(q_d)[:, -1]
    images = []
    for k, i in enumerate(idx):
        fig = Figure(figsize=size, dpi=dpi)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.02, 0.02, 0.96, 0.90))
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.plot(tip_path[: i + 1, 0], tip_path[: i + 1, 1], color="tab:blue", lw=0.8, alpha=0.6)
        if goal is not None:
            ax.plot(goal[:, 0], goal[:, 1], "--", color="0.5", lw=0.8)
        ax.plot(pts[k, :, 0], pts[k, :, 1], "-o", color="tab:orange", lw=3, ms=5)
        ax.set_title(f"t = {result.t[i]:.2f} s", fontsize=8)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
        images.append(Image.fromarray(rgba[..., :3]).convert("P", palette=Image.ADAPTIVE))
    buf = io.BytesIO()
    span = float(result.t[-1] - result.t[0])
    duration = duration_ms or max(40, int(1000 * span / frames))
    images[0].save(buf, format="GIF", save_all=True, append_images=images[1:],
                   duration=duration, loop=0)
    return buf.getvalue()
