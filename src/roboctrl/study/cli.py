"""``roboctrl sweep FILE.toml``: a scenario file plus a ``[sweep]`` section.

.. code-block:: toml

    [robot]                 # as in a scenario file (roboctrl.scenario)
    model = "2r"
    [law]                   # the template law: swept gains replace its values
    type = "PDGravityCompensation"
    Kp = 50.0
    Kd = 8.0
    q_d = [0.0, 0.0]
    [simulation]            # t_final, q0 (required), dq0, dt, backend, state_bound
    t_final = 8.0
    q0 = [-1.5708, 0.0]

    [sweep]
    samples = 20            # random draws per grid point (with distributions)
    seed = 0
    chunk_size = 256
    metrics = ["final_error", "settling_time", "peak_torque"]   # default: all
    settle_rel = 0.02       # settling threshold relative to ‖e(0)‖ (and settle_abs)
    converge_tol = 1e-3     # converged: ‖e(t_f)‖ ≤ converge_tol
    plot_metric = "converged"
    boundary = "alpha"      # draw λ_min(K_P) = α on the heat map (gains Kp1, Kp2)
    [sweep.gains]           # name = [grid values] or {dist = ..., ...}
    Kp1 = [2.0, 10.0, 40.0]
    Kp2 = [2.0, 10.0, 40.0]
    [sweep.perturbations]   # parameters of the TRUE robot (the law keeps its model)
    m2 = {dist = "relative", fraction = 0.2}
    l1 = {dist = "normal", mean = 1.0, std = 0.02}

Writes ``samples.csv`` (one row per sample), ``summary.json``, ``heatmap.png`` (two scalar
grid variables) and ``distribution.png`` (random variables) into ``out``; prints a summary.
"""

from __future__ import annotations

import json
import pathlib

from ..errors import ParameterError
from ..scenario import ScenarioError, build_scenario, parse_toml
from .distributions import from_spec

__all__ = ["run_sweep_file", "load_sweep"]

_SWEEP_KEYS = {"gains", "perturbations", "samples", "seed", "chunk_size", "metrics",
               "settle_rel", "settle_abs", "converge_tol", "plot_metric", "boundary"}
_SIM_OK = {"t_final", "q0", "dq0", "dt", "backend", "state_bound", "method"}
_NUMBER_KEYS = ("settle_rel", "settle_abs", "converge_tol")
_INT_KEYS = ("samples", "seed", "chunk_size")


def _variables(path: str, table) -> dict:
    if not isinstance(table, dict):
        raise ScenarioError(f"{path}: expected a table of name = [values] or {{dist = ...}}, got "
                            f"{table!r}")
    out = {}
    for name, spec in table.items():
        where = f"{path}.{name}"
        if isinstance(spec, dict):
            try:
                out[name] = from_spec(where, spec)
            except ParameterError as exc:
                raise ScenarioError(str(exc)) from None
        elif isinstance(spec, list):
            if not spec:
                raise ScenarioError(f"{where}: empty grid; expected at least one value")
            out[name] = spec
        else:
            raise ScenarioError(f"{where}: expected a list of values (a grid) or a table "
                                f"{{dist = \"normal\" | \"uniform\" | \"lognormal\" | "
                                f"\"relative\", ...}}, got {spec!r}")
    return out


