"""The subcommands of ``roboctrl``; each returns an exit status."""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

__all__ = [
    "cmd_tour", "cmd_simulate", "cmd_check", "cmd_derive", "cmd_analyse_force", "cmd_sweep",
    "cmd_time_scaling", "cmd_contact_force", "cmd_redundancy", "cmd_jerk", "cmd_lyapunov",
]


def cmd_tour(args: argparse.Namespace) -> int:
    from ..errors import ParameterError
    from ..report.tour import run_tour

    if args.jobs is not None and args.jobs < 1:
        raise ParameterError(f"--jobs: expected a positive number of worker processes, got "
                             f"{args.jobs}")
    try:
        # this process owns the fork server it starts (it exits after the tour)
        start = "forkserver" if sys.platform.startswith("linux") else "spawn"
        return run_tour(out=args.out, robot=args.robot, progress=not args.quiet,
                        jobs=args.jobs, only=args.only, start_method=start)
    except ParameterError as exc:  # run_tour names its argument only=; here it is --only
        head, sep, rest = str(exc).partition(" matches no section")
        if sep and head.startswith("only = "):
            raise ParameterError(f"--only: {head[len('only = '):]}{sep}{rest}") from None
        raise


def _short(path) -> str:
    from .._validate import elide

    return repr(elide(str(path), 160))


def _outputs(sc, plot):
    """The files ``roboctrl simulate`` writes, by key path or option."""
    out = {f"output.{k}": (k, p) for k, p in sc.output.items()}
    if plot:
        out["--plot"] = ("plot", pathlib.Path(plot))
    return out


