"""Storing fewer samples: ``record_every=k`` and batches reduced on the fly.

``record_every=k`` keeps every k-th sample (and the last) of the same integration, on the
numpy path, the member loop and the 2R lane loop; ``summary_only=True`` keeps per member the
final sample, the largest, final and RMS error norm and the peak torque, checked here
against the same reductions of the full result (an independent route: the stored
trajectory), across chunks of members and blocks of time.
"""

from __future__ import annotations

import numpy as np
import pytest

import roboctrl
from roboctrl.control import PD, PID, FeedbackLinearization, PDGravityCompensation
from roboctrl.errors import SimulationError
from roboctrl.models import Planar2R
from roboctrl.simulation import core, lanes, loop
from roboctrl.simulation.result import SimulationSummary
from roboctrl.trajectory import Sinusoid

ROBOT = Planar2R()
Q0 = np.array([0.3, -0.4])
# (backend, state_bound): the lane loop, the member loop (a bound beyond the lane loop's
# exact sine), the numpy path
PATHS = [("compiled", 1e6), ("compiled", 1e9), ("numpy", 1e6)]


def _laws(B):
    s = np.linspace(0.0, 1.0, B)
    Kp = (60.0 + 80.0 * s)[:, None, None] * np.eye(2)
    ref = Sinusoid(Q0, 0.3, 1.5)
    return {
        "PD+g": PDGravityCompensation(ROBOT, Kp=Kp, Kd=15.0, q_d=[0.6, 0.2]),
        "PID": PID(Kp=Kp, Ki=30.0, Kd=12.0, q_d=[0.6, 0.2]),
        "FL": FeedbackLinearization(ROBOT, Kp=Kp, Kd=20.0, reference=ref),
    }


@pytest.mark.parametrize("backend,bound", PATHS)
@pytest.mark.parametrize("k", [1, 7, 10])
def test_record_every_keeps_every_kth_sample_of_the_same_run(backend, bound, k):
    law = _laws(5)["PID"]
    q0 = Q0 + np.linspace(0, 0.2, 5)[:, None]
    full = roboctrl.simulate(ROBOT, law, 0.403, q0, backend=backend, state_bound=bound)
    some = roboctrl.simulate(ROBOT, law, 0.403, q0, backend=backend, state_bound=bound,
                             record_every=k)
    steps = len(full.t) - 1  # 403: not a multiple of 7 or 10, so the last sample is extra
    idx = np.unique(np.append(np.arange(0, steps + 1, k), steps))
    np.testing.assert_array_equal(some.t, full.t[idx])
    for name in ("q", "dq", "z", "tau", "e"):
        np.testing.assert_array_equal(getattr(some, name), getattr(full, name)[idx], name)
    assert some.record_every == k and some.dt == full.dt and some.backend == backend


@pytest.mark.parametrize("backend,bound", PATHS)
@pytest.mark.parametrize("name", ["PD+g", "PID", "FL"])
def test_a_summary_is_the_reduction_of_the_full_run(backend, bound, name, monkeypatch):
    # small chunks: several chunks of members (compiled) and blocks of steps (numpy)
    monkeypatch.setattr(loop, "CHUNK_BYTES", 20_000)
    monkeypatch.setattr(core, "CHUNK_BYTES", 20_000)
    B = 2 * lanes.LANES + 6  # two blocks of lanes and a partial third
    law = _laws(B)[name]
    q0 = Q0 + np.linspace(0, 0.3, B)[:, None]
    kw = dict(backend=backend, state_bound=bound)
    full = roboctrl.simulate(ROBOT, law, 0.5, q0, **kw)
    s = roboctrl.simulate(ROBOT, law, 0.5, q0, summary_only=True, **kw)
    assert isinstance(s, SimulationSummary) and s.batch_shape == (B,)
    assert s.backend == backend and s.t_final == pytest.approx(0.5)
    np.testing.assert_array_equal(s.q, full.q[-1])
    np.testing.assert_array_equal(s.dq, full.dq[-1])
    np.testing.assert_array_equal(s.z, full.z[-1])
    np.testing.assert_array_equal(s.tau, full.tau[-1])
    np.testing.assert_array_equal(s.peak_torque(), full.peak_torque())
    en = full.error_norm()
    np.testing.assert_allclose(s.max_error(), en.max(axis=0), rtol=1e-14, atol=0)
    np.testing.assert_allclose(s.final_error(), full.final_error(), rtol=1e-14, atol=0)
    np.testing.assert_allclose(s.rms_error(), full.rms_error(), rtol=1e-12, atol=0)
    assert not s.diverged.any() and np.isnan(s.t_diverged).all()
    assert s.summary()["peak_torque"] == pytest.approx(full.summary()["peak_torque"])


