"""The compiled solve of the n-joint forward dynamics (:func:`roboctrl.kernel.cholesky_solve`,
an in-place :math:`LDL^T`) against numpy's solve: it reads the lower triangle only, works at
an offset of the scratch, and turns a singular matrix into non-finite values."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from roboctrl.kernel import cholesky_solve  # noqa: E402


@pytest.mark.parametrize("n", range(1, 9))
def test_solves_positive_definite_systems_from_the_lower_triangle(n, rng):
    solve = cholesky_solve()
    for _ in range(50):
        B = rng.normal(size=(n, n))
        A = B @ B.T + 0.05 * np.eye(n)
        b = rng.normal(size=n)
        expected = np.linalg.solve(A, b)
        # three leading floats of other data, the upper triangle garbage: neither is read
        w = np.concatenate([[7.0, 8.0, 9.0], (np.tril(A) + np.triu(rng.normal(size=(n, n)) * 1e3,
                                                                    1)).ravel(), [5.0]])
        x = b.copy()
        solve(w, 3, n, x)
        bound = 1e-14 * np.linalg.cond(A) * np.abs(expected).max()
        np.testing.assert_allclose(x, expected, rtol=0, atol=bound)
        np.testing.assert_array_equal(w[:3], [7.0, 8.0, 9.0])
        assert w[-1] == 5.0


def test_a_mass_matrix_solve_matches_numpy_to_rounding(rng):
    from roboctrl.models import Planar2R

    robot = Planar2R()
    q = rng.uniform(-3, 3, 2)
    M = robot.inertia(q)
    tau = rng.normal(size=2)
    x = tau.copy()
    cholesky_solve()(M.ravel().copy(), 0, 2, x)
    np.testing.assert_allclose(x, np.linalg.solve(M, tau), rtol=1e-14, atol=1e-14)


def test_a_singular_matrix_gives_non_finite_values():
    x = np.ones(3)
    A = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 2.0]])  # singular 2×2 block
    cholesky_solve()(A.ravel().copy(), 0, 3, x)
    assert not np.isfinite(x).all()
