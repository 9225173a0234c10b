"""Force loops in the Laplace domain (formulary §15, corrections §15).

The final value theorem is checked against a time-domain simulation of the same physical
loop written directly as an ODE (scipy), not through the transfer functions; the Routh
range against the numeric poles just inside and outside it.
"""

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from roboctrl.analysis.force import (
    ForceLoop,
    mass_spring_plant,
    p_control,
    pi_control,
    routh_hurwitz_conditions,
    s,
    two_mass_plant,
)
from roboctrl.errors import DimensionError, InfeasibleError, ParameterError

M, KE, D, DE = 2.0, 400.0, 8.0, 3.0


def simulate_mass(Kp, Ki, F_d, T=30.0, d_e=DE):
    """m ẍ + (d + d_e) ẋ + k_e x = F, F = Kp F_e + Ki ∫F_e, F_e = F_d − (k_e x + d_e ẋ)."""
    DE = d_e

    def f(t, y):
        x, dx, z = y
        Fe = F_d - (KE * x + DE * dx)
        F = Kp * Fe + Ki * z
        return [dx, (F - (D + DE) * dx - KE * x) / M, Fe]

    sol = solve_ivp(f, (0, T), [0.0, 0.0, 0.0], rtol=1e-10, atol=1e-12, dense_output=True)
    x, dx, _ = sol.y[:, -1]
    return F_d - (KE * x + DE * dx), sol


def simulate_two_mass(m1, m2, k, ke, d, d1, Kp, F_d, T=40.0):
    def f(t, y):
        x1, x2, v1, v2 = y
        F = Kp * (F_d - ke * x2)
        a1 = (F - d1 * v1 - d * (v1 - v2) - k * (x1 - x2)) / m1
        a2 = (-d * (v2 - v1) - k * (x2 - x1) - ke * x2) / m2
        return [v1, v2, a1, a2]

    sol = solve_ivp(f, (0, T), [0.0] * 4, rtol=1e-10, atol=1e-12)
    return F_d - ke * sol.y[1, -1]


def test_plants_have_unit_static_gain_and_the_right_form():
    m, ke, d = sp.symbols("m k_e d", positive=True)
    assert sp.simplify(mass_spring_plant() - ke / (m * s**2 + d * s + ke)) == 0
    assert sp.limit(mass_spring_plant(M, KE, D, DE), s, 0) == 1
    assert sp.simplify(sp.limit(two_mass_plant(), s, 0) - 1) == 0
    # the two-mass plant against a hand solution with d = 0
    m1, m2, k = sp.symbols("m_1 m_2 k", positive=True)
    hand = k * ke / ((m1 * s**2 + k) * (m2 * s**2 + k + ke) - k**2)
    assert sp.simplify(two_mass_plant(d=0) - hand) == 0


def test_W_and_We_sum_to_one_and_match_their_definitions():
    loop = ForceLoop(mass_spring_plant(), pi_control())
    PC = loop.P * loop.C
    assert sp.simplify(loop.W - PC / (1 + PC)) == 0
    assert sp.simplify(loop.We - 1 / (1 + PC)) == 0
    assert sp.simplify(loop.W + loop.We - 1) == 0


@pytest.mark.parametrize("Kp", [0.5, 3.0, 10.0])
def test_P_control_steady_error_is_Fd_over_1_plus_KpP0_and_matches_simulation(Kp):
    F_d = 20.0
    loop = ForceLoop(mass_spring_plant(M, KE, D, DE), p_control(Kp))
    fvt = loop.steady_state_error(F_d)
    assert fvt == pytest.approx(F_d / (1 + Kp * 1.0), rel=1e-12)  # P(0) = 1
    sim, _ = simulate_mass(Kp, 0.0, F_d)
    assert sim == pytest.approx(fvt, abs=1e-6)
    # python-control's step response of W_e settles on the same value
    t, y = loop.step_response(np.linspace(0, 30, 3001), F_d=F_d, which="We")
    assert y[-1] == pytest.approx(fvt, abs=1e-6)


