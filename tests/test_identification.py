"""Dynamic identification: base parameters, excitation, estimation, validation.

Every check has an independent route: the base set against Pinocchio's standard
regressor and the symbolic derivation; estimates against the true parameters; the
reported standard deviations against a Monte-Carlo spread; the limits of an excitation
against a fine grid; the identified model's terms against the true model's.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from roboctrl.errors import DimensionError, ParameterError
from roboctrl.identification import (
    IdentifiedModel,
    Limits,
    Sensing,
    base_parameters,
    ideal_measurements,
    identified_planar2r,
    identify,
    measure,
    ols,
    optimise_excitation,
    predict,
    random_states,
    regressor_data,
    span_ranks,
    stack_regressor,
    symbolic_base,
    wls,
)
from roboctrl.identification.excitation import random_excitation
from roboctrl.models import Planar2R
from roboctrl.models.robots import CATALOG
from roboctrl.models.symbolic import derive, derive_robot
from roboctrl.trajectory import FourierSeries, rest_coefficients

LIM2 = Limits(q_min=[-2.0, -2.0], q_max=[2.0, 2.0], dq_max=2.0, ddq_max=8.0)


def _urdf(name, **kw):
    pytest.importorskip("pinocchio")
    from roboctrl.models.urdf import URDFRobot

    return URDFRobot.builtin(name, **kw)


@pytest.fixture(scope="module")
def ur5():
    return derive_robot("ur5").numeric()


@pytest.fixture(scope="module")
def r3():
    return derive_robot("3r").numeric()


# ---------------------------------------------------------------------------------------
# the Fourier reference
# ---------------------------------------------------------------------------------------
def _series(n=2, L=4, seed=0, periods=1):
    rng = np.random.default_rng(seed)
    a, b = rest_coefficients(rng.normal(size=(n, L)), rng.normal(size=(n, L)))
    return FourierSeries(rng.normal(size=n), a, b, omega=2 * np.pi / 4.0, periods=periods)


def test_fourier_derivatives_match_finite_differences_and_rest_at_the_ends():
    r = _series(periods=2)
    t = np.linspace(0.01, r.duration - 0.01, 40001)
    d = r.derivatives(t, 3)
    h = t[1] - t[0]
    for k in range(3):
        fd = np.gradient(d[k], h, axis=0)[2:-2]
        assert np.abs(fd - d[k + 1][2:-2]).max() < 1e-5 * (1 + np.abs(d[k + 1]).max())
    for tt in (0.0, r.period, r.duration, r.duration + 3.0, -1.0):
        q, dq, ddq = r.evaluate(tt)
        assert np.abs(dq).max() < 1e-12 and np.abs(ddq).max() < 1e-12
        np.testing.assert_allclose(q, r.evaluate(0.0)[0], atol=1e-12)


def test_fourier_kernel_matches_numpy():
    r = _series(n=3, L=5, seed=2)
    k = r.kernel()
    P = np.concatenate([np.ravel(x) for x in k.params.arrays])
    out = np.empty(4 * r.n)
    for tt in (-0.5, 0.0, 0.37, 1.9, 3.999, 4.5):
        k.fn(tt, P, out)
        np.testing.assert_allclose(out, np.concatenate(r.derivatives(np.float64(tt), 3)),
                                   atol=1e-12)


def test_fourier_refuses_coefficients_not_at_rest_and_bad_shapes():
    with pytest.raises(ParameterError, match="rest"):
        FourierSeries([0.0], [[1.0, 0.0]], [[0.0, 0.0]], omega=1.0)
    with pytest.raises(DimensionError, match="b: expected shape"):
        FourierSeries([0.0, 0.0], [[0.0, 0.0], [0.0, 0.0]], [[0.0]], omega=1.0)
    with pytest.raises(ParameterError, match="omega"):
        FourierSeries([0.0], [[0.0]], [[0.0]], omega=-1.0)


# ---------------------------------------------------------------------------------------
# base parameters
# ---------------------------------------------------------------------------------------
def test_2r_coefficients_are_a_base_set():
    base = base_parameters(Planar2R())
    assert base.rank == 5 and base.dependent == () and base.base_names == ("a1", "a2", "a3", "a4",
                                                                          "a5")


@pytest.mark.parametrize("name, rank", [("2r", 6), ("3r", 9), ("ur5", 36)])
def test_urdf_base_set_reproduces_the_torque_at_fresh_states(name, rank):
    robot = _urdf(name)
    base = base_parameters(robot)
    assert base.rank == rank and base.residual < 1e-12
    # a clear gap at the rank: the decision does not hang on the tolerance
    assert base.pivots[rank - 1] > 1e-3 and (rank == base.size or base.pivots[rank] < 1e-12)
    q, dq, ddq = random_states(robot, 7, rng=123)  # states the QR never saw
    Y = stack_regressor(robot, q, dq, ddq)
    tau = robot.inverse_dynamics(q, dq, ddq)
    np.testing.assert_allclose(Y @ robot.parameters, tau, atol=1e-10)
    np.testing.assert_allclose(base.regressor(Y) @ base.beta(robot.parameters), tau, atol=1e-9)
    # any a with the same β gives the same torque: move along the null space of T
    T = base.T
    null = np.linalg.svd(T)[2][base.rank:]
    a2 = robot.parameters + null.T @ np.random.default_rng(0).normal(size=null.shape[0])
    np.testing.assert_allclose(Y @ a2, tau, atol=1e-9)


def test_2r_numeric_base_combinations_are_the_textbook_ones():
    """Planar 2R with link lengths l1 = 1 in Pinocchio's standard parameters: the base set
    is ZZ1 + m2 l1², MX1 + m2 l1, MY1, MX2, MY2, ZZ2 (Gautier & Khalil 1990)."""
    base = base_parameters(_urdf("2r"))
    names = set(base.base_names)
    assert {"joint1.mcx + joint2.m", "joint1.mcy", "joint1.Izz + joint2.m", "joint2.mcx",
            "joint2.mcy", "joint2.Izz"} == names


def test_numeric_base_spans_the_symbolic_one_for_the_2r():
    """Three routes to the 2R's torque space: the closed form (a1 … a5), the symbolic
    derivation (its minimal coefficients) and the numeric base of its regressor."""
    closed = Planar2R()
    sym = derive_robot("2r")
    assert [str(k) for k in symbolic_base(sym)] == ["a_1", "a_2", "a_3", "a_4", "a_5"]
    gen = sym.numeric()
    q, dq, ddq = random_states(closed, 60, rng=5)
    Wc, Wg = stack_regressor(closed, q, dq, ddq), stack_regressor(gen, q, dq, ddq)
    assert span_ranks(Wc, Wg) == (5, 5, 5)
    base = base_parameters(gen)
    assert base.rank == 5 and span_ranks(base.regressor(Wg), Wc) == (5, 5, 5)


@pytest.mark.parametrize("name, dims", [("2r", 4), ("3r", 7)])
def test_numeric_base_of_pinocchio_spans_the_symbolic_base(name, dims):
    """Every inertial parameter symbolic (``structural_zeros=False``): without gravity the
    numeric base of Pinocchio's 10-per-link regressor and the symbolic minimal coefficients
    span the same space; with gravity the symbolic set also splits terms by g0 (a
    parameter there), so the numeric span lies inside it."""
    data = CATALOG[name]()
    flat = _urdf(name, gravity=[0.0, 0.0, 0.0])
    sym = derive(data, gravity=None, structural_zeros=False).numeric()
    q, dq, ddq = random_states(flat, 40, rng=2)
    WB = base_parameters(flat).regressor(stack_regressor(flat, q, dq, ddq))
    assert span_ranks(WB, stack_regressor(sym, q, dq, ddq)) == (dims, dims, dims)
    heavy = _urdf(name)
    symg = derive(data, structural_zeros=False).numeric()
    WB = base_parameters(heavy).regressor(stack_regressor(heavy, q, dq, ddq))
    r1, r2, r12 = span_ranks(WB, stack_regressor(symg, q, dq, ddq))
    assert r12 == r2 > r1


@pytest.mark.slow
def test_numeric_base_of_pinocchio_spans_the_symbolic_base_ur5():
    flat = _urdf("ur5", gravity=[0.0, 0.0, 0.0])
    sym = derive(CATALOG["ur5"](), gravity=None, structural_zeros=False).numeric()
    q, dq, ddq = random_states(flat, 40, rng=2)
    WB = base_parameters(flat).regressor(stack_regressor(flat, q, dq, ddq))
    assert span_ranks(WB, stack_regressor(sym, q, dq, ddq)) == (34, 34, 34)
    heavy = _urdf("ur5")
    symg = derive(CATALOG["ur5"](), structural_zeros=False).numeric()
    W = stack_regressor(heavy, q, dq, ddq)
    r1, r2, r12 = span_ranks(base_parameters(heavy).regressor(W), stack_regressor(symg, q, dq, ddq))
    assert (r1, r12) == (36, r2) and r2 > r1
    assert span_ranks(W, stack_regressor(symg, q, dq, ddq))[0] == 36  # the full regressor too


def test_base_parameters_input_errors():
    with pytest.raises(ParameterError, match="rtol"):
        base_parameters(Planar2R(), rtol=2.0)
    with pytest.raises(DimensionError, match="at least 5 rows"):
        base_parameters(W=np.ones((3, 5)))
    with pytest.raises(ParameterError, match="model"):
        base_parameters()


# ---------------------------------------------------------------------------------------
# estimation
# ---------------------------------------------------------------------------------------
def _ideal(robot, seed=3, period=6.0, limits=LIM2, dt=0.01):
    ref = random_excitation(limits, period=period, seed=seed)
    return ideal_measurements(robot, ref, np.arange(0.0, period, dt))


def _assert_relative(est, true, rtol):
    """Every entry to ``rtol`` relative; an entry that is zero (the symbolic UR5 has one;
    the URDF UR5's products of inertia rotated into the joint frames are rounding-level,
    below 1e-12 of the largest) to ``rtol`` of the largest."""
    zero = np.abs(true) <= 1e-12 * np.abs(true).max()
    assert np.max(np.abs(est - true)[~zero] / np.abs(true)[~zero]) < rtol
    assert np.max(np.abs(est - true), initial=0.0) < rtol * np.abs(true).max()


@pytest.mark.parametrize("which", ["2r", "3r", "ur5"])
def test_noise_free_data_recover_the_true_base_parameters(which, r3, ur5):
    robot = {"2r": Planar2R(), "3r": r3, "ur5": ur5}[which]
    n = robot.n
    lim = LIM2 if n == 2 else Limits(q_min=-2.5, q_max=2.5, dq_max=1.5, ddq_max=5.0, n=n)
    base = base_parameters(robot)
    assert base.rank == len(robot.parameters)  # symbolic coefficients: minimal already
    W, tau = regressor_data(robot, base, _ideal(robot, limits=lim, period=8.0))
    true = base.beta(robot.parameters)
    for est in (ols(W, tau), wls(W, tau)):
        _assert_relative(est.beta, true, 1e-8)


def test_noise_free_urdf_ur5_recovers_beta_of_its_standard_parameters():
    robot = _urdf("ur5")
    base = base_parameters(robot)
    lim = Limits(q_min=-2.5, q_max=2.5, dq_max=1.5, ddq_max=5.0, n=6)
    W, tau = regressor_data(robot, base, _ideal(robot, limits=lim, period=8.0, dt=0.04))
    _assert_relative(ols(W, tau).beta, base.beta(robot.parameters), 1e-8)


@pytest.mark.parametrize("method", ["ols", "wls"])
def test_reported_std_matches_the_monte_carlo_spread(method):
    """200 experiments with seeded noise on one regressor: the spread of every estimate
    within 15 % of the standard deviation the estimator reports (mean over runs)."""
    robot = Planar2R()
    base = base_parameters(robot)
    W, tau0 = regressor_data(robot, base, _ideal(robot, dt=0.02))
    sigma = np.array([0.2, 0.2]) if method == "ols" else np.array([0.3, 0.05])
    rng = np.random.default_rng(11)
    fit = ols if method == "ols" else wls
    betas, stds = [], []
    for _ in range(200):
        est = fit(W, tau0 + sigma * rng.standard_normal(tau0.shape))
        betas.append(est.beta)
        stds.append(est.std)
    spread = np.std(betas, axis=0, ddof=1)
    reported = np.mean(stds, axis=0)
    assert np.all(np.abs(spread / reported - 1.0) < 0.15), spread / reported
    # and the estimates centre on the truth
    bias = np.abs(np.mean(betas, axis=0) - base.beta(robot.parameters))
    assert np.all(bias < 4 * reported / math.sqrt(200))


def test_wls_weights_the_noisy_joint_down():
    robot = Planar2R()
    base = base_parameters(robot)
    W, tau0 = regressor_data(robot, base, _ideal(robot, dt=0.02))
    tau = tau0 + np.array([0.5, 0.01]) * np.random.default_rng(1).standard_normal(tau0.shape)
    w = wls(W, tau)
    np.testing.assert_allclose(w.sigma, [0.5, 0.01], rtol=0.15)
    # Gauss–Markov: below the true spread of OLS under this noise (the sandwich formula)
    A = W.reshape(-1, 5)
    S = np.tile([0.5**2, 0.01**2], W.shape[0])
    inv = np.linalg.inv(A.T @ A)
    ols_std = np.sqrt(np.diag(inv @ (A.T * S) @ A @ inv))
    assert np.all(w.std < ols_std) and w.method == "wls"


def test_estimation_input_errors():
    with pytest.raises(DimensionError, match="tau"):
        ols(np.ones((10, 2, 3)), np.ones((10, 3)))
    with pytest.raises(DimensionError, match="more rows"):
        ols(np.ones((1, 2, 3)), np.ones((1, 2)))
    with pytest.raises(ParameterError, match="rank-deficient"):
        ols(np.ones((10, 2, 3)), np.ones((10, 2)))


# ---------------------------------------------------------------------------------------
# excitation
# ---------------------------------------------------------------------------------------
def test_optimised_excitation_is_better_conditioned_and_inside_every_limit():
    exc = optimise_excitation(Planar2R(), LIM2, harmonics=4, period=6.0, samples=50, maxiter=25)
    assert exc.condition < 0.8 * exc.initial_condition
    t = np.arange(0.0, 6.0, 1e-3)
    for ref in (exc.reference, exc.initial):
        q, dq, ddq = ref.evaluate(t)
        assert np.all(q >= LIM2.q_min) and np.all(q <= LIM2.q_max)
        assert np.all(np.abs(dq) <= LIM2.dq_max) and np.all(np.abs(ddq) <= LIM2.ddq_max)
        for end in (0.0, 6.0):
            _, v, acc = ref.evaluate(end)
            assert np.abs(v).max() < 1e-12 and np.abs(acc).max() < 1e-12
    # the reported condition is the stacked base regressor's, recomputed by SVD
    tt = np.linspace(0.0, 6.0, 50, endpoint=False)
    W = stack_regressor(Planar2R(), *exc.reference.evaluate(tt)).reshape(-1, 5)
    assert exc.condition == pytest.approx(np.linalg.cond(W), rel=1e-6)


def test_limits_input_errors():
    with pytest.raises(ParameterError, match="limits.q_max"):
        Limits(q_min=1.0, q_max=0.0, dq_max=1.0, ddq_max=1.0, n=2)
    with pytest.raises(ParameterError, match="limits.dq_max"):
        Limits(q_min=-1.0, q_max=1.0, dq_max=-1.0, ddq_max=1.0, n=2)
    with pytest.raises(DimensionError, match="limits"):
        optimise_excitation(Planar2R(), Limits(q_min=-1, q_max=1, dq_max=1, ddq_max=1, n=3))


# ---------------------------------------------------------------------------------------
# measurement
# ---------------------------------------------------------------------------------------
def test_zero_phase_filter_and_differences_recover_velocity_and_acceleration():
    ref = random_excitation(LIM2, period=6.0, seed=4)
    t = np.arange(0.0, 6.0, 1e-3)
    q, dq, ddq = ref.evaluate(t)
    sensing = Sensing(counts_per_rev=2**18, q_noise=1e-5, cutoff=8.0, decimate=1)
    rng = np.random.default_rng(0)
    meas = measure(t, sensing.quantise(q + 1e-5 * rng.standard_normal(q.shape)), np.zeros_like(q),
                   sensing)
    keep = slice(int(round(meas.t[0] / 1e-3)), int(round(meas.t[-1] / 1e-3)) + 1)
    assert np.abs(meas.dq - dq[keep]).max() < 2e-3 * np.abs(dq).max()
    assert np.abs(meas.ddq - ddq[keep]).max() < 2e-2 * np.abs(ddq).max()


def test_sensing_input_errors():
    with pytest.raises(ParameterError, match="sensing.cutoff"):
        Sensing(cutoff=0.0)
    with pytest.raises(ParameterError, match="sensing.counts_per_rev"):
        Sensing(counts_per_rev=0)
    with pytest.raises(ParameterError, match="Nyquist"):
        measure(np.arange(100) * 0.01, np.zeros((100, 2)), np.zeros((100, 2)), Sensing(cutoff=80.0))


# ---------------------------------------------------------------------------------------
# the identified model and validation
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["2r", "ur5"])
def test_identified_model_terms_equal_the_true_models(name):
    robot = _urdf(name).with_parameters(fv=np.linspace(0.1, 0.3, 2 if name == "2r" else 6))
    base = base_parameters(robot)
    model = IdentifiedModel(robot, base, base.beta(robot.parameters))
    q, dq, ddq = random_states(robot, 3, rng=9)
    np.testing.assert_allclose(model.inertia(q), robot.inertia(q), atol=1e-10)
    np.testing.assert_allclose(model.coriolis_matrix(q, dq), robot.coriolis_matrix(q, dq), atol=1e-10)
    np.testing.assert_allclose(model.gravity(q), robot.gravity(q), atol=1e-10)
    np.testing.assert_allclose(model.fv, robot.fv, atol=1e-12)
    np.testing.assert_allclose(model.inverse_dynamics(q, dq, ddq), robot.inverse_dynamics(q, dq, ddq),
                               atol=1e-9)
    dU = robot.potential_energy(q) - robot.potential_energy(np.zeros(robot.n))
    np.testing.assert_allclose(model.potential_energy(q), dU, atol=1e-9)


def test_identified_planar2r_takes_the_coefficients():
    truth = Planar2R(m=(1.3, 0.7))
    model = identified_planar2r(Planar2R(), truth.parameters)
    q, dq = np.array([0.3, -0.7]), np.array([0.4, 0.9])
    np.testing.assert_allclose(model.inertia(q), truth.inertia(q), atol=1e-14)
    np.testing.assert_allclose(model.coriolis(q, dq), truth.coriolis(q, dq), atol=1e-14)
    k = model.kernel()
    g = np.empty(2)
    k.gravity(q, k.p, g)
    np.testing.assert_allclose(g, truth.gravity(q), atol=1e-14)


def test_identified_ur5_predicts_held_out_torque_within_the_noise(ur5):
    lim = Limits(q_min=-2.5, q_max=2.5, dq_max=1.5, ddq_max=5.0, n=6)
    base = base_parameters(ur5)
    sigma = np.array([0.5, 0.5, 0.3, 0.1, 0.1, 0.05])
    rng = np.random.default_rng(2)
    train, held = _ideal(ur5, seed=3, limits=lim, period=8.0), _ideal(ur5, seed=8, limits=lim,
                                                                      period=8.0)
    W, tau = regressor_data(ur5, base, train)
    est = wls(W, tau + sigma * rng.standard_normal(tau.shape))
    noisy = type(held)(t=held.t, q=held.q, dq=held.dq, ddq=held.ddq,
                       tau=held.tau + sigma * rng.standard_normal(held.tau.shape))
    pred = predict(ur5, base, est.beta, noisy)
    assert np.all(pred.rms < 1.15 * sigma) and np.all(pred.rms > 0.85 * sigma)
    clean = predict(ur5, base, est.beta, held)  # against the true torque: well below the noise
    assert np.all(clean.rms < 0.5 * sigma)


def test_identify_2r_end_to_end_noise_free():
    """Simulated closed-loop experiment (PID on the excitation), exact states."""
    res = identify(Planar2R(), LIM2, period=6.0, harmonics=4, samples=40, maxiter=10)
    assert np.max(np.abs(res.estimate.beta - res.true_beta) / res.true_beta) < 1e-8
    assert res.excitation.condition < res.excitation.initial_condition
    assert np.all(res.prediction.rms < 1e-9)


@pytest.mark.slow
def test_identify_2r_end_to_end_noisy():
    """Encoders, torque noise, zero-phase filter, decimation: within 1 %, and within four
    reported standard deviations of the truth."""
    robot = Planar2R()
    noisy = identify(robot, LIM2, period=6.0, harmonics=4, samples=40, maxiter=10,
                     sensing=Sensing(counts_per_rev=2**16, q_noise=1e-4, tau_noise=0.05,
                                     cutoff=8.0))
    rel = np.abs(noisy.estimate.beta - noisy.true_beta) / noisy.true_beta
    assert np.all(rel < 1e-2) and np.all(noisy.prediction.relative_rms < 0.02)
    assert np.all(np.abs(noisy.estimate.beta - noisy.true_beta) < 4 * noisy.estimate.std)
    assert "| `a1` |" in noisy.to_markdown() and "<table>" in noisy.to_html()
    import matplotlib

    matplotlib.use("Agg")
    fig = noisy.prediction.plot()
    assert len(fig.axes) == 2


@pytest.mark.slow
def test_fourier_reference_runs_compiled_and_agrees_with_numpy():
    from roboctrl import simulate
    from roboctrl.control import PID

    ref = random_excitation(LIM2, harmonics=3, period=2.0, seed=5)
    law = PID(np.diag([200.0, 100.0]), np.diag([50.0, 20.0]), np.diag([30.0, 10.0]), ref)
    q0 = ref.evaluate(0.0)[0]
    fast = simulate(Planar2R(), law, 2.5, q0, backend="auto")
    slow = simulate(Planar2R(), law, 2.5, q0, backend="numpy")
    assert fast.backend != "numpy", fast.backend_reason
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)
    np.testing.assert_allclose(fast.tau, slow.tau, atol=1e-8)


# ---------------------------------------------------------------------------------------
# physically consistent estimates (optional: the sdp extra)
# ---------------------------------------------------------------------------------------
def test_pseudo_inertia_of_a_point_mass_and_of_a_bad_link():
    from roboctrl.identification import pseudo_inertia

    # a point mass m at c: J = m [c; 1][c; 1]^T (rank one, PSD)
    m, c = 2.0, np.array([0.3, -0.1, 0.2])
    I = m * (c @ c * np.eye(3) - np.outer(c, c))
    pi = [m, *(m * c), I[0, 0], I[0, 1], I[1, 1], I[0, 2], I[1, 2], I[2, 2]]
    np.testing.assert_allclose(pseudo_inertia(pi), m * np.outer(np.r_[c, 1.0], np.r_[c, 1.0]),
                               atol=1e-14)
    # Izz > Ixx + Iyy breaks the triangle inequality: not PSD
    assert np.linalg.eigvalsh(pseudo_inertia([1.0, 0, 0, 0, 0.1, 0, 0.1, 0, 0, 0.5]))[0] < 0


@pytest.mark.parametrize("name", ["2r", pytest.param("ur5", marks=pytest.mark.slow)])
def test_consistent_estimate_is_physical_and_keeps_the_base_fit(name):
    pytest.importorskip("cvxpy")
    from roboctrl.identification import consistent_estimate, pseudo_inertia

    robot = _urdf(name)
    n = robot.n
    lim = LIM2 if n == 2 else Limits(q_min=-2.5, q_max=2.5, dq_max=1.5, ddq_max=5.0, n=n)
    base = base_parameters(robot)
    data = _ideal(robot, limits=lim, period=8.0, dt=0.02)
    W = stack_regressor(robot, data.q, data.dq, data.ddq)
    sigma = np.full(n, 0.2)
    tau = data.tau + sigma * np.random.default_rng(0).standard_normal(data.tau.shape)
    # the minimum-norm least-squares π fits as well and is not physical
    pinv = np.linalg.lstsq(W.reshape(-1, W.shape[-1]), tau.reshape(-1), rcond=None)[0]
    assert min(np.linalg.eigvalsh(pseudo_inertia(pinv[10 * i:10 * i + 10]))[0]
               for i in range(n)) < -1e-3
    est = consistent_estimate(W, tau, base, links=n, sigma=sigma)
    assert est.status == "optimal" and np.all(est.min_eigenvalues > -1e-8)
    o = ols(base.regressor(W), tau)
    assert np.all(np.abs(est.beta - o.beta) < 2.0 * o.std)


def test_filtered_and_decimated_data_keep_the_reported_std_honest():
    """Torque noise through the zero-phase filter is correlated; after the default
    decimation the WLS standard deviations match the spread over 60 seeded experiments
    (within 30 %: a Butterworth is no brick wall, and 60 runs know the spread to ~9 %);
    without decimation they understate it several times."""
    robot = Planar2R()
    base = base_parameters(robot)
    ref = random_excitation(LIM2, period=6.0, seed=3)
    t = np.arange(0.0, 6.0, 1e-3)
    data = ideal_measurements(robot, ref, t)
    sigma = np.array([0.1, 0.03])
    out = {}
    for decimate in (None, 1):
        sensing = Sensing(tau_noise=tuple(sigma), cutoff=8.0, decimate=decimate)
        rng = np.random.default_rng(0)
        betas, stds = [], []
        for _ in range(60 if decimate is None else 20):
            meas = measure(t, data.q, data.tau + sigma * rng.standard_normal(data.tau.shape), sensing)
            est = wls(*regressor_data(robot, base, meas))
            betas.append(est.beta)
            stds.append(est.std)
        out[decimate] = np.std(betas, axis=0, ddof=1) / np.mean(stds, axis=0)
    assert np.all(np.abs(out[None] - 1.0) < 0.3), out[None]
    assert np.all(out[1] > 3.0), out[1]


def test_urdf_robot_with_identified_parameters_has_the_true_dynamics():
    """robot.with_parameters(parameters=a) with T a = β̂ and the rest from a wrong CAD
    prior: a different standard vector, the same torque everywhere."""
    from roboctrl.identification import identified_model

    robot = _urdf("2r")
    base = base_parameters(robot)
    W, tau = regressor_data(robot, base, _ideal(robot, dt=0.02))
    beta = ols(W, tau).beta
    q, dq, ddq = random_states(robot, 5, rng=4)
    # a CAD model 10 % heavy: the corrected bodies stay rigid, a URDF robot comes back;
    # 30 % heavy: the corrected first body breaks the triangle inequality (its unidentified
    # I_yy kept, its I_zz lowered), the estimate stays an IdentifiedModel
    for scale, kind in ((1.1, "URDFRobot"), (1.3, "IdentifiedModel")):
        cad = robot.with_parameters(scale=scale)
        a = base.standard(beta, cad.parameters)
        np.testing.assert_allclose(base.beta(a), beta, atol=1e-10)
        assert np.abs(a - robot.parameters).max() > 1e-2  # unidentifiable parts: the CAD's
        model = identified_model(cad, base, beta)
        assert type(model).__name__ == kind
        np.testing.assert_allclose(model.inverse_dynamics(q, dq, ddq),
                                   robot.inverse_dynamics(q, dq, ddq), atol=1e-8)


@pytest.mark.slow
def test_optimised_ur5_excitation_is_better_conditioned_and_inside_every_limit(ur5):
    lim = Limits(q_min=[-2.5, -2.0, -2.5, -3.0, -3.0, -3.0], q_max=[2.5, 0.5, 2.5, 3.0, 3.0, 3.0],
                 dq_max=1.5, ddq_max=5.0)
    exc = optimise_excitation(ur5, lim, harmonics=4, period=10.0, samples=60, maxiter=15)
    assert exc.condition < 0.5 * exc.initial_condition
    q, dq, ddq = exc.reference.evaluate(np.arange(0.0, 10.0, 1e-3))
    assert np.all(q >= lim.q_min) and np.all(q <= lim.q_max)
    assert np.all(np.abs(dq) <= lim.dq_max) and np.all(np.abs(ddq) <= lim.ddq_max)


@pytest.mark.slow
def test_ur5_full_pipeline_predicts_held_out_torque_within_the_noise(ur5):
    """Simulated UR5 under PID on an optimised excitation, encoders and torque noise,
    zero-phase filter and decimation, WLS: every estimate within 3 reported standard
    deviations, the held-out prediction error at the (filtered) noise level per joint."""
    lim = Limits(q_min=[-2.5, -2.0, -2.5, -3.0, -3.0, -3.0], q_max=[2.5, 0.5, 2.5, 3.0, 3.0, 3.0],
                 dq_max=1.5, ddq_max=5.0)
    res = identify(ur5, lim, harmonics=4, period=10.0, samples=60, maxiter=15,
                   sensing=Sensing(counts_per_rev=2**18, q_noise=1e-5, tau_noise=0.1, cutoff=5.0))
    err = np.abs(res.estimate.beta - res.true_beta) / res.estimate.std
    assert np.all(err < 3.0), err
    assert np.all(res.prediction.rms < 1.3 * res.estimate.sigma)
    assert np.all(res.prediction.rms > 0.7 * res.estimate.sigma)


def test_validation_plot_draws_on_given_axes():
    """Prediction.plot(ax=...) draws measured and predicted torque on the caller's Axes
    (one per joint), like every figure of roboctrl; a wrong count is a named error."""
    from matplotlib.figure import Figure

    from roboctrl.errors import ParameterError
    from roboctrl.identification.validation import Prediction

    t = np.linspace(0.0, 1.0, 11)
    tau = np.stack([np.sin(t), np.cos(t)], axis=1)
    pred = Prediction(t=t, tau=tau, tau_hat=tau + 0.01, rms=np.full(2, 0.01))
    fig = Figure()
    axes = fig.subplots(2, 1)
    assert pred.plot(ax=axes) is fig
    np.testing.assert_allclose(axes[1].lines[1].get_ydata(), tau[:, 1] + 0.01)
    with pytest.raises(ParameterError, match="ax"):
        pred.plot(ax=axes[:1])
