"""Samples per second of roboctrl.study.sweep, locally and on a 2-worker Dask LocalCluster.

Two workloads on the 2R with PD + constant gravity compensation (t_final = 5 s, dt = 2 ms,
2 500 RK4 steps per sample):

- ``grid``: K_P = diag(k1, k2) over a 16 × 16 grid — one robot, so every chunk is one
  batched compiled simulate;
- ``monte-carlo``: 2 gain levels × 150 draws of the true robot's masses and first link
  length — one robot per sample, so one compiled simulate per sample.

Run: ``python benchmarks/bench_sweep.py [--quick]``. Prints a table; not a test.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def workloads(quick: bool):
    from roboctrl.study import normal, relative

    k = list(np.linspace(5.0, 120.0, 8 if quick else 16))
    draws = 40 if quick else 150
    return {
        "grid": dict(gains={"Kp1": k, "Kp2": k}, chunk_size=64),
        "monte-carlo": dict(gains={"Kp": [50.0, 200.0]},
                            perturbations={"m1": relative(0.3), "m2": relative(0.3),
                                           "l1": normal(1.0, 0.02, low=0.9, high=1.1)},
                            samples=draws, seed=1, chunk_size=32),
    }


def run(client, quick, workers=None):
    from roboctrl.control import PDGravityCompensation
    from roboctrl.models import Planar2R
    from roboctrl.study import sweep

    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=100.0, Kd=10.0, q_d=[np.pi / 4, 0.0])
    common = dict(t_final=5.0, q0=[-np.pi / 2, 0.0], dt=2e-3, client=client, workers=workers)
    # warm-up: JIT/cache loading in this process or on every worker
    if workers is None:
        sweep(robot, law, gains={"Kp": [50.0, 80.0, 120.0]}, chunk_size=1,
              **{**common, "t_final": 0.1})
    out = {}
    for name, kw in workloads(quick).items():
        t0 = time.perf_counter()
        res = sweep(robot, law, **common, **kw)
        wall = time.perf_counter() - t0
        out[name] = (len(res), wall, res.frame)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller workloads")
    args = ap.parse_args()
    rows = []
    local = run(None, args.quick)
    for name, (n, wall, _) in local.items():
        rows.append(("local (in-process)", name, n, wall))
    pooled = run(None, args.quick, workers=2)
    for name, (n, wall, frame) in pooled.items():
        rows.append(("local, 2 processes (+spawn)", name, n, wall, frame.equals(local[name][2])))
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None, env={"NUMBA_NUM_THREADS": "1"}) as cluster, \
            Client(cluster) as client:
        dask = run(client, args.quick)
    for name, (n, wall, frame) in dask.items():
        rows.append(("dask LocalCluster, 2 workers", name, n, wall))
        same = frame.equals(local[name][2])
        rows[-1] += (same,)
    print(f"cores: {os.cpu_count()}")
    print(f"{'executor':<30} {'workload':<12} {'samples':>8} {'wall [s]':>9} {'samples/s':>10}"
          f"  identical to local")
    for r in rows:
        ident = "" if len(r) == 4 else ("yes" if r[4] else "NO")
        print(f"{r[0]:<30} {r[1]:<12} {r[2]:>8} {r[3]:>9.2f} {r[2] / r[3]:>10.1f}  {ident}")


if __name__ == "__main__":
    main()
