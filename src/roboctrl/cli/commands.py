"""The subcommands of ``roboctrl``; each returns an exit status."""

from __future__ import annotations

import argparse
import json
import pathlib

__all__ = [
    "cmd_tour", "cmd_simulate", "cmd_check", "cmd_derive", "cmd_analyse_force", "cmd_sweep",
    "cmd_time_scaling", "cmd_contact_force", "cmd_redundancy", "cmd_jerk", "cmd_lyapunov",
]


def cmd_tour(args: argparse.Namespace) -> int:
    from ..report.tour import run_tour

    return run_tour(out=args.out, robot=args.robot, progress=not args.quiet)


def _write_outputs(result, outputs: dict, extra_plot=None):
    from ..errors import RoboctrlError
    from ..scenario import ScenarioError

    written = []
    keys = {k: f"output.{k}" for k in outputs}
    if extra_plot:
        outputs = {**outputs, "plot": pathlib.Path(extra_plot)}
        keys["plot"] = "--plot"
    for kind, path in outputs.items():
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            if kind == "plot":
                from ..plot import plot_result

                plot_result(result).savefig(path, dpi=96)
            elif kind == "csv":
                result.to_dataframe().to_csv(path, index=False)
            elif kind == "json":
                path.write_text(json.dumps(result.summary(), indent=2))
            elif kind == "gif":
                from ..plot.animation import arm_gif

                path.write_bytes(arm_gif(result))
        except RoboctrlError:
            raise
        except (OSError, ValueError) as exc:  # a folder, no permission, unknown image format
            raise ScenarioError(f"{keys[kind]}: cannot write {str(path)!r}: "
                                f"{str(exc).splitlines()[0]}") from None
        written.append(str(path))
    return written


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..scenario import load_scenario

    sc = load_scenario(args.file)
    result = sc.run()
    summary = {"law": type(sc.law).__name__, **result.summary(), "backend": result.backend}
    if result.backend_reason:  # why not the compiled path: the part, or the option
        summary["backend_reason"] = result.backend_reason
    written = _write_outputs(result, sc.output, args.plot)
    if args.json:
        print(json.dumps({**summary, "written": written, "warnings": result.warnings}, indent=2))
    else:
        for k, v in summary.items():
            print(f"{k:>12}: {v:.6g}" if isinstance(v, float) else f"{k:>12}: {v}")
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


def _robot_file(path):
    """A DH robot file: ``[[dh]]`` rows (type, a, alpha, d, theta), ``[[link]]`` tables
    (mass, com, inertia, damping; numbers or symbol names) and an optional ``gravity``."""
    import sympy as sp

    from ..scenario.build import ScenarioError, parse_toml

    spec = parse_toml(path)
    for k in spec:
        if k not in ("dh", "link", "gravity", "name"):
            raise ScenarioError(f"{k}: unknown key; expected dh, link, gravity, name")
    rows = spec.get("dh")
    if not isinstance(rows, list) or not rows:
        raise ScenarioError("dh: expected one or more [[dh]] tables")

    def val(path_, v):
        if isinstance(v, bool):
            raise ScenarioError(f"{path_}: expected a number or a symbol name, got {v!r}")
        if isinstance(v, int | float):
            return v
        if isinstance(v, str) and v.isidentifier():
            return sp.Symbol(v)
        if isinstance(v, list):
            return [val(f"{path_}[{i}]", x) for i, x in enumerate(v)]
        raise ScenarioError(f"{path_}: expected a number or a symbol name, got {v!r}")

    dh = []
    for i, r in enumerate(rows):
        if not isinstance(r, dict):
            raise ScenarioError(f"dh[{i}]: expected a table")
        bad = set(r) - {"type", "a", "alpha", "d", "theta"}
        if bad:
            raise ScenarioError(f"dh[{i}].{sorted(bad)[0]}: unknown key")
        dh.append({"joint_type": r.get("type", "R"),
                   **{k: val(f"dh[{i}].{k}", r.get(k, 0.0)) for k in ("a", "alpha", "d", "theta")}})
    links = None
    if "link" in spec:
        links = []
        if not isinstance(spec["link"], list):
            raise ScenarioError(f"link: expected [[link]] tables (one per DH row), got "
                                f"{spec['link']!r}")
        for i, ln in enumerate(spec["link"]):
            if not isinstance(ln, dict):
                raise ScenarioError(f"link[{i}]: expected a table (mass, com, inertia, damping), "
                                    f"got {ln!r}")
            bad = set(ln) - {"mass", "com", "inertia", "damping"}
            if bad:
                raise ScenarioError(f"link[{i}].{sorted(bad)[0]}: unknown key")
            link = {k: val(f"link[{i}].{k}", v) for k, v in ln.items()}
            _physical_link(f"link[{i}]", link)
            links.append(link)
    gravity = val("gravity", spec["gravity"]) if "gravity" in spec else (0.0, 0.0, -9.81)
    if not isinstance(spec.get("name", ""), str):
        raise ScenarioError(f"name: expected a string, got {spec['name']!r}")
    return dh, links, gravity, spec.get("name")


def _physical_link(where: str, link: dict):
    """Numbers of a link must be physical: mass > 0, damping ≥ 0, a positive semidefinite
    inertia (3 principal moments ≥ 0 or a 3×3 tensor); symbols are left to the user."""
    import numpy as np

    from ..scenario.build import ScenarioError

    num = lambda x: isinstance(x, int | float)  # noqa: E731
    if num(link.get("mass")) and not link["mass"] > 0:
        raise ScenarioError(f"{where}.mass: expected a positive mass, got {link['mass']!r}")
    if num(link.get("damping")) and not link["damping"] >= 0:
        raise ScenarioError(f"{where}.damping: expected a non-negative damping, got "
                            f"{link['damping']!r}")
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
        except ValueError as exc:
            msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ScenarioError(_file_key_path(msg)) from None
    else:
        raise ValueError(f"robot: expected 2r, 3r, ur5 or a .toml robot file, got {args.robot!r}")
    print(model.to_latex() if args.latex else model.to_markdown())
    return 0


def cmd_analyse_force(args: argparse.Namespace) -> int:
    from ..scenario.force import analyse_force_file

    report = analyse_force_file(args.file)
    print(report.to_markdown() if args.markdown else report.to_text())
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from ..scenario.sweep import run_sweep_file

    return run_sweep_file(args.file, out=args.out, scheduler=args.scheduler)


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

    sc = load_scenario(args.file)
    trace = lyapunov_along(sc.run())
    print(trace.to_markdown() if args.markdown else trace.to_text())
    if args.plot:
        from ..plot import plot_lyapunov

        plot_lyapunov(trace).savefig(args.plot, dpi=96)
    return 0
