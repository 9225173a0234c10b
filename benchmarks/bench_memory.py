"""Peak memory of a large batch: W3 with 10,000 members (2R, 2 s at 1 kHz), stored in full,
every 10th sample (``record_every=10``), or reduced on the fly (``summary_only=True``).

Each mode runs in its own process, after a warm-up run of one member (imports and the
compiled loop, the floor every mode shares), and reports its peak resident set size (what
``/usr/bin/time -f %M`` reports). Prints one JSON line per mode.

    .venv/bin/python benchmarks/bench_memory.py [--members 10000] [--mode MODE]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import DT, T_W3, emit  # noqa: E402
from _workloads import w3_2r  # noqa: E402

MODES = {"floor": None, "full": {}, "record_every=10": {"record_every": 10},
         "summary_only": {"summary_only": True}}


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def one(mode: str, B: int) -> None:
    import roboctrl
    from roboctrl.simulation.core import check_memory_budget

    robot, law, q0 = w3_2r(1)
    roboctrl.simulate(robot, law, T_W3, q0, dt=DT)  # the floor: imports, compiled loop
    floor = peak_mb()
    t0 = time.perf_counter()
    if MODES[mode] is not None:
        robot, law, q0 = w3_2r(B)
        roboctrl.simulate(robot, law, T_W3, q0, dt=DT, **MODES[mode])
    wall = time.perf_counter() - t0
    kw = MODES[mode] or {}
    stored = check_memory_budget(T_W3, DT, values=6, members=B if MODES[mode] is not None
                                 else 1, **kw)
    emit(workload="W3 memory", members=B if MODES[mode] is not None else 1, mode=mode,
         peak_rss_mb=round(peak_mb(), 1), floor_rss_mb=round(floor, 1),
         stored_mb=round(stored / 2**20, 1),
         wall_s=round(wall, 3))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--members", type=int, default=10_000)
    ap.add_argument("--mode", choices=sorted(MODES))
    a = ap.parse_args()
    if a.mode:
        one(a.mode, a.members)
        return
    for mode in MODES:
        subprocess.run([sys.executable, __file__, "--mode", mode, "--members", str(a.members)],
                       check=True)


if __name__ == "__main__":
    main()