def _json_safe(x):
    """``x`` for strict JSON: NaN and infinities become null."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _write_outputs(result, outputs: dict, extra: dict | None = None) -> list[str]:
    """Write ``result`` to ``outputs`` (key path → (kind, path)); the paths written.
    ``extra`` entries are added to the JSON summary (the divergence of a partial run)."""
    from ..errors import RoboctrlError
    from ..scenario import ScenarioError
    from ..scenario.build import _first_line

    written = []
    for where, (kind, path) in outputs.items():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if kind == "plot":
                from ..plot import plot_result

                plot_result(result).savefig(path, dpi=96)
            elif kind == "csv":
                result.to_dataframe().to_csv(path, index=False)
            elif kind == "json":
                summary = _json_safe({**result.summary(), **(extra or {})})
                path.write_text(json.dumps(summary, indent=2, allow_nan=False))
            elif kind == "gif":
                from ..plot.animation import arm_gif

                path.write_bytes(arm_gif(result))
            elif kind == "html":
                result.animate(path)
        except RoboctrlError:
            raise
        except (OSError, ValueError) as exc:  # a folder, no permission, unknown image format
            raise ScenarioError(f"{where}: cannot write {_short(path)}: "
                                f"{_first_line(exc)}") from None
        written.append(str(path))
    return written


def _run(sc):
    """``sc.run()``; a refusal of the simulation's arguments names the [simulation] key
    (``simulation.disturbance: …``), a divergence stays a SimulationError (exit 1)."""
    from ..errors import SimulationError
    from ..scenario import ScenarioError
    from ..scenario.build import _SIM_KEYS, _first_line

    try:
        return sc.run()
    except (SimulationError, ScenarioError):
        raise
    except ValueError as exc:
        msg = _first_line(exc)
        head, _, rest = msg.partition(":")
        if rest and head in _SIM_KEYS:
            raise ScenarioError(f"simulation.{msg}") from None
        raise ScenarioError(f"simulation: {msg}") from None


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..errors import RoboctrlError, SimulationError
    from ..scenario import load_scenario
    from ..scenario.build import _first_line, refuse_overwrite

    sc = load_scenario(args.file, output_dir=args.out)
    outputs = _outputs(sc, args.plot)
    animate = getattr(args, "animate", None)
    if animate is not None:  # --animate [HTML]: by default beside the other outputs
        src = pathlib.Path(args.file)
        outputs["--animate"] = ("html", pathlib.Path(animate) if animate else
                                pathlib.Path(args.out or src.parent) / (src.stem + ".html"))
    refuse_overwrite([(k, p) for k, (_, p) in outputs.items() if k != "--plot"], args.force,
                     hint=" (or --out DIR to write elsewhere)")
    refuse_overwrite([("--plot", p) for k, (_, p) in outputs.items() if k == "--plot"],
                     args.force)
    try:
        result = _run(sc)
    except SimulationError as exc:
        # a divergence: the outputs of the part of the run that completed, then exit 1
        if outputs and getattr(exc, "result", None) is not None:
            try:
                diverged = {"diverged": _first_line(exc), "t_diverged": exc.time}
                for w in _write_outputs(exc.result, outputs, diverged):
                    print(f"       wrote: {w} (the run up to the divergence)")
            except (RoboctrlError, ValueError) as failed:
                print(f"     warning: the partial run was not written: {_first_line(failed)}")
        raise
    summary = {"law": type(sc.law).__name__, **result.summary(), "backend": result.backend}
    if result.backend_reason:  # why not the compiled path: the part, or the option
        summary["backend_reason"] = result.backend_reason
    if "actuator" in sc.spec and result.saturated_time is not None:  # seconds clipped, per joint
        summary["saturated_time"] = [float(x) for x in result.saturated_time.ravel()]
    written = _write_outputs(result, outputs)
    if args.json:
        print(json.dumps(_json_safe({**summary, "written": written, "warnings": result.warnings}),
                         indent=2))
    else:
        from ..simulation.tables import summary_units

        units = summary_units(result)
        for k, v in summary.items():
            unit = f" {units[k]}" if units.get(k) and isinstance(v, float) and math.isfinite(v) else ""
            if isinstance(v, list):  # per joint
                v = ", ".join(f"{x:.6g}" for x in v) + (f" {units[k]}" if units.get(k) else "")
            print(f"{k:>12}: {v:.6g}{unit}" if isinstance(v, float) else f"{k:>12}: {v}")
        for w in result.warnings:
            print(f"     warning: {w}")
        for w in written:
            print(f"       wrote: {w}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from ..analysis import check_conditions
    from ..scenario import load_scenario

    sc = load_scenario(args.file)
    report = check_conditions(sc.law, sc.robot)
    print(report.to_markdown() if args.markdown else report.to_text())
    return 0


MAX_DH_ROWS = 6   # joints of a robot file (the symbolic derivation grows fast with them)
MAX_SYMBOL = 40   # characters of a symbol name


def _robot_file(path):
    """A DH robot file: ``[[dh]]`` rows (type, a, alpha, d, theta), ``[[link]]`` tables
    (mass, com, inertia, damping; numbers or symbol names) and an optional ``gravity``."""
    import sympy as sp

    from ..scenario.build import ScenarioError, _fmt, _is_number, _k, parse_toml

    spec = parse_toml(path)
    for k in spec:
        if k not in ("dh", "link", "gravity", "name"):
            raise ScenarioError(f"{_k(k)}: unknown key; expected dh, link, gravity, name")
    rows = spec.get("dh")
    if not isinstance(rows, list) or not rows:
        raise ScenarioError("dh: expected one or more [[dh]] tables")
    if len(rows) > MAX_DH_ROWS:
        raise ScenarioError(f"dh: expected at most {MAX_DH_ROWS} [[dh]] rows, got {len(rows)}")

    def scalar(path_, v):
        if _is_number(v):
            return v
        if isinstance(v, str) and v.isidentifier() and len(v) <= MAX_SYMBOL:
            return sp.Symbol(v)
        raise ScenarioError(f"{path_}: expected a number or a symbol name (at most {MAX_SYMBOL} "
                            f"characters), got {_fmt(v)}")

    def flat(path_, v, what="coordinates"):
        if not isinstance(v, list) or len(v) != 3:
            raise ScenarioError(f"{path_}: expected 3 {what} (numbers or symbol names), got "
                                f"{_fmt(v)}")
        return [scalar(f"{path_}[{i}]", x) for i, x in enumerate(v)]

    def link_value(path_, key, v):
        if key in ("mass", "damping"):
            return scalar(path_, v)
        if key == "inertia":
            if isinstance(v, list) and len(v) == 3 and all(isinstance(r, list) for r in v):
                return [flat(f"{path_}[{i}]", r, "entries") for i, r in enumerate(v)]
            return flat(path_, v, "principal moments or a 3×3 tensor")
        return flat(path_, v)

    dh = []
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            raise ScenarioError(f"dh[{i}]: expected a table")
        bad = set(r) - {"type", "a", "alpha", "d", "theta"}
        if bad:
            raise ScenarioError(f"dh[{i}].{_k(sorted(bad)[0])}: unknown key")
        kind = r.get("type", "R")
        if not isinstance(kind, str):
            raise ScenarioError(f"dh[{i}].type: expected \"R\" or \"P\", got {_fmt(kind)}")
        dh.append({"joint_type": kind,
                   **{k: scalar(f"dh[{i}].{k}", r.get(k, 0.0)) for k in ("a", "alpha", "d", "theta")}})
    links = None
    if "link" in spec:
        links = []
        if not isinstance(spec["link"], list) or len(spec["link"]) > MAX_DH_ROWS:
            raise ScenarioError(f"link: expected [[link]] tables (one per DH row), got "
                                f"{_fmt(spec['link'])}")
        for i, ln in enumerate(spec["link"]):
            if not isinstance(ln, dict):
                raise ScenarioError(f"link[{i}]: expected a table (mass, com, inertia, damping), "
                                    f"got {_fmt(ln)}")
            bad = set(ln) - {"mass", "com", "inertia", "damping"}
            if bad:
                raise ScenarioError(f"link[{i}].{_k(sorted(bad)[0])}: unknown key")
            link = {k: link_value(f"link[{i}].{k}", k, v) for k, v in ln.items()}
            _physical_link(f"link[{i}]", link)
            links.append(link)
    gravity = flat("gravity", spec["gravity"], "components") if "gravity" in spec else (
        0.0, 0.0, -9.81)
    if not isinstance(spec.get("name", ""), str):
        raise ScenarioError(f"name: expected a string, got {_fmt(spec['name'])}")
    return dh, links, gravity, spec.get("name")


def _physical_link(where: str, link: dict):
    """Numbers of a link must be physical: mass > 0, damping ≥ 0, a positive semidefinite
    inertia (3 principal moments ≥ 0 or a 3×3 tensor); symbols are left to the user."""
    import numpy as np

    from ..scenario.build import ScenarioError, _fmt

    num = lambda x: isinstance(x, int | float)  # noqa: E731
    if num(link.get("mass")) and not link["mass"] > 0:
        raise ScenarioError(f"{where}.mass: expected a positive mass, got {_fmt(link['mass'])}")
    if num(link.get("damping")) and not link["damping"] >= 0:
        raise ScenarioError(f"{where}.damping: expected a non-negative damping, got "
                            f"{_fmt(link['damping'])}")
    inertia = link.get("inertia")
    if isinstance(inertia, list) and len(inertia) == 3 and all(num(x) for x in inertia):
        if min(inertia) < 0:
            raise ScenarioError(f"{where}.inertia: expected principal moments ≥ 0, got {inertia}")
    elif isinstance(inertia, list) and len(inertia) == 3 and all(
            isinstance(r, list) and len(r) == 3 and all(num(x) for x in r) for r in inertia):
        eig = np.linalg.eigvalsh(0.5 * (np.array(inertia, float) + np.array(inertia, float).T))
        if eig[0] < -1e-12 * max(1.0, abs(eig[-1])):
            raise ScenarioError(f"{where}.inertia: expected a positive semidefinite tensor, got "
                                f"{inertia} with eigenvalues {np.round(eig, 6).tolist()}")


def _file_key_path(msg: str) -> str:
    """The derivation's own row names (``dh_table row 1: a``, ``links[0]: com``) as the
    file's key paths (``dh[0].a``, ``link[0].com``)."""
    import re

    msg = re.sub(r"^dh_table row (\d+): (\w+):",
                 lambda m: f"dh[{int(m.group(1)) - 1}].{m.group(2)}:", msg)
    msg = re.sub(r"^dh_table row (\d+):", lambda m: f"dh[{int(m.group(1)) - 1}]:", msg)
    msg = re.sub(r"^links\[(\d+)\]: (mass|com|inertia|damping):", r"link[\1].\2:", msg)
    return re.sub(r"^links\[(\d+)\]:", r"link[\1]:", re.sub(r"^links:", "link:", msg))


