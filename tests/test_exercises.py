"""Worked-exercise tools, each checked by an independent route."""

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.analysis import lyapunov_along, max_contact_force, rest_to_rest_duration, time_scaling
from roboctrl.cli.main import main
from roboctrl.control import (
    PD,
    FeedbackLinearization,
    PadenPanja,
    PDGravityCancellation,
    PDGravityCompensation,
    SlotineLi,
)
from roboctrl.errors import InfeasibleError, SimulationError
from roboctrl.models import Planar2R
from roboctrl.trajectory import Polynomial, Quintic, Sinusoid, Waypoints


class Scaled:
    """q(t/k): an independent evaluation of the scaled motion by the chain rule."""

    def __init__(self, ref, k):
        self.ref, self.k, self.n = ref, k, ref.n

    def evaluate(self, t):
        q, dq, ddq = self.ref.evaluate(np.asarray(t) / self.k)
        return q, dq / self.k, ddq / self.k**2


@pytest.mark.parametrize("robot, ref, tau_max", [
    (Planar2R(), Quintic([0.0, 0.0], [1.5708, -1.0], T=1.0), [60.0, 25.0]),
    (Planar2R(fv=(2.0, 1.0)), Quintic([0.0, 0.0], [1.5708, -1.0], T=0.5), [80.0, 40.0]),
    (Planar2R(g0=0.0), Waypoints([0.0, 0.4, 1.0], [[0, 0], [1.0, 0.5], [0.2, 1.0]]), [5.0, 2.0]),
])
def test_time_scaling_makes_the_binding_joint_exactly_active(robot, ref, tau_max):
    sol = time_scaling(robot, ref, tau_max)
    tau_max = np.asarray(tau_max)
    # recompute with inverse dynamics at the scaled time, on a grid the solver never saw
    t = np.linspace(0.0, sol.duration, 7919)
    scaled = Scaled(ref, sol.k)
    tau = robot.inverse_dynamics(*scaled.evaluate(t + (getattr(ref, "t0", 0.0))))
    ratio = np.abs(tau).max(0) / tau_max
    assert ratio[sol.binding_joint] == pytest.approx(1.0, abs=1e-6)
    assert np.all(ratio <= 1.0 + 1e-6)
    faster = Scaled(ref, 0.9 * sol.k)
    tau_f = robot.inverse_dynamics(*faster.evaluate(np.linspace(0.0, 0.9 * sol.duration, 7919)))
    assert np.any(np.abs(tau_f) > tau_max)
    assert "k =" in sol.to_markdown() and sol.tau.shape[1] == 2


def test_time_scaling_refuses_when_gravity_alone_violates():
    with pytest.raises(InfeasibleError, match=r"gravity alone needs \|g_1\| = .* > τ_max,1 = 10"):
        time_scaling(Planar2R(), Quintic([0.0, 0.0], [0.5, 0.5], T=1.0), [10.0, 50.0])


def test_max_contact_force_matches_brute_force():
    robot = Planar2R()
    q, tau_max = np.array([0.3, 1.2]), np.array([50.0, 30.0])
    g, J = robot.gravity(q), robot.jacobian(q)
    feasible = lambda F: np.all(np.abs(g + J.T @ F) <= tau_max + 1e-9)
    for d in ([0.0, -1.0], [1.0, 0.0], [0.6, 0.8]):
        d = np.asarray(d) / np.linalg.norm(d)
        sol = max_contact_force(robot, q, tau_max, direction=d)
        f = np.linspace(0, 500, 500001)
        ok = np.all(np.abs(g + np.outer(f, J.T @ d)) <= tau_max, axis=1)
        brute = f[np.argmin(ok) - 1] if not ok.all() else f[-1]
        assert sol.magnitude == pytest.approx(brute, abs=2e-3)
        assert abs(abs(sol.tau[sol.binding_joint]) - tau_max[sol.binding_joint]) < 1e-9
    best = max_contact_force(robot, q, tau_max)

    def along(a):
        """The largest f ≥ 0 with |g + f Jᵀd(a)| ≤ τ_max joint by joint (each joint bounds f
        by its own limit on the side Jᵀd pushes it), for an array of angles ``a``."""
        b = np.stack([np.cos(a), np.sin(a)], -1) @ J  # (Jᵀ d)ᵢ for every angle
        with np.errstate(divide="ignore"):
            room = np.where(b > 0, (tau_max - g) / b, np.where(b < 0, (tau_max + g) / -b, np.inf))
        return room.min(axis=-1)

    for a in (0.1, 2.0, 4.0):  # the closed form agrees with the directional solution
        direction = [np.cos(a), np.sin(a)]
        assert along(np.array(a)) == pytest.approx(
            max_contact_force(robot, q, tau_max, direction=direction).magnitude, rel=1e-12)
    angles = np.linspace(0, 2 * np.pi, 721)
    a0 = angles[np.argmax(along(angles))]
    fine = np.linspace(a0 - 0.01, a0 + 0.01, 4001)  # refine around the best direction
    brute_any = along(fine).max()
    assert best.magnitude == pytest.approx(brute_any, rel=1e-5)  # grid step 5e-6 rad
    assert best.magnitude >= brute_any - 1e-9 and feasible(best.force)
    with pytest.raises(InfeasibleError, match="gravity alone"):
        max_contact_force(robot, [0.0, 0.0], [5.0, 30.0])


