"""Tracking laws of formulary §10 (corrected): feedback linearisation, Paden–Panja, PID.

Every check goes through an independent route: the analytic solution of the imposed
linear error dynamics (matrix exponential), the Lyapunov energy balance of Paden–Panja
evaluated with the true robot's M, and a model whose S is *not* Christoffel to show the
balance test can fail.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import cumulative_simpson

import roboctrl
from roboctrl.control import PD, PID, FeedbackLinearization, PadenPanja
from roboctrl.errors import DimensionError, GainError, ModelError, ParameterError
from roboctrl.models import CartesianRobot, Planar2R
from roboctrl.simulation import ComparisonTable, compare_laws
from roboctrl.trajectory import Quintic, Sinusoid

# the laws are checked on the plain-numpy path (the reference implementation); the
# compiled kernels are compared with it in test_compiled_backend_agrees
simulate = functools.partial(roboctrl.simulate, backend="numpy")

KP = np.array([[60.0, 15.0], [15.0, 40.0]])  # SPD, non-diagonal
KD = np.array([[14.0, 3.0], [3.0, 10.0]])


@pytest.fixture(scope="module")
def robot():
    return Planar2R(fv=(0.5, 0.3))


@pytest.fixture(scope="module")
def ref():
    return Sinusoid(offset=[0.3, -0.2], amplitude=[0.8, 0.6], omega=[1.5, 2.3], phase=[0.1, 0.7])


def _offset_start(ref, dq=(-0.5, 0.8), dqq=(0.4, -0.3)):
    q_d, dq_d, _ = ref.evaluate(0.0)
    return q_d + np.array(dqq), dq_d + np.array(dq)


def _analytic_error(Kp, Kd, e0, de0, t):
    """Solution of ë + Kd ė + Kp e = 0 by the matrix exponential of the 2n×2n system."""
    n = len(e0)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Kp, -Kd]])
    x0 = np.concatenate([e0, de0])
    X = np.stack([sla.expm(A * tk) @ x0 for tk in t])
    return X[:, :n], X[:, n:]


# -- feedback linearisation --------------------------------------------------------------


@pytest.mark.parametrize("gains", [(KP, KD), (np.array([49.0, 25.0]), np.array([7.0, 12.0]))],
                         ids=["full", "diagonal"])
def test_feedback_linearization_exact_model_matches_analytic_error(robot, ref, gains):
    Kp, Kd = gains
    law = FeedbackLinearization(robot, Kp, Kd, ref)
    q0, dq0 = _offset_start(ref)
    res = simulate(robot, law, 2.0, q0, dq0, dt=1e-3, method="rk4")
    Kp_m, Kd_m = np.diag(Kp) if Kp.ndim == 1 else Kp, np.diag(Kd) if Kd.ndim == 1 else Kd
    e_an, de_an = _analytic_error(Kp_m, Kd_m, res.e[0], res.de[0], res.t)
    assert np.abs(res.e[0]).min() > 0.2  # a real initial error
    np.testing.assert_allclose(res.e, e_an, rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.de, de_an, rtol=0, atol=1e-8)
    # the law's own view of the imposed dynamics agrees (for a batch of initial errors too)
    e_law, de_law = law.imposed_error(res.t[::100], res.e[0], res.de[0])
    np.testing.assert_allclose(e_law, e_an[::100], atol=1e-12)
    np.testing.assert_allclose(de_law, de_an[::100], atol=1e-12)
    e_b, _ = law.imposed_error([0.0, 0.5], np.stack([res.e[0], -res.e[0]]), np.zeros((2, 2)))
    assert e_b.shape == (2, 2, 2)
    np.testing.assert_allclose(e_b[:, 1], -e_b[:, 0], atol=1e-14)


def test_feedback_linearization_uses_measured_state_and_ddq_d(robot, ref):
    """u = M(q)[q̈_d + Kp e + Kd ė] + c(q, q̇) + g(q) + F_v q̇, term by term at one state."""
    rng = np.random.default_rng(1)
    law = FeedbackLinearization(robot, KP, KD, ref)
    for t in rng.uniform(0, 3, size=4):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        q_d, dq_d, ddq_d = ref.evaluate(t)
        a = ddq_d + KP @ (q_d - q) + KD @ (dq_d - dq)
        # M a + c + g + F_v q̇ via the Lagrangian identity c = S q̇ and the robot's fv
        want = (robot.inertia(q) @ a + robot.coriolis_matrix(q, dq) @ dq + robot.gravity(q)
                + np.array(robot.fv) * dq)
        np.testing.assert_allclose(law.torque(t, q, dq, None), want, rtol=1e-12, atol=1e-12)


def test_feedback_linearization_wrong_model_keeps_residual_error(robot, ref):
    model = robot.with_parameters(m=(1.4, 0.6), I=(0.12, 0.05), fv=(0.3, 0.5))
    q0, dq0 = _offset_start(ref)
    exact = simulate(robot, FeedbackLinearization(robot, 100.0, 20.0, ref), 4.0, q0, dq0,
                     dt=2e-3)
    wrong = simulate(robot, FeedbackLinearization(model, 100.0, 20.0, ref), 4.0, q0, dq0,
                     dt=2e-3)
    tail = exact.t > 3.0
    assert exact.error_norm()[tail].max() < 1e-5
    assert wrong.error_norm()[tail].max() > 1e-2  # does not vanish with 20–50 % errors


# -- Paden–Panja -------------------------------------------------------------------------


def _paden_panja_V(robot, res, Kp):
    M = robot.inertia(res.q)
    return 0.5 * np.einsum("ti,tij,tj->t", res.de, M, res.de) + 0.5 * np.einsum(
        "ti,ij,tj->t", res.e, Kp, res.e)


def test_paden_panja_drives_error_to_zero_and_V_never_increases(robot, ref):
    law = PadenPanja(robot, KP * 3, KD * 2, ref)
    q0, dq0 = _offset_start(ref)
    res = simulate(robot, law, 4.0, q0, dq0, dt=1e-3)
    V = _paden_panja_V(robot, res, law.Kp)
    np.testing.assert_allclose(law.lyapunov(res, robot), V, rtol=1e-12)
    assert res.error_norm()[0] > 0.4
    assert res.final_error() < 1e-3 * res.error_norm()[0]
    assert np.diff(V).max() <= 1e-9 * V[0]
    # energy balance: V(t) − V(0) = −∫ ėᵀ(K_D + F_v)ė, which needs the Christoffel S
    D = law.Kd + np.diag(robot.fv)
    P = np.einsum("ti,ij,tj->t", res.de, D, res.de)
    dissipated = cumulative_simpson(P, x=res.t, initial=0.0)
    np.testing.assert_allclose(V - V[0], -dissipated, atol=1e-5 * V[0])


class _NonChristoffel2R(Planar2R):
    """The same c = S q̇ but S' = S + N with N q̇ = 0: Ṁ − 2S' is no longer skew."""

    def coriolis_matrix(self, q, dq):
        S = super().coriolis_matrix(q, dq)
        dq = np.asarray(dq, float)
        k = 3.0 * self.coefficients["a2"] * np.sin(np.asarray(q, float)[..., 1])
        d1, d2 = dq[..., 0], dq[..., 1]
        N = np.stack([np.stack([k * d2, -k * d1], -1), np.stack([k * d2, -k * d1], -1)], -2)
        return S + N


def test_paden_panja_balance_detects_a_non_christoffel_S(robot, ref):
    """The energy-balance check above is not vacuous: a wrong S breaks it."""
    fake = _NonChristoffel2R(fv=robot.fv)
    q, dq = np.array([0.3, 0.9]), np.array([0.7, -1.1])
    np.testing.assert_allclose(fake.coriolis(q, dq), fake.coriolis_matrix(q, dq) @ dq, atol=1e-12)
    law = PadenPanja(fake, KP * 3, KD * 2, ref)
    q0, dq0 = _offset_start(ref)
    res = simulate(robot, law, 2.0, q0, dq0, dt=1e-3)
    V = _paden_panja_V(robot, res, law.Kp)
    D = law.Kd + np.diag(robot.fv)
    P = np.einsum("ti,ij,tj->t", res.de, D, res.de)
    dissipated = cumulative_simpson(P, x=res.t, initial=0.0)
    assert np.abs(V - V[0] + dissipated).max() > 100 * 1e-5 * V[0]  # 100× the tolerance


def test_paden_panja_torque_terms(robot, ref):
    rng = np.random.default_rng(2)
    law = PadenPanja(robot, KP, KD, ref)
    t, q, dq = 0.7, rng.normal(size=2), rng.normal(size=2)
    q_d, dq_d, ddq_d = ref.evaluate(t)
    # S from the closed form of corrections "Planar 2R"
    a2 = robot.coefficients["a2"]
    S = a2 * np.sin(q[1]) * np.array([[-dq[1], -(dq[0] + dq[1])], [dq[0], 0.0]])
    want = (robot.inertia(q) @ ddq_d + S @ dq_d + robot.gravity(q) + np.array(robot.fv) * dq_d
            + KP @ (q_d - q) + KD @ (dq_d - dq))
    np.testing.assert_allclose(law.torque(t, q, dq, None), want, rtol=1e-12, atol=1e-12)


# -- PID tracking (law of regulation.py, tracking variant) --------------------------------


def test_pid_tracking_matches_linear_error_dynamics():
    """On a Cartesian robot (M = diag μ, constant g) the PID loop is linear:
    μ ë = μ q̈_d − K_P e − K_I ∫e − K_D ė + g, with a sinusoidal q̈_d generated by an
    exosystem; the augmented system is integrated exactly by expm."""
    plant = CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1)
    w, A, ph = np.array([1.3, 2.1]), np.array([0.4, 0.3]), np.array([0.2, 1.0])
    ref = Sinusoid(offset=[0.1, 0.5], amplitude=A, omega=w, phase=ph)
    Kp, Ki, Kd = np.array([40.0, 30.0]), np.array([20.0, 10.0]), np.array([12.0, 9.0])
    law = PID(Kp, Ki, Kd, ref)
    res = simulate(plant, law, 3.0, q0=[0.0, 0.0], dt=1e-3)
    mu = np.diag(plant.inertia([0.0, 0.0]))
    g = plant.gravity([0.0, 0.0])
    for i in range(2):  # decoupled axes: state (z, e, ė, sin, cos, 1)
        F = np.zeros((6, 6))
        F[0, 1] = 1.0
        F[1, 2] = 1.0
        F[2, :3] = [-Ki[i] / mu[i], -Kp[i] / mu[i], -Kd[i] / mu[i]]
        F[2, 3] = -A[i] * w[i] ** 2  # q̈_d = −A ω² sin(ωt+φ)
        F[2, 5] = g[i] / mu[i]
        F[3, 4], F[4, 3] = w[i], -w[i]
        x0 = [0.0, res.e[0, i], res.de[0, i], np.sin(ph[i]), np.cos(ph[i]), 1.0]
        X = np.stack([sla.expm(F * tk) @ x0 for tk in res.t])
        np.testing.assert_allclose(res.z[:, i], X[:, 0], atol=1e-8)
        np.testing.assert_allclose(res.e[:, i], X[:, 1], atol=1e-8)


def test_pid_tracking_removes_gravity_offset_after_motion(robot):
    ref = Quintic([0.0, 0.0], [0.8, -0.4], T=1.0)
    pid = simulate(robot, PID(200.0, 400.0, 40.0, ref), 5.0, q0=[0.0, 0.0], dt=2e-3)
    pd_ = simulate(robot, PD(200.0, 40.0, ref.evaluate(1.0)[0]), 5.0, q0=[0.0, 0.0], dt=2e-3)
    pd_err = np.linalg.norm(pd_.q[-1] - ref.evaluate(5.0)[0])
    assert pd_err > 0.02  # PD settles off q_d under gravity
    assert pid.final_error() < 1e-2 * pd_err


# -- batches -----------------------------------------------------------------------------


@pytest.mark.parametrize("Law", [FeedbackLinearization, PadenPanja])
def test_batch_of_gains_equals_one_by_one(robot, ref, Law):
    rng = np.random.default_rng(3)
    Kp = np.stack([KP, 2 * KP, np.diag([30.0, 80.0])])
    Kd = np.stack([KD, KD, np.diag([9.0, 6.0])])
    law = Law(robot, Kp, Kd, ref)
    assert law.batch_shape == (3,)
    q, dq = rng.normal(size=(3, 2)), rng.normal(size=(3, 2))
    u = law.torque(0.4, q, dq, None)
    for b in range(3):
        one = Law(robot, Kp[b], Kd[b], ref)
        np.testing.assert_allclose(u[b], one.torque(0.4, q[b], dq[b], None), rtol=1e-13)
    res = simulate(robot, law, 0.2, q0=q, dq0=dq, dt=2e-3)
    one = simulate(robot, Law(robot, Kp[1], Kd[1], ref), 0.2, q0=q[1], dq0=dq[1], dt=2e-3)
    np.testing.assert_allclose(res.q[:, 1], one.q, rtol=0, atol=1e-12)


# -- validation --------------------------------------------------------------------------


@pytest.mark.parametrize("Law", [FeedbackLinearization, PadenPanja])
def test_bad_input_messages(robot, ref, Law):
    with pytest.raises(GainError, match=r"Kp: expected a symmetric positive definite 2×2"):
        Law(robot, np.array([[1.0, 0.0], [0.0, -2.0]]), KD, ref)
    with pytest.raises(GainError, match=r"Kd: expected a symmetric"):
        Law(robot, KP, np.array([[1.0, 2.0], [0.0, 1.0]]), ref)
    with pytest.raises(DimensionError, match=r"reference: expected a reference of dimension 2"):
        Law(robot, KP, KD, Sinusoid([0.0], 1.0, 1.0))
    with pytest.raises(DimensionError, match=r"Kp: expected a scalar, a vector of 2"):
        Law(robot, np.ones(3), KD, ref)
    with pytest.raises(ModelError, match=r"does not provide \['inertia'"):
        Law(type("NoModel", (), {"n": 2})(), KP, KD, ref)
    law = Law(robot, KP, KD, ref)
    with pytest.raises(AttributeError, match="immutable"):
        law.Kp = KP


def test_constant_setpoint_reference(robot):
    law = FeedbackLinearization(robot, 100.0, 20.0, [0.5, -0.5])
    res = simulate(robot, law, 2.0, q0=[0.0, 0.0], dt=2e-3)
    assert res.final_error() < 1e-4


# -- comparison --------------------------------------------------------------------------


def test_compare_laws_table(robot, ref):
    model = robot.with_parameters(m=(1.4, 0.6))
    laws = {
        "FL exact": FeedbackLinearization(robot, 100.0, 20.0, ref),
        "FL wrong": FeedbackLinearization(model, 100.0, 20.0, ref),
        "Paden–Panja": PadenPanja(robot, 400.0, 60.0, ref),
        "PID": PID(400.0, 100.0, 60.0, ref),
    }
    q0, dq0 = _offset_start(ref)
    table = compare_laws(robot, laws, 2.0, q0, dq0, dt=2e-3, backend="numpy")
    assert isinstance(table, ComparisonTable) and len(table) == 4
    assert [r["law"] for r in table] == list(laws)
    single = simulate(robot, laws["FL wrong"], 2.0, q0, dq0, dt=2e-3)
    row = table["FL wrong"]
    e = np.linalg.norm(single.e, axis=-1)
    assert row["final_error"] == pytest.approx(e[-1], rel=1e-12)
    assert row["max_error"] == pytest.approx(e.max(), rel=1e-12)
    assert row["rms_error"] == pytest.approx(np.sqrt(np.trapezoid(e**2, single.t) / 2.0), rel=1e-9)
    assert row["peak_torque"] == pytest.approx(np.abs(single.tau).max(), rel=1e-12)
    assert row["peak_torque_2"] == pytest.approx(np.abs(single.tau[:, 1]).max(), rel=1e-12)
    assert table["FL exact"]["final_error"] < 1e-3 * table["FL wrong"]["final_error"]
    md = table.to_markdown()
    assert md.splitlines()[0].startswith("| law | RMS")
    assert "| Paden–Panja |" in md and len(md.splitlines()) == 6
    df = table.to_dataframe()
    assert list(df.index) == list(laws)
    assert df.loc["PID", "final_error"] == table["PID"]["final_error"]
    assert set(table.results) == set(laws)


def test_compare_laws_bad_input(robot, ref):
    with pytest.raises(ParameterError, match="laws: expected a non-empty dict"):
        compare_laws(robot, {}, 1.0, [0.0, 0.0])
    with pytest.raises(ParameterError, match=r"laws\['pd'\]: expected a law that tracks"):
        compare_laws(robot, {"pd": type("L", (), {"reference": None})()}, 1.0, [0.0, 0.0])


# -- plots -------------------------------------------------------------------------------


def test_tracking_plots(robot, ref):
    from matplotlib.figure import Figure

    from roboctrl.plot.tracking import plot_torques, plot_tracking_error

    laws = {"FL": FeedbackLinearization(robot, 100.0, 20.0, ref),
            "PP": PadenPanja(robot, 400.0, 60.0, ref)}
    table = compare_laws(robot, laws, 0.5, *_offset_start(ref), dt=5e-3, backend="numpy")
    fig = plot_tracking_error(table)
    assert isinstance(fig, Figure) and len(fig.axes[0].lines) == 2
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(),
                               table.results["FL"].error_norm())
    fig2 = plot_torques(table.results)
    assert len(fig2.axes) == 2 and len(fig2.axes[1].lines) == 2
    fig3 = plot_tracking_error(table.results["FL"], ax=Figure().subplots())
    assert len(fig3.axes[0].lines) == 1


@pytest.mark.parametrize("Law", [FeedbackLinearization, PadenPanja])
def test_compiled_backend_agrees(robot, ref, Law):
    """When the compiled loop supports a law it must reproduce the numpy path."""
    from roboctrl.simulation import compiled

    law = Law(robot.with_parameters(m=(1.3, 0.7)), KP, KD, ref)
    if not compiled.plan(robot, law).ok:
        pytest.skip("no compiled kernel for this law")
    q0, dq0 = _offset_start(ref)
    fast = roboctrl.simulate(robot, law, 0.5, q0, dq0, dt=1e-3, backend="compiled")
    slow = simulate(robot, law, 0.5, q0, dq0, dt=1e-3)
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.tau, slow.tau, rtol=0, atol=1e-8)


@pytest.mark.parametrize("make", [
    lambda ref: FeedbackLinearization(Planar2R(), 25.0, 10.0, ref),
    lambda ref: PadenPanja(Planar2R(), 25.0, 10.0, ref),
    lambda ref: PID(25.0, 1.0, 10.0, ref),
    lambda ref: roboctrl.control.SlotineLi(Planar2R(), 25.0, 10.0, 1.0, ref),
    lambda ref: PD(25.0, 10.0, ref),
], ids=["FL", "PP", "PID", "SlotineLi", "PD"])
def test_joint_laws_refuse_a_task_space_reference(make):
    """A Cartesian circle (n = 2 like the arm) was once tracked as if it were q_d(t)."""
    from roboctrl.trajectory import Circle, Constant

    with pytest.raises(ParameterError, match=r"expected a joint-space reference, got the "
                                             r"task-space Ellipse"):
        make(Circle([1.0, 0.5], 0.3, omega=1.0))
    assert make(Constant([0.1, 0.2])).reference.space == "joint"
