"""UR5 computed torque, 10 s at 1 kHz RK4 (issue 12, case c), compiled vs Pinocchio.

The UR5 is the generated symbolic model of the published data
(:func:`roboctrl.models.robots.ur5`); the law is feedback linearisation with the exact
model, q_d = q0 + 0.5 sin t per joint, Kp = 100, Kd = 20 (workload W2). The same loop then
runs on the shipped UR5 URDF (``URDFRobot``, its generated kernel; target ≤ 40 ms per 10 s)
when Pinocchio is importable. Pinocchio, when
importable, runs the same loop on a model built from the same table (its M(q) is compared
first), in a Python RK4 loop (rnea for the law, aba for the plant). Prints JSON lines.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_ur5.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    Q0_UR5,
    T_W2,
    best_of,
    emit,
    not_installed,
    peer,
    pin_model_from_data,
    pin_w2,
    track_error,
)
from _peers import w2_peers  # noqa: E402
from _workloads import _computed_torque, w2_ur5  # noqa: E402

import roboctrl  # noqa: E402
from roboctrl.models.robots import ur5  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    T = 1.0 if a.quick else T_W2
    t0 = time.perf_counter()
    robot, law, _ = w2_ur5()
    t1 = time.perf_counter()
    roboctrl.simulate(robot, law, 0.01, Q0_UR5, backend="compiled")
    t2 = time.perf_counter()
    emit(workload="setup", robot="ur5", derive_or_load_s=t1 - t0,
         first_compiled_call_s=t2 - t1, note="first call compiles the UR5 loop, or loads it "
         "from the numba cache")
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_UR5), 2 if a.quick
                             else 5)
    ours = wall
    emit(workload="W2", case="c", robot="ur5", tool="roboctrl", backend=res.backend,
         sim_time=T, wall_s=wall, cpu_s=cpu, loop_wall_s=res.wall_time,
         realtime_factor=T / wall, final_err=track_error(res.q[-1], Q0_UR5, T),
         target_s=0.030 * T / 10.0)
    pin = peer("pinocchio")
    if pin is None:
        not_installed("pinocchio", "W2 ur5")
    else:
        urdf_ur5(T, ours, res, repeats=2 if a.quick else 5)
        model = pin_model_from_data(pin, ur5())
        rng = np.random.default_rng(0)
        q = rng.uniform(-2, 2, 6)
        dM = float(np.abs(pin.crba(model, model.createData(), q) - robot.inertia(q)).max())
        pin_w2(pin, model, Q0_UR5, T=0.2)
        wall, cpu, qf = best_of(lambda: pin_w2(pin, model, Q0_UR5, T=T), 1 if a.quick else 3)
        emit(workload="W2", case="c", robot="ur5", tool="pinocchio", version=pin.__version__,
             method="python RK4 dt=1ms, rnea (law) + aba (plant) per stage", sim_time=T,
             wall_s=wall, cpu_s=cpu, final_err=track_error(qf, Q0_UR5, T),
             same_model_max_dM=dM, ratio_peer_over_roboctrl=wall / ours)
    w2_peers(ur5(), robot, Q0_UR5, T, ours, "c", repeats=1 if a.quick else 2,
             own_T=min(T, 2.0))


def urdf_ur5(T, ours, generated, repeats):
    """The same loop on the shipped UR5 URDF (``URDFRobot``): its generated, compiled kernel
    (checked against Pinocchio when built), nominal model = the same URDF."""
    from roboctrl.models import URDFRobot

    t0 = time.perf_counter()
    robot = URDFRobot.builtin("ur5")
    law = _computed_torque(robot, Q0_UR5)
    robot.kernel()
    t1 = time.perf_counter()
    roboctrl.simulate(robot, law, 0.01, Q0_UR5)
    t2 = time.perf_counter()
    emit(workload="setup", robot="ur5-urdf", load_and_kernel_s=t1 - t0,
         first_compiled_call_s=t2 - t1, note="kernel(): generate or load the code, check it "
         "against Pinocchio; the first call compiles the loop or loads it from the cache")
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, Q0_UR5), repeats)
    emit(workload="W2", case="c", robot="ur5-urdf", tool="roboctrl", backend=res.backend,
         backend_reason=res.backend_reason, sim_time=T, wall_s=wall, cpu_s=cpu,
         loop_wall_s=res.wall_time, final_err=track_error(res.q[-1], Q0_UR5, T),
         max_dq_vs_generated_dh=float(np.abs(res.q - generated.q).max()),
         ratio_over_generated_dh=wall / ours, target_s=0.040 * T / 10.0)


if __name__ == "__main__":
    main()
