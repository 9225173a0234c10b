"""Closed-loop benchmarks of the compiled path on the planar 2R (issue 12: a, b, d).

(a) W2: computed torque (feedback linearisation, exact model), q_d = q0 + 0.5 sin t,
    Kp = 100, Kd = 20, 10 s at 1 kHz RK4, one run, through ``roboctrl.simulate``.
(b) W3: 1000 batched 2-s runs of the same law with Kp = linspace(50, 200, 1000).
(d) First-call compile time in a fresh process: cold (empty numba and roboctrl caches) and
    warm; also the first call of a second law in the same process.

Peers (Pinocchio, MuJoCo, Drake, Robotics Toolbox) run the same workload when they are
importable in this interpreter (``make bench-peers`` installs them in the benchmarks' own
environment); the ratios are from the same run. Prints JSON lines.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_closed_loop.py [--quick] [--only a,b,d]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _best_peers import pinocchio_parallel_w3  # noqa: E402
from _common import (  # noqa: E402
    B_W3,
    DT,
    Q0_2R,
    T_W2,
    T_W3,
    best_of,
    emit,
    not_installed,
    peer,
    pin_model_from_data,
    pin_w2,
    track_error,
)
from _peers import w2_peers  # noqa: E402
from _workloads import run_probe, w2_2r, w3_2r  # noqa: E402

import roboctrl  # noqa: E402
from roboctrl.models import Planar2R  # noqa: E402
from roboctrl.models.robots import planar_2r  # noqa: E402


def w2_roboctrl(T, repeats):
    robot, law, _ = w2_2r()
    roboctrl.simulate(robot, law, 0.01, Q0_2R)  # compile / load the cache
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_2R, dt=DT), repeats)
    emit(workload="W2", case="a", robot="2r", tool="roboctrl", backend=res.backend,
         method="RK4 dt=1ms, fused compiled loop", sim_time=T, wall_s=wall, cpu_s=cpu,
         loop_wall_s=res.wall_time, realtime_factor=T / wall,
         final_err=track_error(res.q[-1], Q0_2R, T), target_s=0.005 * T / 10.0)
    return wall


def w2_numpy(T):
    robot, law, _ = w2_2r()
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_2R, backend="numpy"),
                             1)
    emit(workload="W2", case="a", robot="2r", tool="roboctrl", backend="numpy", sim_time=T,
         wall_s=wall, cpu_s=cpu, final_err=track_error(res.q[-1], Q0_2R, T))
    return wall


def w2_pinocchio(T, repeats, ours):
    pin = peer("pinocchio")
    if pin is None:
        return not_installed("pinocchio", "W2")
    model = pin_model_from_data(pin, planar_2r())
    # the same robot: M(q) of Pinocchio and of Planar2R agree
    q = np.array([0.3, -0.7])
    dM = np.abs(pin.crba(model, model.createData(), q) - Planar2R().inertia(q)).max()
    pin_w2(pin, model, Q0_2R, T=0.2)
    wall, cpu, qf = best_of(lambda: pin_w2(pin, model, Q0_2R, T=T), repeats)
    emit(workload="W2", case="a", robot="2r", tool="pinocchio", version=pin.__version__,
         method="python RK4 dt=1ms, rnea (law) + aba (plant) per stage", sim_time=T,
         wall_s=wall, cpu_s=cpu, final_err=track_error(qf, Q0_2R, T),
         same_model_max_dM=float(dM), ratio_peer_over_roboctrl=wall / ours)


def w3_roboctrl(T, B, repeats):
    robot, law, _ = w3_2r(B)
    roboctrl.simulate(robot, law, 0.01, Q0_2R)
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_2R, dt=DT), repeats)
    steps = B * int(round(T / DT))
    emit(workload="W3", case="b", robot="2r", tool="roboctrl", backend=res.backend, batch=B,
         sim_time=T, wall_s=wall, cpu_s=cpu, loop_wall_s=res.wall_time,
         robot_steps_per_s=steps / wall, loop_robot_steps_per_s=steps / res.wall_time,
         max_final_err=track_error(res.q[-1], Q0_2R, T), target_robot_steps_per_s=1e7)
    return steps / wall


def w3_pinocchio(T, B, repeats, ours, nthreads=2):
    pin = peer("pinocchio")
    if pin is None or not hasattr(pin, "rneaInParallel"):
        return not_installed("pinocchio (with rneaInParallel)", "W3")
    row = pinocchio_parallel_w3(pin_model_from_data(pin, planar_2r()), Q0_2R, T, B, nthreads,
                                repeats)
    emit(workload="W3", case="b", **row, ratio_roboctrl_over_peer=ours / row["robot_steps_per_s"])


def compile_times():
    # a fresh clone: empty numba cache and empty roboctrl cache (generated loop modules)
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache, ROBOCTRL_CACHE=os.path.join(cache, "rc"))
        for label in ("cold", "warm"):
            d, process_s = run_probe(env, sys.executable)
            emit(workload="compile", case="d", cache=label, process_s=process_s, **d,
                 target_first_single_s=3.0 if label == "cold" else 0.5)


def w3_other_peers():
    for tool in ("mujoco", "pydrake", "roboticstoolbox"):
        if peer(tool) is not None:
            emit(workload="W3", case="b", tool=tool, status="no batched closed-loop API: a "
                 "batch runs member after member, at the robot-steps/s of its W2 line")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default="a,b,d")
    a = ap.parse_args()
    only = a.only.split(",")
    R = 2 if a.quick else 5
    emit(workload="env", python=sys.version.split()[0], numpy=np.__version__,
         cores=os.cpu_count(), omp=os.environ.get("OMP_NUM_THREADS"))
    if "a" in only:
        T = 1.0 if a.quick else T_W2
        ours = w2_roboctrl(T, R)
        w2_numpy(min(T, 1.0))
        w2_pinocchio(T, max(1, R // 2), ours)
        w2_peers(planar_2r(), w2_2r()[0], Q0_2R, T, ours, "a", repeats=max(1, R // 2))
    if "b" in only:
        B = 100 if a.quick else B_W3
        ours = w3_roboctrl(T_W3, B, R)
        w3_pinocchio(T_W3 if not a.quick else 0.2, B, 1 if a.quick else 3, ours)
        w3_other_peers()
    if "d" in only:
        compile_times()


if __name__ == "__main__":
    main()
