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
    assert "(0, 50)" in rep.to_text()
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
    assert "never satisfied" in text and "stable range of K_P: EmptySet" in text
    for kp in (0.5, 3.0, 50.0):  # undamped: the poles sit on the imaginary axis
        assert np.abs(loop.poles(K_P=kp).real).max() < 1e-9