def test_PI_removes_the_steady_error_and_simulation_agrees():
    loop = ForceLoop(mass_spring_plant(M, KE, D, DE), pi_control(2.0, 5.0))
    assert loop.is_stable()
    assert loop.steady_state_error(15.0) == 0.0
    sim, sol = simulate_mass(2.0, 5.0, 15.0, T=60.0)
    assert abs(sim) < 1e-6
    # the time response of the simulated loop equals the W step response of the TF
    t = np.linspace(0, 5, 501)
    _, y = loop.step_response(t, F_d=15.0, which="W")
    x, dx, _ = sol.sol(t)
    assert np.allclose(y, KE * x + DE * dx, atol=1e-5)


def test_two_mass_P_loop_fvt_matches_simulation():
    m1, m2, k, ke, d, d1, Kp = 3.0, 0.5, 2000.0, 300.0, 20.0, 30.0, 0.8
    loop = ForceLoop(two_mass_plant(m1, m2, k, ke, d, d1=d1), p_control(Kp))
    fvt = loop.steady_state_error(10.0)
    assert fvt == pytest.approx(10.0 / (1 + Kp))
    assert simulate_two_mass(m1, m2, k, ke, d, d1, Kp, 10.0) == pytest.approx(fvt, abs=1e-6)


def test_unstable_PI_gains_are_refused_with_the_reason():
    d_e0 = ForceLoop(mass_spring_plant(M, KE, D), pi_control(1.0, "K_I"))
    # Routh: m s³ + d s² + k_e(1+K_P) s + k_e K_I  ⇒  0 < K_I < d(1 + K_P)/m = 8
    assert d_e0.stable_range("K_I") == sp.Interval.open(0, D * 2 / M)
    assert d_e0.is_stable(K_I=7.9) and not d_e0.is_stable(K_I=8.1)
    with pytest.raises(InfeasibleError, match="not asymptotically stable.*final value theorem"):
        d_e0.steady_state_error(10.0, K_I=12.0)
    # and the error of the simulated loop indeed does not settle: it grows
    Fe = [simulate_mass(1.0, 12.0, 10.0, T=T, d_e=0.0)[0] for T in (10.0, 20.0)]
    assert abs(Fe[1]) > 10 * abs(Fe[0]) > 10.0


def test_routh_conditions_symbolic_for_PI_on_a_mass():
    m, ke, d, Kp, Ki = sp.symbols("m k_e d K_P K_I", positive=True)
    loop = ForceLoop(mass_spring_plant(m, ke, d), pi_control(Kp, Ki))
    conds = loop.routh_conditions()
    # the non-trivial one is d (1 + K_P) − m K_I > 0 (up to a positive factor)
    target = d * (1 + Kp) - m * Ki
    assert any(sp.simplify(c / target).is_positive for c in conds)
    assert sp.simplify(loop.steady_state_error_symbolic()) == 0
    lp = ForceLoop(mass_spring_plant(m, ke, d), p_control(Kp))
    assert sp.simplify(lp.steady_state_error_symbolic() - 1 / (1 + Kp)) == 0


def test_routh_agrees_with_roots_on_random_polynomials():
    rng = np.random.default_rng(0)
    for _ in range(30):
        c = rng.uniform(-1, 3, 5)
        c[0] = abs(c[0]) + 0.1
        poly = sum(sp.Float(ci) * s ** (4 - i) for i, ci in enumerate(c))
        hurwitz = all(float(e) > 0 for e in routh_hurwitz_conditions(poly))
        assert hurwitz == bool(np.all(np.roots(c).real < 0))


def test_parameter_errors_name_the_problem():
    loop = ForceLoop(mass_spring_plant(), p_control())
    with pytest.raises(ParameterError, match="give numbers for"):
        loop.poles()
    with pytest.raises(ParameterError, match="unknown parameter"):
        loop.subs(zeta=1.0)


def test_force_step_plot_marks_the_fvt_level():
    from roboctrl.plot.interaction import plot_force_step

    loop = ForceLoop(mass_spring_plant(M, KE, D, DE), p_control(3.0))
    fig = plot_force_step(loop, np.linspace(0, 5, 200), F_d=8.0)
    levels = [ln.get_ydata()[0] for ln in fig.axes[0].lines[2:]]
    assert levels == pytest.approx([8.0, 2.0])  # F_d and F_d/(1 + K_P)


