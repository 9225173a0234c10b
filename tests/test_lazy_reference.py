"""The reference samples of a result are formed on first read (q_d, dq_d; p, dp, p_d, dp_d of
a task-space law), and are then the reference evaluated at the stored times, as before.

The independent route: ``reference.evaluate(result.t)`` (joint) and the forward kinematics
and Jacobian of the stored joint samples (task).
"""

import pickle

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import CartesianFeedbackLinearization, FeedbackLinearization
from roboctrl.models import Planar2R
from roboctrl.trajectory import Circle, Sinusoid

ROBOT = Planar2R()
Q0 = np.array([0.3, 0.6])


class Counting:
    """``ref.evaluate`` counted while the test runs."""

    def __init__(self, monkeypatch, ref):
        self.calls = 0
        cls, original = type(ref), type(ref).evaluate

        def evaluate(this, t):
            if this is ref:
                self.calls += 1
            return original(this, t)

        monkeypatch.setattr(cls, "evaluate", evaluate)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_joint_reference_is_sampled_on_first_read(monkeypatch, backend):
    ref = Sinusoid(Q0, 0.5, 1.0)
    law = FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=ref)
    res = simulate(ROBOT, law, 0.5, Q0, dt=1e-3, backend=backend, record_every=7)
    count = Counting(monkeypatch, ref)
    assert count.calls == 0
    r, dr, _ = ref.evaluate(res.t)
    count.calls = 0
    np.testing.assert_array_equal(res.q_d, r)
    assert count.calls == 1
    np.testing.assert_array_equal(res.dq_d, dr)
    np.testing.assert_array_equal(res.e, r - res.q)
    np.testing.assert_array_equal(res.de, dr - res.dq)
    assert count.calls == 1  # q_d and dq_d from one evaluation, kept
    assert res.q_d is res.q_d
    np.testing.assert_allclose(res.final_error(), np.linalg.norm(r[-1] - res.q[-1]), rtol=0,
                               atol=0)
    assert res.summary()["final_error"] == float(np.linalg.norm(r[-1] - res.q[-1]))


def test_summary_of_an_unread_result_reads_the_reference():
    law = FeedbackLinearization(ROBOT, Kp=100.0, Kd=20.0, reference=Sinusoid(Q0, 0.5, 1.0))
    res = simulate(ROBOT, law, 0.3, Q0)
    r = law.reference.evaluate(res.t)[0]
    assert res.summary()["final_error"] == pytest.approx(np.linalg.norm(r[-1] - res.q[-1]),
                                                         rel=0, abs=0)
    assert res.rms_error() > 0.0


def test_batched_members_and_pickle_keep_the_reference():
    Kp = np.array([50.0, 120.0])[:, None, None] * np.eye(2)
    law = FeedbackLinearization(ROBOT, Kp=Kp, Kd=20.0, reference=Sinusoid(Q0, 0.5, 1.0))
    res = simulate(ROBOT, law, 0.2, Q0)
    r = law.reference.evaluate(res.t)[0]
    assert res.q_d.shape == res.q.shape == (len(res.t), 2, 2)
    one = res.member(1)
    np.testing.assert_array_equal(one.q_d, r)
    np.testing.assert_array_equal(one.e, r - res.q[:, 1])
    fresh = simulate(ROBOT, law, 0.2, Q0)  # pickled before any read
    back = pickle.loads(pickle.dumps(fresh))
    np.testing.assert_array_equal(back.q_d, np.broadcast_to(r[:, None], res.q.shape))
    np.testing.assert_array_equal(back.dq_d, res.dq_d)


def test_task_space_signals_on_first_read():
    ref = Circle([1.0, 0.4], 0.3, omega=2.0)
    law = CartesianFeedbackLinearization(ROBOT, 40.0, 12.0, ref)
    q0 = [0.2, 1.3]
    res = simulate(ROBOT, law, 0.3, q0)
    assert res.q_d is None and res.dq_d is None
    p = ROBOT.forward_kinematics(res.q)[..., :2]
    dp = np.einsum("tij,tj->ti", ROBOT.jacobian(res.q)[:, :2], res.dq)
    pd, dpd, _ = ref.evaluate(res.t)
    np.testing.assert_allclose(res.p, p, rtol=0, atol=1e-14)
    np.testing.assert_allclose(res.dp, dp, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(res.p_d, pd)
    np.testing.assert_array_equal(res.dp_d, dpd)
    np.testing.assert_array_equal(res.e, pd - res.p)


def test_a_deferred_field_is_evaluated_once_and_stays_read_only():
    from dataclasses import FrozenInstanceError

    from roboctrl.simulation.result import Deferred, SimulationResult

    x, calls = np.zeros((3, 2)), []

    def q_d():
        calls.append(1)
        return np.ones((3, 2))

    res = SimulationResult(t=np.arange(3.0), q=x, dq=x, z=x[:, :0], tau=x, q_d=Deferred(q_d))
    assert calls == [] and res.dq_d is None and res.p is None and res.p_d is None
    np.testing.assert_array_equal(res.e, 1.0)
    assert res.de is None and calls == [1]
    assert res.q_d is res.q_d
    assert calls == [1]
    with pytest.raises(FrozenInstanceError):
        res.q_d = None
    plain = SimulationResult(t=np.arange(3.0), q=x, dq=x, z=x[:, :0], tau=x)
    assert plain.q_d is None and plain.e is None
