"""The compiled loops allow floating-point contraction (FMA) and no other fast-math flag: NaN
and infinity keep their IEEE meaning, so a non-finite state or torque is still caught (the
same failure, at the same step, as the numpy path)."""

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import PD, FeedbackLinearization
from roboctrl.errors import SimulationError
from roboctrl.models import Planar2R
from roboctrl.simulation import lanes, loop
from roboctrl.trajectory import Sinusoid

ROBOT = Planar2R()
Q0 = np.array([0.3, 0.6])


def test_the_flags_are_contraction_only():
    assert loop.CONTRACT == {"contract"}
    law = FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=Sinusoid(Q0, 0.5, 1.0))
    lk, mk = law.kernel(2), ROBOT.kernel()
    lane = lanes.lane_loop(lk.lane.kind, mk)
    member = loop.batch_loop(mk, lk, True)
    assert lane.targetoptions["fastmath"] == {"contract"}
    # the window of reference samples the lane loop calls through a pointer: none
    assert not lanes.reference_window(lk.lane.reference).targetoptions.get("fastmath")
    # the shared member loop, bound to this law's kernels, which it calls through pointers:
    # they keep their own flags (none)
    assert member.func.targetoptions["fastmath"] == {"contract"}
    for kernel in member.args[:2]:
        assert not kernel.targetoptions.get("fastmath")


@pytest.mark.parametrize("state_bound", [1e3, 1e7])  # the lane loop, the member loop
def test_an_infinite_torque_is_caught_as_in_numpy(state_bound):
    # K_P e overflows to ±inf in the second member: 'ninf' would let the compiler drop the
    # test |u| < inf
    Kp = np.array([50.0, 8e307, 100.0])[:, None, None] * np.eye(2)
    law = PD(Kp=Kp, Kd=5.0, q_d=[5.0, 0.5])
    errs = []
    for backend in ("compiled", "numpy"):
        with pytest.raises(SimulationError) as info:
            simulate(ROBOT, law, 0.2, Q0, backend=backend, state_bound=state_bound,
                     torque_bound=np.inf)
        errs.append(info.value)
    assert str(errs[0]) == str(errs[1])
    for e in errs:
        np.testing.assert_array_equal(e.result.diverged, [False, True, False])


def test_kernels_a_loop_calls_compute_as_on_their_own(monkeypatch):
    # numba compiles a callee without flags of its own with its caller's: the lane loop
    # (contraction) reads its reference from a window of samples compiled on its own (no
    # disk cache here: compiled in this process), which holds bit for bit what the
    # reference kernel gives alone at the stage times the lane loop reads
    from numba import njit

    from roboctrl.kernel import cached_jit
    from roboctrl.trajectory import Polynomial

    ref = Polynomial([0.3, -0.4], [0.0, 0.8], T=0.6, t0=0.05, degree=9)
    law = FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=ref)
    monkeypatch.setattr(lanes, "cached_jit", lambda fn, key, **kw: cached_jit(fn, "", **kw))
    monkeypatch.setattr(lanes, "memo", lambda key, build: build())
    simulate(ROBOT, law, 0.05, Q0, backend="compiled")
    rk = law.kernel(2).lane.reference
    alone = njit(rk.fn.py_func, error_model="numpy")
    P = rk.params.rows(())[0]
    t = np.linspace(0.0, 0.6, 301)
    h = t[-1] / 300
    RW = np.full(301 * lanes.RW_COLS, np.nan)
    lanes.reference_window(rk)(t, 0, 301, h, 0.5 * h, P, RW)
    RW = RW.reshape(301, lanes.RW_COLS)
    for k, col in ((7, 0), (7, 8), (7, 16), (300, 0)):
        b = np.full(8, np.nan)
        alone(t[k] + (0.0, 0.5 * h, h)[col // 8], P, b)
        np.testing.assert_array_equal(RW[k, col:col + 8], b)
    assert np.isnan(RW[300, 8:]).all()  # the last step has no further stage


def test_a_pointer_is_made_once_and_typed_as_its_signature():
    # the lane loop takes its window of reference samples as a pointer whose address and
    # numba type are made once; it fills the same samples as the dispatcher it points to
    from numba import typeof

    from roboctrl.kernel import pointer, signatures

    law = FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=Sinusoid(Q0, 0.5, 1.0))
    rk = law.kernel(2).lane.reference
    window = lanes.reference_window(rk)
    p = pointer(window, "reference_window")
    assert pointer(window, "reference_window") is p and p.fn is window
    assert typeof(p) == signatures()["reference_window_fn"]
    assert p.__wrapper_address__() > 0
    t = np.linspace(0.0, 1.0, 41)
    P = rk.params.rows(())[0]
    mk = ROBOT.kernel()
    loop = lanes.lane_loop(law.kernel(2).lane.kind, mk)
    outs = []
    reduce_ = pointer(lanes._compiled()["reduce"], "lane_reduce")
    for fn in (p, window):  # the loop called through the pointer and through the dispatcher
        X, U = np.zeros((41, 1, 4)), np.zeros((41, 1, 2))
        X[0, 0] = [0.3, 0.6, 0.0, 0.0]
        G = np.zeros((1, lanes.NG))
        G[0, :4], G[0, 4:8] = [100.0, 0, 0, 100.0], [20.0, 0, 0, 20.0]
        loop(fn, reduce_, 0, 1, t, np.array(mk.p, float), np.array(mk.p[:7], float), P, 1,
             np.zeros((5, 1)), G, 1e6, np.inf, 1, X, U, np.zeros((1, 4)), np.zeros((1, 2)),
             np.zeros(1, np.int64), np.zeros(1, np.int64), *lanes.scratch())
        outs.append((X, U))
    np.testing.assert_array_equal(outs[0][0], outs[1][0])
    np.testing.assert_array_equal(outs[0][1], outs[1][1])
    assert np.isfinite(outs[0][0]).all() and np.abs(outs[0][0][-1, 0, :2] - Q0).max() < 0.6


@pytest.mark.parametrize("steps", [1, 255, 256, 257, 512, 513])
@pytest.mark.parametrize("record_every", [1, 256])
def test_the_lane_loop_reads_its_reference_across_window_boundaries(steps, record_every,
                                                                   monkeypatch):
    # windows of 256 steps: a run of one step, one window, one window and the last step
    # alone, two windows, …: the lane loop agrees with the numpy path at every stored sample
    seen = []
    run = lanes.run
    monkeypatch.setattr(lanes, "run", lambda *a, **k: seen.append(1) or run(*a, **k))
    Kp = np.array([60.0, 140.0])[:, None, None] * np.eye(2)
    law = FeedbackLinearization(ROBOT, Kp=Kp, Kd=20.0,
                                reference=Sinusoid(Q0, [0.4, 0.3], [3.0, 5.0], [0.2, 0.0]))
    kw = dict(dt=1e-3, record_every=record_every)
    fast = simulate(ROBOT, law, steps * 1e-3, Q0, **kw)
    slow = simulate(ROBOT, law, steps * 1e-3, Q0, backend="numpy", **kw)
    assert fast.backend == "compiled" and seen == [1]
    np.testing.assert_array_equal(fast.t, slow.t)
    np.testing.assert_allclose(fast.q, slow.q, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(fast.tau, slow.tau, rtol=1e-10, atol=1e-9)
