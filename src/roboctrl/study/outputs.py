"""The files of ``roboctrl sweep``: a sweep run and written into a folder.

:func:`write_sweep` writes ``samples.csv`` (one row per sample), ``summary.json``,
``heatmap.png`` (two scalar grid variables; with ``boundary = "alpha"`` the line
:math:`\\lambda_{min}(K_P) = \\alpha` drawn on it) and ``distribution.png`` (random
variables) into ``out``, and prints a summary. The sweep file is read by
:mod:`roboctrl.scenario.sweep`.
"""

from __future__ import annotations

import json
import os
import pathlib
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .engine import sweep
from .region import _alpha

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["write_sweep"]


def write_sweep(robot: RobotModel, law: Controller | Callable[..., Any], sweep_kw: dict,
                plot: dict, out: str | os.PathLike[str] = "sweep", *, scheduler: Any = None,
                progress: bool | dict[str, Any] = True) -> int:
    """Run :func:`~roboctrl.study.sweep` of ``law`` on ``robot``, write its files into ``out``
    and print a summary; return the exit status 0.

    ``sweep_kw`` are the keyword arguments of the sweep and ``plot`` the figure options
    (``metric``, ``boundary``), as :func:`roboctrl.scenario.sweep.load_sweep` returns them;
    ``scheduler`` is the address of a Dask scheduler (default: run locally).
    """
    res = sweep(robot, law, client=scheduler, progress=progress, **sweep_kw)
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    csv = out / "samples.csv"
    res.frame.to_csv(csv, index=False)
    written.append(csv)
    summary = res.summary()
    metric = plot["metric"] or ("converged" if "converged" in res.frame else "final_error")
    if metric not in res.frame.columns:
        metric = res.metrics[0]
    scalar_grid = [v.name for v in res.variables if v.values is not None and v.scalar]
    if len(scalar_grid) >= 2:
        x, y = scalar_grid[:2]
        boundary = label = None
        if plot["boundary"] == "alpha":
            a = _alpha(robot)
            summary["alpha"] = a
            index = {v.name: v.index for v in res.variables}
            i, j, Kp = index[x], index[y], law.Kp
            boundary = lambda X, Y: _lam_min(Kp, i, j, X, Y) - a  # noqa: E731
            label = f"λ_min = α = {a:.3g}"
        fig = res.heatmap(metric, x, y, boundary=boundary, boundary_label=label)
        units = _metric_units(robot, law)
        with_unit = lambda name: f"{name} [{units[name]}]" if units.get(name) else name  # noqa: E731
        fig.axes[0].set_xlabel(with_unit(x))
        fig.axes[0].set_ylabel(with_unit(y))
        fig.axes[-1].set_ylabel(with_unit(metric))  # the colour bar
        fig.savefig(out / "heatmap.png", dpi=96)
        written.append(out / "heatmap.png")
    if res.random_names:
        m = metric if metric not in ("converged", "diverged") else "final_error"
        if m not in res.frame.columns:
            m = next(c for c in res.metrics if c not in ("converged", "diverged", "t_diverged"))
        by = scalar_grid[0] if len(scalar_grid) == 1 and \
            res.frame[scalar_grid[0]].nunique() <= 6 else None
        fig = res.distribution(m, log=m in ("final_error", "rms_error"), by=by)
        fig.savefig(out / "distribution.png", dpi=96)
        written.append(out / "distribution.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    written.append(out / "summary.json")
    print(f"{'samples':>20}: {summary['samples']} ({res.executor}, "
          f"{summary['samples_per_second']:.1f} samples/s)")
    if "converged_fraction" in summary:
        print(f"{'converged':>20}: {100 * summary['converged_fraction']:.1f} %")
    print(f"{'diverged':>20}: {100 * summary['diverged_fraction']:.1f} %")
    if "alpha" in summary:
        print(f"{'alpha':>20}: {summary['alpha']:.6g}")
    units = _metric_units(robot, law)
    for k, v in summary.items():
        if isinstance(v, dict):
            u = f" {units[k]}" if units.get(k) else ""
            print(f"{k:>20}: median {v['median']:.4g}{u}, 5–95 % [{v['p05']:.4g}, "
                  f"{v['p95']:.4g}]{u}")
    for w in written:
        print(f"{'wrote':>20}: {w}")
    return 0


def _metric_units(robot: Any, law: Any) -> dict[str, str]:
    """The units of the built-in sweep metrics (a joint-space law's error in the joints'
    unit, a task-space one's in m) and of the hardware axes."""
    from ..simulation.tables import joint_units

    u = joint_units(robot)
    joint = getattr(getattr(law, "reference", None), "space", "joint") == "joint"
    err = u["position"] if joint else "m"
    return {"final_error": err, "rms_error": err, "settling_time": "s",
            "peak_torque": u["torque"], "t_diverged": "s", "control_period": "s",
            "torque_limit": u["torque"], "rate_limit": f"{u['torque']}/s" if u["torque"] else ""}


def _lam_min(Kp, i, j, X, Y):
    """λ_min of the template ``Kp`` with its diagonal entries ``i, j`` set to ``X, Y``."""
    import numpy as np

    X, Y = np.broadcast_arrays(np.asarray(X, float), np.asarray(Y, float))
    K = np.broadcast_to(np.asarray(Kp, float), X.shape + np.shape(Kp)).copy()
    K[..., i, i], K[..., j, j] = X, Y
    return np.linalg.eigvalsh(K)[..., 0]
