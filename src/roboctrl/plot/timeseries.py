"""Time-series views of a :class:`~roboctrl.simulation.SimulationResult`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.figure import Figure
    from numpy.typing import NDArray

    from ..simulation.result import SimulationResult

__all__ = ["plot_result", "new_figure"]


def new_figure(
    nrows: int = 1, ncols: int = 1, *, fig: Figure | None = None,
    figsize: tuple[float, float] | None = None, **kw: Any,
) -> tuple[Figure, NDArray[np.object_]]:
    """A figure with a grid of axes, without pyplot's global state (safe headless)."""
    from matplotlib.figure import Figure

    fig = fig if fig is not None else Figure(figsize=figsize or (4.2 * ncols, 2.6 * nrows),
                                             layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _flat(a):
    """Time-major data with batch members folded into columns: (T, B*k)."""
    return a.reshape(a.shape[0], -1)


def plot_result(result: SimulationResult, fig: Figure | None = None) -> Figure:
    """Joint positions (with the reference), errors and torques against time.

    Returns the :class:`matplotlib.figure.Figure`; never shows it.
    """
    has_ref = result.q_d is not None
    has_err = result.e is not None
    rows = 2 + int(has_err)
    fig, axes = new_figure(rows, 1, fig=fig, figsize=(6.4, 2.2 * rows), sharex=True)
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
    ax[0].set_ylabel("joint position")
    ax[0].legend(loc="best", fontsize="small", ncol=2)
    row = 1
    if has_err:
        e = _flat(result.e)
        label = "e = q_d − q" if has_ref else "e = p_d − p"
        for j in range(e.shape[1]):
            ax[row].plot(t, e[:, j], lw=1.0)
        ax[row].set_ylabel(label)
        row += 1
    tau = _flat(result.tau)
    for j in range(tau.shape[1]):
        ax[row].plot(t, tau[:, j], lw=1.0, label=f"$u_{j % n + 1}$" if j < n else None)
    ax[row].set_ylabel("torque [N m]")
    ax[row].set_xlabel("t [s]")
    ax[row].legend(loc="best", fontsize="small", ncol=2)
    for a in ax:
        a.grid(True, alpha=0.3)
    return fig
