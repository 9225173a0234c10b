"""The compiled member loop: RK4 over the kernels of a robot and a law, member by member.

:func:`member_loop` is one numba loop for every closed loop: it calls the plant's
``forward_dynamics`` and the law's kernel (:mod:`roboctrl.kernel`) through function
pointers of the protocol's signatures and knows nothing of what they compute, so it is
compiled once and cached on disk by numba; :func:`batch_loop` binds it to a plant and a
law. Each kernel is compiled on its own, once per structure, and cached under its stable
key (:func:`roboctrl.kernel.entry`); parameters travel as arrays, so one compiled kernel
serves every parameter set and batch member of its structure.
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import threading
import time as _time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..kernel import LawKernel, ModelKernel, cached_jit, entry, jit, kernel_key, memo, signatures

__all__ = ["OK", "BAD_SAMPLE", "NONFINITE_STEP", "CONTRACT", "batch_loop",
           "member_loop", "scratch", "grid", "rows", "in_threads", "threads", "stored_steps", "drive", "run",
           "sampled_loop", "run_sampled"]

# status codes of a member
OK = 0
BAD_SAMPLE = 1  # the check of sample k (state, torque, bounds) failed
NONFINITE_STEP = 2  # the RK4 step produced a non-finite state at sample k

#: the bytes of trajectory one chunk of members holds while a batch is reduced on the fly
CHUNK_BYTES = 4 << 20

#: the fast-math flags of the compiled loops: floating-point contraction (FMA) only — no
#: 'nnan' / 'ninf', so NaN and infinity keep their IEEE meaning and the checks of a sample
#: stay
CONTRACT = frozenset({"contract"})


def _rk4_update(x, kk, h6, m):
    """``x[:m] += h/6 (k1 + 2(k2 + k3) + k4)``; whether the new state is finite."""
    finite = True
    for i in range(m):
        x[i] = x[i] + h6 * (kk[0, i] + 2.0 * (kk[1, i] + kk[2, i]) + kk[3, i])
        if not math.isfinite(x[i]):
            finite = False
    return finite


def _record(b, j, x, u, X, U, sb, tb, n):
    """Write the sample ``x``, ``u`` to slot ``j`` of member ``b``; whether it is bad
    (non-finite, :math:`|q_i|, |\\dot q_i| > sb` or :math:`|u_i| > tb`)."""
    bad = False
    for i in range(n):
        U[b, j, i] = u[i]
        if not math.isfinite(u[i]) or abs(u[i]) > tb:
            bad = True
    for i in range(x.shape[0]):
        X[b, j, i] = x[i]
        bad = bad or not math.isfinite(x[i])
        if i < 2 * n:
            bad = bad or abs(x[i]) > sb
    return bad


def _keep_failure(b, j, X, U, XF, UF):
    """A failed member's sample: slot ``j`` of ``X``, ``U`` into ``XF[b]``, ``UF[b]``."""
    for i in range(X.shape[2]):
        XF[b, i] = X[b, j, i]
    for i in range(U.shape[2]):
        UF[b, i] = U[b, j, i]


def _steps_compiled():
    """The compiled helpers of the member loops, inlined into them."""
    return memo("roboctrl.simulation.loop.helpers", lambda: tuple(
        jit(f, inline="always", fastmath=set(CONTRACT))
        for f in (_rk4_update, _keep_failure, _record)))


def scratch(plant: ModelKernel, law: LawKernel) -> tuple[np.ndarray, ...]:
    """The work arrays of one thread of a member loop (allocated once per thread)."""
    n, nz = plant.n, law.state_size
    nx = 2 * n + nz
    e = np.empty
    return (e(nx), e(nx), e((4, nx)), e(n), e(n), e(n), e(nz), e(nz), e(n), e(n),
            np.full(max(law.work, 1), np.nan), np.zeros(max(plant.work, 1)))


