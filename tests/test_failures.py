"""Failures keep their context on every path: numpy RK4, adaptive and compiled.

A divergence — a non-finite RK4 stage, a non-finite law output, a bound exceeded — is a
one-line SimulationError with the time, the state, the torque and the partial result; the
numpy and compiled paths report the same run the same way; in a batch the failed members
are named and the others run to the end; the step count is bounded by a memory budget
before anything is allocated; a failure in the first steps suggests a smaller dt from the
closed loop's fastest eigenvalue; a long numpy run can show a progress bar.
"""

from __future__ import annotations

import math
import re
import time
import tracemalloc

import numpy as np
import pytest

import roboctrl
from roboctrl.control import PD, PDGravityCompensation
from roboctrl.errors import DimensionError, ParameterError, SimulationError
from roboctrl.models import Planar2R
from roboctrl.simulation.core import MEMORY_BUDGET, check_memory_budget
from roboctrl.simulation.failure import MESSAGE_LIMIT
from roboctrl.simulation.result import SimulationResult

ROBOT = Planar2R()
Q0 = np.array([0.3, -0.4])


def _fail(backend, law, t_final=1.0, q0=Q0, **kw):
    with pytest.raises(SimulationError) as info:
        roboctrl.simulate(ROBOT, law, t_final, q0, backend=backend, **kw)
    err = info.value
    assert "\n" not in str(err) and len(str(err)) <= MESSAGE_LIMIT
    return err


def _context(err, dt):
    """The error carries time, state, torque and the samples before the failure."""
    assert err.time is not None and err.state is not None and err.torque is not None
    res = err.result
    assert isinstance(res, SimulationResult) and len(res.t) >= 1
    assert res.t[-1] < err.time + 1e-12 and err.time - res.t[-1] <= dt + 1e-12
    assert np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.tau))


# ---------------------------------------------------- the same failure on both paths --
def test_a_non_finite_rk4_stage_is_a_divergence_with_context_on_both_paths():
    # a stiff PD with no state bound: the state overflows to inf inside an RK4 stage; the
    # numpy path raised DimensionError from the model's input check, without context
    law = PD(Kp=1e7, Kd=1e3, q_d=[0.5, 0.5])
    errs = {b: _fail(b, law, state_bound=math.inf) for b in ("numpy", "compiled")}
    for b, err in errs.items():
        assert "became non-finite" in str(err), b
        _context(err, 1e-3)
        assert err.result.backend == b
    a, b = errs["numpy"], errs["compiled"]
    assert abs(a.time - b.time) <= 1e-3 + 1e-15 and type(a) is type(b)
    assert len(a.result.t) == len(b.result.t)
    # before the blow-up both paths integrate the same numbers
    np.testing.assert_allclose(a.result.q[:2], b.result.q[:2], rtol=1e-9)


def test_a_bound_exceeded_is_reported_identically_on_both_paths():
    law = PD(Kp=1e7, Kd=1e3, q_d=[0.5, 0.5])
    a, b = (_fail(be, law) for be in ("numpy", "compiled"))
    assert str(a) == str(b) and a.time == b.time == 1e-3
    assert "state_bound = 1e+06" in str(a)
    _context(a, 1e-3)
    np.testing.assert_allclose(a.state, b.state, rtol=1e-9)


class _NaNLaw:
    """A user law (numpy path only) whose torque turns NaN from ``t_bad`` on, or only at
    the half-step times of RK4 (``stage=True``)."""

    state_size = 0

    def __init__(self, t_bad, stage=False):
        self.t_bad, self.stage = t_bad, stage

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        u = -20.0 * np.asarray(q) - 5.0 * np.asarray(dq)
        half = abs(t * 1e3 - round(t * 1e3)) > 0.25  # t between two grid points
        if t >= self.t_bad and (half or not self.stage):
            return np.full_like(u, np.nan)
        return u

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


def test_a_law_returning_nan_is_a_divergence_at_that_sample():
    # the last stage of the step from 0.249 s evaluates the law at 0.25 s first
    err = _fail("numpy", _NaNLaw(0.25))
    assert err.time == pytest.approx(0.25) and "step from t = 0.249 s became non-finite" \
        in str(err)
    _context(err, 1e-3)
    # at the first sample: nothing ran, the torque is the NaN
    with pytest.raises(SimulationError, match="at t = 0 s: the torque became non-finite") as e:
        roboctrl.simulate(ROBOT, _NaNLaw(0.0), 1.0, Q0)
    assert e.value.result is None and np.all(np.isnan(e.value.torque))


