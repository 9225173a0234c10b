"""Entry point of the ``roboctrl`` command.

Exit status: 0 on success, 1 when a simulation diverged (the message gives the time and
the state), 2 for bad input (the message gives the key path or the argument).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]


class _Formatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Adds "(default: …)" only where it tells something: not to a flag (store_true), a
    default of None, or a help text that states its default already."""

    def _get_help_string(self, action):
        help_ = action.help or ""
        if ("default" in help_ or action.default is None or action.nargs == 0
                or action.default is argparse.SUPPRESS):
            return help_
        return super()._get_help_string(action)


def _add(sub, name, func, help_, description, epilog=""):
    p = sub.add_parser(name, help=help_, description=description, epilog=epilog,
                       formatter_class=_Formatter)
    p.set_defaults(func=func)
    return p


def _version() -> str:
    """The installed distribution's version (its metadata), "unknown" when not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("roboctrl")
    except PackageNotFoundError:  # pragma: no cover - a source tree on sys.path
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    from .commands import (
        cmd_analyse_force,
        cmd_check,
        cmd_contact_force,
        cmd_derive,
        cmd_jerk,
        cmd_lyapunov,
        cmd_redundancy,
        cmd_simulate,
        cmd_sweep,
        cmd_time_scaling,
        cmd_tour,
    )
    from .compile import cmd_compile
    from .examples import cmd_examples
    from .identify import cmd_identify

    p = argparse.ArgumentParser(
        prog="roboctrl",
        description="Dynamics and control of robot manipulators: every law of the Robotics II "
        "formulary, with its stability conditions checked and its closed loop simulated.",
        epilog="Examples:\n  roboctrl tour --out report\n  roboctrl simulate examples/"
        "pd_gravity_compensation.toml\n  roboctrl check examples/pd_gravity_compensation.toml\n"
        "  roboctrl derive 2r\n  roboctrl analyse-force examples/force_pi.toml\n"
        "  roboctrl examples                       (the example files, and --to DIR to copy one)",
        formatter_class=_Formatter,
    )
    p.add_argument("--version", action="version", version=f"roboctrl {_version()}",
                   help="print the installed version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    t = _add(sub, "tour", cmd_tour, "run every law on a robot and write a report",
             "Run every capability of the library (regulation with its conditions, iterative "
             "learning, tracking with an exact and a wrong model, adaptive, Cartesian and "
             "task-frame control, constrained/reduced dynamics, force loops, impedance, hybrid, "
             "visual servoing, the digital controller on an imperfect robot, dynamic "
             "identification, the arm in 3-D), print a summary table and write report.html (self-contained) "
             "and report.md into the output folder.")
    t.add_argument("--out", default="report",
                   help="output folder (the tour's own: its report files are rewritten)")
    t.add_argument("--robot", default="2r",
                   help="robot for the joint-space sections: 2r, ur5 or a path to a URDF file")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.add_argument("--jobs", type=int, default=None,
                   help="worker processes running the sections side by side (default: one "
                        "per core, at most 4; 1 runs them in this process)")
    t.add_argument("--only", action="append", default=None, metavar="PREFIX",
                   help="run only the sections whose title starts with PREFIX (e.g. §8 or "
                        "'From the formulary'; repeatable)")

    s = _add(sub, "simulate", cmd_simulate, "simulate a scenario file",
             "Build the robot, the nominal model, the law and the reference of a TOML scenario "
             "file ([robot], optional [nominal], [law], optional [reference] and [environment], "
             "[simulation]; the lab's optional [control] period and delay, [actuator], "
             "[sensor], [joint_limits], [robot.friction]), simulate the closed loop and print a "
             "summary (final and RMS error, peak torque). Outputs named in [output] (plot, "
             "csv, json, gif) are written inside the file's folder (or --out DIR); an "
             "existing file is kept unless --force. After a divergence (exit status 1) the "
             "outputs hold the run up to it. Examples of every law: the examples/ folder.")
    s.add_argument("file", help="scenario TOML file")
    s.add_argument("--plot", metavar="PNG", help="also write the time-series figure here")
    s.add_argument("--animate", nargs="?", const="", default=None, metavar="HTML",
                   help="also write an interactive 3-D animation of the run, one offline HTML "
                        "file (default: FILE's name with .html, in --out DIR or FILE's folder)")
    s.add_argument("--json", action="store_true", help="print the summary as JSON")
    s.add_argument("--out", metavar="DIR",
                   help="folder the [output] paths are relative to (default: the scenario "
                   "file's folder); they may not leave it")
    s.add_argument("--force", action="store_true", help="overwrite existing output files")

    c = _add(sub, "check", cmd_check, "check a law's sufficient stability conditions",
             "Evaluate the sufficient conditions of the scenario's law on its robot (gains "
             "symmetric positive definite, λ_min(K_P) > α, γ ≥ 2, …) without simulating. Exit "
             "status 0 whether or not they hold; the verdict is printed.")
    c.add_argument("file", help="scenario TOML file")
    c.add_argument("--markdown", action="store_true", help="print the report as Markdown")

    d = _add(sub, "derive", cmd_derive, "derive a robot's dynamic model symbolically",
             "Derive M(q), the Christoffel symbols, S(q, q̇), g(q), the energies, p(q), J(q) and "
             "the regressor with its minimal dynamic coefficients from a DH table. ROBOT is a "
             "built-in name (2r, 3r, ur5) or a TOML robot file with [[dh]] rows and [[link]] "
             "tables. Printed as a Unicode drawing (SymPy's pretty printer) unless --latex or "
             "--markdown.")
    d.add_argument("robot", help="2r, 3r, ur5 or a robot TOML file")
    d.add_argument("--latex", action="store_true",
                   help="print LaTeX (align* blocks) instead of the Unicode drawing")
    d.add_argument("--markdown", action="store_true",
                   help="print Markdown with $$…$$ blocks instead of the Unicode drawing")
    d.add_argument("--numeric", action="store_true",
                   help="substitute the file's numeric parameters (default: symbols)")

    f = _add(sub, "analyse-force", cmd_analyse_force, "analyse a force loop in the Laplace domain",
             "Build the plant P(s) of a mass–spring–damper contact model ([plant]: mass_spring "
             "or two_mass) and the controller C(s) ([controller]: P or PI) from a TOML file "
             "(numbers or symbol names; [analysis]: F_d, t_final, gain), print W(s), W_e(s), "
             "the poles, the stability verdict, the gain and phase margins of L = PC, "
             "the steady-state error by the final value theorem (only when the loop is "
             "asymptotically stable) and the gain range for stability (inequalities, each exact "
             "bound followed by its decimal value).")
    f.add_argument("file", help="force-loop TOML file")
    f.add_argument("--markdown", action="store_true", help="print a worked solution in Markdown")
    f.add_argument("--plot", metavar="DIR", help="write the Bode, Nyquist and root-locus "
                   "figures (PNG) into this folder (the root locus over analysis.gain when named)")
    f.add_argument("--force", action="store_true", help="overwrite existing --plot figures")

    w = _add(sub, "sweep", cmd_sweep, "run a gain sweep / Monte-Carlo study",
             "Run a scenario over a grid of gains and/or random model perturbations ([sweep] "
             "section; [sweep.hardware] makes control_period, torque_limit or rate_limit an "
             "axis), print a summary and write the per-sample table (CSV) and plots.")
    w.add_argument("file", help="sweep TOML file")
    w.add_argument("--out", default="sweep", help="output folder")
    w.add_argument("--force", action="store_true",
                   help="overwrite the files of a previous sweep in the output folder")
    w.add_argument("--scheduler", help="address of a Dask scheduler (default: run locally)")

    ts = _add(sub, "time-scaling", cmd_time_scaling, "torque-limited uniform time scaling",
              "Find the smallest uniform time scaling k of a joint trajectory such that the "
              "scaled torques τ_k = (M q'' + c(q, q'))/k² + g stay within the bounds.")
    ts.add_argument("file", help="TOML file with [robot], [reference] and [limits]")
    ts.add_argument("--markdown", action="store_true", help="print a worked solution")

    cf = _add(sub, "contact-force", cmd_contact_force, "maximum contact force under torque bounds",
              "Largest end-effector force (in a direction, or of any direction) the arm can "
              "exert at a configuration with |g(q) + Jᵀ F| ≤ τ_max, solved as a linear program.")
    cf.add_argument("file", help="TOML file with [robot] and [contact] (q, tau_max, optional "
                    "direction)")
    cf.add_argument("--markdown", action="store_true", help="print a worked solution")

    rd = _add(sub, "redundancy", cmd_redundancy, "task-priority redundancy resolution",
              "Resolve two tasks on a planar redundant arm with priorities, at the velocity or "
              "the acceleration level (pseudo-inverse, null-space projector, damped least "
              "squares), and print the steps of the worked solution.")
    rd.add_argument("file", help="TOML file with [robot] l and [redundancy] q, tasks, level")
    rd.add_argument("--markdown", action="store_true", help="print a worked solution")

    jk = _add(sub, "jerk", cmd_jerk, "shortest rest-to-rest motion under v, a, jerk bounds",
              "The shortest duration of a rest-to-rest polynomial timing law (degree 3, 5 = "
              "minimum jerk, 7 or 9) moving DELTA under bounds on the peak velocity, "
              "acceleration and jerk, from the laws' closed-form peaks.")
    jk.add_argument("delta", type=float, help="the displacement |q_f − q_0|")
    jk.add_argument("--v-max", type=float, help="velocity bound")
    jk.add_argument("--a-max", type=float, help="acceleration bound")
    jk.add_argument("--j-max", type=float, help="jerk bound")
    jk.add_argument("--degree", type=int, default=5, choices=(3, 5, 7, 9),
                    help="degree of the timing law")
    jk.add_argument("--markdown", action="store_true", help="print a worked solution")

    ex = _add(sub, "examples", cmd_examples, "list the example files, or copy one out",
              "Without NAME: list the example files shipped with the package (name, the "
              "command that reads it, its first sentence). With NAME: copy that file into --to "
              "DIR, to run and edit it, e.g. roboctrl examples pd_gravity_compensation && "
              "roboctrl simulate pd_gravity_compensation.toml.")
    ex.add_argument("name", nargs="?", help="an example's name (as listed; .toml optional)")
    ex.add_argument("--to", default=".", metavar="DIR", help="folder to copy it into")
    ex.add_argument("--force", action="store_true", help="overwrite an existing file")

    co = _add(sub, "compile", cmd_compile, "compile the examples' closed loops ahead of time",
              "Compile the loops and kernels of every example `roboctrl simulate` reads (each "
              "run for two steps, in worker processes side by side) into roboctrl's cache, so "
              "that their first run, and that of any closed loop of the same laws, models "
              "and references, loads machine code instead of compiling it. make runs it after "
              "installing; running it again loads what is cached. Exit status 1 if an "
              "example failed (named on stderr).")
    co.add_argument("--jobs", type=int, default=None,
                    help="worker processes (default: one per core, at most 4; 1 compiles in "
                         "this process)")
    co.add_argument("--quiet", action="store_true", help="print nothing unless one failed")

    ly = _add(sub, "lyapunov", cmd_lyapunov, "a law's Lyapunov function along a simulated run",
              "Simulate a scenario file and evaluate the Lyapunov function of its law "
              "(PD + g, Paden–Panja, Slotine–Li, feedback linearisation, …) and its derivative "
              "along the run, to show V̇ ≤ 0 numerically.")
    ly.add_argument("file", help="scenario TOML file")
    ly.add_argument("--plot", metavar="PNG", help="write V(t) and dV/dt here")
    ly.add_argument("--force", action="store_true", help="overwrite an existing --plot file")
    ly.add_argument("--markdown", action="store_true", help="print a worked solution")

    idf = _add(sub, "identify", cmd_identify, "identify a robot's base parameters",
               "Dynamic identification from a simulated experiment: the base parameters of the "
               "robot's regressor (QR with column pivoting), a Fourier excitation optimised for "
               "the condition number under [limits], the experiment with the [sensing] "
               "(encoders, torque noise, zero-phase filter), the [estimator] (WLS or OLS, "
               "standard deviation of every estimate) and the torque prediction on a held-out "
               "excitation. Example: examples/identify_2r.toml.")
    idf.add_argument("file", help="identification TOML file")
    idf.add_argument("--json", action="store_true", help="print the summary as JSON")
    idf.add_argument("--markdown", action="store_true", help="print the result as Markdown")
    idf.add_argument("--report", metavar="PATH",
                     help="write a report section: HTML, or Markdown when PATH ends in .md "
                          "(figures beside it)")
    idf.add_argument("--plot", metavar="PNG", help="write the held-out torque prediction here")
    idf.add_argument("--force", action="store_true", help="overwrite existing output files")
    return p


MAX_MESSAGE = 300  # characters of an error line


def _line(prefix: str, exc: BaseException) -> str:
    """One line of at most MAX_MESSAGE characters: the message's first line, cut."""
    from .._validate import elide
    from ..scenario.build import _first_line

    return prefix + elide(_first_line(exc), MAX_MESSAGE - len(prefix))


def main(argv: Sequence[str] | None = None) -> int:
    from ..errors import RoboctrlError, SimulationError

    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    import numpy as np

    try:
        # floating-point overflow on the way to a divergence is reported once, by the
        # simulation's own message (time and state), not as NumPy warning lines
        with np.errstate(all="ignore"):
            return int(args.func(args) or 0)
    except SimulationError as exc:
        print(_line(f"roboctrl {args.command}: ", exc), file=sys.stderr)
        return 1
    except BrokenPipeError:  # pragma: no cover - output piped into `head`
        sys.stderr.close()
        return 0
    except (RoboctrlError, ValueError, OSError) as exc:  # OSError: a file that cannot be written
        print(_line(f"roboctrl {args.command}: error: ", exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