@pytest.mark.parametrize("degree", [3, 5, 7, 9])
def test_rest_to_rest_duration_hits_the_binding_bound(degree):
    out = rest_to_rest_duration(0.8, v_max=1.0, a_max=3.0, j_max=20.0, degree=degree)
    ref = Polynomial([0.0], [0.8], out["T"], degree=degree)
    t = np.linspace(0, out["T"], 200001)
    d = ref.derivatives(t, 3)
    peak = {"velocity": np.abs(d[1]).max(), "acceleration": np.abs(d[2]).max(),
            "jerk": np.abs(d[3]).max()}
    bounds = {"velocity": 1.0, "acceleration": 3.0, "jerk": 20.0}
    assert peak[out["binding"]] == pytest.approx(bounds[out["binding"]], rel=1e-6)
    assert all(peak[k] <= bounds[k] * (1 + 1e-6) for k in bounds)


def _runs():
    robot = Planar2R()
    ref = Sinusoid([0.3, 0.2], [0.4, 0.3], [1.0, 1.7])
    wrong = robot.with_parameters(m=(1.4, 0.6))
    return robot, [
        PDGravityCancellation(robot, 80.0, 15.0, [0.5, 0.3]),
        PDGravityCompensation(robot, 80.0, 15.0, [0.5, 0.3]),
        PD(80.0, 15.0, [np.pi / 2, 0.0]),  # upright: g(q_d) = 0
        FeedbackLinearization(robot, 80.0, 15.0, ref),
        PadenPanja(robot, 80.0, 15.0, ref),
        SlotineLi(wrong, 80.0, 15.0, 3.0, ref),
    ]


@pytest.mark.parametrize("index", range(6))
def test_lyapunov_function_is_non_increasing_along_runs(index):
    robot, laws = _runs()
    res = simulate(robot, laws[index], 3.0, [0.0, 0.1], [0.5, -0.5], dt=1e-3)
    trace = lyapunov_along(res)
    assert trace.non_increasing, trace.to_text()
    assert trace.V[-1] < 0.5 * trace.V[0]
    assert np.all(trace.dV[5:-5] <= 1e-6 * np.abs(trace.V).max())


def test_lyapunov_detects_the_flipped_adaptive_sign():
    robot, laws = _runs()
    good = laws[-1]

    class Flipped(SlotineLi):
        def state_derivative(self, t, q, dq, z):
            return -super().state_derivative(t, q, dq, z)

    bad = Flipped(good.model, 80.0, 15.0, 3.0, good.reference)
    try:
        res = simulate(robot, bad, 3.0, [0.0, 0.1], [0.5, -0.5], dt=1e-3)
    except SimulationError as err:  # it may even diverge: judge the part that ran
        res = err.result
    assert not lyapunov_along(res).non_increasing


def test_exercise_commands(capsys):
    assert main(["time-scaling", "examples/time_scaling.toml", "--markdown"]) == 0
    assert "binding joint" in capsys.readouterr().out
    assert main(["contact-force", "examples/contact_force.toml"]) == 0
    assert "|F| = 64.715" in capsys.readouterr().out
