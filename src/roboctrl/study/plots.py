"""Figures of a study: a metric over two gains, and its distribution under model uncertainty.

Both take ``ax=None`` (draw into a new figure from
:func:`roboctrl.plot.timeseries.new_figure`) and return the
:class:`matplotlib.figure.Figure`; pyplot is never used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..plot.timeseries import new_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from .result import StudyResult

__all__ = ["heatmap", "distribution", "ecdf"]


def _column(result, name):
    if name not in result.frame.columns:
        raise ParameterError(f"{name!r}: not a column of the study; expected one of "
                             f"{list(result.frame.columns)}")
    return result.frame[name]


def heatmap(result: StudyResult, metric: str, x: str | None = None, y: str | None = None, *,
            ax: Axes | None = None, reduce: str = "mean",
            boundary: Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike] | None = None,
            boundary_label: str | None = None, log: bool = False, cmap: str = "viridis") -> Figure:
    """A metric over two grid variables (mean over the random draws), as an image.

    Parameters
    ----------
    result : StudyResult
    metric : str
        A metric column (booleans such as ``converged`` show as fractions).
    x, y : str
        Two scalar grid variables (default: the first two).
    reduce : {"mean", "median", "max", "min"}
        How the draws of one grid point are combined.
    boundary : callable ``f(X, Y) -> array``, optional
        Its zero level is drawn over the map (e.g. :math:`\\lambda_{min}(K_P) - \\alpha`).
    log : bool
        Colour on a logarithmic scale.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import LogNorm

    grid = [v.name for v in result.variables if v.values is not None and v.scalar]
    if x is None or y is None:
        if len(grid) < 2:
            raise ParameterError(f"heatmap: needs two scalar grid variables, the study has "
                                 f"{grid}")
        x, y = x or grid[0], y or next(g for g in grid if g != (x or grid[0]))
    for name in (x, y):
        if name not in grid:
            raise ParameterError(f"heatmap: {name!r} is not a scalar grid variable; expected one "
                                 f"of {grid}")
    _column(result, metric)
    if reduce not in ("mean", "median", "max", "min"):
        raise ParameterError(f"reduce: expected mean, median, max or min, got {reduce!r}")
    df = result.frame.astype({metric: float})
    table = df.groupby([y, x])[metric].agg(reduce).unstack(x)
    xs, ys = table.columns.to_numpy(float), table.index.to_numpy(float)
    Z = table.to_numpy(float)
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=(5.2, 4.2))
        ax = axes[0, 0]
    else:
        fig = ax.figure
    finite = Z[np.isfinite(Z)]
    norm = None
    if log and finite.size and np.any(finite > 0):
        pos = finite[finite > 0]
        norm = LogNorm(vmin=pos.min(), vmax=pos.max())
    mesh = ax.pcolormesh(_edges(xs), _edges(ys), np.ma.masked_invalid(Z), cmap=cmap, norm=norm,
                         shading="flat")
    fig.colorbar(mesh, ax=ax, label=metric if reduce == "mean" else f"{reduce} {metric}")
    if boundary is not None:
        fx = np.linspace(xs.min(), xs.max(), 400)
        fy = np.linspace(ys.min(), ys.max(), 400)
        FX, FY = np.meshgrid(fx, fy)
        F = np.asarray(boundary(FX, FY), float)
        ax.contour(FX, FY, F, levels=[0.0], colors="r", linewidths=2.0, linestyles="--")
        if boundary_label:
            ax.plot([], [], "r--", lw=2.0, label=boundary_label)
            ax.legend(loc="upper right", fontsize="small", framealpha=0.8)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    n_div = float(np.mean(result.frame["diverged"])) if "diverged" in result.frame else 0.0
    ax.set_title(f"{metric} over ({x}, {y}); diverged: {100 * n_div:.1f} %", fontsize="small")
    return fig


def _edges(c):
    """Cell edges around sorted centres ``c`` (non-uniform spacing allowed)."""
    c = np.asarray(c, float)
    if len(c) == 1:
        return np.array([c[0] - 0.5, c[0] + 0.5])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def ecdf(values: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Empirical CDF of the finite ``values``: ``(sorted x, F(x) = i/N)``.

    >>> ecdf([3.0, 1.0, 2.0])
    (array([1., 2., 3.]), array([0.33333333, 0.66666667, 1.        ]))
    """
    x = np.sort(np.asarray(values, float)[np.isfinite(np.asarray(values, float))])
    return x, np.arange(1, len(x) + 1) / max(len(x), 1)


def distribution(result: StudyResult, metric: str, *, fig: Figure | None = None, bins: int = 30,
                 log: bool = False, by: str | None = None,
                 ax: Sequence[Axes] | None = None) -> Figure:
    """Histogram and empirical CDF of a metric over the samples, with the diverged fraction.

    Diverged samples (and samples where the metric is not finite, such as an unsettled
    settling time) are left out of both panels and counted in the title; the ECDF is
    scaled by the fraction of samples shown, so it ends at ``1 − left out``.

    Parameters
    ----------
    result : StudyResult
    metric : str
    by : str, optional
        A grid variable: one curve per value.
    ax : two matplotlib Axes, optional
        Draw the histogram and the ECDF there (the counts then title the first one, not
        the caller's figure).

    Returns
    -------
    matplotlib.figure.Figure
    """
    col = _column(result, metric).to_numpy(float)
    div = result.frame["diverged"].to_numpy(bool) if "diverged" in result.frame else \
        np.zeros(len(col), bool)
    fig, axes = new_figure(1, 2, fig=fig, figsize=(9.0, 3.4), ax=ax)
    h, c = axes[0, 0], axes[0, 1]
    groups = [(None, np.ones(len(col), bool))]
    if by is not None:
        vals = _column(result, by).to_numpy()
        groups = [(f"{by} = {u:g}", vals == u) for u in np.unique(vals)]
    x_all = col[~div & np.isfinite(col)]
    edges = None
    if x_all.size:
        lo, hi = x_all.min(), x_all.max()
        if log and lo > 0:
            edges = np.geomspace(lo, hi if hi > lo else lo * 10, bins + 1)
        else:
            edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
    for label, mask in groups:
        x = col[mask & ~div & np.isfinite(col)]
        if edges is not None and x.size:
            h.hist(x, bins=edges, alpha=0.6 if by else 0.9, label=label)
        xs, F = ecdf(x)
        share = x.size / max(int(mask.sum()), 1)
        c.step(xs, F * share, where="post", label=label)
    for a in (h, c):
        if log:
            a.set_xscale("log")
        a.set_xlabel(metric)
        a.grid(True, alpha=0.3)
    h.set_ylabel("samples")
    c.set_ylabel("fraction of samples ≤ x")
    c.set_ylim(0.0, 1.02)
    if by is not None:
        c.legend(fontsize="small")
    n = len(col)
    n_div = int(div.sum())
    n_nan = int((~div & ~np.isfinite(col)).sum())
    title = (f"{metric}: {n} samples, diverged {n_div} ({100 * n_div / max(n, 1):.1f} %)"
             + (f", not finite {n_nan}" if n_nan else ""))
    if ax is None:
        fig.suptitle(title, fontsize="small")
    else:
        h.set_title(title, fontsize="small")
    return fig
