"""roboctrl beside every peer at its best, every ratio from this one run (cases a, b, c).

(a) W2 on the planar 2R, (b) W3: 1000 batched 2R loops, 2 s each (and W4: the numpy batch
at other sizes), (c) W2 on the UR5 (roboctrl's generated symbolic model; the peers load
the URDF written from the same DH table). The peers (:mod:`_best_peers`): Pinocchio's C++
algorithms in a compiled RK4 loop (-O3 -march=native), single- and multi-threaded for the
batch, Pinocchio's parallel Python API, the hand-vectorised numpy batch, Drake's C++
``InverseDynamicsController`` diagram (fixed RK3, default integrator, RK5 / RK3 at the
accuracy of ours), MuJoCo ``mj_step`` from C (law a C callback) and from Python. A peer that is missing prints
``unavailable: <reason>``.

With an exact nominal model roboctrl's plant reuses the law's M, S q̇ + g within a stage
(member loop: generated models, planar nR); the peers do not, so (c) is compared with that
reuse off, and the reuse is measured on its own (:func:`reuse_off`). The 2R lane loop of
(a) and (b) shares the stage's sine and cosine between law and plant and recomputes M;
(a) is also run in the member loop with the reuse off (law and plant evaluate everything
separately), beside it.

One JSON object per line; ``results.py`` (``make bench-peers``) writes RESULTS.md from them.

    OMP_NUM_THREADS=1 .venv-bench/bin/python benchmarks/bench_best.py [--quick] [--only a,b,c]
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _best_peers as bp  # noqa: E402
from _common import (  # noqa: E402
    B_W3,
    DT,
    T_W2,
    T_W3,
    best_of,
    emit,
    peer,
    pin_model_from_data,
    track_error,
)
from _peers import _urdf_file  # noqa: E402
from _workloads import w2_2r, w2_ur5, w3_2r  # noqa: E402

import roboctrl  # noqa: E402
from roboctrl.models.robots import planar_2r, ur5  # noqa: E402

#: the keyword of ``roboctrl.simulate`` that turns the reuse off, when this roboctrl has it
REUSE_KEYWORD = "reuse_dynamics"


def cpu_model():
    """The CPU's model name and the vector extensions -march=native may use."""
    try:
        info = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    name = next((s.split(":", 1)[1].strip() for s in info if s.startswith("model name")),
                platform.machine())
    flags = next((s.split(":", 1)[1].split() for s in info if s.startswith("flags")), [])
    have = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    return f"{name} ({', '.join(have) or 'no AVX2'})"


