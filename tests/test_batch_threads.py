"""The threads of a batch (:func:`roboctrl.simulation.loop.in_threads`): the caller's and
those of one pool per worker count, kept across runs, and a fresh one in a forked child
(whose inherited pool has no threads: reusing it would hang)."""

from __future__ import annotations

import multiprocessing
import threading

import numpy as np
import pytest

pytest.importorskip("numba")

import roboctrl  # noqa: E402
from roboctrl.control import FeedbackLinearization  # noqa: E402
from roboctrl.models import Planar2R  # noqa: E402
from roboctrl.simulation import loop  # noqa: E402
from roboctrl.trajectory import Sinusoid  # noqa: E402


def _batch(B=96):
    robot = Planar2R()
    Kp = np.linspace(50.0, 200.0, B)[:, None, None] * np.eye(2)
    law = FeedbackLinearization(robot, Kp=Kp, Kd=20.0,
                                reference=Sinusoid(offset=[0.1, 0.2], amplitude=0.5, omega=1.0))
    return robot, law


def _final(T=0.2):
    robot, law = _batch()
    res = roboctrl.simulate(robot, law, T, [0.1, 0.2])
    return res.q[:, -1]


def test_runs_share_one_pool_and_its_threads(monkeypatch):
    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "2")
    a = _final()
    pool = loop._POOLS[1]  # two workers: the caller and one thread of the pool
    names = {t.name for t in threading.enumerate() if t.name.startswith("roboctrl-batch")}
    b = _final()
    assert loop._POOLS[1] is pool
    assert {t.name for t in threading.enumerate()
            if t.name.startswith("roboctrl-batch")} == names and len(names) == 1
    np.testing.assert_array_equal(a, b)
    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "1")  # one thread: no pool
    np.testing.assert_array_equal(_final(), a)


def _child(queue):
    queue.put(_final())


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(),
                    reason="no fork on this platform")
def test_a_forked_child_runs_batches_on_its_own_pool(monkeypatch):
    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "2")
    expected = _final()  # the parent's pool exists before the fork
    assert 1 in loop._POOLS
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_child, args=(queue,))
    child.start()
    try:
        got = queue.get(timeout=120)
    finally:
        child.join(30)
        if child.is_alive():
            child.kill()
    assert child.exitcode == 0
    np.testing.assert_array_equal(got, expected)


def test_chunks_cover_the_members_once_and_a_failure_is_raised_after_the_others(monkeypatch):
    import time

    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "2")
    seen, owners = [], set()

    def call(a, b, work):
        owners.add((threading.get_ident(), id(work)))
        seen.append((a, b))

    loop.in_threads(103, 10, lambda: [np.zeros(1)], call)
    spans = sorted(seen)
    assert spans[0][0] == 0 and spans[-1][1] == 103
    assert all(x[1] == y[0] for x, y in zip(spans, spans[1:]))  # contiguous, once each
    assert all(a % 10 == 0 for a, _ in spans) and len(spans) == 4  # two per worker
    assert len({t for t, _ in owners}) == len(owners)  # one set of work arrays per thread
    finished = []

    def failing(a, b, work):
        if a == 0:
            raise ValueError("chunk 0 failed")
        time.sleep(0.05)
        finished.append(a)

    with pytest.raises(ValueError, match="chunk 0 failed"):
        loop.in_threads(40, 10, lambda: None, failing)
    done = sorted(finished)  # what ran had finished: nothing runs after the raise
    time.sleep(0.2)
    assert done == sorted(finished) and set(done) <= {10, 20, 30}


def test_a_batch_does_not_wait_for_another_callers_batch(monkeypatch):
    """Two callers share the pool: while one's long chunks hold its thread, the other's
    batch runs on its own thread and returns without waiting for them."""
    import time

    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "2")
    started = threading.Event()

    def slow(a, b, work):
        started.set()
        time.sleep(0.4)

    other = threading.Thread(target=loop.in_threads, args=(20, 10, lambda: None, slow))
    other.start()
    try:
        assert started.wait(5)
        time.sleep(0.05)  # both of its chunks have started: the pool's thread is busy
        seen = []
        t0 = time.perf_counter()
        loop.in_threads(40, 10, lambda: None, lambda a, b, w: seen.append(a))
        assert time.perf_counter() - t0 < 0.2 and sorted(seen) == [0, 10, 20, 30]
    finally:
        other.join()


def test_stored_samples_are_written_with_streaming_stores():
    """The lane loop's sample stores: a[i, j, k] = v, as non-temporal stores followed by an
    sfence on x86-64 (plain stores elsewhere); a stored batch equals its members run one by
    one through the member loop."""
    import numba

    from roboctrl.simulation import lanes

    store, fence = lanes._streaming()

    @numba.njit
    def put(a, v):
        store(a, 1, 2, 0, v)
        fence()

    a = np.zeros((3, 4, 2))
    put(a, 2.5)
    assert a[1, 2, 0] == 2.5 and a.sum() == 2.5
    if lanes._STREAMING:
        ir = next(iter(put.inspect_llvm().values()))
        assert "!nontemporal" in ir and "llvm.x86.sse.sfence" in ir
    robot, law = _batch(70)
    batch = roboctrl.simulate(robot, law, 0.1, [0.3, 0.6], dt=1e-3)
    assert batch.backend == "compiled" and "lane" not in (batch.backend_reason or "")
    for b in (0, 63, 64, 69):  # the first and last of each lane block
        one = FeedbackLinearization(robot, Kp=law.Kp[b], Kd=20.0, reference=law.reference)
        alone = roboctrl.simulate(robot, one, 0.1, [0.3, 0.6], dt=1e-3,
                                  joint_limits=roboctrl.JointLimits(-100.0, 100.0))
        np.testing.assert_allclose(batch.q[:, b], alone.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch.tau[:, b], alone.tau, rtol=0, atol=1e-9)
