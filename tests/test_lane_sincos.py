"""The lane loop's sine and cosine (:func:`roboctrl.simulation.lanes.lane_sincos`) on a dense
grid, compiled as the loop runs it (inlined, with floating-point contraction, in a loop LLVM
vectorises), against libm (``math.sin``, ``math.cos`` — NumPy's float64 sin/cos agree with
them here, checked) to 4 ulp; an independent route: the identities sin² + cos² = 1 and
sin(x + π/2) = cos x to rounding, and NaN / infinity in, NaN out."""

import math

import numpy as np
import pytest

from roboctrl.simulation import lanes

ULP = 4


@pytest.fixture(scope="module")
def vector_sincos():
    """``(sin, cos)`` of an array by the inlined lane sine/cosine in a contracted loop."""
    from numba import njit

    sincos = lanes._compiled()["sincos"]

    def run(x, s, c):
        for i in range(x.shape[0]):
            s[i], c[i] = sincos(x[i])

    loop = njit(run, fastmath=set(lanes.CONTRACT), error_model="numpy")

    def call(x):
        s, c = np.empty_like(x), np.empty_like(x)
        loop(x, s, c)
        return s, c

    return call


def ulps(a, ref):
    return np.abs(a - ref) / np.spacing(np.maximum(np.abs(ref), 1e-300))


def test_dense_grid_within_4_ulp_of_libm(vector_sincos, rng):
    big = lanes.LANE_ANGLE_MAX * (1 - 1e-9)
    k = np.arange(-10**6, 10**6, 3.0) * (np.pi / 2)  # the zeros, where the reduction matters
    x = np.concatenate([
        np.linspace(-8.0, 8.0, 1_600_001), np.linspace(-big, big, 1_000_001),
        rng.uniform(-big, big, 400_000), k, np.nextafter(k, np.inf), np.nextafter(k, -np.inf),
        [0.0, -0.0, 5e-324, 1e-300, 1e-9, np.pi / 4, -np.pi / 4]])
    x = x[np.abs(x) < lanes.LANE_ANGLE_MAX]
    s, c = vector_sincos(x)
    sub = x[:: 97]
    np.testing.assert_array_equal(np.sin(sub), [math.sin(v) for v in sub])
    np.testing.assert_array_equal(np.cos(sub), [math.cos(v) for v in sub])
    assert ulps(s, np.sin(x)).max() <= ULP
    assert ulps(c, np.cos(x)).max() <= ULP
    # most arguments are within one ulp: the polynomials are not merely inside the bound
    assert np.mean(ulps(s, np.sin(x)) <= 1) > 0.999


def test_identities_and_non_finite(vector_sincos, rng):
    x = rng.uniform(-1e3, 1e3, 100_000)
    s, c = vector_sincos(x)
    np.testing.assert_allclose(s * s + c * c, 1.0, rtol=0, atol=4e-16)
    sh, ch = vector_sincos(x + np.pi / 2)
    np.testing.assert_allclose(sh, c, rtol=0, atol=1e-12)  # x + π/2 is itself rounded
    np.testing.assert_allclose(ch, -s, rtol=0, atol=1e-12)
    s, c = vector_sincos(np.array([np.nan, np.inf, -np.inf]))
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


def test_python_form_is_the_compiled_one_to_an_ulp(vector_sincos, rng):
    x = rng.uniform(-100.0, 100.0, 3000)
    s, c = vector_sincos(x)
    sp, cp = np.array([lanes._lane_sincos(v) for v in x]).T
    assert ulps(s, sp).max() <= 1 and ulps(c, cp).max() <= 1
