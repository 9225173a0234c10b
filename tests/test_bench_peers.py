"""The benchmarks' own formulas (benchmarks/_best_peers.py), each against an independent route.

The benchmark scripts are not tests; these check what their rows rest on: the closed-form
2R of the numpy peer against roboctrl's model, the exact W2 solution against an
integration of the closed loop, and the numpy batch against roboctrl's numpy path.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
bp = pytest.importorskip("_best_peers")


def test_closed_form_2r_matches_the_model():
    from roboctrl.models import Planar2R
    from roboctrl.models.robots import planar_2r

    A, B, D, G1, G2 = bp.planar_2r_terms(planar_2r())
    robot = Planar2R()
    for q in np.random.default_rng(1).uniform(-3, 3, (5, 2)):
        c = math.cos(q[1])
        M = np.array([[A + 2 * B * c, D + B * c], [D + B * c, D]])
        assert np.allclose(M, robot.inertia(q), atol=1e-14, rtol=0)
        g = np.array([G1 * math.cos(q[0]) + G2 * math.cos(q[0] + q[1]),
                      G2 * math.cos(q[0] + q[1])])
        assert np.allclose(g, robot.gravity(q), atol=1e-13, rtol=0)


def test_exact_solution_of_w2_against_an_integration():
    # q*(T) from e(t) = -0.5 t e^{-10t} against roboctrl's numpy RK4 of the whole closed
    # loop at a fine step (its error ~ h⁴)
    from _workloads import w2_2r

    from roboctrl.simulation import simulate

    robot, law, q0 = w2_2r()
    T = 0.3
    res = simulate(robot, law, T, q0, dt=1e-4, backend="numpy")
    assert bp.exact_error(res.q[-1], q0, T) < 1e-12
    # and it is not blind: a wrong final state is seen
    assert bp.exact_error(res.q[-1] + 1e-6, q0, T) > 1e-6


def test_numpy_batch_matches_roboctrl():
    from _workloads import w3_2r

    from roboctrl.models.robots import planar_2r
    from roboctrl.simulation import simulate

    T, B = 0.05, 3
    robot, law, q0 = w3_2r(B)
    ref = simulate(robot, law, T, q0, backend="numpy")
    row = bp.numpy_batch(planar_2r(), q0, T, B, 1)
    assert row["max_final_err"] == pytest.approx(bp.track_error(ref.q[-1], q0, T), rel=1e-9)
