"""The compiled form of spline waypoints (more than two points).

The kernel is checked against the numpy method (SciPy's B-spline) and, independently,
against the conditions that define the spline: its pieces are quintics that pass through
the waypoints, join with continuous derivatives up to the fourth and start and end at rest
(6(K − 1) conditions for the 6(K − 1) coefficients: the spline is unique), and its
derivatives are those of its position (finite differences). Its closed loops against
the numpy path: ``tests/test_expression_kernel.py``.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from numpy.polynomial import Polynomial

from roboctrl.trajectory import Waypoints

SPLINES = {
    "three": Waypoints([0.0, 0.2, 0.4], [[0.3, -0.4], [0.6, 0.0], [0.5, 0.2]]),
    "four": Waypoints([0.0, 0.5, 1.2, 2.0], [[0.0, 0.0], [0.5, -0.3], [0.2, 0.4], [1.0, 1.0]]),
    "uneven": Waypoints([-0.3, -0.25, 0.1, 0.9, 1.0, 2.5, 2.6],
                        [[0.1, 0.0], [0.2, -0.1], [0.8, 0.4], [-0.5, 0.3], [-0.4, 0.2],
                         [0.6, 0.9], [0.6, 1.0]]),
}


def _run_kernel(rk, t):
    P, out, rows = rk.params.rows(())[0], np.full(4 * rk.n, np.nan), []
    for s in t:
        rk.fn(float(s), P, out)
        rows.append(out.reshape(4, rk.n).copy())
    return np.stack(rows, 1)  # (4, T, n)


def _times(ref):
    a, b = float(ref.times[0]), float(ref.times[-1])
    return np.concatenate([np.linspace(a - 0.5, b + 0.5, 601), ref.times,
                           np.nextafter(ref.times, np.inf), np.nextafter(ref.times, -np.inf)])


@pytest.mark.parametrize("name", list(SPLINES))
def test_spline_kernel_equals_the_numpy_method(name):
    ref = SPLINES[name]
    rk = ref.kernel()
    K = ref.times.shape[0]
    assert rk.n == 2 and rk.order == 3 and rk.params.size == K + (K - 1) * 6 * 2
    t = _times(ref)
    got = _run_kernel(rk, t)
    want = ref.derivatives(t, 3)
    for k in range(4):
        scale = max(1.0, np.abs(want[k]).max())
        np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-12 * scale,
                                   err_msg=f"order {k}")


@pytest.mark.parametrize("name", list(SPLINES))
def test_spline_kernel_pieces_are_the_unique_c4_quintic_spline_at_rest(name):
    ref = SPLINES[name]
    rk = ref.kernel()
    K, n, T = ref.times.shape[0], ref.n, ref.times
    coef = rk.params.arrays[rk.params.names.index("coef")]
    assert coef.shape == (K - 1, 6, n)
    mids = 0.5 * (T[:-1] + T[1:])
    pieces = [[Polynomial(coef[s, :, i]) for i in range(n)] for s in range(K - 1)]

    def at(s, i, t, k):  # k-th derivative of piece s at time t (about its midpoint)
        return pieces[s][i].deriv(k)(t - mids[s]) if k else pieces[s][i](t - mids[s])

    scale = np.abs(ref.points).max()
    for i in range(n):
        for s in range(K - 1):  # through the waypoints
            assert at(s, i, T[s], 0) == pytest.approx(ref.points[s, i], abs=1e-12 * scale)
            assert at(s, i, T[s + 1], 0) == pytest.approx(ref.points[s + 1, i], abs=1e-12 * scale)
        for s in range(K - 2):  # C⁴ at the interior waypoints
            for k in range(1, 5):
                h = (T[s + 2] - T[s]) / 2
                a, b = at(s, i, T[s + 1], k), at(s + 1, i, T[s + 1], k)
                assert a == pytest.approx(b, abs=1e-9 * scale / h**k), (s, k)
        for k in (1, 2):  # at rest at both ends
            assert abs(at(0, i, T[0], k)) < 1e-9 * scale / (T[1] - T[0]) ** k
            assert abs(at(K - 2, i, T[-1], k)) < 1e-9 * scale / (T[-1] - T[-2]) ** k


def test_spline_kernel_derivatives_are_those_of_its_position():
    ref = SPLINES["uneven"]
    rk = ref.kernel()
    t = np.linspace(-0.29, 2.59, 97)
    t = t[np.min(np.abs(t[:, None] - ref.times[None]), 1) > 2e-3]  # (the jerk is C¹ only)
    h = 1e-4
    d, up, down = (_run_kernel(rk, t + e) for e in (0.0, h, -h))
    for k in range(3):
        fd = (up[k] - down[k]) / (2 * h)
        np.testing.assert_allclose(d[k + 1], fd, atol=1e-5 * max(1.0, np.abs(d[k + 1]).max()))


def test_waypoints_of_different_counts_have_different_keys_and_one_count_one_kernel():
    a = SPLINES["three"].kernel()
    b = Waypoints([0.0, 1.0, 3.0], [[0.0, 0.0], [1.0, 1.0], [0.0, 1.0]]).kernel()
    c = SPLINES["four"].kernel()
    assert a.key == b.key != c.key and a.fn is b.fn
    assert "_spline_factory" in a.key and a.key.endswith("(2,3)")


def test_joint_references_load_scipy_interpolate_only_for_a_spline():
    code = ("import sys\nimport roboctrl.trajectory.joint as j\n"
            "j.Waypoints([0.0, 1.0], [[0.0], [1.0]]).kernel\n"
            "print('scipy.interpolate' in sys.modules)\n"
            "j.Waypoints([0.0, 1.0, 2.0], [[0.0], [1.0], [0.5]])\n"
            "print('scipy.interpolate' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True"]


def test_taylor_coefficients_are_scaled_derivatives_at_the_midpoints():
    ref = SPLINES["four"]
    rk = ref.kernel()
    coef = rk.params.arrays[rk.params.names.index("coef")]
    mids = 0.5 * (ref.times[:-1] + ref.times[1:])
    for j in range(4):
        np.testing.assert_allclose(coef[:, j] * math.factorial(j),
                                   ref.derivatives(mids, 3)[j], rtol=1e-12, atol=1e-12)
