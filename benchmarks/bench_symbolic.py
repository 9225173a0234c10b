"""Symbolic modelling benchmark: derivation and code-generation time, cold vs warm cache,
and evaluation time of the generated M, c, g (single state and a batch of 1000).

Run: ``OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_symbolic.py [--numba]``.
It uses a fresh temporary cache directory, so the first ("cold") numbers include the full
derivation; the "warm" numbers are a second process that only imports the cached code.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
import timeit

import numpy as np

ROBOTS = ("2r", "3r", "ur5")


def _best(fn, number):
    return min(timeit.repeat(fn, number=number, repeat=5)) / number


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--numba", action="store_true", help="also time numba-jitted kernels")
    args = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="roboctrl_bench_")
    os.environ["ROBOCTRL_CACHE"] = cache
    from roboctrl.models import symbolic

    print(f"cache: {cache}")
    print(f"{'robot':6} {'n':>2} {'coefs':>5} {'derive [s]':>11} {'codegen [s]':>12} "
          f"{'warm process [s]':>17}")
    numerics = {}
    for name in ROBOTS:
        t0 = time.perf_counter()
        model = symbolic.derive_robot(name)
        model._d  # noqa: B018 - force the derivation
        t1 = time.perf_counter()
        num = model.numeric()
        t2 = time.perf_counter()
        code = (f"import time; t = time.perf_counter(); from roboctrl.models import symbolic; "
                f"symbolic.derive_robot({name!r}).numeric(); "
                f"assert symbolic.DERIVATIONS[0] == 0; print(time.perf_counter() - t)")
        warm = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                    check=True, env=dict(os.environ)).stdout)
        numerics[name] = num
        print(f"{name:6} {num.n:2d} {num.parameters.size:5d} {t1 - t0:11.2f} {t2 - t1:12.2f} "
              f"{warm:17.2f}  (incl. imports)")

    print()
    print(f"{'robot':6} {'call':10} {'single [µs]':>12} {'batch 1000 [µs]':>16} "
          f"{'per state [µs]':>15}")
    rng = np.random.default_rng(0)
    for name, num in numerics.items():
        q, dq = rng.uniform(-2, 2, (2, num.n))
        Q, DQ = rng.uniform(-2, 2, (2, 1000, num.n))
        # (each lambda is timed before the loop moves on; the defaults bind this robot's)
        calls = {
            "M": (lambda num=num, q=q: num.inertia(q), lambda num=num, Q=Q: num.inertia(Q)),
            "c": (lambda num=num, q=q, dq=dq: num.coriolis(q, dq),
                  lambda num=num, Q=Q, DQ=DQ: num.coriolis(Q, DQ)),
            "g": (lambda num=num, q=q: num.gravity(q), lambda num=num, Q=Q: num.gravity(Q)),
        }
        for label, (single, batch) in calls.items():
            ts, tb = _best(single, 200) * 1e6, _best(batch, 20) * 1e6
            print(f"{name:6} {label:10} {ts:12.1f} {tb:16.1f} {tb / 1000:15.3f}")
        kernels, p = num.compiled_kernels()
        out = np.empty((num.n, num.n))
        tk = _best(lambda k=kernels, q=q, p=p, out=out: k["inertia"](q, p, out), 200) * 1e6
        print(f"{name:6} {'M kernel':10} {tk:12.1f} {'(plain Python)':>16}")
        if args.numba:
            import numba

            jit = numba.njit(kernels["inertia"])
            t0 = time.perf_counter()
            jit(q, p, out)
            tc = time.perf_counter() - t0
            tj = _best(lambda jit=jit, q=q, p=p, out=out: jit(q, p, out), 2000) * 1e6
            print(f"{name:6} {'M numba':10} {tj:12.2f} {'':>16} (compile {tc:.1f} s)")


if __name__ == "__main__":
    main()
