"""A Lyapunov function along a run: :math:`V(t)` and :math:`\\dot V(t)` (formulary §8–13)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .timeseries import new_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..analysis.exercises import LyapunovTrace

__all__ = ["plot_lyapunov"]


def plot_lyapunov(trace: LyapunovTrace, ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """:math:`V` and its numerical derivative against time; returns the figure.

    ``trace`` is a :class:`~roboctrl.analysis.exercises.LyapunovTrace`
    (:func:`roboctrl.analysis.lyapunov_along`); on one given Axes ``ax`` only :math:`V` is
    drawn, on two both.
    """
    if ax is None:
        fig, axes = new_figure(2, 1, figsize=(6.0, 4.0), sharex=True)
        ax0, ax1 = axes[:, 0]
    elif np.size(np.asarray(ax, dtype=object)) == 2:
        fig, axes = new_figure(2, 1, ax=ax)
        ax0, ax1 = axes[:, 0]
    else:
        fig, ax0, ax1 = ax.figure, ax, None
    ax0.plot(trace.t, trace.V, lw=1.2)
    ax0.set_ylabel("V")
    ax0.set_title(trace.law, fontsize=9)
    if ax1 is not None:
        ax1.plot(trace.t, trace.dV, lw=1.0)
        ax1.axhline(0, color="0.5", lw=0.8)
        ax1.set_ylabel("dV/dt")
        ax1.set_xlabel("t [s]")
    return fig
