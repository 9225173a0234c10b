"""The cost of the digital controller and the imperfect robot on the compiled path.

W2 of ``benchmarks/README.md`` (the planar 2R under computed torque, q_d = q0 + 0.5 sin t,
Kp = 100, Kd = 20, 10 s at dt = 1 ms, one run, through ``roboctrl.simulate``), ideal and
with every hardware part on: the law sampled at 1 kHz (zero-order hold), torque
saturation with a rate limit, encoder quantisation (2^16 counts per revolution) with
Gaussian noise, the filtered velocity (100 Hz) and joint stops. The target is at most 2×
the ideal run. The ideal run uses the 2R lane loop, the hardware run the member loop
(``result.backend_reason``); ``--member`` also times the ideal run forced into the member
loop through a part that only takes the lane loop away (joint stops out of reach), which
separates the cost of the loop from that of the hardware.

``--robot ur5`` runs the same cases on the generated UR5 (case (c)'s W2, member loop), with
limits that never bind, and also the law sampled alone and the joint stops alone (the law
then runs at every stage, in its one-pass form: the plant reuses nothing).

Prints JSON lines (best of ``--repeats``) and the load average, since figures taken on a
loaded machine mean little.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_hardware.py [--repeats 5] [--member]
        [--robot ur5]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import DT, T_W2, emit  # noqa: E402
from _workloads import w2_2r, w2_ur5  # noqa: E402

import roboctrl  # noqa: E402
from roboctrl import Actuator, JointLimits, Sensor  # noqa: E402


def best_run(fn, repeats):
    """``(wall, cpu, result)`` of the fastest of ``repeats`` calls of ``fn`` (its own
    result, so the loop's time is that of the same run)."""
    best = (float("inf"), float("nan"), None)
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        res = fn()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best[0]:
            best = (wall, cpu, res)
    return best


def everything(robot="2r"):
    """The hardware keywords of the full case (on the UR5: limits that never bind)."""
    torque = [80.0, 40.0] if robot == "2r" else 1e4
    return dict(control_period=DT,
                actuator=Actuator(torque_limit=torque, rate_limit=5e4 if robot == "2r" else 1e7),
                sensor=Sensor(counts_per_rev=2**16, noise_std=1e-5, seed=0,
                              velocity="filtered", cutoff=100.0),
                joint_limits=JointLimits(-3.0, 3.0) if robot == "2r" else JointLimits(-7.0, 7.0))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--member", action="store_true",
                    help="also time the ideal run in the member loop")
    ap.add_argument("--t-final", type=float, default=T_W2)
    ap.add_argument("--robot", choices=("2r", "ur5"), default="2r",
                    help="the planar 2R (default) or the generated UR5 (W2 of case (c))")
    args = ap.parse_args(argv)
    robot, law, q0 = w2_2r() if args.robot == "2r" else w2_ur5()
    T = args.t_final
    cases = {"ideal": {}, "every part": everything(args.robot)}
    if args.member or args.robot == "ur5":  # joint stops out of reach: the law every stage
        cases["ideal, member loop"] = dict(joint_limits=JointLimits(-100.0, 100.0))
        cases["sampled only"] = dict(control_period=DT)
    walls = {}
    for name, kw in cases.items():
        roboctrl.simulate(robot, law, 0.01, q0, dt=DT, **kw)  # compile / load the cache
        wall, cpu, res = best_run(lambda kw=kw: roboctrl.simulate(robot, law, T, q0, dt=DT,
                                                                   **kw), args.repeats)
        walls[name] = wall
        emit(workload="W2+hardware", case=name, robot=args.robot, backend=res.backend,
             loop=res.backend_reason or ("lane loop" if args.robot == "2r" else "member loop"),
             sim_time=T, wall_s=wall, cpu_s=cpu,
             loop_wall_s=res.wall_time, ratio_to_ideal=wall / walls["ideal"],
             saturated_s=float(res.saturated_time.max()),
             load_average=os.getloadavg()[0])
    ratio = walls["every part"] / walls["ideal"]
    print(f"every part / ideal = {ratio:.2f} (target <= 2); load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
