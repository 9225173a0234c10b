"""Entry point of the ``roboctrl`` command."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="roboctrl",
        description="Dynamics and control of robot manipulators: every law of the Robotics II "
        "formulary, checked and simulated.",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    tour = sub.add_parser("tour", help="run every law on the 2R and write a report",
                          description="Run every capability of the library on a robot, print a "
                          "summary table and write an HTML and a Markdown report.")
    tour.add_argument("--out", default="report", help="output folder (default: report)")
    tour.add_argument("--robot", default="2r", help="2r, ur5 or a path to a URDF file")
    tour.set_defaults(func=_tour)
    return p


def _tour(args) -> int:
    from ..report.tour import run_tour

    return run_tour(out=args.out, robot=args.robot)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    return int(args.func(args) or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
