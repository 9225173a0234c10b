"""Studies at scale: gain sweeps and Monte-Carlo robustness, locally or on a Dask cluster.

:func:`sweep` runs a law over a grid and/or random samples of gains and of the true
robot's parameters and returns a :class:`StudyResult` (a pandas table of metrics per
sample, an xarray view of grids, plots). Dask is imported only when a ``client`` is given.
"""

from .._deprecated import lazy_exports_with_moved

_LAZY = {
    "sweep": ".engine",
    "prepare": ".engine",
    "run_chunk": ".engine",
    "StudyResult": ".engine",
    "StudySpec": ".engine",
    "METRICS": ".engine",
    "Distribution": ".distributions",
    "normal": ".distributions",
    "uniform": ".distributions",
    "lognormal": ".distributions",
    "relative": ".distributions",
    "heatmap": ".plots",
    "distribution": ".plots",
    "kp_convergence_region": ".region",
    "KpRegion": ".region",
    "write_sweep": ".outputs",
}
# moved to roboctrl.scenario.sweep (files are read there); the module's shim warns
_MOVED = {"run_sweep_file": ".cli", "load_sweep": ".cli"}
__getattr__, __dir__ = lazy_exports_with_moved(__name__, _LAZY, _MOVED)

__all__ = [*_LAZY]