def test_a_summary_of_a_task_space_law_and_of_a_law_without_reference():
    from roboctrl.control import CartesianFeedbackLinearization
    from roboctrl.trajectory import Circle

    ref = Circle(center=[1.0, 0.8], radius=0.1, omega=2.0)
    law = CartesianFeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=ref)
    q0 = np.array([[0.3, 0.9], [0.4, 0.8]])
    for backend in ("numpy", "auto"):
        full = roboctrl.simulate(ROBOT, law, 0.3, q0, backend=backend)
        s = roboctrl.simulate(ROBOT, law, 0.3, q0, summary_only=True, backend=backend)
        np.testing.assert_allclose(s.max_error(), full.error_norm().max(axis=0), rtol=1e-12)
        np.testing.assert_allclose(s.rms_error(), full.rms_error(), rtol=1e-10)

    class Free:  # a user law with neither reference nor kernel
        state_size = 0

        def initial_state(self):
            return np.zeros(0)

        def torque(self, t, q, dq, z):
            return -5.0 * np.asarray(dq)

        def state_derivative(self, t, q, dq, z):
            return np.zeros(np.shape(q)[:-1] + (0,))

    s = roboctrl.simulate(ROBOT, Free(), 0.2, Q0, summary_only=True)
    assert s.e_max is None and s.peak_torque().shape == (2,)
    with pytest.raises(ValueError, match="without"):
        s.max_error()


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_summary_marks_the_failed_members(backend):
    Kp = np.full(40, 80.0)
    Kp[[5, 33]] = 1e7
    law = PD(Kp=Kp[:, None, None] * np.eye(2), Kd=10.0, q_d=[0.5, 0.5])
    with pytest.raises(SimulationError, match="2 of 40 members: \\[5\\]") as info:
        roboctrl.simulate(ROBOT, law, 0.3, Q0, backend=backend, summary_only=True)
    s = info.value.result
    assert isinstance(s, SimulationSummary)
    assert list(np.flatnonzero(s.diverged)) == [5, 33]
    assert np.isnan(s.q[[5, 33]]).all() and np.isnan(s.max_error()[[5, 33]]).all()
    assert np.isnan(s.peak_torque()[[5, 33]]).all()
    good = np.ones(40, bool)
    good[[5, 33]] = False
    assert np.isfinite(s.q[good]).all() and np.isfinite(s.max_error()[good]).all()
    one = roboctrl.simulate(ROBOT, PD(Kp=80.0, Kd=10.0, q_d=[0.5, 0.5]), 0.3, Q0,
                            backend=backend)
    np.testing.assert_allclose(s.max_error()[0], one.error_norm().max(), rtol=1e-12)
    kept = roboctrl.simulate(ROBOT, law, 0.3, Q0, backend=backend, summary_only=True,
                             on_failure="keep")
    assert kept.warnings == [str(info.value)]


@pytest.mark.parametrize("backend,bound", PATHS)
def test_chunks_with_and_without_a_failed_member_fold_alike(backend, bound, monkeypatch):
    # a chunk without a failed member is folded in compiled, one with a failed member
    # by numpy (its samples from the failure on blanked): the healthy members' summaries
    # are the reductions of the kept full run whichever way their chunk went. Small chunks
    # (of 32 members, or of 5 steps on the numpy path), one thread (its chunks reuse their
    # buffers), and member 50 unstable under RK4 at this step: it fails at step 5, after
    # the first block of steps
    from roboctrl.simulation.result import Reduction

    monkeypatch.setattr(loop, "CHUNK_BYTES", 20_000)
    monkeypatch.setattr(core, "CHUNK_BYTES", 20_000)
    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", "1")
    seen = {"fold": 0, "numpy": 0, "loop": 0}
    fold_in, take = Reduction.__call__, Reduction.take

    def spy(self, members, steps, X, U, fail):
        seen["numpy" if np.any(fail >= 0) else "fold"] += 1
        return fold_in(self, members, steps, X, U, fail)

    def spy_take(self, *args):
        seen["loop"] += 1
        return take(self, *args)

    monkeypatch.setattr(Reduction, "__call__", spy)
    monkeypatch.setattr(Reduction, "take", spy_take)
    Kp = np.full(70, 80.0)
    Kp[50] = 5.7e5
    law = PD(Kp=Kp[:, None, None] * np.eye(2), Kd=10.0, q_d=[0.5, 0.5])
    kw = dict(backend=backend, state_bound=bound, torque_bound=np.inf, on_failure="keep")
    full = roboctrl.simulate(ROBOT, law, 0.3, Q0, **kw)
    s = roboctrl.simulate(ROBOT, law, 0.3, Q0, summary_only=True, **kw)
    # the lane loop (bound 1e6) reduces the run itself, once; the others fold chunks both ways
    lane = backend == "compiled" and bound == 1e6
    assert (seen["loop"] == 1 and not seen["fold"] + seen["numpy"]) if lane else \
        (seen["fold"] and seen["numpy"] and not seen["loop"])
    assert list(np.flatnonzero(s.diverged)) == [50] and s.t_diverged[50] == pytest.approx(0.005)
    good = np.arange(70) != 50
    np.testing.assert_array_equal(s.q[good], full.q[-1][good])
    np.testing.assert_array_equal(s.peak_torque()[good], full.peak_torque()[good])
    np.testing.assert_allclose(s.max_error()[good], full.error_norm().max(axis=0)[good],
                               rtol=1e-14, atol=0)
    np.testing.assert_allclose(s.final_error()[good], full.final_error()[good], rtol=1e-14)
    np.testing.assert_allclose(s.rms_error()[good], full.rms_error()[good], rtol=1e-12)
    assert np.isnan(s.max_error()[50]) and np.isnan(s.peak_torque()[50]).all()


def test_a_long_batch_summary_stores_no_trajectory():
    # 2,000 members × 5,001 steps would be 480 MB stored; the summary holds a few MB
    import tracemalloc

    law = PDGravityCompensation(ROBOT, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    q0 = Q0 + np.zeros((2000, 1))
    roboctrl.simulate(ROBOT, law, 0.01, q0[:64], summary_only=True)  # compile first
    tracemalloc.start()
    s = roboctrl.simulate(ROBOT, law, 5.0, q0, summary_only=True)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 40e6 and s.final_error().max() < 1e-6


@pytest.mark.parametrize("threads", ["1", "2"])
def test_the_lane_loop_reduces_a_run_itself(monkeypatch, threads):
    # a 2R batch in the lane loop summarised inside the loop (Reduction.take, no chunk of
    # samples folded) under a setpoint law (the error is the lane's q_d - q) and a tracking
    # law (the reference samples the loop reads): the reductions of the full run, over two
    # blocks of lanes and a partial third, members from different initial states
    from roboctrl.simulation import lanes
    from roboctrl.simulation.result import Reduction

    monkeypatch.setenv("ROBOCTRL_NUM_THREADS", threads)
    taken, folded = [], []
    take, fold_in = Reduction.take, Reduction.__call__
    monkeypatch.setattr(Reduction, "take", lambda self, *a: (taken.append(1), take(self, *a)))
    monkeypatch.setattr(Reduction, "__call__",
                        lambda self, *a: (folded.append(1), fold_in(self, *a)))
    B = 2 * lanes.LANES + 6  # two blocks of lanes and a partial third
    q0 = np.stack([np.linspace(0.2, 0.9, B), np.linspace(-0.5, 0.4, B)], axis=-1)
    for law in (PD(Kp=90.0, Kd=14.0, q_d=[0.6, 0.2]),
                FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=Sinusoid(Q0, 0.3, 2.0))):
        assert lanes.accepts(ROBOT.kernel(), law.kernel(2), 1e6)
        taken.clear()
        full = roboctrl.simulate(ROBOT, law, 0.4, q0)
        s = roboctrl.simulate(ROBOT, law, 0.4, q0, summary_only=True)
        assert taken == [1] and not folded and s.backend == "compiled"
        np.testing.assert_array_equal(s.q, full.q[-1])
        np.testing.assert_array_equal(s.tau, full.tau[-1])
        np.testing.assert_array_equal(s.peak_torque(), full.peak_torque())
        np.testing.assert_allclose(s.max_error(), full.error_norm().max(axis=0), rtol=1e-14)
        np.testing.assert_allclose(s.final_error(), full.final_error(), rtol=1e-14)
        np.testing.assert_allclose(s.rms_error(), full.rms_error(), rtol=1e-12)
        assert len(set(np.round(s.max_error(), 9))) == B  # the members differ


def test_a_lane_loop_summary_blanks_a_member_whose_step_turned_non_finite():
    # Kp = 1e200: the first RK4 step of member 3 overflows (NONFINITE_STEP at step 1); its
    # final sample and every reduction are NaN, and its recorded failure is the initial
    # sample, as in the stored run; the others are the full run's reductions
    Kp = np.full(40, 80.0)
    Kp[3] = 1e200
    law = PD(Kp=Kp[:, None, None] * np.eye(2), Kd=10.0, q_d=[0.5, 0.5])
    kw = dict(torque_bound=np.inf, on_failure="keep")
    full = roboctrl.simulate(ROBOT, law, 0.2, Q0, **kw)
    s = roboctrl.simulate(ROBOT, law, 0.2, Q0, summary_only=True, **kw)
    assert s.backend == full.backend == "compiled"
    assert list(np.flatnonzero(s.diverged)) == [3] and s.t_diverged[3] == full.t_diverged[3]
    assert s.warnings == full.warnings
    for a in (s.q[3], s.tau[3], s.peak_torque()[3], [s.max_error()[3]], [s.final_error()[3]],
              [s.rms_error()[3]]):
        assert np.isnan(a).all()
    good = np.arange(40) != 3
    np.testing.assert_array_equal(s.q[good], full.q[-1][good])
    np.testing.assert_allclose(s.rms_error()[good], full.rms_error()[good], rtol=1e-12)


@pytest.mark.parametrize("Kp, torque_bound", [(1e200, np.inf), (5.7e5, np.inf), (80.0, 30.0)],
                         ids=["non-finite step", "state bound", "torque bound"])
def test_a_lane_loop_summary_reports_a_failure_as_the_stored_run(Kp, torque_bound):
    # the summarised lane loop stores one sample per member: the failure it reports (time,
    # what, the state and torque of the sample, or of the last finite one) is the stored
    # run's
    law = PD(Kp=Kp, Kd=10.0, q_d=[0.5, 0.5])
    errs = []
    for summary_only in (False, True):
        with pytest.raises(SimulationError) as info:
            roboctrl.simulate(ROBOT, law, 0.2, Q0, summary_only=summary_only,
                              torque_bound=torque_bound)
        errs.append(info.value)
    assert str(errs[0]) == str(errs[1])
    assert errs[1].result.backend == "compiled"
