"""Views of a Cartesian run: the end-effector path, task-frame errors, manipulability.

Each function takes ``ax=None`` (or ``fig=None``) and returns the
:class:`matplotlib.figure.Figure`; nothing is shown. Batched runs draw one line per member.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from .timeseries import new_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.result import SimulationResult

__all__ = ["plot_path", "plot_task_frame_errors", "plot_manipulability", "plot_cartesian"]


def _need_task(result, what):
    if result.p is None or result.p_d is None:
        raise ParameterError(
            f"{what}: expected a run with a task-space reference (result.p, result.p_d), "
            f"got a run without one"
        )


def _ax(ax, figsize=(4.2, 3.4)):
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=figsize)
        return fig, axes[0, 0]
    return ax.figure, ax


def _members(a):
    """(T, *batch, k) → (T, B, k)."""
    return a.reshape(a.shape[0], -1, a.shape[-1])


def plot_path(result: SimulationResult, ax: Axes | None = None) -> Figure:
    """End-effector path :math:`p(t)` against the desired :math:`p_d(t)` in the x–y plane."""
    _need_task(result, "plot_path")
    fig, ax = _ax(ax)
    p, pd = _members(result.p), _members(result.p_d)
    ax.plot(pd[:, 0, 0], pd[:, 0, 1], "--", color="0.3", lw=1.2, label="$p_d$")
    for b in range(p.shape[1]):
        ax.plot(p[:, b, 0], p[:, b, 1], lw=1.2, label="$p$" if b == 0 else None)
    ax.plot(p[0, :, 0], p[0, :, 1], "o", ms=4, color="C0", label="start")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def task_errors(result: SimulationResult) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tangential and normal errors :math:`e_t = R^T e` along the run, shape ``(T, *batch, 2)``."""
    from ..trajectory.cartesian import path_frame, task_frame_errors

    _need_task(result, "task_errors")
    ref = getattr(result.controller, "reference", None)
    if ref is None:
        raise ParameterError("task_errors: expected a run whose controller has a reference, "
                             f"got {type(result.controller).__name__} without one")
    return task_frame_errors(path_frame(ref, result.t), result.e, result.de)


def plot_task_frame_errors(result: SimulationResult, fig: Figure | None = None, *,
                           ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """Tangential and normal errors :math:`e_t = R^T(p_d - p)` against time (two rows, or
    the two Axes ``ax``)."""
    e_t, _ = task_errors(result)
    fig, axes = new_figure(2, 1, fig=fig, figsize=(6.0, 4.0), sharex=True, ax=ax)
    e_t = _members(e_t)
    for i, name in enumerate(("tangential $e_{t,1}$ [m]", "normal $e_{t,2}$ [m]")):
        ax = axes[i, 0]
        for b in range(e_t.shape[1]):
            ax.plot(result.t, e_t[:, b, i], lw=1.1)
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def plot_manipulability(result: SimulationResult, ax: Axes | None = None) -> Figure:
    """Manipulability :math:`\\sqrt{\\det JJ^T}` of the simulated arm along the run.

    When the law damps its inverse (:class:`~roboctrl.control.CartesianFeedbackLinearization`),
    the samples where its singularity measure was below the threshold are shaded.
    """
    fig, ax = _ax(ax, figsize=(6.0, 2.6))
    robot, law = result.robot, result.controller
    m = result.p.shape[-1] if result.p is not None else None
    J = robot.jacobian(result.q)
    if m is not None:
        J = J[..., :m, :]
    w = np.prod(np.linalg.svd(J, compute_uv=False), axis=-1)
    w2 = w.reshape(w.shape[0], -1)
    for b in range(w2.shape[1]):
        ax.plot(result.t, w2[:, b], lw=1.1, label=r"$\sqrt{\det JJ^T}$" if b == 0 else None)
    eps = getattr(law, "damping_threshold", 0.0)
    if eps and callable(getattr(law, "singularity_measure", None)):
        mu = law.singularity_measure(result.q).reshape(w2.shape)
        damped = np.any(mu < eps, axis=1)
        if np.any(damped):
            ax.fill_between(result.t, 0, 1, where=damped, transform=ax.get_xaxis_transform(),
                            color="C3", alpha=0.15, label="damped inverse")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("manipulability")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig


def plot_cartesian(result: SimulationResult, fig: Figure | None = None, *,
                   ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """Overview: path (left), task-frame errors (when the reference is planar and moving) and
    manipulability (right); on ``ax``, four Axes: path, two errors, manipulability."""
    if ax is not None:
        fig, given = new_figure(4, 1, ax=ax)
        path, axes = given[0, 0], np.array([[None, a] for a in given[1:, 0]], dtype=object)
    else:
        fig, axes = new_figure(3, 2, fig=fig, figsize=(9.5, 6.5))
        gs = axes[0, 0].get_gridspec()
        for a in axes[:, 0]:
            a.remove()
        path = fig.add_subplot(gs[:, 0])
    plot_path(result, ax=path)
    try:
        e_t, _ = task_errors(result)
    except (ValueError, AttributeError):
        e_t = None
    if e_t is not None:
        e_t = _members(e_t)
        for i, name in enumerate(("tangential error [m]", "normal error [m]")):
            axes[i, 1].plot(result.t, e_t[:, :, i], lw=1.1)
            axes[i, 1].set_ylabel(name)
            axes[i, 1].grid(True, alpha=0.3)
    else:
        e = _members(result.e)
        axes[0, 1].plot(result.t, np.linalg.norm(e, axis=-1), lw=1.1)
        axes[0, 1].set_ylabel("‖p_d − p‖ [m]")
        axes[1, 1].set_visible(False)
    plot_manipulability(result, ax=axes[2, 1])
    return fig
