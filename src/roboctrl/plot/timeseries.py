"""Time-series views of a :class:`~roboctrl.simulation.SimulationResult`."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._figure import new_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.result import SimulationResult

__all__ = ["plot_result", "new_figure"]


def _flat(a):
    """Time-major data with batch members folded into columns: (T, B*k)."""
    return a.reshape(a.shape[0], -1)


def plot_result(result: SimulationResult, fig: Figure | None = None, *,
                ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """Joint positions (with the reference), errors and torques against time.

    Draws on ``ax`` when given (3 Axes, or 2 for a law without an error), else on ``fig``
    or a new figure. Returns the :class:`matplotlib.figure.Figure`; never shows it.
    """
    from ..simulation.tables import joint_units

    has_ref = result.q_d is not None
    has_err = result.e is not None
    rows = 2 + int(has_err)
    fig, axes = new_figure(rows, 1, fig=fig, figsize=(6.4, 2.2 * rows), sharex=True, ax=ax)
    ax = axes[:, 0]
    t = result.t
    n = result.q.shape[-1]
    q = _flat(result.q)
    for j in range(q.shape[1]):
        ax[0].plot(t, q[:, j], lw=1.2, label=f"$q_{j % n + 1}$" if j < n else None)
    if has_ref:
        qd = _flat(result.q_d)
        for j in range(min(n, qd.shape[1])):
            ax[0].plot(t, qd[:, j], "--", lw=1.0, color="0.3",
                       label="$q_d$" if j == 0 else None)
    units = joint_units(result.robot)
    unit = lambda k: f" [{units[k]}]" if units[k] else ""  # noqa: E731
    ax[0].set_ylabel("joint position" + unit("position"))
    ax[0].legend(loc="best", fontsize="small", ncol=2)
    row = 1
    if has_err:
        e = _flat(result.e)
        label = "e = q_d − q" + unit("position") if has_ref else "e = p_d − p [m]"
        for j in range(e.shape[1]):
            ax[row].plot(t, e[:, j], lw=1.0)
        ax[row].set_ylabel(label)
        row += 1
    tau = _flat(result.tau)
    for j in range(tau.shape[1]):
        ax[row].plot(t, tau[:, j], lw=1.0, label=f"$u_{j % n + 1}$" if j < n else None)
    ax[row].set_ylabel("torque" + unit("torque"))
    ax[row].set_xlabel("t [s]")
    ax[row].legend(loc="best", fontsize="small", ncol=2)
    for a in ax:
        a.grid(True, alpha=0.3)
    return fig