def cmd_derive(args: argparse.Namespace) -> int:
    import pathlib

    from ..models import symbolic

    name = args.robot.lower()
    if name in ("2r", "3r") and not args.numeric:
        model = symbolic.planar(int(name[0]))  # the course's symbols l_i, m_i, dc_i, I_i
    elif name in ("2r", "3r", "ur5"):
        model = symbolic.derive_robot(name)
    elif pathlib.Path(args.robot).suffix == ".toml":
        from ..scenario import ScenarioError

        dh, links, gravity, title = _robot_file(pathlib.Path(args.robot))
        try:
            model = symbolic.derive(dh, links, gravity, name=title)
        except (ValueError, ArithmeticError) as exc:
            from ..scenario.build import _first_line

            raise ScenarioError(_file_key_path(_first_line(exc))) from None
    else:
        from ..scenario.build import _fmt

        raise ValueError(f"robot: expected 2r, 3r, ur5 or a .toml robot file, got {_fmt(args.robot)}")
    if args.latex and args.markdown:
        raise ValueError("--latex, --markdown: expected at most one of them")
    print(model.to_latex() if args.latex else model.to_markdown() if args.markdown
          else model.to_pretty())
    return 0


def cmd_analyse_force(args: argparse.Namespace) -> int:
    from ..scenario.force import analyse_force_file

    report = analyse_force_file(args.file)
    if getattr(args, "plot", None):
        from ..plot.frequency import force_figure_names
        from ..scenario.build import refuse_overwrite

        refuse_overwrite([("--plot", pathlib.Path(args.plot) / n)
                          for n in force_figure_names(report.gain)], args.force)
    print(report.to_markdown() if args.markdown else report.to_text())
    if getattr(args, "plot", None):
        from ..errors import ParameterError
        from ..plot.frequency import write_force_figures
        from ..scenario import ScenarioError
        from ..scenario.build import _first_line

        try:
            written = write_force_figures(report.loop, args.plot, gain=report.gain)
        except ParameterError as exc:
            raise ScenarioError(f"--plot: {_first_line(exc)}") from None
        except OSError as exc:
            raise ScenarioError(f"--plot: cannot write {_short(args.plot)}: "
                                f"{_first_line(exc)}") from None
        for w in written:
            print(f"       wrote: {w}")
        if report.gain is not None:
            print(f"        note: no Bode or Nyquist plot: they need a number for "
                  f"{report.gain}, whose root locus is drawn instead")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    import sys

    from ..scenario.sweep import run_sweep_file

    # the progress bar on a terminal only: a log or a pipe gets the result lines alone
    return run_sweep_file(args.file, out=args.out, scheduler=args.scheduler, force=args.force,
                          progress=sys.stderr.isatty())


