"""The generated model kernels of case (c): per-call times of the compiled UR5 (symbolic and
URDF) kernels, and the 10 s W2 run with the plant's reuse of the law's terms off.

Run it against two checkouts in turn (``PYTHONPATH=<other>/src``) to compare before and
after a change of the code generator; it prints one JSON line per figure, with the load
average.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_model_kernels.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Q0_UR5, T_W2, best_of, emit  # noqa: E402
from _workloads import _computed_torque, w2_ur5  # noqa: E402
from bench_best import reuse_off  # noqa: E402

import roboctrl  # noqa: E402


def _per_call(mk, calls=20000):
    """Nanoseconds per call of each kernel, from a jitted loop of ``calls`` calls."""
    from numba import njit

    n = mk.n
    inertia, coriolis_matrix, gravity, fd = (mk.inertia, mk.coriolis_matrix, mk.gravity,
                                             mk.forward_dynamics)

    @njit(cache=False)
    def loop(which, q, dq, p, M, g, w, out, calls):
        for k in range(calls):
            q[0] = 1e-6 * k
            if which == 0:
                inertia(q, p, M)
            elif which == 1:
                coriolis_matrix(q, dq, p, M)
            elif which == 2:
                gravity(q, p, g)
            else:
                fd(q, dq, g, p, out, w, False)
        return M[0, 0] + g[0] + out[0]

    rng = np.random.default_rng(0)
    q, dq = rng.uniform(-2, 2, (2, n))
    M, g, out, w = np.empty((n, n)), np.zeros(n), np.empty(n), np.zeros(max(mk.work, 1))
    p = np.ascontiguousarray(mk.p, float)
    times = {}
    for which, name in enumerate(("inertia", "coriolis_matrix", "gravity",
                                  "forward_dynamics")):
        loop(which, q, dq, p, M, g, w, out, 10)
        best = min(_timed(loop, which, q, dq, p, M, g, w, out, calls) for _ in range(5))
        times[name] = best / calls * 1e9
    return times


def _timed(fn, *args):
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--T", type=float, default=T_W2)
    ap.add_argument("--only", choices=("symbolic", "urdf", "both"), default="both")
    a = ap.parse_args()
    label = str(Path(roboctrl.__file__).parent)
    robot, law, _ = w2_ur5()
    if a.only != "urdf":
        _runs(robot, law, "symbolic ur5", label, a)
    if a.only != "symbolic":
        from roboctrl.models import URDFRobot

        urdf = URDFRobot.builtin("ur5")
        _runs(urdf, _computed_torque(urdf, Q0_UR5), "urdf ur5", label, a)


def _runs(robot, law, model, label, a):
    """The kernels' per-call times and the W2 run with the reuse off, of one model."""
    emit(what="kernel_ns", model=model, src=label, load=os.getloadavg(),
         **_per_call(robot.kernel()))
    with reuse_off() as (kw, how, _):
        roboctrl.simulate(robot, law, 0.01, Q0_UR5, **kw)
        wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, a.T, Q0_UR5, **kw),
                                 a.repeats)
    emit(what="W2 c reuse off", model=model, src=label, T=a.T, wall_s=wall, cpu_s=cpu,
         backend=res.backend, q_end=res.q[-1].tolist(), how=how, load=os.getloadavg())


if __name__ == "__main__":
    main()
