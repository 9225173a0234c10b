"""Issue 3 benchmark: the numpy reference path, 10 s at 1 kHz RK4, planar 2R, a simple law.

Prints the wall time of one run of PD + constant gravity compensation through
``roboctrl.simulate(..., backend="numpy")`` and, for scale, the compiled path on the same
loop. Not a test; one run (the numpy loop takes seconds).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_numpy_loop.py [--t-final 10]
"""

from __future__ import annotations

import argparse
import json
import time

import roboctrl
from roboctrl.control import PDGravityCompensation
from roboctrl.models import Planar2R


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=10.0)
    a = ap.parse_args()
    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    for backend in ("numpy", "compiled"):
        if backend == "compiled":
            roboctrl.simulate(robot, law, 0.01, [0.0, 0.0], backend=backend)  # compile/load
        c0, t0 = time.process_time(), time.perf_counter()
        res = roboctrl.simulate(robot, law, a.t_final, [0.0, 0.0], dt=1e-3, backend=backend)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(json.dumps({"workload": "numpy_loop", "backend": backend, "sim_time": a.t_final,
                          "steps": len(res.t) - 1, "wall_s": wall, "cpu_s": cpu,
                          "realtime_factor": a.t_final / wall,
                          "final_error": float(res.final_error())}), flush=True)


if __name__ == "__main__":
    main()