def git_rev():
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=here,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no",
                                "src"], cwd=here.parent, capture_output=True,
                               text=True).stdout.strip()
        return rev + ("+dirty src" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


@contextlib.contextmanager
def reuse_off():
    """``(simulate keyword arguments, how)`` that run the member loop without the plant's
    reuse of the law's M, S q̇ + g.

    Uses ``simulate(..., reuse_dynamics=False)`` when roboctrl has it; else wraps the
    private ``roboctrl.simulation.loop.run`` so it is called with ``share=False`` (the
    runner looks it up at each call) and records whether the reuse had been on."""
    if REUSE_KEYWORD in inspect.signature(roboctrl.simulate).parameters:
        yield {REUSE_KEYWORD: False}, f"simulate({REUSE_KEYWORD}=False)", None
        return
    from roboctrl.simulation import loop

    original, seen = loop.run, []

    def run(mk, lk, share, *args, **kw):
        seen.append(bool(share))
        return original(mk, lk, False, *args, **kw)

    loop.run = run
    try:
        yield {}, ("no public switch in this roboctrl: the private roboctrl.simulation."
                   "loop.run called with share=False"), seen
    finally:
        loop.run = original


def ours_w2(case, robot, law, q0, T, repeats, **kw):
    roboctrl.simulate(robot, law, 0.01, q0, **kw)  # compile or load the loop
    wall, cpu, res = best_of(lambda: roboctrl.simulate(robot, law, T, q0, dt=DT, **kw),
                             repeats)
    return dict(case=case, workload="W2", tool="roboctrl", version=roboctrl.__version__,
                backend=res.backend, sim_time=T, wall_s=wall, cpu_s=cpu,
                loop_wall_s=res.wall_time, final_err=track_error(res.q[-1], q0, T),
                exact_err=bp.exact_error(res.q[-1], q0, T))


def with_ratio(row, ours, case, workload):
    """Emit ``row`` with its wall and CPU times over ``ours`` (roboctrl's row of the case)."""
    row = {"case": case, "workload": workload, **row}
    if "wall_s" in row:
        row["ratio_peer_over_roboctrl"] = row["wall_s"] / ours["wall_s"]
        row["ratio_cpu_peer_over_roboctrl"] = row["cpu_s"] / ours["cpu_s"]
    emit(**row)
    return row


def w2_peers(case, data, robot, q0, T, R, ours, log):
    """The compiled peers of W2 on ``data`` (C++ Pinocchio, Drake's C++ controller at
    ``ours``' accuracy, MuJoCo from C and from Python), each row with its ratio to ``ours``;
    the same model checked through M(q) at a test configuration."""
    qt = q0 + np.linspace(-0.4, 0.3, len(q0))
    Mref, urdf = robot.inertia(qt), _urdf_file(data)
    for row in bp.pinocchio_cpp_w2(data, urdf, q0, T, R, Mref, qt, log=log):
        with_ratio(row, ours, case, "W2")
    for row in bp.drake_idc(data, q0, T, max(1, R // 2), ours["exact_err"], Mref, qt,
                            quick=T < T_W2):
        with_ratio(row, ours, case, "W2")
    with_ratio(bp.mujoco_c(data, q0, T, R, Mref, qt, log=log), ours, case, "W2")
    with_ratio(bp.mujoco_step(data, q0, T, max(1, R // 2), Mref, qt), ours, case, "W2")


def case_a(T, R, log):
    robot, law, q0 = w2_2r()
    ours = ours_w2("a", robot, law, q0, T, R)
    ours["method"] = ("compiled 2R lane loop, RK4 dt=1ms (law and plant share the stage's "
                      "sine and cosine; M recomputed by the plant; no switch)")
    emit(**ours)
    # the same closed loop with law and plant evaluating everything separately: a state
    # bound above the lane loop's sine/cosine range sends it to the member loop, run there
    # with the reuse off
    with reuse_off() as (kw, how, seen):
        sep = ours_w2("a", robot, law, q0, T, R, state_bound=1e7, **kw)
    sep["method"] = (f"compiled member loop (state_bound=1e7 leaves the lane loop), law and "
                     f"plant evaluate separately, reuse off: {how}")
    sep["ratio_over_lane_loop"] = sep["wall_s"] / ours["wall_s"]
    if seen is not None:
        sep["reuse_was_on"] = any(seen)
    emit(**sep)
    w2_peers("a", planar_2r(), robot, q0, T, R, ours, log)


def ours_batch(B, T, R, threads, **kw):
    """roboctrl's W3 batch of ``B`` on ``threads`` threads (``kw``: further ``simulate``
    options): ``(q0, best wall, its CPU, result)``."""
    robot, law, q0 = w3_2r(B)
    os.environ["ROBOCTRL_NUM_THREADS"] = str(threads)
    try:
        roboctrl.simulate(robot, law, 0.01, q0, **kw)
        return (q0, *best_of(lambda: roboctrl.simulate(robot, law, T, q0, dt=DT, **kw), R))
    finally:
        del os.environ["ROBOCTRL_NUM_THREADS"]


def case_b(T, B, R, sizes, log):
    steps = B * int(round(T / DT))
    ours = {}
    for threads in (1, 2):
        q0, wall, cpu, res = ours_batch(B, T, R, threads)
        ours[threads] = (steps / wall, steps / cpu)
        emit(case="b", workload="W3", tool="roboctrl", version=roboctrl.__version__,
             backend=res.backend, method=f"compiled 2R lane loop, every sample stored, "
             f"{threads} thread(s)", record="every sample",
             threads=threads, batch=B, sim_time=T, wall_s=wall, cpu_s=cpu,
             loop_wall_s=res.wall_time, robot_steps_per_s=steps / wall,
             max_final_err=track_error(res.q[-1], q0, T))
        # what the peers return: each member's final state (and here its error and torque
        # reductions), no trajectory
        q0, wall, cpu, res = ours_batch(B, T, R, threads, summary_only=True)
        emit(case="b", workload="W3", tool="roboctrl", version=roboctrl.__version__,
             backend=res.backend, method=f"compiled 2R lane loop, summary_only=True (final "
             f"states and per-member reductions, no trajectory, as the peers), {threads} "
             f"thread(s)", record="summary", threads=threads, batch=B, sim_time=T,
             wall_s=wall, cpu_s=cpu, robot_steps_per_s=steps / wall,
             max_final_err=track_error(res.q, q0, T))

    def ratio(row, threads):
        row = {"case": "b", "workload": "W3", **row}
        if "robot_steps_per_s" in row:
            row["ratio_roboctrl_over_peer"] = ours[threads][0] / row["robot_steps_per_s"]
            row["ratio_cpu_roboctrl_over_peer"] = (ours[threads][1] * row["cpu_s"]
                                                   / (B * int(round(T / DT))))
            row["ratio_against_roboctrl_threads"] = threads
        emit(**row)

    data = planar_2r()
    for row in bp.pinocchio_cpp_w3(data, _urdf_file(data), q0, T, B, (1, 2), max(1, R // 2),
                                   log=log):
        ratio(row, row.get("threads", 1))
    pin = peer("pinocchio")
    model = pin_model_from_data(pin, data) if pin is not None else None
    for threads in (1, 2):
        ratio(bp.pinocchio_parallel_w3(model, q0, T, B, threads, max(1, R // 2))
              if model is not None else bp.unavailable("pinocchio is not importable"),
              threads)
    ratio(bp.numpy_batch(data, q0, T, B, max(1, R // 2)), 1)
    for size in sizes:  # W4: the numpy batch at other sizes, beside ours at the same size
        wall = ours_batch(size, T, max(1, R // 2), 1)[1]
        row = bp.numpy_batch(data, q0, T, size, 1)
        row.update(case="b", workload="W4",
                   roboctrl_1thread_robot_steps_per_s=size * int(round(T / DT)) / wall,
                   ratio_roboctrl_over_peer=row["wall_s"] / wall)
        emit(**row)


def case_c(T, R, log):
    robot, law, q0 = w2_ur5()
    on = ours_w2("c", robot, law, q0, T, R)
    on["method"] = "compiled member loop (generated UR5), plant reuses the law's M, S q̇ + g"
    on["reuse"] = True
    with reuse_off() as (kw, how, seen):
        off = ours_w2("c", robot, law, q0, T, R, **kw)
    off["method"] = f"compiled member loop (generated UR5), reuse off: {how}"
    off["reuse"] = False
    if seen is not None:
        off["reuse_was_on"] = any(seen)
    on["ratio_reuse_off_over_on"] = off["wall_s"] / on["wall_s"]
    emit(**on)
    emit(**off)
    w2_peers("c", ur5(), robot, q0, T, R, off, log)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="short runs, for a smoke test")
    ap.add_argument("--only", default="a,b,c")
    a = ap.parse_args()
    only = a.only.split(",")
    R = 2 if a.quick else 5

    def log(msg):
        emit(event="log", message=msg)

    versions = {name: bp.version(name) for name in
                ("pin", "mujoco", "drake", "numpy", "numba", "roboctrl")}
    emit(event="start", python=sys.version.split()[0], cpu=cpu_model(), cores=os.cpu_count(),
         omp=os.environ.get("OMP_NUM_THREADS"), loadavg=bp.load_average(),
         roboctrl_git=git_rev(), versions=versions, quick=a.quick)
    if "a" in only:
        case_a(1.0 if a.quick else T_W2, R, log)
    if "b" in only:
        case_b(0.2 if a.quick else T_W3, 100 if a.quick else B_W3, R,
               (10,) if a.quick else (1, 100, 10000), log)
    if "c" in only:
        case_c(1.0 if a.quick else T_W2, R, log)
    emit(event="end", loadavg=bp.load_average())


if __name__ == "__main__":
    main()
