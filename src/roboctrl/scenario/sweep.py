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
    [sweep.hardware]        # the lab as an axis: control_period (a sample rate),
    control_period = [0.001, 0.01]   # torque_limit, rate_limit (of [actuator])

The scenario's [control], [actuator], [sensor] and [joint_limits] apply to every run (a
noisy [sensor] gives each sample its own noise stream).

:func:`load_sweep` checks every key (errors start with the key path) before anything is
simulated; :func:`run_sweep_file` then runs the sweep and writes its outputs with
:func:`roboctrl.study.outputs.write_sweep`.
"""

from __future__ import annotations

import os
import pathlib
from typing import TYPE_CHECKING, Any

from ..errors import ParameterError
from ..study.distributions import from_spec
from ..study.engine import prepare
from ..study.outputs import write_sweep
from .build import (
    BAD_VALUE,
    ScenarioError,
    _first_line,
    _fmt,
    _is_number,
    _k,
    build_scenario,
    parse_toml,
    refuse_overwrite,
)

if TYPE_CHECKING:
    from .build import Scenario

__all__ = ["run_sweep_file", "load_sweep"]

_SWEEP_KEYS = {"gains", "perturbations", "hardware", "samples", "seed", "chunk_size", "metrics",
               "settle_rel", "settle_abs", "converge_tol", "plot_metric", "boundary"}
_SIM_OK = {"t_final", "q0", "dq0", "dt", "backend", "state_bound", "method"}
_NUMBER_KEYS = ("settle_rel", "settle_abs", "converge_tol")
_INT_KEYS = ("samples", "seed", "chunk_size")
MAX_SAMPLES = 10**6  # runs of one sweep (grid points × random draws)


def _variables(path: str, table) -> dict:
    if not isinstance(table, dict):
        raise ScenarioError(f"{path}: expected a table of name = [values] or {{dist = ...}}, got "
                            f"{_fmt(table)}")
    out = {}
    for name, spec in table.items():
        where = f"{path}.{_k(name)}"
        if not name.isidentifier():
            raise ScenarioError(f"{where}: expected the name of a gain or a parameter (Kp, Kp1, "
                                f"m2, …)")
        if isinstance(spec, dict):
            odd = next((k for k in spec if not k.isidentifier()), None)
            if odd is not None:  # (a name from_spec would print unquoted)
                raise ScenarioError(f"{where}.{_k(odd)}: unknown key of a distribution")
            if not isinstance(spec.get("dist"), str):
                raise ScenarioError(f"{where}.dist: expected the name of a distribution "
                                    f"(\"normal\", \"uniform\", \"lognormal\", \"relative\"), got "
                                    f"{_fmt(spec.get('dist'))}")
            try:
                out[name] = from_spec(where, spec)
            except ParameterError as exc:  # (its message starts with the key path)
                raise ScenarioError(_first_line(exc)) from None
            except BAD_VALUE as exc:
                raise ScenarioError(f"{where}: {_first_line(exc)}") from None
        elif isinstance(spec, list):
            if not spec:
                raise ScenarioError(f"{where}: empty grid; expected at least one value")
            out[name] = spec
        else:
            raise ScenarioError(f"{where}: expected a list of values (a grid) or a table "
                                f"{{dist = \"normal\" | \"uniform\" | \"lognormal\" | "
                                f"\"relative\", ...}}, got {_fmt(spec)}")
    return out


def load_sweep(path: str | os.PathLike[str]) -> tuple[Scenario, dict[str, Any], dict[str, Any]]:
    """Parse and validate a sweep file; returns ``(scenario, keyword arguments of sweep, plot options)``.

    Every problem is a :class:`~roboctrl.scenario.ScenarioError` with its key path, raised
    before anything is simulated.
    """
    path = pathlib.Path(path)
    spec = parse_toml(path)
    table = spec.pop("sweep", None)
    if not isinstance(table, dict):
        raise ScenarioError("sweep: missing section [sweep]" if table is None else
                            f"sweep: expected a table [sweep], got {_fmt(table)}")
    for k in table:
        if k not in _SWEEP_KEYS:
            raise ScenarioError(f"sweep.{_k(k)}: unknown key; expected some of {sorted(_SWEEP_KEYS)}")
    sc = build_scenario(spec, base_dir=path.parent)
    sim = dict(sc.simulation)
    lab = {k: sim.pop(k) for k in ("control_period", "control_delay", "actuator", "sensor",
                                   "joint_limits") if k in sim}
    for k in sim:
        if k not in _SIM_OK:
            raise ScenarioError(f"simulation.{_k(k)}: not supported in a sweep; expected some of "
                                f"{sorted(_SIM_OK)}")
    if sim.pop("method", "rk4") != "rk4":
        raise ScenarioError("simulation.method: a sweep runs fixed-step \"rk4\"")
    kw = {"gains": _variables("sweep.gains", table.get("gains", {})),
          "perturbations": _variables("sweep.perturbations", table.get("perturbations", {})),
          "hardware": _variables("sweep.hardware", table.get("hardware", {})), **lab}
    if not kw["gains"] and not kw["perturbations"] and not kw["hardware"]:
        raise ScenarioError("sweep: nothing to sweep; give [sweep.gains], "
                            "[sweep.perturbations] and/or [sweep.hardware]")
    for k in _INT_KEYS:
        if k in table:
            v = table[k]
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "seed" else 1):
                raise ScenarioError(f"sweep.{k}: expected a {'non-negative' if k == 'seed' else 'positive'} "
                                    f"integer, got {_fmt(v)}")
            kw[k] = v
    for k in _NUMBER_KEYS:
        if k in table:
            v = table[k]
            if not _is_number(v) or v < 0:
                raise ScenarioError(f"sweep.{k}: expected a non-negative number, got {_fmt(v)}")
            kw[k] = float(v)
    if "metrics" in table:
        m = table["metrics"]
        if not isinstance(m, list) or not m or not all(isinstance(x, str) for x in m):
            raise ScenarioError(f"sweep.metrics: expected a non-empty list of names, got {_fmt(m)}")
        kw["metrics"] = m
    plot = {"metric": table.get("plot_metric"), "boundary": table.get("boundary")}
    if plot["boundary"] not in (None, "alpha"):
        raise ScenarioError(f"sweep.boundary: expected \"alpha\", got {_fmt(plot['boundary'])}")
    kw.update(t_final=sim.pop("t_final"), q0=sim.pop("q0"), dq0=sim.pop("dq0", None), **sim)
    try:
        spec = prepare(sc.robot, sc.law, **kw)
    except BAD_VALUE as exc:
        msg = _first_line(exc)
        head = msg.split(":", 1)[0]
        top = head.split(".", 1)[0]
        if top in ("gains", "perturbations", "hardware", "samples", "metrics", "seed", "chunk_size",
                   *_NUMBER_KEYS):
            raise ScenarioError(f"sweep.{msg}") from None
        raise ScenarioError(f"sweep: {msg}") from None
    if spec.n_samples > MAX_SAMPLES:
        raise ScenarioError(f"sweep.samples: {spec.n_samples:.3g} runs (grid points × samples); "
                            f"expected at most {MAX_SAMPLES:.0e}")
    if plot["metric"] is not None and not isinstance(plot["metric"], str):
        raise ScenarioError(f"sweep.plot_metric: expected a metric name, got {_fmt(plot['metric'])}")
    if plot["boundary"] == "alpha":
        # the heat map's axes are the first two scalar grid variables: the line
        # λ_min(K_P) = α lives in their plane only when they are diagonal entries of K_P
        axes = [v for v in spec.variables if v.values is not None and v.scalar][:2]
        if len(axes) < 2 or any(v.base != "Kp" or v.index is None for v in axes):
            raise ScenarioError(f"sweep.boundary: \"alpha\" draws λ_min(K_P) = α over the "
                                f"first two grid gains, which must be diagonal entries of Kp "
                                f"(Kp1, Kp2, …); got {[v.name for v in axes]}")
    return sc, kw, plot


#: the files a sweep writes into its folder (roboctrl.study.outputs.write_sweep)
SWEEP_FILES = ("samples.csv", "summary.json", "heatmap.png", "distribution.png")


def run_sweep_file(path: str | os.PathLike[str], out: str | os.PathLike[str] = "sweep", scheduler: Any = None,
                   progress: bool | dict[str, Any] = True, *, force: bool = True) -> int:
    """Run the sweep file ``path``; write its outputs into ``out``; return the exit status 0.

    ``scheduler`` is the address of a Dask scheduler (default: run locally). With
    ``force=False`` a file of a previous sweep in ``out`` is refused (checked after the
    file is validated, before anything runs).
    """
    sc, kw, plot = load_sweep(path)
    refuse_overwrite([("--out", pathlib.Path(out) / name) for name in SWEEP_FILES], force)
    try:
        return write_sweep(sc.robot, sc.law, kw, plot, out, scheduler=scheduler,
                           progress=progress)
    except ArithmeticError as exc:  # a drawn robot or gain beyond what a float holds
        raise ScenarioError(f"sweep: a run failed on its values: {_first_line(exc)}; expected "
                            f"[sweep.gains] and [sweep.perturbations] of physical size") from None
