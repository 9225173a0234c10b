"""roboctrl.models.base.condition_number: numpy.linalg.cond's 2-norm condition number, in
closed form for 1×1 and 2×2 matrices (the constrained simulations' per-stage checks)."""

from __future__ import annotations

import numpy as np
import pytest

from roboctrl.models.base import condition_number


@pytest.mark.parametrize("k", [1, 2, 3])
def test_equals_numpy_for_single_matrices_and_batches(k, rng):
    A = rng.normal(size=(300, k, k)) * rng.uniform(0.01, 100.0, (300, 1, 1))
    if k > 1:  # ill conditioned: condition numbers near 1e6 … 1e8
        A[:50, -1] = A[:50, 0] + 1e-7 * rng.normal(size=(50, k)) * np.abs(A[:50, 0])
    expected = np.linalg.cond(A)
    tol = 1e-14 * expected**2  # relative: a few ulps times the condition number (the SVD too)
    assert np.all(np.abs(condition_number(A) - expected) <= tol)
    batch = condition_number(A.reshape(30, 10, k, k))
    assert batch.shape == (30, 10) and np.all(np.abs(batch.ravel() - expected) <= tol)
    one = np.array([condition_number(a) for a in A])
    assert np.all(np.abs(one - expected) <= tol)
    assert np.shape(condition_number(A[0])) == ()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_singular_is_infinite_and_non_finite_is_nan(k):
    zero = np.zeros((k, k))
    assert condition_number(zero) == np.inf
    assert np.all(condition_number(np.stack([zero, np.eye(k)])) == [np.inf, 1.0])
    for bad in (np.nan, np.inf):
        m = np.eye(k)
        m[0, 0] = bad
        assert np.isnan(condition_number(m))
        got = condition_number(np.stack([m, 2.0 * np.eye(k)]))
        assert np.isnan(got[0]) and got[1] == pytest.approx(1.0)
    if k == 2:  # rows proportional: exactly singular
        assert condition_number(np.array([[1.0, 2.0], [2.0, 4.0]])) == np.inf


@pytest.mark.parametrize("scale", [1e-300, 1e-170, 1e-100, 1.0, 1e80, 1e160, 1e300])
def test_any_scale_and_orthogonal_matrices(scale):
    M = np.array([[2.0, 1.0], [1.0, 3.0]]) * scale
    assert condition_number(M) == pytest.approx(np.linalg.cond(M), rel=1e-14)
    for th in np.linspace(0.1, 3.0, 7):
        R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]) * scale
        assert abs(condition_number(R) - 1.0) <= 1e-14
