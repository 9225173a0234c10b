"""The tour as a user runs it: ``roboctrl tour`` in a fresh process, warm caches.

Runs the command ``--repeats`` times (each a new interpreter, its default worker count) and
prints one JSON line per run and a summary: the wall time, and the CPU time of the whole
machine over the run (``/proc/stat``: the tour's worker processes are children of a fork
server, not of the command, so the command's own rusage misses them). The target is ≤ 8 s
warm on two cores. With ``--cold`` every run gets empty caches (numba's and roboctrl's):
the time of a first tour after a change of the sources. Prints the load average too (a
shared machine inflates every figure).

    .venv/bin/python benchmarks/bench_tour.py [--repeats 5] [--cold] [--jobs N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit  # noqa: E402


def machine_cpu_s() -> float:
    """Busy CPU seconds of the machine so far (user, nice, system, irq, softirq)."""
    with open("/proc/stat") as f:
        fields = f.readline().split()[1:]
    user, nice, system, _idle, _iowait, irq, softirq = map(int, fields[:7])
    return (user + nice + system + irq + softirq) / os.sysconf("SC_CLK_TCK")


def one(out: str, cold: bool, jobs: int | None) -> tuple[float, float]:
    env = dict(os.environ)
    if cold:
        env["ROBOCTRL_CACHE"] = tempfile.mkdtemp(prefix="tour-cache-")
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="tour-numba-")
    cmd = [sys.executable, "-m", "roboctrl.cli.main", "tour", "--out", out, "--quiet"]
    if jobs is not None:
        cmd += ["--jobs", str(jobs)]
    c0, t0 = machine_cpu_s(), time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0, machine_cpu_s() - c0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--cold", action="store_true", help="empty caches for every run")
    ap.add_argument("--jobs", type=int, default=None, help="worker processes (default: "
                    "the tour's own, one per core)")
    a = ap.parse_args()
    out = tempfile.mkdtemp(prefix="tour-report-")
    if not a.cold:
        one(out, False, a.jobs)  # the caches filled, the files in the page cache
    walls, cpus = [], []
    for k in range(a.repeats):
        wall, cpu = one(out, a.cold, a.jobs)
        walls.append(wall)
        cpus.append(cpu)
        emit(workload="tour", run=k, cold=a.cold, wall_s=round(wall, 2),
             machine_cpu_s=round(cpu, 2))
    emit(workload="tour", cold=a.cold, repeats=a.repeats, cores=os.cpu_count(),
         min_wall_s=round(min(walls), 2), median_wall_s=round(statistics.median(walls), 2),
         median_machine_cpu_s=round(statistics.median(cpus), 2),
         load_average=[round(x, 2) for x in os.getloadavg()],
         target_wall_s=None if a.cold else 8.0)


if __name__ == "__main__":
    main()