# -- marginal loops (poles on the imaginary axis) --------------------------------------------
def test_routh_conditions_refuse_polynomials_with_imaginary_roots():
    """A first-column zero (ε device) means a root with Re ≥ 0: never Hurwitz."""
    for poly in (s**2 + 1, s**3 + s**2 + s + 1, (s + 2) * (s**2 + 200), s**3 + s + 1,
                 s**4 + 2 * s**3 + 5 * s**2 + 8 * s + 4):
        conds = routh_hurwitz_conditions(poly)
        roots = np.roots([float(c) for c in sp.Poly(poly, s).all_coeffs()])
        assert roots.real.max() > -1e-6  # by construction: not Hurwitz
        assert not all(sp.sympify(c).is_positive for c in conds), poly
    # an undamped mass under P force control oscillates for every K_P: no stable range
    undamped = ForceLoop(mass_spring_plant(1, 100, 0), p_control("K_P"))
    assert undamped.stable_range("K_P") == sp.EmptySet


def test_routh_agrees_with_known_roots_including_imaginary_pairs():
    rng = np.random.default_rng(1)
    for _ in range(20):
        roots = [-int(rng.integers(1, 4))]
        for _ in range(int(rng.integers(1, 3))):
            re, im = int(rng.integers(-1, 2)), int(rng.integers(1, 4))  # Re ∈ {−1, 0, 1}
            roots += [complex(re, im), complex(re, -im)]
        poly = sp.expand(sp.prod([s - sp.nsimplify(r) for r in roots]))
        hurwitz = all(sp.sympify(c).is_positive for c in routh_hurwitz_conditions(poly))
        assert hurwitz == all(r.real < 0 for r in roots), (roots, poly)


def test_marginally_stable_loop_is_not_called_stable_despite_round_off():
    """PI on K_P=1, K_I=d(1+K_P)/m: poles ±j√200 exactly, np.roots puts them at Re ≈ −1e-16."""
    m, ke, d, Kp, Ki = 1.0, 100.0, 2.0, 1.0, 4.0
    loop = ForceLoop(mass_spring_plant(m, ke, d), pi_control(Kp, Ki))
    assert np.all(loop.poles().real < 0)  # what the sign test alone would trust
    assert not loop.is_stable()
    assert "not asymptotically stable" in loop.stability()["verdict"]
    with pytest.raises(InfeasibleError, match="final value theorem does not apply"):
        loop.steady_state_error(10.0)
    # the physical loop as an ODE: the force error keeps oscillating, it has no limit
    def f(t, y):
        x, dx, z = y
        Fe = 10.0 - ke * x
        return [dx, (Kp * Fe + Ki * z - d * dx - ke * x) / m, Fe]

    sol = solve_ivp(f, (0, 40), [0.0, 0.0, 0.0], rtol=1e-10, atol=1e-12, dense_output=True)
    late = 10.0 - ke * sol.sol(np.linspace(30, 40, 2001))[0]
    assert np.ptp(late) > 1.0


def test_plant_parameters_and_force_step_are_validated():
    with pytest.raises(ParameterError, match="m: expected a positive finite number, got -1"):
        mass_spring_plant(-1, 100, 10)
    with pytest.raises(ParameterError, match="d: expected a non-negative finite number"):
        mass_spring_plant(1, 100, -10)
    with pytest.raises(ParameterError, match="k: expected a positive finite number"):
        two_mass_plant(1, 1, 0, 100)
    assert mass_spring_plant(1, 100, 0) == 100 / (s**2 + 100)  # d = 0 is allowed
    loop = ForceLoop(mass_spring_plant(1, 100, 10), p_control(4))
    with pytest.raises(DimensionError, match="F_d: expected finite values, got nan"):
        loop.steady_state_error(np.nan)


def test_the_laplace_variable_cannot_be_a_parameter_name():
    from roboctrl.analysis.force import mass_spring_plant
    from roboctrl.errors import ParameterError

    with pytest.raises(ParameterError, match="reserved for the Laplace variable"):
        mass_spring_plant(m="s")


def test_a_cancelled_unstable_plant_pole_is_not_hidden():
    """P = 1/(s − 1) with C = (s − 1)/(s + 2): P·C = 1/(s + 2) looks stable, the loop is not."""
    from roboctrl.analysis.force import ForceLoop, s

    loop = ForceLoop(1 / (s - 1), (s - 1) / (s + 2))
    assert not loop.is_stable()
    assert np.any(np.isclose(loop.poles(), 1.0))
