"""The numpy path's single-state shortcuts give the numbers of the general code.

One state at one time (a simulation's stage) takes shortcuts: a reference evaluated on
floats, a diagonal gain applied as a product by its diagonal, the feedback-linearising
torque as one inverse-dynamics call, a URDF robot's Pinocchio calls without the batch
wrapper, the stage checks on Python lists. Each is compared with the general route (the
array path, the matrix product, the explicit sum of the model's terms, a batch of one)
and the checks still refuse what they refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import roboctrl
from roboctrl.control import PD, FeedbackLinearization, PadenPanja
from roboctrl.control.base import matvec
from roboctrl.errors import DimensionError, SimulationError
from roboctrl.models import Planar2R
from roboctrl.simulation.core import _abs_max, _field, _rows_bad
from roboctrl.trajectory import Constant, Polynomial, Sinusoid, Waypoints

REFERENCES = {
    "sinusoid, one frequency": Sinusoid([0.1, -0.2, 0.3], 0.5, 1.3, 0.2),
    "sinusoid, per joint": Sinusoid([0.1, -0.2, 0.3], [0.5, 0.2, 1.0], [1.0, 2.0, 1.0],
                                    [0.0, 0.0, 0.4]),
    "cubic": Polynomial([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5, degree=3),
    "quintic": Polynomial([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5, degree=5),
    "degree 7": Polynomial([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5, degree=7),
    "degree 9": Polynomial([0.0, 1.0], [1.0, -1.0], 2.0, t0=0.5, degree=9),
    "constant": Constant([0.3, -0.1]),
    "two waypoints": Waypoints([0.0, 1.5], [[0.0, 1.0], [1.0, 0.0]]),
    "spline": Waypoints([0.0, 0.7, 1.5], [[0.0, 1.0], [0.4, 0.2], [1.0, 0.0]]),
}
TIMES = (-0.3, 0.0, 0.5, 0.9, 1.234, 2.5, 3.0)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_a_reference_at_one_scalar_time_equals_its_array_evaluation(name):
    ref = REFERENCES[name]
    for t in TIMES:
        column = ref.derivatives(np.array([t]), 5)  # the array path, at a time array
        for scalar in (t, np.float64(t), np.asarray(t)):
            got = ref.evaluate(scalar)
            assert len(got) == 3
            for k in range(3):
                assert got[k].shape == (ref.n,)
                np.testing.assert_allclose(got[k], column[k][0], rtol=1e-15, atol=1e-15,
                                           err_msg=f"{name}, t = {t}, order {k}")
        high = ref.derivatives(np.float64(t), 5)
        for k in range(6):
            np.testing.assert_allclose(high[k], column[k][0], rtol=1e-15, atol=1e-15,
                                       err_msg=f"{name}, t = {t}, order {k}")
        np.testing.assert_allclose(ref.jerk(t), column[3][0], rtol=1e-15, atol=1e-15)


def test_the_scalar_sinusoid_is_its_formula():
    # q_d = o + A sin(w t + p): the derivatives by hand, at one time
    o, A, w, p, t = 0.2, 0.5, 1.7, 0.3, 0.8
    ref = Sinusoid([o, o], A, w, p)
    q, dq, ddq = ref.evaluate(t)
    np.testing.assert_allclose(q, o + A * math.sin(w * t + p), rtol=1e-15)
    np.testing.assert_allclose(dq, A * w * math.cos(w * t + p), rtol=1e-15)
    np.testing.assert_allclose(ddq, -A * w * w * math.sin(w * t + p), rtol=1e-15)


@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_a_non_finite_scalar_time_is_still_refused(t):
    for name in ("sinusoid, one frequency", "quintic", "constant"):
        with pytest.raises(DimensionError, match="t: expected finite values"):
            REFERENCES[name].evaluate(t)


@pytest.mark.parametrize("Kp", [3.0, [1.0, 2.0, 4.0], [[4.0, 1.0, 0.0], [1.0, 3.0, 0.5],
                                                       [0.0, 0.5, 2.0]]])
def test_a_gain_applied_to_an_error_is_its_matrix_product(Kp):
    law = PD(Kp, 1.0, [0.0, 0.0, 0.0])
    rng = np.random.default_rng(3)
    for x in (rng.normal(size=3), rng.normal(size=(4, 3)), np.array([0.0, -0.0, 1e300])):
        want = matvec(law.Kp, x)
        got = law._times("Kp", x)
        assert got.shape == want.shape
        if np.ndim(Kp) < 2:  # diagonal: the same numbers
            np.testing.assert_array_equal(got, want)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-15)
    diagonal = law._products["Kp"]
    assert (diagonal is None) == (np.ndim(Kp) == 2)


def test_a_batch_of_gain_sets_keeps_the_matrix_product():
    Kp = np.linspace(1.0, 2.0, 4)[:, None, None] * np.eye(2)
    law = PD(Kp, 1.0, [0.0, 0.0])
    assert law._products["Kp"] is None and law._products["Kd"] is not None
    x = np.random.default_rng(4).normal(size=(4, 2))
    np.testing.assert_array_equal(law._times("Kp", x), matvec(Kp, x))


class _Parts:
    """A nominal model with only the parts the law names (no inverse_dynamics)."""

    def __init__(self, robot):
        self.robot, self.n = robot, robot.n

    def inertia(self, q):
        return self.robot.inertia(q)

    def coriolis(self, q, dq):
        return self.robot.coriolis(q, dq)

    def gravity(self, q):
        return self.robot.gravity(q)

    def friction(self, dq):
        return self.robot.friction(dq)


def _explicit(model, law, t, q, dq):
    """u = M(q) a + c + g + F_v dq with a = q̈_d + K_P e + K_D ė, term by term."""
    r, dr, ddr = law.reference.evaluate(np.array([t]))
    a = ddr[0] + law.Kp @ (r[0] - q) + law.Kd @ (dr[0] - dq)
    return (model.inertia(q) @ a + model.coriolis(q, dq) + model.gravity(q)
            + model.friction(dq))


def _urdf_robots():
    pytest.importorskip("pinocchio")
    from roboctrl.models import URDFRobot
    from roboctrl.models.robots import planar_3r
    from roboctrl.models.urdf import urdf_from_robot_data

    data = planar_3r()
    links = tuple(type(link)(link.mass, link.com, link.inertia, damping=0.3 + 0.1 * i)
                  for i, link in enumerate(data.links))
    damped = URDFRobot.from_xml(urdf_from_robot_data(type(data)(data.name, data.dh, links,
                                                                data.gravity)),
                                gravity=(0, -9.81, 0))
    return URDFRobot.builtin("ur5"), damped


def test_feedback_linearisation_is_the_sum_of_the_model_terms():
    rng = np.random.default_rng(5)
    models = [Planar2R(fv=(0.2, 0.1)), *(_urdf_robots())]
    for model in models:
        n = model.n
        ref = Sinusoid(rng.normal(size=n), 0.4, 1.1)
        for law_model in (model, _Parts(model)):  # inverse_dynamics, or the parts
            law = FeedbackLinearization(law_model, [30.0 + i for i in range(n)], 8.0, ref)
            for _ in range(3):
                t, q, dq = float(rng.uniform(0, 3)), rng.normal(size=n), rng.normal(size=n)
                u = law.torque(t, q, dq, np.zeros(0))
                np.testing.assert_allclose(u, _explicit(model, law, t, q, dq), rtol=1e-12,
                                           atol=1e-12 * np.abs(u).max())


@pytest.mark.parametrize("which", [0, 1])
def test_urdf_single_state_calls_equal_a_batch_of_one(which):
    robot = _urdf_robots()[which]
    n = robot.n
    rng = np.random.default_rng(6)
    q, dq, a = (rng.normal(size=n) for _ in range(3))
    calls = {"inertia": (q,), "coriolis_matrix": (q, dq), "coriolis": (q, dq),
             "gravity": (q,), "inverse_dynamics": (q, dq, a), "forward_dynamics": (q, dq, a)}
    for name, args in calls.items():
        one = getattr(robot, name)(*args)
        batch = getattr(robot, name)(*(x[None] for x in args))[0]
        assert one.shape == batch.shape, name
        np.testing.assert_allclose(one, batch, rtol=1e-12, atol=1e-12, err_msg=name)
        # lists and float32 take the checked route to the same numbers
        other = getattr(robot, name)(*(x.astype(np.float32).astype(float).tolist()
                                       for x in args))
        assert other.shape == one.shape
    tau = robot.inverse_dynamics(q, dq, a)
    np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), a, rtol=1e-9, atol=1e-9)
    if which == 1:  # the damped 3R: friction enters both directions
        assert np.any(robot.friction(dq) != 0.0)
        np.testing.assert_allclose(tau, robot.inertia(q) @ a + robot.coriolis(q, dq)
                                   + robot.gravity(q) + robot.friction(dq), rtol=1e-12)


@pytest.mark.parametrize("which", [0, 1])
def test_urdf_unchecked_single_state_forms_are_the_public_methods(which):
    """URDFRobot._single_state() (the numpy loop's plant and law calls, without checks)
    gives the public methods' numbers bit for bit, the damping included."""
    robot = _urdf_robots()[which]
    inverse, forward = robot._single_state()
    rng = np.random.default_rng(8)
    for _ in range(5):
        q, dq, a = (rng.normal(size=robot.n) for _ in range(3))
        np.testing.assert_array_equal(inverse(q, dq, a), robot.inverse_dynamics(q, dq, a))
        np.testing.assert_array_equal(forward(q, dq, a), robot.forward_dynamics(q, dq, a))


def test_the_stage_torque_of_feedback_linearisation_is_its_torque():
    """FeedbackLinearization._stage_torque(): torque's numbers bit for bit on a URDF robot;
    the checked torque itself for a model without single-state forms or a full gain."""
    rng = np.random.default_rng(9)
    for robot in _urdf_robots():
        n = robot.n
        ref = Sinusoid(rng.normal(size=n), 0.4, 1.1)
        law = FeedbackLinearization(robot, [30.0 + i for i in range(n)], 8.0, ref)
        stage = law._stage_torque()
        assert stage != law.torque
        for _ in range(4):
            t, q, dq = float(rng.uniform(0, 3)), rng.normal(size=n), rng.normal(size=n)
            np.testing.assert_array_equal(stage(t, q, dq, np.zeros(0)),
                                          law.torque(t, q, dq, np.zeros(0)))
        full = np.diag(np.arange(30.0, 30.0 + n)) + 0.5  # symmetric, positive definite
        coupled = FeedbackLinearization(robot, full, 8.0, ref)
        assert coupled._stage_torque() == coupled.torque
        parts = FeedbackLinearization(_Parts(robot), 30.0, 8.0, ref)
        assert parts._stage_torque() == parts.torque


def test_a_urdf_run_on_the_numpy_path_is_the_run_through_the_public_methods(monkeypatch):
    """The numpy loop's single-state forms change no number of a run (W2 on the UR5 and
    on the damped 3R), nor its failure report when the law's torque turns non-finite."""
    import roboctrl.simulation.core as core

    for robot in _urdf_robots():
        n = robot.n
        q0 = np.linspace(-0.3, 0.4, n)
        law = FeedbackLinearization(robot, 100.0, 20.0, Sinusoid(q0, 0.5, 1.0))
        fast = roboctrl.simulate(robot, law, 0.3, q0, backend="numpy")
        with monkeypatch.context() as m:  # the field as it was: the checked methods
            m.setattr(core, "_field", lambda *a, **k: _field(*a[:5]))
            slow = roboctrl.simulate(robot, law, 0.3, q0, backend="numpy")
        for name in ("q", "dq", "tau"):
            np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
    bad = FeedbackLinearization(robot, 100.0, 20.0, Sinusoid(q0, 0.5, 1.0))
    inverse = robot._single_state()[0]
    monkeypatch.setattr(type(robot), "_single_state", lambda self: (
        lambda q, dq, a: inverse(q, dq, a) * (np.nan if dq[0] > 0.05 else 1.0),
        robot.forward_dynamics))
    with pytest.raises(SimulationError, match=r"non-finite"):
        roboctrl.simulate(robot, bad, 2.0, q0, dq0=np.full(n, 0.06), backend="numpy")


@pytest.mark.parametrize("arg", [0, 1, 2])
def test_urdf_single_state_calls_still_refuse_bad_input(arg):
    robot = _urdf_robots()[0]
    good = [np.zeros(6), np.zeros(6), np.zeros(6)]
    names = ("q", "dq", "tau")
    for bad in (np.array([0, 0, 0, 0, 0, np.nan]), np.full(6, np.inf), np.zeros(5)):
        args = list(good)
        args[arg] = bad
        with pytest.raises(DimensionError, match=rf"^{names[arg]}: expected"):
            robot.forward_dynamics(*args)
        with pytest.raises(DimensionError, match=rf"^{('q', 'dq', 'ddq')[arg]}: expected"):
            robot.inverse_dynamics(*args)
    # finite values whose sum overflows take the full check, and pass it
    args = list(good)
    args[arg] = np.full(6, 1e308)
    with np.errstate(all="ignore"):
        assert robot.forward_dynamics(*args).shape == (6,)


def test_the_stage_checks_on_lists():
    assert _rows_bad(np.array([1.0, -2.0, 3.0])) is None
    assert _rows_bad(np.array([1e308, 1e308])) is None  # finite, the sum overflows
    np.testing.assert_array_equal(_rows_bad(np.array([1.0, np.nan])), True)
    np.testing.assert_array_equal(_rows_bad(np.array([[1.0, 2.0], [np.inf, -np.inf],
                                                     [1e308, 1e308]])), [False, True, False])
    big = np.zeros((100, 3))
    big[7, 1] = np.nan
    assert np.flatnonzero(_rows_bad(big)).tolist() == [7]
    rng = np.random.default_rng(8)
    for a in (rng.normal(size=4), rng.normal(size=(3, 5)), rng.normal(size=(40, 12)),
              np.array([-0.0, 0.0])):
        assert _abs_max(a) == np.abs(a).max()


class _ListLaw:
    """A user law (duck-typed) returning a list of ints for one state."""

    state_size = 0

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        return [0, 0] if np.ndim(q) == 1 else np.zeros(np.shape(q))

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


def test_user_laws_keep_their_contract():
    robot = Planar2R()
    free = roboctrl.simulate(robot, _ListLaw(), 0.05, [0.3, 0.2], backend="numpy")
    assert free.tau.shape == (51, 2) and np.all(free.tau == 0.0)
    # a subclass overriding torque runs as it says
    class Doubled(PadenPanja):
        def torque(self, t, q, dq, z):
            return 2.0 * super().torque(t, q, dq, z)

    ref = Sinusoid([0.1, 0.2], 0.3, 1.0)
    law, plain = Doubled(robot, 50.0, 10.0, ref), PadenPanja(robot, 50.0, 10.0, ref)
    res = roboctrl.simulate(robot, law, 0.02, [0.1, 0.2], backend="numpy")
    np.testing.assert_allclose(res.tau[0], 2.0 * plain.torque(0.0, [0.1, 0.2], [0.0, 0.0],
                                                              None), rtol=1e-14)


@pytest.mark.parametrize("T", [2e300, 1e-300])
def test_a_polynomial_duration_whose_powers_overflow_is_refused(T):
    """Quintic(T=2e300).evaluate raised OverflowError (T**k), T=1e-300 ZeroDivisionError."""
    from roboctrl.errors import ParameterError
    from roboctrl.trajectory import Quintic

    with pytest.raises(ParameterError, match=r"^T: expected a duration between 1e-30 and 1e\+30 s"):
        Quintic([0.0, 0.0], [1.2, -0.8], T=T)
    assert np.isfinite(Quintic([0.0, 0.0], [1.2, -0.8], T=1e29).evaluate(1.0)[2]).all()
