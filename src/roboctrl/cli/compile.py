"""``roboctrl compile``: the compiled loops and kernels of the shipped examples, ahead of time.

A closed loop runs compiled after numba has compiled its parts once (seconds), which a
later process loads from roboctrl's cache (a fraction of a second). This command compiles
them before their first run: it runs every example that ``roboctrl simulate`` reads for
two steps, in worker processes side by side, so the shared loops (the member, sampled and
2R lane loops) and the kernels of every built-in law, reference and model those examples
use are in the cache. ``make`` runs it after installing; it is safe to run again (what is
cached loads and is not compiled twice).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

__all__ = ["cmd_compile", "compile_example", "simulate_examples"]


def simulate_examples() -> list[str]:
    """The names of the shipped examples ``roboctrl simulate`` reads, sorted."""
    from .examples import list_examples

    return [name for name, (kind, _) in list_examples().items() if kind == "simulate"]


def compile_example(name: str) -> tuple[str, str, float]:
    """Run the shipped example ``name`` for two steps: ``(name, backend, seconds)``; the
    backend is "compiled" when its closed loop has kernels (they are compiled now, or loaded
    from the cache), else "numpy" with the reason."""
    from .. import simulate
    from ..scenario import load_scenario
    from .examples import scenario_folder

    start = time.perf_counter()
    sc = load_scenario(os.fspath(scenario_folder().joinpath(f"{name}.toml")))
    opts = dict(sc.simulation)
    opts.pop("t_final")
    q0, dq0 = opts.pop("q0"), opts.pop("dq0", None)
    opts.pop("record_every", None)
    res = simulate(sc.robot, sc.law, 2 * opts.get("dt", 1e-3), q0, dq0, **opts)
    backend = res.backend if res.backend == "compiled" else \
        f"{res.backend} ({res.backend_reason})"
    return name, backend, time.perf_counter() - start


def _attempt(call, *args):
    """``(call(*args), None)``, or ``(None, the exception)``."""
    try:
        return call(*args), None
    except Exception as exc:
        return None, exc


def cmd_compile(args: argparse.Namespace) -> int:
    from ..errors import ParameterError
    from ..report.tour import _default_jobs

    names = simulate_examples()
    if args.jobs is not None and args.jobs < 1:
        raise ParameterError(f"--jobs: expected a positive number of processes, got {args.jobs}")
    jobs = max(1, min(args.jobs or _default_jobs(), len(names)))
    start = time.perf_counter()
    failed = []
    with contextlib.ExitStack() as stack:
        if jobs == 1:
            results = ((name, _attempt(compile_example, name)) for name in names)
        else:
            pool = stack.enter_context(ProcessPoolExecutor(jobs, mp_context=get_context("spawn")))
            futures = [(name, pool.submit(compile_example, name)) for name in names]
            results = ((name, _attempt(fut.result)) for name, fut in futures)
        for name, (item, exc) in results:
            if exc is not None:  # one example's failure is reported, the others run
                failed.append(name)
                print(f"{name}: {type(exc).__name__}: {exc}", file=sys.stderr)
            elif not args.quiet:
                print(f"{name:34s} {item[2]:6.2f} s  {item[1]}", flush=True)
    if not args.quiet or failed:
        print(f"compiled the closed loops of {len(names) - len(failed)} of {len(names)} "
              f"examples in {time.perf_counter() - start:.1f} s ({jobs} processes)")
    return 1 if failed else 0
