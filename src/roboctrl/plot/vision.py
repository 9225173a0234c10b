"""Views of a visual-servoing run (:class:`~roboctrl.vision.VisualServoResult`).

Each function takes ``ax=None`` (or ``fig=None``) and returns the figure; nothing shows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .timeseries import new_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from mpl_toolkits.mplot3d import Axes3D

    from ..vision.ibvs import VisualServoResult

__all__ = ["plot_image_features", "plot_servo_signals", "plot_camera_path"]


def plot_image_features(result: VisualServoResult, ax: Axes | None = None) -> Figure:
    """Feature trajectories in the image plane (pixels): start ○, end ·, goal ×.

    The image border is drawn; :math:`v` grows downwards as in the image.
    """
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=(4.8, 3.8))
        ax = axes[0, 0]
    fig = ax.figure
    cam = result.camera
    w, h = cam.image_size
    ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.4", lw=0.8)
    px = result.pixels()
    goal = cam.to_pixels(np.asarray(result.s_d).reshape(-1, 2))
    for i in range(px.shape[1]):
        line, = ax.plot(px[:, i, 0], px[:, i, 1], lw=1.2, label=f"point {i + 1}")
        c = line.get_color()
        ax.plot(px[0, i, 0], px[0, i, 1], "o", mfc="none", color=c)
        ax.plot(px[-1, i, 0], px[-1, i, 1], ".", color=c)
        ax.plot(goal[i, 0], goal[i, 1], "x", color="k")
    ax.set_xlim(-0.05 * w, 1.05 * w)
    ax.set_ylim(1.05 * h, -0.05 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.set_title("image plane (○ start, × goal)", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_servo_signals(result: VisualServoResult, fig: Figure | None = None, *,
                       ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """Feature errors :math:`s - s^*` and the camera twist :math:`[V; \\Omega]` against time."""
    fig, axes = new_figure(2, 1, fig=fig, figsize=(6.4, 4.6), sharex=True, ax=ax)
    ax = axes[:, 0]
    t = result.t
    e = result.e
    for j in range(e.shape[1]):
        ax[0].plot(t, e[:, j], lw=1.0, label=f"$e_{{{'uv'[j % 2]}{j // 2 + 1}}}$")
    ax[0].set_ylabel("s − s* [px]")
    ax[0].legend(loc="best", fontsize="x-small", ncol=4)
    names = ["$V_x$", "$V_y$", "$V_z$", r"$\Omega_x$", r"$\Omega_y$", r"$\Omega_z$"]
    for j in range(6):
        ax[1].plot(t, result.twist[:, j], "-" if j < 3 else "--", lw=1.0, label=names[j])
    ax[1].set_ylabel("twist [m/s, rad/s]")
    ax[1].set_xlabel("t [s]")
    ax[1].legend(loc="best", fontsize="x-small", ncol=2)
    for a in ax:
        a.grid(True, alpha=0.3)
    return fig


def plot_camera_path(result: VisualServoResult, ax: Axes3D | None = None) -> Figure:
    """The camera's optical centre in 3-D, its optical axis at the start and the end, the target."""
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=(4.8, 4.2), subplot_kw={"projection": "3d"})
        ax = axes[0, 0]
    fig = ax.figure
    p = result.position
    ax.plot(p[:, 0], p[:, 1], p[:, 2], lw=1.4, label="camera path")
    if result.points is not None:
        P = np.asarray(result.points)
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], color="k", marker="s", s=12, label="target")
    scale = 0.25 * max(float(np.ptp(p, axis=0).max()), float(np.median(result.depth[0])))
    for k, colour in ((0, "tab:green"), (-1, "tab:red")):
        o, z = result.pose[k, :3, 3], result.pose[k, :3, 2]
        ax.quiver(*o, *(scale * z), color=colour)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("camera path (optical axis: start green, end red)", fontsize="medium")
    ax.legend(loc="best", fontsize="small")
    return fig
