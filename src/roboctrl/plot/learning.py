"""Figures of iterative learning (formulary §9)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .timeseries import new_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..analysis.learning import ILCResult

__all__ = ["plot_ilc"]


def plot_ilc(result: ILCResult, ax: Axes | None = None) -> Figure:
    """:math:`\\|e_i\\|` against the iteration on a log scale, with the a-priori bound.

    Draws the measured final errors, the envelope :math:`\\|e_1\\|\\rho^{i-1}` (when
    :math:`\\rho < 1`), the tolerance and the iteration bound
    :math:`1 + \\ln(\\mathrm{tol}/\\|e_1\\|)/\\ln\\rho`. Returns the figure; never shows it.
    """
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=(5.0, 3.2))
        ax = axes[0, 0]
    else:
        fig = ax.figure
    err = np.asarray(result.errors)
    k = err.shape[0]
    it = np.arange(1, k + 1)
    flat = err.reshape(k, -1)
    for j in range(flat.shape[1]):
        ax.semilogy(it, flat[:, j], "o-", lw=1.2, ms=4,
                    label=r"measured $\|e_i\|$" if j == 0 else None)
    rho = float(result.rho)
    if 0 < rho < 1:
        ax.semilogy(it, np.max(flat[0]) * rho ** (it - 1), "--", color="0.3",
                    label=rf"bound $\|e_1\|\rho^{{i-1}}$, $\rho$ = {rho:.3g}")
    ax.axhline(result.tol, color="tab:red", lw=0.8, ls=":", label=f"tol = {result.tol:g}")
    bound = float(result.iteration_bound)
    if math.isfinite(bound):
        ax.axvline(bound, color="tab:green", lw=0.8, ls="-.",
                   label=f"iteration bound {bound:.2f}")
    ax.set_xlabel("iteration i")
    ax.set_ylabel(r"$\|q_d - q_i\|$")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return fig
