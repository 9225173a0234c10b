"""Slotine–Li adaptive control (formulary §12 as corrected).

Checks: with a wrong nominal model e → 0 while V = ½sᵀMs + ½ãᵀΓ⁻¹ã (true robot's M)
never increases and obeys the energy balance V̇ = −sᵀ(K_D + F_v)s; with a persistently
exciting reference â → a_true; the flipped sign of the update diverges; batches equal
one-by-one runs; bad input gives named errors.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

import roboctrl
from roboctrl.control import SlotineLi
from roboctrl.errors import DimensionError, GainError, ModelError, SimulationError
from roboctrl.models import CartesianRobot, Planar2R
from roboctrl.trajectory import Sinusoid

simulate = functools.partial(roboctrl.simulate, backend="numpy")


class SumOfSines:
    """q_d,i = o_i + Σ_k A_ki sin(ω_ki t + φ_ki): a persistently exciting reference.

    Written here (only ``n`` and ``evaluate``) to check that any reference object works.
    """

    def __init__(self, offset, A, w, phi):
        self.o, self.A, self.w, self.phi = (np.asarray(x, float) for x in (offset, A, w, phi))
        self.n = self.o.shape[0]

    def evaluate(self, t):
        arg = np.asarray(t, float)[..., None, None] * self.w + self.phi
        q = self.o + (self.A * np.sin(arg)).sum(-2)
        dq = (self.A * self.w * np.cos(arg)).sum(-2)
        ddq = -(self.A * self.w**2 * np.sin(arg)).sum(-2)
        return q, dq, ddq


PE_REF = SumOfSines([0.3, -0.2], [[0.6, 0.5], [0.3, 0.4], [0.2, 0.2]],
                    [[1.0, 1.3], [2.7, 3.1], [4.3, 5.9]], [[0.0, 0.5], [1.0, 2.0], [0.3, 0.1]])


@pytest.fixture(scope="module")
def robot():
    return Planar2R(fv=(0.5, 0.3))  # 7 parameters: a1..a5, fv1, fv2


@pytest.fixture(scope="module")
def wrong(robot):
    """Nominal model off by 20–70 % in every parameter."""
    return robot.with_parameters(m=(1.4, 0.6), I=(0.12, 0.05), fv=(0.3, 0.5))


def _start(ref, offset=(0.3, -0.2)):
    q_d, dq_d, _ = ref.evaluate(0.0)
    return q_d + np.array(offset), dq_d


class _WithDissipation:
    """The law with one more state, D(t) = ∫ sᵀ(K_D + F_v)s dt (true F_v), integrated by
    the simulator with RK4 accuracy, for the energy balance V(t) − V(0) = −D(t)."""

    def __init__(self, law, robot):
        self.law, self.fv = law, np.asarray(robot.fv)
        self.state_size, self.reference = law.state_size + 1, law.reference
        self._Lam = np.linalg.solve(law.Kd, law.Kp)

    def initial_state(self):
        return np.concatenate([self.law.initial_state(), [0.0]])

    def torque(self, t, q, dq, z):
        return self.law.torque(t, q, dq, z[..., :-1])

    def state_derivative(self, t, q, dq, z):
        q_d, dq_d, _ = self.reference.evaluate(t)
        s = dq_d + self._Lam @ (q_d - q) - dq
        P = s @ self.law.Kd @ s + s @ (self.fv * s)
        return np.concatenate([self.law.state_derivative(t, q, dq, z[..., :-1]), [P]])


def _run_with_balance(robot, law, t_final, q0, dq0, dt):
    """Simulate; return the run (z = â only), V along it and the dissipated energy."""
    res = simulate(robot, _WithDissipation(law, robot), t_final, q0, dq0, dt=dt)
    dissipated = res.z[:, -1]
    res = dataclasses.replace(res, z=res.z[:, :-1], controller=law)
    q_d, dq_d, _ = law.reference.evaluate(res.t)
    e = q_d - res.q
    Lam = np.linalg.solve(law.Kd, law.Kp)
    s = dq_d + e @ Lam.T - res.dq
    M = robot.inertia(res.q)  # the true robot's inertia
    at = res.z - robot.parameters
    V = 0.5 * np.einsum("ti,tij,tj->t", s, M, s) + 0.5 * np.einsum(
        "ti,ij,tj->t", at, np.linalg.inv(law.Gamma), at)
    return res, V, dissipated


# -- the law -------------------------------------------------------------------------------


def test_torque_and_update_terms(robot, wrong):
    """u = M̂q̈_r + Ŝq̇_r + ĝ + F̂_v q̇_r + K_D s when â = the model's own parameters
    (computed from M, S, g, not the regressor), and d/dt â = Γ Yᵀ s."""
    rng = np.random.default_rng(0)
    Kp, Kd = np.array([[80.0, 10.0], [10.0, 50.0]]), np.array([[15.0, 2.0], [2.0, 9.0]])
    Gamma = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    law = SlotineLi(wrong, Kp, Kd, Gamma, PE_REF)
    Lam = np.linalg.inv(Kd) @ Kp
    np.testing.assert_allclose(law.Lambda, Lam, rtol=1e-12)
    np.testing.assert_array_equal(law.initial_state(), wrong.parameters)
    for t in rng.uniform(0, 5, size=3):
        q, dq = rng.normal(size=2), rng.normal(size=2)
        q_d, dq_d, ddq_d = PE_REF.evaluate(t)
        e, de = q_d - q, dq_d - dq
        dq_r, ddq_r = dq_d + Lam @ e, ddq_d + Lam @ de
        s = dq_r - dq
        want = (wrong.inertia(q) @ ddq_r + wrong.coriolis_matrix(q, dq) @ dq_r
                + wrong.gravity(q) + np.array(wrong.fv) * dq_r + Kd @ s)
        u = law.torque(t, q, dq, wrong.parameters)
        np.testing.assert_allclose(u, want, rtol=1e-11, atol=1e-11)
        # K_D s = K_P e + K_D ė for the default Λ (the formulary's form)
        np.testing.assert_allclose(Kd @ s, Kp @ e + Kd @ de, rtol=1e-12, atol=1e-12)
        Y = wrong.regressor(q, dq, dq_r, ddq_r)
        np.testing.assert_allclose(law.state_derivative(t, q, dq, wrong.parameters),
                                   Gamma @ Y.T @ s, rtol=1e-12, atol=1e-12)


def test_wrong_model_error_vanishes_and_V_non_increasing(robot, wrong):
    ref = Sinusoid(offset=[0.3, -0.2], amplitude=[0.8, 0.6], omega=[1.5, 2.3], phase=[0.1, 0.7])
    Gamma = np.diag([5.0, 5.0, 5.0, 100.0, 100.0, 5.0, 5.0])  # faster on the gravity terms
    law = SlotineLi(wrong, 100.0, 20.0, Gamma, ref)
    q0, dq0 = _start(ref, (0.4, -0.3))
    res, V, dissipated = _run_with_balance(robot, law, 6.0, q0, dq0, dt=2e-3)
    en = res.error_norm()

    def rms(a, b):
        w = (res.t >= a) & (res.t <= b)
        return np.sqrt(np.mean(en[w] ** 2))

    assert en[0] > 0.4 and en[-1] < 0.03 * en[0]
    assert rms(4.0, 6.0) < rms(1.0, 3.0)  # still shrinking (convergence is asymptotic)
    assert np.diff(V).max() <= 1e-9 * V[0]
    # V̇ = −sᵀ(K_D + F_v)s: so ∫ sᵀK_D s ≤ V(0) (s ∈ L², hence s, e → 0 by Barbalat)
    np.testing.assert_allclose(V - V[0], -dissipated, atol=1e-3 * V[0])
    np.testing.assert_allclose(law.lyapunov(res, robot), V, rtol=1e-12, atol=1e-14)
    # the comparison: feedback linearisation with the same wrong model keeps its error
    fl = roboctrl.control.FeedbackLinearization(wrong, 100.0, 20.0, ref)
    res_fl = simulate(robot, fl, 6.0, q0, dq0, dt=2e-3)
    en_fl = res_fl.error_norm()
    assert np.sqrt(np.mean(en_fl[res.t >= 4.0] ** 2)) > 3 * rms(4.0, 6.0)


def test_persistent_excitation_estimates_converge():
    robot = Planar2R()  # 5 parameters
    model = robot.with_parameters(m=(1.4, 0.6), I=(0.12, 0.05))
    a = robot.parameters
    law = SlotineLi(model, 100.0, 20.0, 20.0, PE_REF)
    res = simulate(robot, law, 15.0, *_start(PE_REF), dt=5e-3)
    rel0 = np.abs(model.parameters - a) / a
    rel = np.abs(res.z[-1] - a) / a
    assert rel0.min() > 0.1 and rel0.max() >= 0.4 - 1e-12  # every parameter 13–40 % off
    assert rel.max() < 0.03
    assert res.final_error() < 1e-3


def test_setpoint_is_not_exciting():
    """Contrast: a constant set-point drives e → 0 but â stays away from a (no PE)."""
    robot = Planar2R()
    model = robot.with_parameters(m=(1.4, 0.6), I=(0.12, 0.05))
    law = SlotineLi(model, 100.0, 20.0, 20.0, [0.5, 0.3])
    res = simulate(robot, law, 5.0, [0.0, 0.0], dt=5e-3)
    assert res.final_error() < 1e-2 * res.error_norm()[0]
    assert np.max(np.abs(res.z[-1] - robot.parameters) / robot.parameters) > 0.1


class _Flipped:
    """The same law with d/dt â = −Γ Yᵀ s (the sign error the corrections warn about)."""

    def __init__(self, law):
        self.law, self.state_size, self.reference = law, law.state_size, law.reference

    def initial_state(self):
        return self.law.initial_state()

    def torque(self, t, q, dq, z):
        return self.law.torque(t, q, dq, z)

    def state_derivative(self, t, q, dq, z):
        return -self.law.state_derivative(t, q, dq, z)


def test_flipped_update_sign_does_not_pass():
    robot = Planar2R()
    model = robot.with_parameters(m=(1.4, 0.6), I=(0.12, 0.05))
    law = SlotineLi(model, 100.0, 20.0, 5.0, PE_REF)
    q0, dq0 = _start(PE_REF)
    good = simulate(robot, law, 1.0, q0, dq0, dt=1e-3)
    V_good = law.lyapunov(good, robot)
    assert np.diff(V_good).max() <= 1e-9 * V_good[0]
    with pytest.raises(SimulationError, match="diverged") as info:
        simulate(robot, _Flipped(law), 1.0, q0, dq0, dt=1e-3, state_bound=1e3)
    partial = info.value.result
    V_bad = law.lyapunov(partial, robot)
    assert V_bad.max() > 10 * V_bad[0]  # V grows: the proof's cancellation is gone
    assert np.abs(info.value.state[:4]).max() > 1e3 > 10 * np.abs(good.dq).max()


# -- generality and batches ----------------------------------------------------------------


def test_works_on_any_model_with_a_regressor():
    """A Cartesian robot (parameters μ, g, F_v): same law, same guarantees."""
    robot = CartesianRobot(m=(2.0, 1.0), g0=9.81, gravity_axis=1, fv=(0.4, 0.2))
    model = robot.with_parameters(m=(1.0, 1.6), fv=(0.1, 0.5))
    ref = Sinusoid(offset=[0.0, 0.2], amplitude=[0.3, 0.2], omega=[1.1, 1.7])
    law = SlotineLi(model, 50.0, 15.0, [2.0, 2.0, 5.0, 1.0, 1.0], ref)
    assert law.state_size == 5
    res, V, dissipated = _run_with_balance(robot, law, 5.0, *_start(ref, (0.2, -0.1)), 2e-3)
    assert res.final_error() < 0.1 * res.error_norm()[0]
    assert np.diff(V).max() <= 1e-9 * V[0]
    np.testing.assert_allclose(V - V[0], -dissipated, atol=1e-4 * V[0])


def test_energy_balance_residual_is_integration_error(robot, wrong):
    """The residual of V(t) − V(0) + ∫sᵀ(K_D+F_v)s shrinks like h⁴ (RK4): it is
    integration error, not a modelling one."""
    law = SlotineLi(wrong, 100.0, 20.0, 5.0, PE_REF)
    q0, dq0 = _start(PE_REF, (0.4, -0.3))
    resid = []
    for dt in (4e-3, 2e-3):
        _, V, d = _run_with_balance(robot, law, 0.5, q0, dq0, dt)
        resid.append(np.abs(V - V[0] + d).max() / V[0])
    assert resid[1] < 1e-3 and resid[0] / resid[1] > 8


def test_batch_equals_one_by_one(wrong, robot):
    rng = np.random.default_rng(4)
    Kp = np.stack([np.diag([100.0, 60.0]), np.array([[80.0, 10.0], [10.0, 50.0]]), 40 * np.eye(2)])
    Kd = np.stack([20 * np.eye(2), np.diag([15.0, 9.0]), 10 * np.eye(2)])
    Gamma = np.stack([np.eye(7), 3 * np.eye(7), np.diag(np.arange(1.0, 8.0))])
    ref = Sinusoid(offset=[0.3, -0.2], amplitude=[0.8, 0.6], omega=[1.5, 2.3])
    law = SlotineLi(wrong, Kp, Kd, Gamma, ref)
    assert law.batch_shape == (3,) and law.initial_state().shape == (3, 7)
    q0 = rng.normal(scale=0.3, size=(3, 2))
    res = simulate(robot, law, 0.5, q0, dt=2e-3)
    assert res.z.shape == (251, 3, 7)
    q, dq, z = rng.normal(size=(3, 2)), rng.normal(size=(3, 2)), rng.normal(size=(3, 7))
    u, dz = law.torque(0.3, q, dq, z), law.state_derivative(0.3, q, dq, z)
    for b in range(3):
        one = SlotineLi(wrong, Kp[b], Kd[b], Gamma[b], ref)
        np.testing.assert_allclose(u[b], one.torque(0.3, q[b], dq[b], z[b]), rtol=1e-12)
        np.testing.assert_allclose(dz[b], one.state_derivative(0.3, q[b], dq[b], z[b]),
                                   rtol=1e-12)
        r1 = simulate(robot, one, 0.5, q0[b], dt=2e-3)
        np.testing.assert_allclose(res.q[:, b], r1.q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.z[:, b], r1.z, rtol=0, atol=1e-12)
    # a batch of states with one gain set and a batch of initial estimates
    a0 = wrong.parameters * np.array([[1.0], [1.2], [0.8]])
    law2 = SlotineLi(wrong, 100.0, 20.0, 1.0, ref, a_hat0=a0)
    np.testing.assert_array_equal(law2.initial_state(), a0)


def test_user_lambda(wrong):
    law = SlotineLi(wrong, 100.0, 20.0, 1.0, [0.0, 0.0], Lambda=[3.0, 4.0])
    np.testing.assert_array_equal(law.Lambda, np.diag([3.0, 4.0]))
    q, dq = np.array([0.1, -0.2]), np.array([0.3, 0.0])
    _, _, dq_r, ddq_r, s = law.reference_signals(0.0, q, dq)
    np.testing.assert_allclose(dq_r, np.diag([3.0, 4.0]) @ (-q))
    np.testing.assert_allclose(ddq_r, np.diag([3.0, 4.0]) @ (-dq))
    np.testing.assert_allclose(s, dq_r - dq)


# -- validation ----------------------------------------------------------------------------


class _NoRegressor:
    n = 2
    parameters = np.ones(5)

    def inertia(self, q):
        return np.eye(2)


class _RaisingRegressor(_NoRegressor):
    def regressor(self, q, dq, dq_r, ddq_r):
        raise NotImplementedError


class _NoParameters(_NoRegressor):
    parameters = None

    def regressor(self, q, dq, dq_r, ddq_r):
        return np.zeros((2, 5))


def test_bad_input_messages(wrong):
    ref = [0.0, 0.0]
    with pytest.raises(GainError, match=r"Gamma: expected a symmetric positive definite 7×7"):
        SlotineLi(wrong, 100.0, 20.0, np.diag([1.0, 1, 1, 1, 1, 1, -1]), ref)
    with pytest.raises(GainError, match=r"Gamma: expected a symmetric 7×7"):
        SlotineLi(wrong, 100.0, 20.0, np.triu(np.ones((7, 7))), ref)
    with pytest.raises(DimensionError, match=r"Gamma: expected a scalar, a vector of 7"):
        SlotineLi(wrong, 100.0, 20.0, np.ones(5), ref)
    with pytest.raises(DimensionError,
                       match=r"a_hat0: expected shape \(\.\.\., 7\), got shape \(5,\)"):
        SlotineLi(wrong, 100.0, 20.0, 1.0, ref, a_hat0=np.ones(5))
    with pytest.raises(ModelError, match=r"does not provide \['regressor'\]"):
        SlotineLi(_NoRegressor(), 100.0, 20.0, 1.0, ref)
    with pytest.raises(ModelError, match=r"has no regressor"):
        SlotineLi(_RaisingRegressor(), 100.0, 20.0, 1.0, ref)
    with pytest.raises(ModelError, match=r"does not provide `parameters`"):
        SlotineLi(_NoParameters(), 100.0, 20.0, 1.0, ref)
    with pytest.raises(GainError, match=r"Kp: expected a symmetric positive definite"):
        SlotineLi(wrong, -1.0, 20.0, 1.0, ref)
    with pytest.raises(GainError, match=r"Lambda: expected .* positive real parts"):
        SlotineLi(wrong, 100.0, 20.0, 1.0, ref, Lambda=[[1.0, 0.0], [0.0, -2.0]])
    with pytest.raises(DimensionError, match=r"reference: expected shape \(2,\)"):
        SlotineLi(wrong, 100.0, 20.0, 1.0, [0.0, 0.0, 0.0])
    law = SlotineLi(wrong, 100.0, 20.0, 1.0, ref)
    with pytest.raises(AttributeError, match="immutable"):
        law.Gamma = np.eye(7)


# -- plots ---------------------------------------------------------------------------------


def test_parameter_estimate_plot(robot, wrong):
    from matplotlib.figure import Figure

    from roboctrl.plot.tracking import plot_parameter_estimates

    law = SlotineLi(wrong, 100.0, 20.0, 5.0, PE_REF)
    res = simulate(robot, law, 0.2, *_start(PE_REF), dt=5e-3)
    fig = plot_parameter_estimates(res, a_true=robot.parameters)
    assert isinstance(fig, Figure) and len(fig.axes) == 7
    assert [ax.get_ylabel() for ax in fig.axes] == list(wrong.parameter_names)
    np.testing.assert_allclose(fig.axes[3].lines[0].get_ydata(), res.z[:, 3])
    np.testing.assert_allclose(fig.axes[3].lines[1].get_ydata(), robot.parameters[3])


def test_compiled_backend_agrees(robot, wrong):
    """When the compiled loop supports the law it must reproduce the numpy path."""
    from roboctrl.simulation import compiled

    law = SlotineLi(wrong, np.array([[80.0, 10.0], [10.0, 50.0]]), 20.0,
                    np.diag(np.arange(1.0, 8.0)), Sinusoid([0.3, -0.2], 0.5, [1.5, 2.3]))
    if not compiled.plan(robot, law).ok:
        pytest.skip("no compiled kernel for this law")
    q0, dq0 = _start(law.reference, (0.3, -0.2))
    fast = roboctrl.simulate(robot, law, 0.5, q0, dq0, dt=1e-3, backend="compiled")
    slow = simulate(robot, law, 0.5, q0, dq0, dt=1e-3)
    np.testing.assert_allclose(fast.q, slow.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.z, slow.z, rtol=0, atol=1e-9)