def test_a_law_returning_nan_inside_a_stage_fails_the_step():
    err = _fail("numpy", _NaNLaw(0.25, stage=True))
    # the first half-step time at or after 0.25 s lies in the step from 0.25 to 0.251 s
    assert err.time == pytest.approx(0.251) and "step from t = 0.25 s" in str(err)
    _context(err, 1e-3)
    assert np.all(np.isfinite(err.state)) and np.all(np.isfinite(err.torque))


def test_the_adaptive_path_keeps_the_context():
    err = _fail("numpy", _NaNLaw(0.25), method="adaptive")
    assert 0.2 < err.time <= 0.25 + 1e-3 and "non-finite" in str(err)
    _context(err, 1e-3)
    assert err.result.method == "adaptive"
    law = PD(Kp=1e-6, Kd=1e-6, q_d=[0.0, 0.0])  # falls under gravity: |dq| leaves 3 rad/s
    err = _fail("numpy", law, t_final=5.0, method="adaptive", state_bound=3.0)
    assert "state_bound = 3" in str(err) and np.max(np.abs(err.state[2:4])) > 3.0
    _context(err, 1e-3)


def test_the_compiled_path_refuses_a_nan_disturbance_as_the_numpy_path_does():
    law = PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])
    msgs = set()
    for backend in ("numpy", "compiled", "auto"):
        with pytest.raises(DimensionError, match="disturbance: expected finite values") as e:
            roboctrl.simulate(ROBOT, law, 0.1, Q0, backend=backend, disturbance=[np.nan, 0.0])
        msgs.add(str(e.value))
    assert len(msgs) == 1
    with pytest.raises(DimensionError, match="disturbance"):
        roboctrl.simulate(ROBOT, law, 0.1, Q0, backend="compiled", disturbance=[np.inf, 0.0])


# ----------------------------------------------------------------------------- batches --
def _stiff_batch(B, bad):
    Kp = np.full(B, 80.0)
    Kp[bad] = 1e7
    return PD(Kp=Kp[:, None, None] * np.eye(2), Kd=10.0, q_d=[0.5, 0.5])


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_diverging_member_does_not_stop_the_others(backend):
    B, bad = 40, [3, 17, 35]
    law = _stiff_batch(B, bad)
    err = _fail(backend, law)
    msg = str(err)
    assert msg.startswith("simulation diverged in 3 of 40 members: [3] at t = 0.001 s (")
    assert "[17] at t = 0.001 s" in msg and "[35]" in msg and "the other 37 ran to t = 1 s" in msg
    res = err.result
    assert res.t[-1] == 1.0 and res.q.shape == (1001, B, 2)
    want = np.zeros(B, bool)
    want[bad] = True
    np.testing.assert_array_equal(res.diverged, want)
    np.testing.assert_allclose(res.t_diverged[bad], 1e-3)
    assert np.all(np.isnan(res.t_diverged[~want]))
    # the failed members: their good sample, then NaN; the others as alone
    assert np.all(np.isfinite(res.q[0, bad])) and np.all(np.isnan(res.q[1:, bad]))
    one = roboctrl.simulate(ROBOT, PD(Kp=80.0, Kd=10.0, q_d=[0.5, 0.5]), 1.0, Q0,
                            backend=backend)
    np.testing.assert_allclose(res.q[:, 0], one.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.tau[:, 20], one.tau, rtol=0, atol=1e-9)
    assert err.state.shape == (B, 4) and np.all(np.isnan(err.state[~want]))
    # on_failure="keep": the same result, returned, with the message as a warning
    kept = roboctrl.simulate(ROBOT, law, 1.0, Q0, backend=backend, on_failure="keep")
    assert kept.warnings[-1] == msg
    np.testing.assert_array_equal(kept.diverged, want)
    np.testing.assert_array_equal(kept.q, res.q)
    assert kept.member(3).diverged and not kept.member(4).diverged


def test_both_paths_name_the_same_members_at_the_same_times():
    law = _stiff_batch(37, [1, 34])
    a, b = (_fail(be, law, t_final=0.2) for be in ("numpy", "compiled"))
    assert str(a) == str(b)
    np.testing.assert_array_equal(a.result.t_diverged, b.result.t_diverged)
    np.testing.assert_allclose(a.result.q, b.result.q, rtol=0, atol=1e-9)


