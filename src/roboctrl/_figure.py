"""The figure and axes a drawing function works on: the caller's ``ax`` (one Axes or a
grid of them) or ``fig``, else a new pyplot-free figure. One helper for every layer that
draws (plot, the analysis views, identification), so they all take ``ax=`` alike."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from matplotlib.figure import Figure
    from numpy.typing import NDArray

__all__ = ["new_figure"]


def new_figure(
    nrows: int = 1, ncols: int = 1, *, fig: Figure | None = None,
    figsize: tuple[float, float] | None = None, ax: Any = None, **kw: Any,
) -> tuple[Figure, NDArray[np.object_]]:
    """A figure with a grid of axes, without pyplot's global state (safe headless).

    With ``ax`` — one :class:`~matplotlib.axes.Axes` for a one-cell grid, else
    ``nrows·ncols`` of them (a list or an array, row-major) — nothing is created: the
    axes are returned as the grid, with the figure of the first.
    """
    import numpy as np
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    if ax is not None:
        from ._validate import describe
        from .errors import ParameterError

        if fig is not None:
            raise ParameterError("fig, ax: expected one of them, got both")
        axes = np.empty(1, dtype=object)
        axes[0] = ax
        if not isinstance(ax, Axes):
            axes = np.asarray(ax, dtype=object).reshape(-1)
        if axes.size != nrows * ncols or not all(isinstance(a, Axes) for a in axes):
            raise ParameterError(f"ax: expected {nrows * ncols} matplotlib Axes ({nrows} × "
                                 f"{ncols}, row-major), got {describe(ax)}")
        return axes[0].figure, axes.reshape(nrows, ncols)
    fig = fig if fig is not None else Figure(figsize=figsize or (4.2 * ncols, 2.6 * nrows),
                                             layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes
