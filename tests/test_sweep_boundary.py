"""`roboctrl sweep` heat-map boundary λ_min(K_P) = α: the right λ_min, on the right axes."""

import numpy as np
import pytest

from roboctrl.scenario import ScenarioError
from roboctrl.scenario.sweep import load_sweep
from roboctrl.study.outputs import _lam_min

BASE = """
[robot]
model = "2r"
[law]
type = "PDGravityCompensation"
Kp = [[50.0, 20.0], [20.0, 50.0]]
Kd = 8.0
q_d = [0.7853982, 0.0]
[simulation]
t_final = 1.0
q0 = [0.0, 0.0]
dt = 0.01
[sweep]
boundary = "alpha"
[sweep.gains]
"""


def test_lambda_min_keeps_the_template_off_diagonal():
    """It was min(X, Y): right only for a diagonal template."""
    rng = np.random.default_rng(4)
    X, Y = rng.uniform(1.0, 90.0, (2, 50))
    K = np.array([[50.0, 20.0], [20.0, 50.0]])
    closed = (X + Y) / 2 - np.sqrt(((X - Y) / 2) ** 2 + 20.0**2)  # 2×2 eigenvalue formula
    np.testing.assert_allclose(_lam_min(K, 0, 1, X, Y), closed, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_lam_min(K, 1, 0, Y, X), closed, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_lam_min(np.diag([7.0, 9.0]), 0, 1, X, Y), np.minimum(X, Y))
    K3 = np.diag([3.0, 60.0, 60.0])  # entries 2 and 3 swept; entry 1 keeps the minimum
    assert np.allclose(_lam_min(K3, 1, 2, X, Y), np.minimum(3.0, np.minimum(X, Y)))


@pytest.mark.parametrize("gains", ["Kd1 = [2.0, 9.0]\nKd2 = [2.0, 9.0]\n",
                                   "Kp1 = [30.0, 60.0]\n", "Kp = [30.0, 60.0]\nKd = [1.0, 2.0]\n"])
def test_alpha_boundary_needs_two_diagonal_kp_entries(gains, tmp_path):
    """A grid over Kd1, Kd2 had the line min(Kd1, Kd2) = α drawn as 'λ_min(K_P) = α'."""
    f = tmp_path / "s.toml"
    f.write_text(BASE + gains)
    with pytest.raises(ScenarioError, match=r"sweep\.boundary: \"alpha\" draws λ_min\(K_P\) = "
                                            r"α .* diagonal entries of Kp"):
        load_sweep(f)


def test_alpha_boundary_with_kp_entries_loads_and_runs(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(BASE + "Kp1 = [30.0, 60.0]\nKp2 = [30.0, 60.0]\n")
    sc, kw, plot = load_sweep(f)
    assert plot["boundary"] == "alpha" and set(kw["gains"]) == {"Kp1", "Kp2"}
    from roboctrl.scenario.sweep import run_sweep_file

    assert run_sweep_file(f, out=tmp_path / "out", progress=False) == 0
    assert (tmp_path / "out" / "heatmap.png").stat().st_size > 1000