def test_many_failures_are_elided_in_one_line():
    B = 500
    law = _stiff_batch(B, np.arange(B))  # all of them
    for backend in ("numpy", "compiled"):
        err = _fail(backend, law, t_final=0.1)
        msg = str(err)
        assert re.search(r"… and \d+ more$", msg) and msg.startswith("simulation diverged in "
                                                                     "500 of 500 members")
        # nothing ran to the end: the result stops at the last good sample of any member
        assert len(err.result.t) == 1 and err.result.diverged.all()
    law = _stiff_batch(B, np.arange(0, B, 2))
    msg = str(_fail("compiled", law, t_final=0.1))
    assert "250 of 500" in msg and "the other 250 ran to t = 0.1 s" in msg


def test_a_multi_axis_batch_names_members_by_index_tuple():
    Kp = np.full((2, 3), 80.0)
    Kp[1, 2] = 1e7
    law = PD(Kp=Kp[..., None, None] * np.eye(2), Kd=10.0, q_d=[0.5, 0.5])
    for backend in ("numpy", "compiled"):
        err = _fail(backend, law, t_final=0.05)
        assert "1 of 6 members: [(1, 2)] at t = 0.001 s" in str(err)
        assert err.result.diverged.shape == (2, 3) and err.result.diverged[1, 2]
        assert err.result.diverged.sum() == 1


class _Batch3:
    """Three joint-space PD members; the middle one feeds the position back with the
    wrong sign (unstable: it leaves state_bound = 50 within a second)."""

    state_size = 0
    batch_shape = (3,)
    K = np.array([60.0, -500.0, 60.0])[:, None]

    def initial_state(self):
        return np.zeros((3, 0))

    def torque(self, t, q, dq, z):
        return self.K * (np.array([0.5, 0.5]) - q) - 8.0 * dq

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


def test_the_adaptive_path_runs_the_other_members_on():
    err = _fail("numpy", _Batch3(), t_final=1.0, method="adaptive", state_bound=50.0)
    assert "1 of 3 members: [1] at t = " in str(err) and "state_bound = 50" in str(err)
    res = err.result
    assert res.t[-1] == 1.0 and np.all(np.isfinite(res.q[:, [0, 2]]))
    np.testing.assert_array_equal(res.diverged, [False, True, False])
    assert 0.0 < res.t_diverged[1] < 1.0
    alone = roboctrl.simulate(ROBOT, PD(Kp=60.0, Kd=8.0, q_d=[0.5, 0.5]), 1.0, Q0,
                              method="adaptive")
    np.testing.assert_allclose(res.q[:, 2], alone.q, atol=1e-6)
    np.testing.assert_allclose(res.q[:, 0], alone.q, atol=1e-6)


# ----------------------------------------------------------------------- memory budget --
def test_a_huge_run_is_refused_before_anything_is_allocated():
    law = PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])
    tracemalloc.start()
    t0 = time.perf_counter()
    with pytest.raises(ParameterError) as info:
        roboctrl.simulate(ROBOT, law, 1e7, Q0)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert time.perf_counter() - t0 < 2.0 and peak < 50e6
    msg = str(info.value)
    assert "t_final = 1e+07 s" in msg and "dt = 0.001 s" in msg and "memory_budget = 2 GiB" \
        in msg and "\n" not in msg and len(msg) <= MESSAGE_LIMIT
    # the budget is a keyword; a summary stores only the time grid
    with pytest.raises(ParameterError, match="memory_budget = 1 MiB"):
        roboctrl.simulate(ROBOT, law, 100.0, Q0, memory_budget=2**20)
    with pytest.raises(ParameterError, match="memory_budget"):
        roboctrl.simulate(ROBOT, law, 1.0, Q0, memory_budget=-1.0)


def test_the_estimate_is_what_a_run_stores():
    # independently: the bytes of the result's state and torque arrays plus the time grid
    law = PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])
    for k in (1, 7):
        res = roboctrl.simulate(ROBOT, law, 0.5, np.zeros((5, 2)), record_every=k)
        stored = res.q.base.nbytes + res.tau.base.nbytes if res.q.base is not None else None
        T = len(res.t)
        assert T == math.ceil(500 / k) + 1
        want = 8 * (501 + T * 5 * (4 + 2))
        assert check_memory_budget(0.5, 1e-3, values=6, members=5, record_every=k) == want
        if stored is not None:
            assert stored == want - 8 * 501
    assert MEMORY_BUDGET == 2 * 1024**3
    assert check_memory_budget(1e7, 1e-3, values=6, summary_only=True, budget=math.inf) == \
        8 * (10**10 + 1)
    with pytest.raises(ParameterError, match="simulation.t_final = .* simulation.dt"):
        check_memory_budget(1e7, 1e-3, values=6, prefix="simulation.")