def batch_loop(plant: ModelKernel, law: LawKernel, share: bool) -> Any:
    """The compiled loop ``run(b0, b1, t, p, P, dist, sb, tb, re, X, U, XF, UF, status, fail,
    *work)`` of this plant and law: :func:`member_loop` bound to their kernels.

    It integrates the members ``b0 … b1-1`` with RK4 on the grid ``t`` and writes every
    ``re``-th sample (and the last) to ``X`` (B, T, nx) and ``U`` (B, T, n), member-major, so
    a member writes contiguous memory. ``P`` (B, ·) holds the law's parameter row of each
    member, ``dist`` (B, n) a constant disturbance added to the torque, ``p`` the plant's
    parameters. On a bad sample (non-finite, ``|q|, |q̇| > sb``, ``|u| > tb``) a member stops
    and ``status[b]`` / ``fail[b]`` say what happened at which step, ``XF[b]`` / ``UF[b]``
    the state and torque of that sample (of the last finite sample when the RK4 step turned
    non-finite). The work arrays (:func:`scratch`) come from the caller, so the loop
    allocates nothing and runs without reference counting and without the GIL: parallelism
    comes from threads running disjoint ranges. With ``share`` the plant reuses the
    :math:`M` and :math:`S\\dot q + g` the law left in its scratch (same model, same
    parameters, same state).

    Sample ``k`` is written to slot ``j = ⌈k / re⌉`` at every step, so a slot holds the last
    sample written to it, the recorded one: no branch on the record.
    """
    return functools.partial(member_loop(), *_entries(plant, law), plant.n, law.state_size,
                             bool(share))


def _entries(plant: ModelKernel, law: LawKernel) -> tuple[Any, Any]:
    """The law's kernel and the plant's ``forward_dynamics`` as the entry points the shared
    loops call through pointers (:func:`roboctrl.kernel.entry`, each under its stable key)."""
    return entry(law.fn, law.key), entry(plant.forward_dynamics, plant.key + ".forward_dynamics")


def member_loop() -> Any:
    """The one compiled member loop ``run(law, fd, n, nz, share, b0, b1, t, …)`` of every
    closed loop (:func:`batch_loop` binds its first five arguments).

    The law's kernel and the plant's ``forward_dynamics`` are function-typed arguments
    (:func:`roboctrl.kernel.signatures`): the loop calls them through pointers, so it is
    compiled once, whatever the law, the plant or their sizes, and cached on disk; each
    kernel is compiled (and cached) on its own (:func:`roboctrl.kernel.entry`)."""
    key = kernel_key(member_loop)
    return memo(key, lambda: _build_member_loop(key))


def _build_member_loop(key):
    from numba import types as T

    rk4_update, keep_failure, record = _steps_compiled()

    def run(law_fn, fd, N, NZ, SHARE, b0, b1, t, p, P, dist, sb, tb, re, X, U, XF, UF,
            status, fail, x, xs, kk, u, q, dq, z, dz, tau, ddq, wl, wp):
        NX = 2 * N + NZ
        steps = t.shape[0] - 1
        h = t[steps] / steps
        hh = 0.5 * h
        h6 = h / 6.0
        for b in range(b0, b1):
            Pb, db = P[b], dist[b]
            for i in range(NX):
                x[i] = X[b, 0, i]
            for i in range(wl.shape[0]):
                wl[i] = math.nan
            status[b] = OK
            fail[b] = -1
            j = 0  # the slot of this sample
            c = 0  # k mod re
            for k in range(steps + 1):
                tk = t[k]
                last = k == steps
                stop = False
                jw = j
                for st in range(1 if last else 4):
                    # the stage state xs and time ts
                    if st == 0:
                        ts = tk
                        for i in range(NX):
                            xs[i] = x[i]
                    elif st == 3:
                        ts = tk + h
                        for i in range(NX):
                            xs[i] = x[i] + h * kk[2, i]
                    else:
                        ts = tk + hh
                        for i in range(NX):
                            xs[i] = x[i] + hh * kk[st - 1, i]
                    for i in range(N):
                        q[i] = xs[i]
                        dq[i] = xs[N + i]
                    for i in range(NZ):
                        z[i] = xs[2 * N + i]
                    law_fn(ts, q, dq, z, Pb, u, dz, wl)
                    if st == 0:
                        if record(b, j, x, u, X, U, sb, tb, N):
                            status[b] = BAD_SAMPLE
                            fail[b] = k
                            stop = True
                            break
                        if c == 0 or last:
                            j += 1
                        if last:
                            break
                    for i in range(N):
                        tau[i] = u[i] + db[i]
                    if SHARE:
                        fd(q, dq, tau, p, ddq, wl, True)
                    else:
                        fd(q, dq, tau, p, ddq, wp, False)
                    for i in range(N):
                        kk[st, i] = dq[i]
                        kk[st, N + i] = ddq[i]
                    for i in range(NZ):
                        kk[st, 2 * N + i] = dz[i]
                if stop:
                    keep_failure(b, jw, X, U, XF, UF)
                    break
                if last:
                    break
                if not rk4_update(x, kk, h6, NX):
                    status[b] = NONFINITE_STEP
                    fail[b] = k + 1
                    keep_failure(b, jw, X, U, XF, UF)
                    break
                c += 1
                if c == re:
                    c = 0

    s = signatures()
    a1, a2, a3, i1, f8, i8 = s["a1"], s["a2"], s["a3"], s["i1"], T.float64, T.int64
    sig = T.void(s["law_fn"], s["forward_dynamics_fn"], i8, i8, T.boolean, i8, i8, a1, a1,
                 a2, a2, f8, f8, i8, a3, a3, a2, a2, i1, i1,
                 a1, a1, a2, a1, a1, a1, a1, a1, a1, a1, a1, a1)
    return cached_jit(run, key, signature=sig, options={"fastmath": set(CONTRACT)})


