"""URDF robots on the numpy path (Pinocchio) against a hand-written Pinocchio RK4 loop.

W2 on the shipped UR5 URDF (feedback linearisation with the exact model, q_d = q0 + 0.5
sin t, Kp = 100, Kd = 20, RK4 at 1 kHz): ``simulate(..., backend="numpy")`` — the path a URDF
robot takes when its generated kernel is refused — against ``_common.pin_w2`` (a Python
RK4 loop with ``rnea`` for the law and ``aba`` for the plant, the least a Python loop
around Pinocchio can do), and the compiled path for scale. The target is a numpy path
within 1.5× of the hand-written loop. Prints JSON lines, with the load average (the machine
may be shared: a loaded machine inflates every figure).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_urdf.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import Q0_UR5, best_of, emit, not_installed, peer, pin_w2  # noqa: E402
from _workloads import _computed_torque  # noqa: E402

import roboctrl  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    pin = peer("pinocchio")
    if pin is None:
        not_installed("pinocchio", "W2 ur5 urdf")
        return
    from roboctrl.models import URDFRobot

    T, reps = (0.5, 2) if a.quick else (2.0, 3)
    robot = URDFRobot.builtin("ur5")
    law = _computed_torque(robot, Q0_UR5)
    load = os.getloadavg()
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_UR5,
                                                       backend="numpy"), reps)
    hwall, hcpu, qf = best_of(lambda: pin_w2(pin, robot.pinocchio_model, Q0_UR5, T=T), reps)
    emit(workload="W2", robot="ur5-urdf", tool="roboctrl", backend=res.backend, sim_time=T,
         wall_s=wall, cpu_s=cpu, per_10s_s=wall * 10.0 / T)
    emit(workload="W2", robot="ur5-urdf", tool="pinocchio", method="python RK4 dt=1ms, rnea "
         "(law) + aba (plant) per stage", sim_time=T, wall_s=hwall, cpu_s=hcpu,
         per_10s_s=hwall * 10.0 / T, max_dq=float(np.abs(qf - res.q[-1]).max()))
    roboctrl.simulate(robot, law, 0.01, Q0_UR5)  # compile, or load from the cache
    cwall, ccpu, fast = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_UR5), reps)
    emit(workload="W2", robot="ur5-urdf", tool="roboctrl", backend=fast.backend, sim_time=T,
         wall_s=cwall, cpu_s=ccpu, per_10s_s=cwall * 10.0 / T)
    emit(summary="numpy path / hand-written Pinocchio loop", ratio_wall=wall / hwall,
         ratio_cpu=cpu / hcpu, target=1.5, load_average_before=load,
         load_average_after=os.getloadavg())


if __name__ == "__main__":
    main()
