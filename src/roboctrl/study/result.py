"""The result of a study: :class:`StudyResult`, a table of metrics per sample."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._optional import require

if TYPE_CHECKING:
    import xarray as xr
    from matplotlib.figure import Figure

__all__ = ["StudyResult"]


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Metrics per sample of a study.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per sample: ``sample``, ``grid`` (grid point), ``draw`` (random draw), a
        column per variable (its value; for non-scalar grid values, the position in the
        list of ``values``) and a column per metric.
    variables : tuple of Variable
    metrics : tuple of str
    draws : int
        Random draws per grid point.
    executor : str
        ``"local"``, ``"local-processes"`` or ``"dask"``.
    wall_time : float
        Seconds for the whole study.
    """

    frame: object
    variables: tuple
    metrics: tuple
    draws: int
    executor: str
    wall_time: float
    settings: dict = field(default_factory=dict)

    @property
    def grid_names(self) -> tuple:
        return tuple(v.name for v in self.variables if v.values is not None)

    @property
    def random_names(self) -> tuple:
        return tuple(v.name for v in self.variables if v.values is None)

    def __len__(self):
        return len(self.frame)

    @property
    def samples_per_second(self) -> float:
        return len(self.frame) / self.wall_time if self.wall_time > 0 else float("inf")

    def diverged_fraction(self) -> float:
        return float(np.mean(self.frame["diverged"])) if len(self.frame) else 0.0

    def to_xarray(self) -> xr.Dataset:
        """An :class:`xarray.Dataset` of the metrics over the grid variables (and ``draw``)."""
        require("xarray", "StudyResult.to_xarray")  # pandas' to_xarray imports it
        dims = list(self.grid_names) + ["draw"]
        df = self.frame.set_index(dims)
        cols = [c for c in self.frame.columns if c not in dims and c not in
                ("sample", "grid")]
        return df[cols].to_xarray()

    def summary(self) -> dict:
        """Counts, the diverged fraction and quantiles of the numeric metrics."""
        df = self.frame
        out = {"samples": int(len(df)), "diverged_fraction": self.diverged_fraction(),
               "wall_time": float(self.wall_time), "samples_per_second": self.samples_per_second,
               "executor": self.executor}
        if "converged" in df:
            out["converged_fraction"] = float(np.mean(df["converged"]))
        for m in self.metrics:
            if m in ("diverged", "converged", "t_diverged"):
                continue
            x = df[m].to_numpy(float)
            x = x[np.isfinite(x)]
            if len(x):
                out[m] = {"median": float(np.median(x)), "p05": float(np.quantile(x, 0.05)),
                          "p95": float(np.quantile(x, 0.95)), "max": float(x.max())}
        return out

    def heatmap(self, metric: str, x: str | None = None, y: str | None = None,
                **kw: Any) -> Figure:
        """See :func:`roboctrl.study.plots.heatmap`."""
        from .plots import heatmap

        return heatmap(self, metric, x=x, y=y, **kw)

    def distribution(self, metric: str, **kw: Any) -> Figure:
        """See :func:`roboctrl.study.plots.distribution`."""
        from .plots import distribution

        return distribution(self, metric, **kw)


def _frame(spec, parts):
    pd = require("pandas", "sweep")

    cols = {c: np.concatenate([p[c] for p in parts]) if parts else np.empty(0)
            for c in spec.columns}
    df = pd.DataFrame(cols)
    for c in ("sample", "grid", "draw"):
        df[c] = df[c].astype(np.int64)
    for v in spec.variables:
        if not v.scalar:
            df[v.name] = df[v.name].astype(np.int64)
    for c in ("diverged", "converged"):
        if c in df:
            df[c] = df[c].astype(bool)
    return df