def threads() -> int:
    """Threads for a batch: ``$ROBOCTRL_NUM_THREADS``, else numba's thread count (the cores)."""
    import os

    env = os.environ.get("ROBOCTRL_NUM_THREADS")
    if env:
        return max(1, int(env))
    from numba import config

    return max(1, int(config.NUMBA_NUM_THREADS))


def grid(x0: np.ndarray, t_final: float, dt: float
         ) -> tuple[tuple[int, ...], int, NDArray[np.float64], float]:
    """The batch shape, member count, the time grid and its step of a run."""
    batch = x0.shape[:-1]
    steps = max(1, int(round(t_final / dt)))
    t = np.linspace(0.0, t_final, steps + 1)
    return batch, math.prod(batch), t, t_final / steps


def stored_steps(steps: int, record_every: int) -> NDArray[np.int64]:
    """The steps whose samples are stored: every ``record_every``-th and the last."""
    ks = np.arange(0, steps + 1, record_every)
    return ks if ks[-1] == steps else np.append(ks, steps)


def drive(loop: Any, t: NDArray[np.float64], consts: tuple, members: tuple, x0: np.ndarray,
          n: int, sb: float, tb: float, *, block: int, work: Callable[[], tuple],
          member_major: bool, record_every: int = 1, reduce: Callable | None = None,
          extra: int = 0, last_only: bool = False) -> dict[str, Any]:
    """Run a compiled loop ``loop(b0, b1, t, *consts, *members, sb, tb, re, X, U, XF, UF,
    status, fail, *work)`` over the members of ``x0`` (B, nx) in threads (chunks of
    multiples of ``block``); the raw result dict of :func:`roboctrl.simulate`.

    ``members`` are the per-member arrays (member on axis 0); ``X``, ``U`` are member-major
    (B, T, ·) or time-major (T, B, ·), their first sample the initial state. With
    ``reduce`` nothing is stored: chunks of members of about :data:`CHUNK_BYTES` run one
    after the other in each thread into a buffer of every step, and
    ``reduce(members_slice, steps, X, U, fail)`` (time-major views) folds each chunk in.
    With ``extra`` the loop also takes ``E`` (``extra`` further signals of every stored
    sample, laid out as ``X``) and ``S`` (B, n) after ``fail``; they come back as ``e``
    (time-major; not with ``reduce``) and ``saturated_time``. With ``last_only`` (a loop
    that reduces its run itself) ``X``, ``U`` hold one sample, each member's latest, and
    come back as ``x``, ``u`` (1, B, ·); the steps are those of a reduced run.
    """
    B, nx = x0.shape
    steps = t.shape[0] - 1
    status = np.zeros(B, dtype=np.int64)
    fail = np.full(B, -1, dtype=np.int64)
    XF, UF = np.full((B, nx), np.nan), np.full((B, n), np.nan)

    S = np.zeros((B, n))

    def buffers(sl, T, kept=None):
        """``X``, ``U``, ``E`` for the members ``sl`` (the arrays ``kept`` when they have
        that shape: the chunks of one call reuse theirs, and touch no fresh memory), the
        first sample the initial state."""
        m = sl.stop - sl.start
        shape = ((m, T) if member_major else (T, m)) + (nx,)
        if kept is not None and kept[0].shape == shape:
            X, U, E = kept
        else:
            X = np.empty(shape)
            U, E = np.empty(X.shape[:2] + (n,)), np.empty(X.shape[:2] + (extra,))
        (X[:, 0] if member_major else X[0])[...] = x0[sl]
        return X, U, E

    def more(sl, E):
        return (E, S[sl]) if extra else ()

    def tmajor(a):
        return a.transpose(1, 0, 2) if member_major else a

    ks = stored_steps(steps, 1 if reduce is not None or last_only else record_every)
    t0 = _time.perf_counter()
    if reduce is None:
        X, U, E = buffers(slice(0, B), 1 if last_only else len(ks))
        in_threads(B, block, work, lambda b0, b1, w: loop(
            b0, b1, t, *consts, *members, sb, tb, record_every, X, U, XF, UF, status, fail,
            *more(slice(0, B), E), *w))
        out = {"x": tmajor(X), "u": tmajor(U)}
        if extra:
            out["e"] = tmajor(E)
    else:
        L = max(block, CHUNK_BYTES // (8 * (nx + n) * (steps + 1)) // block * block)

        def call(b0, b1, w):
            kept = None
            for c0 in range(b0, b1, L):
                sl = slice(c0, min(b1, c0 + L))
                X, U, E = kept = buffers(sl, steps + 1, kept)
                loop(0, sl.stop - c0, t, *consts, *(a[sl] for a in members), sb, tb, 1, X, U,
                     XF[sl], UF[sl], status[sl], fail[sl], *more(sl, E), *w)
                reduce(sl, ks, tmajor(X), tmajor(U), fail[sl])

        in_threads(B, L, work, call)
        out = {}
    out.update(t=t[ks], steps=ks, dt=float(t[-1] / steps), wall_time=_time.perf_counter() - t0,
               status=status, fail=fail, fail_x=XF, fail_u=UF)
    if extra:
        out["saturated_time"] = S
    return out


def run(mk: ModelKernel, lk: LawKernel, share: bool, dist: ArrayLike, x0: np.ndarray,
        t_final: float, dt: float, sb: float, tb: float, *, record_every: int = 1,
        reduce: Callable | None = None) -> dict[str, Any]:
    """Any closed loop with kernels in the member loop (:func:`batch_loop`): the raw
    result dict of :func:`drive`, with the run's ``batch`` shape."""
    n = mk.n
    batch, _, t, _ = grid(x0, t_final, dt)
    batch = np.broadcast_shapes(lk.params.batch_shape, batch)
    nx = x0.shape[-1]
    x0 = rows(x0, batch, (nx,))
    out = drive(batch_loop(mk, lk, share), t, (np.array(mk.p, dtype=float),),
                (lk.params.rows(batch), rows(dist, batch, (n,))), x0, n, sb, tb, block=1,
                work=lambda: scratch(mk, lk), member_major=True, record_every=record_every,
                reduce=reduce)
    out["batch"] = batch
    return out


def rows(a: ArrayLike, batch: tuple[int, ...], tail: tuple[int, ...]) -> NDArray[np.float64]:
    """Broadcast ``a`` to ``batch + tail`` and flatten: ``(B, prod(tail))``, a fresh C array
    (one compiled signature for every call)."""
    a = np.broadcast_to(np.asarray(a, float), batch + tail)
    return np.array(a.reshape((-1, math.prod(tail))), dtype=float, order="C")


def in_threads(B: int, block: int, work: Callable[[], tuple[np.ndarray, ...]],
               call: Callable[[int, int, tuple[np.ndarray, ...]], Any]) -> None:
    """Run ``call(b0, b1, work_arrays)`` on contiguous chunks of ``range(B)`` (multiples of
    ``block``), two per core, in GIL-free threads — the caller's and ``workers - 1`` of a
    kept pool — that each own one set of work arrays (``work()``) and take the next chunk
    until none is left: a core shared with other work then takes fewer chunks. (Each
    chunk costs ≈ 90 µs of dispatch: four per core made a 1000-member 2R run of 2 ms
    1.07 ms where this takes 0.70, and a 2 s one no faster.)"""
    workers = min(-(-B // block), threads())
    if workers == 1:
        call(0, B, work())
        return
    chunks = min(-(-B // block), 2 * workers)
    edges = np.minimum(np.linspace(0, -(-B // block), chunks + 1).round().astype(int) * block, B)
    spans = [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    taken = itertools.count()  # next() is atomic under the GIL

    def runner():
        arrays = None
        for i in iter(taken.__next__, None):
            if i >= len(spans):
                return
            arrays = work() if arrays is None else arrays
            call(*spans[i], arrays)

    pool = _pool(workers - 1)
    jobs = [pool.submit(runner) for _ in range(workers - 1)]
    try:
        runner()
    finally:
        # a job still queued (the pool busy with another caller's batch) has taken no
        # chunk: it is cancelled, not waited for; the others finish theirs before this
        # returns (or raises)
        for job in jobs:
            job.cancel() or job.result()


#: the thread pools of :func:`in_threads`, one per worker count, kept for the process
#: (starting two threads and a pool at each call cost ≈ 0.5 ms: 1 % of a 1000-member
#: batch of 2 s, most of a short one); emptied in a forked child, whose pools have no
#: threads
_POOLS: dict[int, Any] = {}
_POOLS_LOCK = threading.Lock()


def _forget_pools() -> None:
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()  # a fork may have caught it held


os.register_at_fork(after_in_child=_forget_pools)


def _pool(workers: int) -> Any:
    """The process's pool of ``workers`` threads (made at its first use)."""
    with _POOLS_LOCK:
        pool = _POOLS.get(workers)
        if pool is None:
            from concurrent.futures import ThreadPoolExecutor

            pool = _POOLS[workers] = ThreadPoolExecutor(workers,
                                                        thread_name_prefix="roboctrl-batch")
        return pool


def sampled_loop(plant: ModelKernel, law: LawKernel, sampler: Any) -> Any:
    """The compiled sampled-data loop ``run(b0, b1, t, p, C, P, dist, H, nu, sb, tb, re, X,
    U, XF, UF, status, fail, E, S, *work)`` (:mod:`roboctrl.simulation.hardware`).

    As :func:`batch_loop`, with the law evaluated only at every ``C[3]``-th step (the
    sample instants) on the measurement of the ``sampler``
    (:class:`~roboctrl.simulation.hardware.SamplerKernel`: sensor, delay line, actuator),
    its state advanced there by :math:`z_{k+1} = z_k + T_c\\dot z_k` (``T_c = C[2]``), and
    the applied torque held while RK4 integrates the plant (its ``q``, ``q̇``; ``z`` has no
    derivative between samples). ``H`` (B, 3n) and ``nu`` (B, ·) are the sampler's rows
    and each member's noise. Besides ``X`` and ``U`` (the applied torque) the loop writes
    ``E`` (B, T, 3n): the measured q̂, the velocity estimate and the command of each stored
    sample (those of the last sample instant), and adds to ``S`` (B, n) the time each
    joint's applied torque differed from the command. One compiled loop serves every law,
    plant and sampler: it calls their kernels through pointers (:func:`member_loop`).
    """
    key = kernel_key(sampled_loop)
    loop = memo(key, lambda: _build_sampled_loop(key))
    return functools.partial(loop, *_entries(plant, law),
                             entry(sampler.measure, sampler.key + ".measure"),
                             entry(sampler.actuate, sampler.key + ".actuate"),
                             plant.n, law.state_size)


def _build_sampled_loop(key):
    """The one sampled loop, for every law, plant, sensor and actuator (function-typed
    arguments, as in :func:`member_loop`)."""
    from numba import types as T

    rk4_update, keep_failure, record = _steps_compiled()

    def run(law_fn, fd, measure, actuate, N, NZ, b0, b1, t, p, C, P, dist, H, nu, sb, tb, re, X, U, XF, UF,
            status, fail, E, S, x, xs, kk, u, q, dq, z, dz, tau, ddq, wl, wp, qm, dqm, cmd,
            held, sat, st):
        NX = 2 * N + NZ
        steps = t.shape[0] - 1
        h = t[steps] / steps
        hh = 0.5 * h
        h6 = h / 6.0
        Tc = C[2]
        M = int(C[3])
        for b in range(b0, b1):
            Pb, db, Hb, nub = P[b], dist[b], H[b], nu[b]
            for i in range(NX):
                x[i] = X[b, 0, i]
            for i in range(wl.shape[0]):
                wl[i] = math.nan
            for i in range(st.shape[0]):
                st[i] = 0.0
            status[b] = OK
            fail[b] = -1
            j = 0  # the slot of this sample
            c = 0  # k mod re
            ms = 0  # k mod M
            s = 0  # the sample instant
            for k in range(steps + 1):
                tk = t[k]
                last = k == steps
                if ms == 0:
                    if s > 0:
                        for i in range(NZ):
                            x[2 * N + i] = x[2 * N + i] + Tc * dz[i]
                    for i in range(N):
                        q[i] = x[i]
                        dq[i] = x[N + i]
                    for i in range(NZ):
                        z[i] = x[2 * N + i]
                    measure(s, q, dq, Hb, nub, C, st, qm, dqm)
                    law_fn(tk, qm, dqm, z, Pb, u, dz, wl)
                    actuate(s, u, Hb, st, cmd, held, sat)
                    s += 1
                for i in range(N):
                    E[b, j, i] = qm[i]
                    E[b, j, N + i] = dqm[i]
                    E[b, j, 2 * N + i] = cmd[i]
                if record(b, j, x, held, X, U, sb, tb, N):
                    status[b] = BAD_SAMPLE
                    fail[b] = k
                    keep_failure(b, j, X, U, XF, UF)
                    break
                jw = j
                if c == 0 or last:
                    j += 1
                if last:
                    break
                for i in range(N):
                    S[b, i] += h * sat[i]
                    tau[i] = held[i] + db[i]
                for st_ in range(4):
                    if st_ == 0:
                        for i in range(2 * N):
                            xs[i] = x[i]
                    elif st_ == 3:
                        for i in range(2 * N):
                            xs[i] = x[i] + h * kk[2, i]
                    else:
                        for i in range(2 * N):
                            xs[i] = x[i] + hh * kk[st_ - 1, i]
                    for i in range(N):
                        q[i] = xs[i]
                        dq[i] = xs[N + i]
                    fd(q, dq, tau, p, ddq, wp, False)
                    for i in range(N):
                        kk[st_, i] = dq[i]
                        kk[st_, N + i] = ddq[i]
                if not rk4_update(x, kk, h6, 2 * N):
                    status[b] = NONFINITE_STEP
                    fail[b] = k + 1
                    keep_failure(b, jw, X, U, XF, UF)
                    break
                c += 1
                if c == re:
                    c = 0
                ms += 1
                if ms == M:
                    ms = 0

    s = signatures()
    a1, a2, a3, i1, f8, i8 = s["a1"], s["a2"], s["a3"], s["i1"], T.float64, T.int64
    sig = T.void(s["law_fn"], s["forward_dynamics_fn"], s["measure_fn"], s["actuate_fn"],
                 i8, i8, i8, i8, a1, a1, a1, a2, a2,
                 a2, a2, f8, f8, i8, a3, a3, a2, a2, i1, i1, a3, a2,
                 a1, a1, a2, a1, a1, a1, a1, a1, a1, a1, a1, a1,
                 a1, a1, a1, a1, a1, a1)
    return cached_jit(run, key, signature=sig, options={"fastmath": set(CONTRACT)})


def run_sampled(mk: ModelKernel, lk: LawKernel, sampler: Any, hw: Any, dist: ArrayLike,
                x0: np.ndarray, t_final: float, dt: float, sb: float, tb: float, *,
                record_every: int = 1, reduce: Callable | None = None) -> dict[str, Any]:
    """A sampled-data closed loop (``hw``, a :class:`~roboctrl.simulation.hardware.Hardware`)
    in :func:`sampled_loop`: the raw result dict of :func:`drive` with ``e`` and
    ``saturated_time``, and the run's ``batch`` shape."""
    n = mk.n
    batch, _, t, h = grid(x0, t_final, dt)
    batch = np.broadcast_shapes(lk.params.batch_shape, batch, hw.batch_shape())
    nx = x0.shape[-1]
    x0 = rows(x0, batch, (nx,))
    B = x0.shape[0]
    steps = t.shape[0] - 1
    nu = hw.noise(B, steps).reshape(B, -1) if hw.noisy else np.zeros((B, 1))
    C = np.append(sampler.coefficients, float(hw.m))

    def work():
        e = np.empty
        return scratch(mk, lk) + (e(n), e(n), e(n), e(n), e(n), np.zeros(max(sampler.state, 1)))

    out = drive(sampled_loop(mk, lk, sampler), t, (np.array(mk.p, dtype=float), C),
                (lk.params.rows(batch), rows(dist, batch, (n,)), sampler.rows(hw, batch),
                 np.ascontiguousarray(nu)), x0, n, sb, tb, block=1, work=work,
                member_major=True, record_every=record_every, reduce=reduce, extra=3 * n)
    out["batch"] = batch
    return out
