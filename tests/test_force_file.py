"""`roboctrl analyse-force`: the file's loop, FVT against the step response, refusal, ranges."""

import re

import numpy as np
import pytest

from roboctrl.analysis.force_file import analyse_force
from roboctrl.cli.main import main


def test_fvt_matches_step_response_for_p_control():
    loop, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 10.0}, "P",
                              {"Kp": 3.0}, F_d=8.0, t_final=6.0)
    text = rep.to_text()
    e_inf = float(re.search(r"W_e\(0\)·F_d = ([0-9.e+-]+)", text).group(1))
    assert e_inf == pytest.approx(8.0 / (1 + 3.0 * 1.0))  # F_d/(1 + K_P P(0)), P(0) = 1
    y = float(re.search(r"F_e\(6 s\) = ([0-9.e+-]+)", text).group(1))
    assert y == pytest.approx(e_inf, rel=1e-4)


def test_unstable_pi_is_refused():
    _, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 10.0}, "PI",
                           {"Kp": 4.0, "Ki": 80.0}, F_d=1.0)
    assert "refused" in rep.to_text() and "not asymptotically stable" in rep.to_text()


def test_symbolic_range_agrees_with_poles():
    loop, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 10.0}, "PI",
                              {"Kp": 4.0, "Ki": "K_I"}, gain="K_I")
    assert "stable range of K_I: 0 < K_I < 50\n" in rep.to_text()
    for ki, stable in ((1.0, True), (49.0, True), (51.0, False), (200.0, False)):
        assert bool(np.all(loop.poles(K_I=ki).real < 0)) == stable


def test_cli_analyse_force(capsys, tmp_path):
    assert main(["analyse-force", "examples/force_pi.toml"]) == 0
    assert "asymptotically stable" in capsys.readouterr().out
    assert main(["analyse-force", "examples/force_p_symbolic.toml", "--markdown"]) == 0
    assert "stable range of K_I" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text("[plant]\ntype = 'mass_spring'\nm = -1\n[controller]\ntype = 'P'\nKp = 1\n")
    assert main(["analyse-force", str(bad)]) == 2
    assert "plant.m: expected a non-negative value" in capsys.readouterr().err


def test_undamped_plant_has_no_stable_range_and_says_why():
    loop, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 0.0}, "P",
                              {"Kp": "K_P"}, gain="K_P")
    text = rep.to_text()
    assert "never satisfied" in text and "stable range of K_P: no real value of K_P" in text
    for kp in (0.5, 3.0, 50.0):  # undamped: the poles sit on the imaginary axis
        assert np.abs(loop.poles(K_P=kp).real).max() < 1e-9


BASE = "[plant]\ntype = 'mass_spring'\nm = 1\nk_e = 100\nd = 10\n[controller]\ntype = 'PI'\nKp = 1\n"


@pytest.mark.parametrize("tail, pattern", [
    # a symbol named s printed as, but was not, the Laplace variable (m s³ read "s*s**2")
    ("Ki = 's'\n", r"controller\.Ki: the symbol name 's' is the Laplace variable"),
    # gain errors named no key ("analysis: symbol: ...")
    ("Ki = 'K_I'\n[analysis]\ngain = 'K_X'\n",
     r"analysis\.gain: expected the name of a symbolic parameter of the file \(K_I\), got 'K_X'"),
    ("Ki = 'K_I'\n[analysis]\ngain = 3\n", r"analysis\.gain: .* got 3"),
    ("Ki = 2\n[analysis]\ngain = 'K_I'\n", r"analysis\.gain: .*none: every value is a number"),
])
def test_file_errors_name_the_key(tail, pattern, tmp_path, capsys):
    f = tmp_path / "f.toml"
    f.write_text(BASE + tail)
    assert main(["analyse-force", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(pattern, err), err


def test_p_control_needs_a_positive_gain(tmp_path, capsys):
    """K_P = 0 gave the empty pole list [] and the verdict 'asymptotically stable'."""
    f = tmp_path / "f.toml"
    f.write_text(BASE.replace("'PI'", "'P'").replace("Kp = 1", "Kp = 0"))
    assert main(["analyse-force", str(f)]) == 2
    assert "controller.Kp: expected a positive gain" in capsys.readouterr().err


def test_symbolic_file_says_the_step_response_was_not_simulated():
    _, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 10.0}, "PI",
                           {"Kp": 1.0, "Ki": "K_I"}, t_final=2.0)
    assert "step response check: not simulated: the parameters K_I are symbols" in rep.to_text()


def test_fvt_of_a_stable_pi_is_zero_and_the_step_response_agrees():
    """PI removes the steady-state error (corrections §15); W_e(0) computed independently
    from P(0) = 1: F_e,∞ = F_d/(1 + C(0)P(0)) → 0 as C(0) → ∞."""
    loop, rep = analyse_force("mass_spring", {"m": 1.0, "k_e": 100.0, "d": 10.0}, "PI",
                              {"Kp": 4.0, "Ki": 20.0}, F_d=10.0, t_final=8.0)
    text = rep.to_text()
    assert "F_e,∞ = W_e(0)·F_d = 0 for F_d = 10" in text
    y = float(re.search(r"F_e\(8 s\) = ([0-9.e+-]+)", text).group(1))
    assert abs(y) < 1e-3


def test_two_mass_file_plant_and_range_against_a_hand_derivation():
    """examples/force_p_symbolic.toml: P(s) = k_e(ds + k)/[(m1s² + ds + k)(m2s² + ds + k + k_e)
    − (ds + k)²], expanded by hand for m1 = 1, m2 = 0.5, k = 200, k_e = 100, d = 2; the
    Routh range of K_I against the poles on either side of its end."""
    import sympy as sp

    from roboctrl.analysis.force import s

    loop, rep = analyse_force("two_mass", {"m1": 1.0, "m2": 0.5, "k": 200.0, "k_e": 100.0,
                                           "d": 2.0}, "PI", {"Kp": 0.5, "Ki": "K_I"}, gain="K_I")
    hand = (400 * s + 40000) / (s**4 + 6 * s**3 + 800 * s**2 + 400 * s + 40000)
    assert sp.simplify(loop.P - hand) == 0
    end = float(loop.stable_range("K_I").sup)
    assert 0.15 < end < 0.25
    for ki, stable in ((0.5 * end, True), (0.99 * end, True), (1.01 * end, False)):
        assert bool(np.all(loop.poles(K_I=ki).real < 0)) == stable
    assert "W_e(0)·F_d = 0·F_d" in rep.to_text()  # PI: no steady-state error where stable
