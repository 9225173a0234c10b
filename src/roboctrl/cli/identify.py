"""``roboctrl identify FILE.toml``: dynamic identification from a simulated experiment.

The file's sections (each key checked, a bad value reported with its key path):

- ``[robot]`` — the simulated robot, as in a scenario file (``model = "2r"``, ``"3r"``,
  ``"ur5"``, a ``.urdf`` path, with the 2R's parameters);
- ``[limits]`` — ``q_min``, ``q_max``, ``dq_max``, ``ddq_max`` of the excitation (a number
  or one per joint);
- ``[excitation]`` — ``harmonics``, ``period`` [s], ``samples``, ``maxiter``, ``seed``
  (each optional; the section marks the file as an identification file);
- ``[sensing]`` (optional; absent: noise-free data) — ``counts_per_rev``, ``q_noise``,
  ``tau_noise``, ``cutoff`` [Hz], ``order``, ``seed``, ``decimate``;
- ``[estimator]`` (optional) — ``method = "wls"`` or ``"ols"``, ``validation_seed``;
- ``[simulation]`` (optional) — ``dt``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
from typing import Any

__all__ = ["cmd_identify", "identify_file"]

_SECTIONS = {
    "robot": None,
    "limits": {"q_min": "joint", "q_max": "joint", "dq_max": "joint", "ddq_max": "joint"},
    "excitation": {"harmonics": "int", "period": "number", "samples": "int", "maxiter": "int",
                   "seed": "int"},
    "sensing": {"counts_per_rev": "int", "q_noise": "number", "tau_noise": "joint",
                "cutoff": "number", "order": "int", "seed": "int", "decimate": "int"},
    "estimator": {"method": "string", "validation_seed": "int"},
    "simulation": {"dt": "number"},
}
_RANGES = {  # integer keys: (smallest, largest)
    "excitation.harmonics": (2, 20), "excitation.samples": (4, 5000),
    "excitation.maxiter": (0, 10000), "excitation.seed": (0, 2**32 - 1),
    "sensing.counts_per_rev": (1, 2**40), "sensing.order": (1, 10),
    "sensing.seed": (0, 2**32 - 1), "sensing.decimate": (1, 10**6),
    "estimator.validation_seed": (0, 2**32 - 1),
}


def _values(section: str, table: dict, n: int) -> dict:
    from ..scenario.build import ScenarioError, _check, _fmt, _k

    keys = _SECTIONS[section]
    out = {}
    for key, value in table.items():
        where = f"{section}.{_k(key)}"
        if key not in keys:
            raise ScenarioError(f"{where}: unknown key; expected some of {sorted(keys)}")
        kind = keys[key]
        if kind == "joint":
            if isinstance(value, list):
                v = _check(where, value, "vector")
                if len(v) != n:
                    raise ScenarioError(f"{where}: expected {n} values (one per joint), got {len(v)}")
                out[key] = v
            else:
                out[key] = _check(where, value, "number")
        else:
            out[key] = _check(where, value, kind)
        if kind == "int" and where in _RANGES:
            lo, hi = _RANGES[where]
            if not lo <= out[key] <= hi:
                raise ScenarioError(f"{where}: expected an integer from {lo} to {hi}, got "
                                    f"{_fmt(value)}")
        if kind == "number" and key in ("period", "dt", "cutoff") and out[key] <= 0:
            raise ScenarioError(f"{where}: expected a positive number, got {_fmt(value)}")
    return out


def identify_file(path: str | pathlib.Path) -> Any:
    """Read, check and run an identification file; the ``Identification``."""
    from ..errors import SimulationError
    from ..identification import Limits, Sensing, identify
    from ..scenario.build import BAD_VALUE, ScenarioError, _first_line, _k, _robot, _table, parse_toml

    path = pathlib.Path(path)
    spec = parse_toml(path)
    for k in spec:
        if k not in _SECTIONS:
            raise ScenarioError(f"{_k(k)}: unknown section or key; expected some of "
                                f"{sorted(_SECTIONS)}")
    robot = _robot(_table(spec, "robot", True), path.parent)
    n = robot.n
    lim = _values("limits", _table(spec, "limits", True), n)
    for req in ("q_min", "q_max", "dq_max", "ddq_max"):
        if req not in lim:
            raise ScenarioError(f"limits.{req}: missing")
    exc = _values("excitation", _table(spec, "excitation", True), n)
    sensing_t = _table(spec, "sensing", False)
    sens = _values("sensing", sensing_t, n)
    est = _values("estimator", _table(spec, "estimator", False), n)
    sim = _values("simulation", _table(spec, "simulation", False), n)
    method = est.get("method", "wls")
    if method not in ("ols", "wls"):
        raise ScenarioError(f"estimator.method: expected \"ols\" or \"wls\", got {method!r}")
    dt = sim.get("dt", 1e-3)
    if dt > 0.05:
        raise ScenarioError(f"simulation.dt: expected at most 0.05 s, got {dt!r}")
    period = exc.get("period", 10.0)
    if period / dt > 2e6:
        raise ScenarioError(f"excitation.period: expected at most 2e6 steps of simulation.dt, got "
                            f"{period!r} s at dt = {dt!r} s")
    try:
        limits = Limits(n=n, **lim)
    except BAD_VALUE as e:
        raise ScenarioError(_first_line(e)) from None
    sensing = None
    if "sensing" in spec:
        if "tau_noise" in sens and isinstance(sens["tau_noise"], list):
            sens["tau_noise"] = tuple(sens["tau_noise"])
        try:
            sensing = Sensing(**sens)
        except BAD_VALUE as e:
            raise ScenarioError(_first_line(e)) from None
    try:
        return identify(robot, limits, sensing=sensing, method=method,
                        harmonics=exc.get("harmonics", 5), period=period,
                        samples=exc.get("samples", 100), maxiter=exc.get("maxiter", 100),
                        seed=exc.get("seed", 0), dt=dt,
                        validation_seed=est.get("validation_seed", 1))
    except SimulationError:
        raise
    except BAD_VALUE as e:  # a refusal by the pipeline (its message names the argument)
        msg = _first_line(e)
        head = msg.split(":", 1)[0]
        if head.startswith(("limits.", "sensing.")) or head == "limits":
            raise ScenarioError(msg) from None
        for section in ("excitation", "simulation"):
            if head in _SECTIONS[section]:
                raise ScenarioError(f"{section}.{msg}") from None
        raise ScenarioError(f"excitation: {msg}") from None


def cmd_identify(args: argparse.Namespace) -> int:
    """Run ``roboctrl identify``; print the summary (or JSON / Markdown), write a report."""
    from ..scenario.build import refuse_overwrite

    outputs = [(f"--{k}", getattr(args, k)) for k in ("report", "plot") if getattr(args, k)]
    refuse_overwrite(outputs, args.force)
    res = identify_file(args.file)
    if args.json:
        from .commands import _json_safe

        print(json.dumps(_json_safe({**res.summary(), "names": list(res.base.base_names),
                                     "estimate": res.estimate.beta.tolist(),
                                     "std": res.estimate.std.tolist()}), indent=2))
    elif args.markdown:
        print(res.to_markdown())
    else:
        s = res.summary()
        print(f"base parameters: {s['rank']} of {s['parameters']}")
        print(f"excitation condition number: {s['condition_initial']:.4g} -> {s['condition']:.4g}"
              f" (largest use of a limit {s['limit_ratio']:.3f})")
        width = max(len(x) for x in res.base.base_names)
        for k, name in enumerate(res.base.base_names):
            true = "" if res.true_beta is None else f"   true {res.true_beta[k]: .6g}"
            print(f"  {name:<{width}}  {res.estimate.beta[k]: .6g} ± {res.estimate.std[k]:.3g}"
                  f"{true}")
        print("held-out torque RMS per joint [N m]: "
              + ", ".join(f"{x:.4g}" for x in s["rms"]))
    if args.plot:
        pathlib.Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        res.prediction.plot().savefig(args.plot, dpi=96)
    if args.report:
        from ..report.document import Report
        from ..report.tour_identification import identification_section

        rep = Report(f"Dynamic identification: {pathlib.Path(args.file).name}")
        identification_section(rep.section("Dynamic identification"), res)
        out = pathlib.Path(args.report)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix == ".md":
            out.write_text(rep.to_markdown(out.parent / f"{out.stem}_figures",
                                           prefix=f"{out.stem}_figures"))
        else:
            out.write_text(rep.to_html())
    return 0