# ---------------------------------------------------------------------- the dt hint --
def _hint(msg):
    m = re.search(r"\|λ\| ≈ ([0-9.e+-]+) 1/s .* try dt = ([0-9.e+-]+) s", msg)
    assert m, msg
    return float(m.group(1)), float(m.group(2))


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_stiff_loop_diverging_at_once_suggests_a_dt(backend):
    Kp, Kd, q0 = 1e7, 1e3, np.array([0.5, 0.5])
    law = PD(Kp=Kp, Kd=Kd, q_d=q0)
    err = _fail(backend, law, q0=q0)  # from rest at q_d: gravity's offset grows
    assert err.time <= 0.01
    lam, dt = _hint(str(err))
    # independently: the linearisation at q = q_d of M q̈ = Kp (q_d - q) - (Kd + Fv) q̇ - g
    # (there the torque vanishes, and g and its gradient, ~ 30 N·m/rad, are nothing beside
    # Kp)
    M = ROBOT.inertia(q0)
    Minv = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)],
                  [-Minv * Kp, -Minv @ (Kd * np.eye(2) + np.diag(ROBOT.fv))]])
    want = np.max(np.abs(np.linalg.eigvals(A)))
    assert lam == pytest.approx(want, rel=1e-2)
    assert dt == pytest.approx(2.0 / want, rel=0.05)
    # and the suggested step works
    res = roboctrl.simulate(ROBOT, law, 0.2, Q0, dt=0.99 * dt, backend=backend)
    assert np.all(np.isfinite(res.q)) and res.e[-1] == pytest.approx(0.0, abs=1e-3)


def test_no_dt_hint_for_a_late_or_a_non_stiff_failure():
    # a torque bound hit at t = 0 by a mild loop: dt is fine, no hint
    err = _fail("numpy", PD(Kp=400.0, Kd=5.0, q_d=[1.5, 1.0]), torque_bound=300.0)
    assert err.time == 0.0 and "try dt" not in str(err)
    # a fall under gravity after many steps: no hint
    err = _fail("compiled", PD(Kp=1e-6, Kd=1e-6, q_d=[0.0, 0.0]), t_final=5.0,
                state_bound=3.0)
    assert err.time > 0.1 and "try dt" not in str(err)


# ----------------------------------------------------------------------- progress bar --
def test_a_progress_bar_on_request_only(capsys):
    law = PDGravityCompensation(ROBOT, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    roboctrl.simulate(ROBOT, law, 0.3, Q0, backend="numpy", progress=True)
    err = capsys.readouterr().err
    assert "simulate" in err and "step" in err
    roboctrl.simulate(ROBOT, law, 0.3, Q0, backend="numpy")  # stderr is not a terminal here
    roboctrl.simulate(ROBOT, law, 0.3, Q0, backend="numpy", progress=False)
    assert capsys.readouterr().err == ""
    with pytest.raises(ParameterError, match="progress"):
        roboctrl.simulate(ROBOT, law, 0.3, Q0, progress="yes")


def test_bad_new_keywords_are_named():
    law = PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])
    for kw, name in ((dict(on_failure="ignore"), "on_failure"),
                     (dict(record_every=0), "record_every"),
                     (dict(record_every=2.5), "record_every"),
                     (dict(record_every=True), "record_every"),
                     (dict(summary_only="no"), "summary_only")):
        with pytest.raises(ParameterError, match=f"^{name}: expected"):
            roboctrl.simulate(ROBOT, law, 0.1, Q0, **kw)


def test_an_adaptive_step_that_cannot_be_taken_is_a_failure_with_context(monkeypatch):
    import scipy.integrate

    class Stuck(scipy.integrate.RK45):  # gives up after 0.1 s, as RK45 does when its step
        def step(self):                 # falls below the spacing of floats
            if self.t > 0.1:
                self.status = "failed"
                return "Required step size is less than spacing between numbers."
            return super().step()

    monkeypatch.setattr(scipy.integrate, "RK45", Stuck)
    law = PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])
    err = _fail("numpy", law, method="adaptive")
    assert "the integrator failed (Required step size is less than spacing between numbers)" \
        in str(err)
    assert 0.1 < err.time < 0.2
    _context(err, 0.1)
