"""Cost per RK4 step as the number of joints grows, 2 … 7 (issue 12, case e).

Planar nR arms of uniform rods (total length 2 m) derived symbolically, each under
feedback linearisation with its exact model (W2 law and reference), 2 s at 1 kHz; the
closed-form Planar2R is the n = 2 baseline. Pinocchio, when importable, runs the same
loop (Python RK4, rnea + aba) on the same arms. Prints one JSON line per (tool, n).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_scaling.py [--max-joints 7] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    best_of,
    emit,
    not_installed,
    peer,
    pin_model_from_data,
    pin_w2,
)
from _workloads import planar_arm, scaling_2r, scaling_loop  # noqa: E402

import roboctrl  # noqa: E402
from roboctrl.models.symbolic import derive  # noqa: E402


def run(loop, T, repeats, label, n):
    robot, law, q0 = loop
    c0 = time.perf_counter()
    roboctrl.simulate(robot, law, 0.01, q0, backend="compiled")
    first = time.perf_counter() - c0
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, q0), repeats)
    steps = len(res.t) - 1
    emit(workload="scaling", case="e", tool="roboctrl", model=label, joints=n, sim_time=T,
         first_call_s=first, wall_s=wall, cpu_s=cpu, loop_ns_per_step=res.wall_time / steps * 1e9,
         ns_per_step=wall / steps * 1e9)
    return res.wall_time / steps


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--max-joints", type=int, default=7)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    T, R = (0.5, 2) if a.quick else (2.0, 5)
    pin = peer("pinocchio")
    if pin is None:
        not_installed("pinocchio", "scaling")
    run(scaling_2r(), T, R, "Planar2R (closed form)", 2)
    for n in range(2, a.max_joints + 1):
        data = planar_arm(n)
        t0 = time.perf_counter()
        robot = derive(data).numeric()
        emit(workload="scaling", tool="roboctrl", joints=n, derive_or_load_s=time.perf_counter()
             - t0)
        ours = run(scaling_loop(robot, n), T, R, "generated symbolic", n)
        if pin is not None:
            model = pin_model_from_data(pin, data)
            q0 = np.linspace(0.3, -0.3, n)
            Tp = min(T, 0.5)
            wall, cpu, _ = best_of(lambda m=model, q=q0, t=Tp: pin_w2(pin, m, q, T=t),
                                   1 if a.quick else 2)
            steps = int(round(Tp / 1e-3))
            emit(workload="scaling", case="e", tool="pinocchio", joints=n, sim_time=Tp,
                 method="python RK4, rnea + aba", wall_s=wall, ns_per_step=wall / steps * 1e9,
                 ratio_peer_over_roboctrl=(wall / steps) / ours)


if __name__ == "__main__":
    main()
