"""Views of tracking runs: error norms, adaptive estimates, torques (formulary §10, §12).

Each function takes one :class:`~roboctrl.simulation.SimulationResult` or a dict
``name → result`` (e.g. ``compare_laws(...).results``), draws on ``ax``/``fig`` when
given, and returns the :class:`matplotlib.figure.Figure`; nothing is shown.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from .timeseries import new_figure

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.compare import ComparisonTable
    from ..simulation.result import SimulationResult

__all__ = ["plot_tracking_error", "plot_parameter_estimates", "plot_torques"]


def _runs(results) -> dict:
    if isinstance(results, dict):
        if not results:
            raise ParameterError("results: expected a non-empty dict of name → result, got {}")
        return results
    if hasattr(results, "results") and isinstance(results.results, dict):  # ComparisonTable
        return results.results
    if hasattr(results, "t") and hasattr(results, "q"):
        name = type(getattr(results, "controller", None)).__name__
        return {name: results}
    raise ParameterError(
        f"results: expected a SimulationResult or a dict of name → SimulationResult, "
        f"got {type(results).__name__}"
    )


def _fig_ax(ax, fig, nrows=1, figsize=None):
    if ax is not None:
        return ax.figure, np.array([[ax]])
    return new_figure(nrows, 1, fig=fig, figsize=figsize, sharex=True)


def plot_tracking_error(
    results: SimulationResult | Mapping[str, SimulationResult] | ComparisonTable,
    ax: Axes | None = None, *, fig: Figure | None = None, log: bool = True,
) -> Figure:
    """:math:`\\|e(t)\\|_2` of each run against time (log scale by default).

    Batched runs draw one line per member.
    """
    runs = _runs(results)
    fig, axes = _fig_ax(ax, fig)
    a = axes[0, 0]
    for name, res in runs.items():
        if res.e is None:
            raise ParameterError(f"results[{name!r}]: this run has no reference, so no error")
        en = np.asarray(res.error_norm()).reshape(len(res.t), -1)
        for j in range(en.shape[1]):
            a.plot(res.t, en[:, j], lw=1.2, label=str(name) if j == 0 else None)
    if log:
        a.set_yscale("log")
    a.set_xlabel("t [s]")
    a.set_ylabel("‖e‖ = ‖q_d − q‖")
    a.grid(True, alpha=0.3)
    a.legend(loc="best", fontsize="small")
    return fig


def plot_parameter_estimates(
    result: SimulationResult, a_true: ArrayLike | None = None, fig: Figure | None = None, *,
    names: Sequence[str] | None = None, ax: Axes | Sequence[Axes] | None = None,
) -> Figure:
    """The adaptive estimates :math:`\\hat a(t)` (the controller state) against ``a_true``.

    One panel per parameter; ``a_true`` (e.g. ``robot.parameters``) is drawn dashed.
    ``names`` default to the law's ``model.parameter_names``.
    """
    z = np.asarray(result.z)
    p = z.shape[-1]
    if p == 0:
        raise ParameterError("result: the law has no internal state, so there are no estimates")
    if names is None:
        model = getattr(getattr(result, "controller", None), "model", None)
        names = tuple(getattr(model, "parameter_names", ())) or tuple(
            f"a{i + 1}" for i in range(p))
    if a_true is not None:
        a_true = np.asarray(a_true, dtype=float)
        if a_true.shape != (p,):
            raise ParameterError(f"a_true: expected shape ({p},), got shape {a_true.shape}")
    fig, axes = new_figure(p, 1, fig=fig, figsize=(6.4, 1.5 * p + 0.6), sharex=True, ax=ax)
    zf = z.reshape(len(result.t), -1, p)
    for i in range(p):
        a = axes[i, 0]
        for j in range(zf.shape[1]):
            a.plot(result.t, zf[:, j, i], lw=1.2, label="$\\hat a$" if j == 0 else None)
        if a_true is not None:
            a.axhline(a_true[i], ls="--", lw=1.0, color="0.3", label="true")
        a.set_ylabel(str(names[i]) if i < len(names) else f"a{i + 1}")
        a.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def plot_torques(
    results: SimulationResult | Mapping[str, SimulationResult] | ComparisonTable,
    fig: Figure | None = None, *, ax: Axes | Sequence[Axes] | None = None,
) -> Figure:
    """The commanded torques :math:`u_i(t)`, one panel per joint (or per Axes of ``ax``),
    one line per run."""
    runs = _runs(results)
    n = next(iter(runs.values())).tau.shape[-1]
    fig, axes = new_figure(n, 1, fig=fig, figsize=(6.4, 2.0 * n), sharex=True, ax=ax)
    for name, res in runs.items():
        tau = np.asarray(res.tau).reshape(len(res.t), -1, n)
        for i in range(n):
            for j in range(tau.shape[1]):
                axes[i, 0].plot(res.t, tau[:, j, i], lw=1.0, label=str(name) if j == 0 else None)
    for i in range(n):
        axes[i, 0].set_ylabel(f"$u_{i + 1}$ [N m]")
        axes[i, 0].grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("t [s]")
    return fig
