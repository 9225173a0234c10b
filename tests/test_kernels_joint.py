"""The kernels of the joint-space references and laws against their numpy methods.

The references' kernels are checked directly against ``evaluate()`` and ``jerk()`` before,
inside and after their motion. The closed loops are generated from three lists — the
tracking laws :data:`LAWS`, the nominal models :data:`NOMINALS` (exact and wrong) and the
references :data:`REFS` — and run through :func:`roboctrl.simulate` on both backends, in
the 2R lane loop (the default state bound) and in the member loop (``state_bound=1e7``,
above ``lanes.LANE_ANGLE_MAX``), compared sample by sample to 1e-10 on q, q̇, z and τ.
Each distinct (law, reference kind, loop) compiles its own loop (1–3 s on a cold cache),
so the runs are short.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import roboctrl
from roboctrl.control import (
    PID,
    FeedbackLinearization,
    IterativeLearning,
    PadenPanja,
    SlotineLi,
)
from roboctrl.kernel import NoKernel
from roboctrl.models import Planar2R
from roboctrl.simulation import compiled, lanes
from roboctrl.trajectory import Constant, Cubic, Polynomial, Quintic, Sinusoid, Waypoints

TOL = 1e-10
T_FINAL = 0.5
MEMBER_LOOP = 1e7  # a state bound above LANE_ANGLE_MAX: the member loop runs
assert MEMBER_LOOP > lanes.LANE_ANGLE_MAX

ROBOT = Planar2R(fv=(0.3, 0.2))
NOMINALS = {"exact": ROBOT, "wrong": ROBOT.with_parameters(m=(1.3, 0.7), fv=(0.1, 0.4))}
Q0 = np.array([0.35, -0.3])
DIST = np.array([0.5, -0.3])
# every motion starts, runs and ends within the 0.5-s runs
REFS = {
    "constant": Constant([0.6, 0.2]),
    "cubic": Cubic([0.3, -0.4], [1.0, 0.5], T=0.3, t0=0.1),
    "quintic": Quintic([0.3, -0.4], [-0.5, 0.9], T=0.3),
    "degree7": Polynomial([0.3, -0.4], [0.9, 0.0], T=0.3, t0=0.05, degree=7),
    "degree9": Polynomial([0.3, -0.4], [0.0, 0.8], T=0.35, t0=0.1, degree=9),
    "sinusoid": Sinusoid([0.3, -0.4], [0.5, 0.3], [1.5, 2.0], [0.0, 0.4]),
    "waypoints2": Waypoints([0.05, 0.35], [[0.3, -0.4], [0.8, 0.1]]),
}
# the tracking laws: name → law(nominal model, reference, Kp)
LAWS = {
    "FeedbackLinearization": lambda m, r, kp=100.0: FeedbackLinearization(m, kp, 20.0, r),
    "PadenPanja": lambda m, r, kp=100.0: PadenPanja(m, kp, [20.0, 15.0], r),
    "SlotineLi": lambda m, r, kp=100.0: SlotineLi(m, kp, 20.0, np.diag(np.arange(1.0, 8.0)),
                                                  r),
}
# the PID uses no model: it runs with each reference once
PID_LAW = lambda r, kp=80.0: PID(kp, 30.0, [15.0, 12.0], r)  # noqa: E731
# the loops a 2R law runs in: name → state bound
LOOPS = {"lanes": 1e6, "members": MEMBER_LOOP}


def _kernel_times(ref):
    """Times before, inside and after the motion of ``ref`` (and its boundaries)."""
    t0 = getattr(ref, "t0", None)
    if t0 is None and getattr(ref, "times", None) is not None:
        t0 = ref.times[0]
    T = getattr(ref, "T", None)
    if T is None and getattr(ref, "times", None) is not None:
        T = ref.times[-1] - ref.times[0]
    t0, T = (0.0, 1.0) if t0 is None else (float(t0), float(T))
    return np.concatenate([np.linspace(t0 - 0.5, t0 + T + 0.5, 401), [t0, t0 + T]])


# --------------------------------------------------------------------- references --
@pytest.mark.parametrize("name", list(REFS))
def test_reference_kernel_equals_evaluate_and_jerk(name):
    ref = REFS[name]
    rk = ref.kernel()
    assert rk.n == 2 and rk.order == 3
    P = rk.params.rows(())[0]
    out = np.full(4 * rk.n, np.nan)
    for t in _kernel_times(ref):
        rk.fn(t, P, out)
        want = np.concatenate([*ref.evaluate(t), ref.jerk(t)])
        np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-14, err_msg=f"t = {t}")


def test_polynomial_kernel_is_the_numpy_evaluation_bit_for_bit():
    # the same Horner evaluation of the same coefficients, divided by the same T^k
    for name in ("cubic", "quintic", "degree7", "degree9", "waypoints2"):
        ref = REFS[name]
        rk = ref.kernel()
        P, out = rk.params.rows(())[0], np.empty(8)
        for t in _kernel_times(ref):
            rk.fn(t, P, out)
            np.testing.assert_array_equal(out, np.concatenate([*ref.evaluate(t),
                                                               ref.jerk(t)]))


def test_every_polynomial_degree_shares_one_kernel():
    keys = {REFS[k].kernel().key for k in ("cubic", "quintic", "degree7", "degree9",
                                           "waypoints2")}
    assert len(keys) == 1


def test_a_reference_without_kernel_is_named():
    class Mine:
        n = 2

        def evaluate(self, t):
            return np.full(2, 0.1), np.zeros(2), np.zeros(2)

    p = compiled.plan(ROBOT, PID_LAW(Mine()))
    assert not p.ok and "the reference Mine of PID has no compiled kernel" in p.reason


# ---------------------------------------------------------------------------- laws --
def _agree(a, b, name):
    assert a.backend == "compiled" and b.backend == "numpy"
    assert a.q.shape == b.q.shape and a.z.shape == b.z.shape
    np.testing.assert_array_equal(a.t, b.t)
    for what in ("q", "dq", "z", "tau"):
        np.testing.assert_allclose(getattr(a, what), getattr(b, what), rtol=0, atol=TOL,
                                   err_msg=f"{name}: {what}")


def _both_loops(law, q0=Q0, **kw):
    """The numpy run and the compiled runs in both loops, compared."""
    b = roboctrl.simulate(ROBOT, law, T_FINAL, q0, backend="numpy", disturbance=DIST, **kw)
    for loop, sb in LOOPS.items():
        a = roboctrl.simulate(ROBOT, law, T_FINAL, q0, backend="compiled", disturbance=DIST,
                              state_bound=sb, **kw)
        _agree(a, b, loop)
    return b


def _runs_in_lanes(law):
    return lanes.accepts(ROBOT.kernel(), law.kernel(2), 1e6)


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("ref", list(REFS))
@pytest.mark.parametrize("nominal", list(NOMINALS))
@pytest.mark.parametrize("law", list(LAWS))
def test_tracking_law_agrees_with_numpy(law, nominal, ref):
    the_law = LAWS[law](NOMINALS[nominal], REFS[ref])
    res = _both_loops(the_law)
    assert np.ptp(res.q[:, 0]) > 1e-2  # the run moved
    # the 2R laws with a lane form run in lanes by default, none above LANE_ANGLE_MAX
    assert _runs_in_lanes(the_law) == (law != "SlotineLi")
    assert not lanes.accepts(ROBOT.kernel(), the_law.kernel(2), MEMBER_LOOP)


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("ref", list(REFS))
def test_pid_agrees_with_numpy(ref):
    law = PID_LAW(REFS[ref])
    res = _both_loops(law)
    assert np.ptp(res.z[:, 0]) > 1e-4  # the integral moved
    assert _runs_in_lanes(law)


def test_iterative_learning_agrees_with_numpy():
    # a batch of learning gains with a batch of learnt feedforwards (γK_P in the PD kernel)
    law = IterativeLearning(Kp=60.0, Kd=[30.0, 8.0], gamma=np.array([2.0, 3.0]),
                            q_d=[0.8, 0.3], u_prev=[[5.0, 1.0], [4.0, 2.0]], iteration=2)
    res = _both_loops(law)
    assert res.q.shape == (501, 2, 2)
    assert _runs_in_lanes(law)
    want = np.array([[2.0], [3.0]]) * 60.0 * (np.array([0.8, 0.3]) - Q0) + [[5.0, 1.0],
                                                                            [4.0, 2.0]]
    np.testing.assert_allclose(res.tau[0], want, rtol=1e-14)


def _batched(name, kp):
    """The law ``name`` with the gain ``kp`` (a batch or one member) on a quintic."""
    if name == "PID":
        return PID_LAW(REFS["quintic"], kp)
    return LAWS[name](NOMINALS["wrong"], REFS["quintic"], kp)


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("loop", list(LOOPS))
@pytest.mark.parametrize("name", [*LAWS, "PID"])
def test_batched_run_equals_the_single_runs(name, loop):
    s = np.array([0.0, 0.5, 1.0])
    Kp = (60.0 + 80.0 * s)[:, None, None] * np.eye(2) + 5.0 * s[:, None, None]
    q0 = Q0 + s[:, None] * [0.1, -0.2]
    law = _batched(name, Kp)
    a = roboctrl.simulate(ROBOT, law, T_FINAL, q0, backend="compiled",
                          state_bound=LOOPS[loop])
    assert a.q.shape == (501, 3, 2)
    for k in range(3):
        c = roboctrl.simulate(ROBOT, _batched(name, Kp[k]), T_FINAL, q0[k], backend="compiled",
                              state_bound=LOOPS[loop])
        for what in ("q", "dq", "z", "tau"):
            np.testing.assert_array_equal(getattr(a, what)[:, k], getattr(c, what),
                                          err_msg=what)


# ---------------------------------------------------------------- kernel contracts --
@pytest.mark.parametrize("law", ["FeedbackLinearization", "PadenPanja"])
def test_tracking_kernels_leave_the_nominal_dynamics_for_the_plant(law, rng):
    # u as the numpy law has it, and M^(q) row-major in w[0:n*n], S^(q, q̇) q̇ + g^(q) in
    # w[n*n:n*n+n] (a generated plant with the same model reuses them)
    nominal = NOMINALS["wrong"]
    the_law = LAWS[law](nominal, REFS["sinusoid"])
    lk = the_law.kernel(2)
    assert lk.leaves_dynamics and lk.nominal is not None and lk.state_size == 0
    P = lk.params.rows(())[0]
    u, dz, z = np.empty(2), np.empty(0), np.empty(0)
    for t in (0.0, 0.13, 0.4):
        q, dq = rng.uniform(-2, 2, (2, 2))
        w = np.full(lk.work, np.nan)
        lk.fn(t, q, dq, z, P, u, dz, w)
        np.testing.assert_allclose(u, the_law.torque(t, q, dq, None), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(w[:4], nominal.inertia(q).ravel(), rtol=1e-14)
        np.testing.assert_allclose(w[4:6], nominal.coriolis(q, dq) + nominal.gravity(q),
                                   rtol=1e-13, atol=1e-13)


def test_tracking_kernels_keep_their_reference_past_the_nominal_scratch():
    # a plant reusing the law's dynamics gets the law's w as its scratch (its `work`
    # floats): the reference the law keeps between calls lies beyond them
    class Roomy(Planar2R):
        def kernel(self):
            return dataclasses.replace(super().kernel(), work=40)

    nominal = Roomy(fv=(0.3, 0.2))
    for make in (LAWS["FeedbackLinearization"], LAWS["PadenPanja"]):
        small = make(ROBOT, REFS["sinusoid"]).kernel(2)
        big = make(nominal, REFS["sinusoid"]).kernel(2)
        assert big.work >= 40 + 6 * 2 + 1 and small.work < big.work


def test_slotine_li_kernel_is_the_numpy_law(rng):
    nominal = NOMINALS["wrong"]
    law = LAWS["SlotineLi"](nominal, REFS["degree9"])
    lk = law.kernel(2)
    assert lk.state_size == 7 and not lk.leaves_dynamics
    P = lk.params.rows(())[0]
    u, dz = np.empty(2), np.empty(7)
    for t in (0.0, 0.2, 0.6):
        q, dq = rng.uniform(-2, 2, (2, 2))
        z = rng.uniform(0.1, 2.0, 7)
        lk.fn(t, q, dq, z, P, u, dz, np.full(lk.work, np.nan))
        np.testing.assert_allclose(u, law.torque(t, q, dq, z), rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(dz, law.state_derivative(t, q, dq, z), rtol=1e-13,
                                   atol=1e-12)


def test_slotine_li_refuses_a_nominal_kernel_without_a_fitting_regressor():
    class NoRegressor(Planar2R):
        def kernel(self):
            return dataclasses.replace(super().kernel(), regressor=None)

    class FiveColumns(Planar2R):
        def kernel(self):
            return dataclasses.replace(super().kernel(), regressor_columns=5)

    ref = REFS["sinusoid"]
    for model, match in ((NoRegressor(fv=(0.3, 0.2)), "SlotineLi: the nominal model "
                          "NoRegressor has no compiled regressor kernel"),
                         (FiveColumns(fv=(0.3, 0.2)), "SlotineLi: the regressor kernel of "
                          "FiveColumns has 5 columns, the adaptive state 7")):
        law = SlotineLi(model, 100.0, 20.0, 0.5, ref)
        with pytest.raises(NoKernel, match=match):
            law.kernel(2)
        p = compiled.plan(ROBOT, law)
        assert not p.ok and p.reason == match