def cmd_time_scaling(args: argparse.Namespace) -> int:
    from ..scenario.exercises import time_scaling_file

    sol = time_scaling_file(args.file)
    print(sol.to_markdown() if args.markdown else sol.to_text())
    return 0


def cmd_contact_force(args: argparse.Namespace) -> int:
    from ..scenario.exercises import contact_force_file

    sol = contact_force_file(args.file)
    print(sol.to_markdown() if args.markdown else sol.to_text())
    return 0


def cmd_redundancy(args: argparse.Namespace) -> int:
    from ..scenario.exercises import redundancy_file

    sol = redundancy_file(args.file)
    print(sol.to_markdown() if args.markdown else sol.to_text())
    return 0


def cmd_jerk(args: argparse.Namespace) -> int:
    from ..analysis import rest_to_rest_duration

    out = rest_to_rest_duration(args.delta, v_max=args.v_max, a_max=args.a_max,
                                j_max=args.j_max, degree=args.degree)
    if not math.isfinite(out["T"]):
        from ..scenario import ScenarioError

        raise ScenarioError(f"delta: the shortest duration overflows (T = {out['T']:g} s for "
                            f"delta = {args.delta:g}); expected a displacement and bounds whose "
                            f"ratio a float can hold")
    pk = out["peaks"]
    if args.markdown:
        print("### Shortest rest-to-rest motion under bounds\n")
        print(f"Timing law of degree {out['degree']}: peaks of the normalised law "
              f"$c_v = {pk['velocity']:.6g}$, $c_a = {pk['acceleration']:.6g}$, "
              f"$c_j = {pk['jerk']:.6g}$, so $T \\ge c_v\\Delta/v_{{max}}$, "
              "$T \\ge \\sqrt{c_a\\Delta/a_{max}}$, $T \\ge \\sqrt[3]{c_j\\Delta/j_{max}}$.\n")
        print("| bound | shortest T [s] |\n|---|---|")
        for k, v in out["candidates"].items():
            print(f"| {k} | {v:.6g} |")
        print(f"\n**T = {out['T']:.6g} s**, set by the {out['binding']} bound.")
    else:
        for k, v in out["candidates"].items():
            print(f"{k:>12} bound → T ≥ {v:.6g} s")
        print(f"shortest duration T = {out['T']:.6g} s (binding: {out['binding']})")
    return 0


def cmd_lyapunov(args: argparse.Namespace) -> int:
    from ..analysis import lyapunov_along
    from ..scenario import load_scenario
    from ..scenario.build import refuse_overwrite

    sc = load_scenario(args.file)
    if args.plot:
        refuse_overwrite([("--plot", args.plot)], args.force)
    trace = lyapunov_along(_run(sc))
    print(trace.to_markdown() if args.markdown else trace.to_text())
    if args.plot:
        from ..plot import plot_lyapunov
        from ..scenario import ScenarioError
        from ..scenario.build import _first_line

        try:
            plot_lyapunov(trace).savefig(args.plot, dpi=96)
        except (OSError, ValueError) as exc:
            raise ScenarioError(f"--plot: cannot write {_short(args.plot)}: "
                                f"{_first_line(exc)}") from None
    return 0
