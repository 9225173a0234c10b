"""The subcommands of ``roboctrl``; each returns an exit status."""

from __future__ import annotations

import json
import pathlib

__all__ = [
    "cmd_tour", "cmd_simulate", "cmd_check", "cmd_derive", "cmd_analyse_force", "cmd_sweep",
    "cmd_time_scaling", "cmd_contact_force",
]


def cmd_tour(args) -> int:
    from ..report.tour import run_tour

    return run_tour(out=args.out, robot=args.robot, progress=not args.quiet)


def _write_outputs(result, outputs: dict, extra_plot=None):
    written = []
    if extra_plot:
        outputs = {**outputs, "plot": pathlib.Path(extra_plot)}
    for kind, path in outputs.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        if kind == "plot":
            result.plot().savefig(path, dpi=96)
        elif kind == "csv":
            result.to_dataframe().to_csv(path, index=False)
        elif kind == "json":
            path.write_text(json.dumps(result.summary(), indent=2))
        elif kind == "gif":
            from ..plot.animation import arm_gif

            path.write_bytes(arm_gif(result))
        written.append(str(path))
    return written


def cmd_simulate(args) -> int:
    from ..scenario import load_scenario

    sc = load_scenario(args.file)
    result = sc.run()
    summary = {"law": type(sc.law).__name__, **result.summary(), "backend": result.backend}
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


def cmd_check(args) -> int:
    from ..analysis import check_conditions
    from ..scenario import load_scenario

    sc = load_scenario(args.file)
    report = check_conditions(sc.law, sc.robot)
    print(report.to_markdown() if args.markdown else report.to_text())
    return 0


def cmd_derive(args) -> int:
    from ..models import symbolic

    model = symbolic.derive_from_cli(args.robot, numeric=args.numeric)
    print(model.to_latex() if args.latex else model.to_markdown())
    return 0


def cmd_analyse_force(args) -> int:
    from ..analysis.force_file import analyse_force_file

    report = analyse_force_file(args.file)
    print(report.to_markdown() if args.markdown else report.to_text())
    return 0


def cmd_sweep(args) -> int:
    from ..study.cli import run_sweep_file

    return run_sweep_file(args.file, out=args.out, scheduler=args.scheduler)


def cmd_time_scaling(args) -> int:
    from ..analysis.exercises import time_scaling_file

    sol = time_scaling_file(args.file)
    print(sol.to_markdown() if args.markdown else sol.to_text())
    return 0


def cmd_contact_force(args) -> int:
    from ..analysis.exercises import contact_force_file

    sol = contact_force_file(args.file)
    print(sol.to_markdown() if args.markdown else sol.to_text())
    return 0