def load_sweep(path):
    """Parse and validate a sweep file; returns ``(scenario, keyword arguments of sweep, plot options)``.

    Every problem is a :class:`~roboctrl.scenario.ScenarioError` with its key path, raised
    before anything is simulated.
    """
    from .engine import prepare

    path = pathlib.Path(path)
    spec = parse_toml(path)
    table = spec.pop("sweep", None)
    if not isinstance(table, dict):
        raise ScenarioError("sweep: missing section [sweep]" if table is None else
                            f"sweep: expected a table [sweep], got {table!r}")
    for k in table:
        if k not in _SWEEP_KEYS:
            raise ScenarioError(f"sweep.{k}: unknown key; expected some of {sorted(_SWEEP_KEYS)}")
    sc = build_scenario(spec, base_dir=path.parent)
    sim = dict(sc.simulation)
    for k in sim:
        if k not in _SIM_OK:
            raise ScenarioError(f"simulation.{k}: not supported in a sweep; expected some of "
                                f"{sorted(_SIM_OK)}")
    if sim.pop("method", "rk4") != "rk4":
        raise ScenarioError("simulation.method: a sweep runs fixed-step \"rk4\"")
    kw = {"gains": _variables("sweep.gains", table.get("gains", {})),
          "perturbations": _variables("sweep.perturbations", table.get("perturbations", {}))}
    if not kw["gains"] and not kw["perturbations"]:
        raise ScenarioError("sweep: nothing to sweep; give [sweep.gains] and/or "
                            "[sweep.perturbations]")
    for k in _INT_KEYS:
        if k in table:
            v = table[k]
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "seed" else 1):
                raise ScenarioError(f"sweep.{k}: expected a {'non-negative' if k == 'seed' else 'positive'} "
                                    f"integer, got {v!r}")
            kw[k] = v
    for k in _NUMBER_KEYS:
        if k in table:
            v = table[k]
            if isinstance(v, bool) or not isinstance(v, int | float) or v < 0:
                raise ScenarioError(f"sweep.{k}: expected a non-negative number, got {v!r}")
            kw[k] = float(v)
    if "metrics" in table:
        m = table["metrics"]
        if not isinstance(m, list) or not m or not all(isinstance(x, str) for x in m):
            raise ScenarioError(f"sweep.metrics: expected a non-empty list of names, got {m!r}")
        kw["metrics"] = m
    plot = {"metric": table.get("plot_metric"), "boundary": table.get("boundary")}
    if plot["boundary"] not in (None, "alpha"):
        raise ScenarioError(f"sweep.boundary: expected \"alpha\", got {plot['boundary']!r}")
    kw.update(t_final=sim.pop("t_final"), q0=sim.pop("q0"), dq0=sim.pop("dq0", None), **sim)
    try:
        spec = prepare(sc.robot, sc.law, **kw)
    except (ValueError, TypeError) as exc:
        msg = str(exc).splitlines()[0]
        head = msg.split(":", 1)[0]
        top = head.split(".", 1)[0]
        if top in ("gains", "perturbations", "samples", "metrics", "seed", "chunk_size",
                   *_NUMBER_KEYS):
            raise ScenarioError(f"sweep.{msg}") from None
        raise ScenarioError(f"sweep: {msg}") from None
    if plot["metric"] is not None and not isinstance(plot["metric"], str):
        raise ScenarioError(f"sweep.plot_metric: expected a metric name, got {plot['metric']!r}")
    if plot["boundary"] == "alpha":
        # the heat map's axes are the first two scalar grid variables: the line
        # λ_min(K_P) = α lives in their plane only when they are diagonal entries of K_P
        axes = [v for v in spec.variables if v.values is not None and v.scalar][:2]
        if len(axes) < 2 or any(v.base != "Kp" or v.index is None for v in axes):
            raise ScenarioError(f"sweep.boundary: \"alpha\" draws λ_min(K_P) = α over the "
                                f"first two grid gains, which must be diagonal entries of Kp "
                                f"(Kp1, Kp2, …); got {[v.name for v in axes]}")
    return sc, kw, plot


def run_sweep_file(path, out="sweep", scheduler=None, progress=True) -> int:
    """Run the sweep file ``path``; write its outputs into ``out``; return the exit status 0.

    ``scheduler`` is the address of a Dask scheduler (default: run locally).
    """
    from .engine import sweep
    from .region import _alpha

    sc, kw, plot = load_sweep(path)
    res = sweep(sc.robot, sc.law, client=scheduler, progress=progress, **kw)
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
            a = _alpha(sc.robot)
            summary["alpha"] = a
            index = {v.name: v.index for v in res.variables}
            i, j, Kp = index[x], index[y], sc.law.Kp
            boundary = lambda X, Y: _lam_min(Kp, i, j, X, Y) - a  # noqa: E731
            label = f"λ_min = α = {a:.3g}"
        fig = res.heatmap(metric, x, y, boundary=boundary, boundary_label=label)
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
    for k, v in summary.items():
        if isinstance(v, dict):
            print(f"{k:>20}: median {v['median']:.4g}, 5–95 % [{v['p05']:.4g}, {v['p95']:.4g}]")
    for w in written:
        print(f"{'wrote':>20}: {w}")
    return 0


def _lam_min(Kp, i, j, X, Y):
    """λ_min of the template ``Kp`` with its diagonal entries ``i, j`` set to ``X, Y``."""
    import numpy as np

    X, Y = np.broadcast_arrays(np.asarray(X, float), np.asarray(Y, float))
    K = np.broadcast_to(np.asarray(Kp, float), X.shape + np.shape(Kp)).copy()
    K[..., i, i], K[..., j, j] = X, Y
    return np.linalg.eigvalsh(K)[..., 0]
