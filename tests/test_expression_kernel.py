"""The compiled form of formula references and the bounds on their symbolic work.

The kernel (generated ``math`` code) is checked against the numpy method (generated NumPy
code of the same SymPy derivatives) and, independently, against finite differences of
each formula written by hand in NumPy; a warm cache builds a reference without SymPy; a
formula whose derivatives would be huge, or with a constant beyond the float range, is a
one-line error, fast. Closed loops on formula and spline references (the other reference
that gained a kernel, ``tests/test_trajectory_spline.py``) against the numpy path.
"""

from __future__ import annotations

import os
import pickle
import re
import subprocess
import sys
import time

import numpy as np
import pytest

import roboctrl
from roboctrl.cli.main import main
from roboctrl.control import PID, FeedbackLinearization
from roboctrl.errors import NoKernel, ParameterError
from roboctrl.models import Planar2R
from roboctrl.simulation import compiled
from roboctrl.trajectory import ExpressionReference, Waypoints
from roboctrl.trajectory.expression import MAX_OPERATIONS

# formula → the same function written in NumPy (the independent route)
FORMULAS = {
    "0.5*sin(t) + 0.2*sin(3*t)": lambda t: 0.5 * np.sin(t) + 0.2 * np.sin(3 * t),
    "0.4*cos(2*t) - 0.4": lambda t: 0.4 * np.cos(2 * t) - 0.4,
    "exp(-t)*cos(3*t) + t**3": lambda t: np.exp(-t) * np.cos(3 * t) + t**3,
    "tan(0.3*t) + atan(t) - tanh(2*t)": lambda t: np.tan(0.3 * t) + np.arctan(t) - np.tanh(2 * t),
    "sqrt(t + 2)*log(t + 3)": lambda t: np.sqrt(t + 2) * np.log(t + 3),
    "sinh(0.5*t)/cosh(0.2*t) + pi*e**(t/2)":
        lambda t: np.sinh(0.5 * t) / np.cosh(0.2 * t) + np.pi * np.e ** (t / 2),
    "abs(t - 0.3)*t + (t + 1)**2.5": lambda t: np.abs(t - 0.3) * t + (t + 1) ** 2.5,
    "0.30000000000000004*t": lambda t: 0.30000000000000004 * t,
}
TEXTS = list(FORMULAS)


def _times(rng, k=40):
    t = rng.uniform(0.05, 1.5, k)
    return t[np.abs(t - 0.3) > 0.02]  # away from the kink of abs(t − 0.3)


def _fd(f, t, h):
    """Derivatives of orders 1, 2 and 3 of f at t by central differences of fourth order."""
    fm3, fm2, fm1, f0, fp1, fp2, fp3 = (f(t + j * h) for j in range(-3, 4))
    return ((-fp2 + 8 * fp1 - 8 * fm1 + fm2) / (12 * h),
            (-fp2 + 16 * fp1 - 30 * f0 + 16 * fm1 - fm2) / (12 * h * h),
            (-fp3 + 8 * fp2 - 13 * fp1 + 13 * fm1 - 8 * fm2 + fm3) / (8 * h**3))


def _kernel_rows(rk, t):
    out, rows = np.full(4 * rk.n, np.nan), []
    P = rk.params.rows(())[0]
    for s in t:
        rk.fn(float(s), P, out)
        rows.append(out.reshape(4, rk.n).copy())
    return np.stack(rows, 1)  # (4, T, n)


def test_kernel_equals_the_numpy_method_and_finite_differences_of_each_formula(rng):
    ref = ExpressionReference(TEXTS)
    rk = ref.kernel()
    assert rk.n == len(TEXTS) and rk.order == 3 and rk.params.size == 0
    t = _times(rng)
    got = _kernel_rows(rk, t)
    want = ref.derivatives(t, 3)
    for k in range(4):
        np.testing.assert_allclose(got[k], want[k], rtol=1e-13, atol=1e-13, err_msg=f"order {k}")
    for i, f in enumerate(FORMULAS.values()):
        np.testing.assert_allclose(got[0][:, i], f(t), rtol=1e-14, atol=1e-14)
        for k, fd in enumerate(_fd(f, t, 5e-3), start=1):
            scale = max(1.0, np.abs(got[k][:, i]).max())
            np.testing.assert_allclose(got[k][:, i], fd, atol=2e-5 * scale,
                                       err_msg=f"{TEXTS[i]}: order {k}")


_FORMULA = ["0.5*sin(t) + 0.2*sin(3*t)", "0.4*cos(2*t) - 0.4 + abs(t - 0.1)"]
_SPLINE = ([0.0, 0.1, 0.25, 0.4], [[0.3, -0.4], [0.6, 0.0], [0.5, 0.2], [0.2, 0.1]])
_ROBOT = Planar2R(fv=(0.3, 0.2))
CLOSED_LOOPS = {  # the references that gained a kernel, under a law without and with a model
    "formula-PID": lambda: PID(80.0, 30.0, [15.0, 12.0], ExpressionReference(_FORMULA)),
    "spline-PID": lambda: PID(80.0, 30.0, [15.0, 12.0], Waypoints(*_SPLINE)),
    "spline-FL": lambda: FeedbackLinearization(_ROBOT, 100.0, 20.0, Waypoints(*_SPLINE)),
}


@pytest.mark.parametrize("name", list(CLOSED_LOOPS))
def test_formula_and_spline_references_run_compiled_and_match_the_numpy_path(name):
    law = CLOSED_LOOPS[name]()
    p = compiled.plan(_ROBOT, law)
    assert p.ok, p.reason
    fast = roboctrl.simulate(_ROBOT, law, 0.4, [0.1, -0.2], backend="compiled")
    slow = roboctrl.simulate(_ROBOT, law, 0.4, [0.1, -0.2], backend="numpy")
    assert fast.backend == "compiled" and slow.backend == "numpy"
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)
    np.testing.assert_allclose(fast.tau, slow.tau, atol=1e-8)


def test_kernel_key_names_the_generated_source_and_differs_between_formulas():
    from roboctrl._cache import source_hash

    a, b = ExpressionReference(["sin(t)", "t"]), ExpressionReference(["sin(t)", "t"])
    c = ExpressionReference(["sin(t)", "2*t"])
    assert a.kernel().key == b.kernel().key != c.kernel().key
    assert source_hash(a._module) in a.kernel().key and a._module.__name__ in a.kernel().key
    assert a.kernel().fn is b.kernel().fn  # jitted once per process


def test_a_complex_valued_formula_has_no_kernel():
    ref = ExpressionReference(["sin(t)", "(-1)**t"])  # real at integer t only
    with pytest.raises(NoKernel, match=r"expressions\[1\] takes complex values"):
        ref.kernel()
    np.testing.assert_allclose(ref.derivatives(np.array([0.0, 2.0]), 0)[0][:, 1], [1.0, 1.0])


def test_pickled_reference_is_rebuilt_from_its_formulas():
    ref = ExpressionReference(["exp(-t)*sin(2*t)"], space="task")
    back = pickle.loads(pickle.dumps(ref))
    t = np.linspace(0.0, 1.0, 5)
    assert back.space == "task" and back.expressions == ref.expressions
    for a, b in zip(back.derivatives(t, 4), ref.derivatives(t, 4)):
        np.testing.assert_array_equal(a, b)


_WARM = """
import sys, numpy as np
from roboctrl.trajectory import ExpressionReference, Waypoints
r = ExpressionReference(["0.5*sin(t) + 0.2*sin(3*t)", "0.4*cos(2*t) - 0.4"])
d = r.derivatives(np.linspace(0.0, 3.0, 7), 3)
print(r.kernel().key)
print(float(d[3][2, 1]))
print("sympy" in sys.modules)
"""


@pytest.mark.slow  # fresh processes
def test_a_warm_cache_builds_the_reference_and_its_kernel_without_sympy(tmp_path):
    env = dict(os.environ, ROBOCTRL_CACHE=str(tmp_path / "cache"),
               NUMBA_CACHE_DIR=str(tmp_path / "numba"))

    def run():
        out = subprocess.run([sys.executable, "-c", _WARM], env=env, capture_output=True,
                             text=True, check=True)
        return out.stdout.split()

    cold, warm = run(), run()
    assert cold[2] == "True" and warm[2] == "False"  # no parsing, no differentiation warm
    assert cold[:2] == warm[:2]  # the same kernel key (the loop's disk cache) and values


# ----------------------------------------------------------------- bounded work --
NESTED = "sin(" * 40 + "t" + ")" * 40  # 205 characters; its third derivative: 760,000 nodes


@pytest.mark.parametrize("depth", [20, 40])
def test_deeply_nested_formula_is_refused_fast_with_one_line(depth, tmp_path, monkeypatch):
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path))
    text = "sin(" * depth + "t" + ")" * depth
    import sympy  # noqa: F401 (its import is not the work bounded here)

    t0 = time.perf_counter()
    with pytest.raises(ParameterError) as info:
        ExpressionReference(["t", text])
    assert time.perf_counter() - t0 < 2.0
    msg = str(info.value)
    assert "\n" not in msg and len(msg) <= 300, msg
    assert msg.startswith("expressions[1]: 'sin(sin(") and f"{MAX_OPERATIONS:,}" in msg, msg
    assert re.search(r"its derivative of order [23] (has|would have)", msg), msg


def test_a_large_but_reasonable_formula_is_accepted():
    text = " + ".join(f"0.{k}*sin({k}*t + 0.{k})*exp(-0.0{k}*t)" for k in range(1, 10))
    t = np.linspace(0.0, 2.0, 9)
    ref = ExpressionReference([text])
    f = lambda t: sum(0.1 * k * np.sin(k * t + 0.1 * k) * np.exp(-0.01 * k * t)  # noqa: E731
                      for k in range(1, 10))
    np.testing.assert_allclose(ref.evaluate(t)[0][:, 0], f(t), rtol=1e-13)


@pytest.mark.parametrize("text, pattern", [
    ("pi**1000", r"the constant pi\*\*1000 is too large \(about 10\^497\)"),
    ("pi**1000*t", r"the constant pi\*\*1000 is too large"),
    ("exp(800)*t", r"the constant exp\(800\) is not a finite float \(about 10\^347\)"),
    ("t*exp(700)*exp(700)", r"the constant exp\(1400\) is not a finite float"),
    ("exp(exp(exp(10)))", r"the constant exp\(exp\(10\)\) is not a finite float"),
    ("cosh(1e308)", r"is not a finite float"),
])
def test_constants_beyond_float_range_are_refused_innermost_first(text, pattern):
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=r"expressions\[0\]: expression .*" + pattern):
        ExpressionReference([text])
    assert time.perf_counter() - t0 < 2.0


def test_a_huge_coefficient_of_a_derivative_is_refused():
    with pytest.raises(ParameterError, match=r"its derivative of order 3 is the constant .* "
                                             r"not a finite float"):
        ExpressionReference(["exp(1e103*t)"])


@pytest.mark.parametrize("formula", [NESTED, "pi**1000"])
def test_cli_hostile_formula_is_one_line_exit_2(formula, tmp_path, capsys):
    f = tmp_path / "e.toml"
    f.write_text(f'[robot]\nmodel = "2r"\n[law]\ntype = "PID"\nKp = 80.0\nKd = 30.0\n'
                 f'Ki = 10.0\n[reference]\ntype = "expression"\n'
                 f'expressions = ["{formula}", "t"]\n[simulation]\nt_final = 0.1\n'
                 f'q0 = [0.0, 0.0]\n')
    t0 = time.perf_counter()
    assert main(["simulate", str(f)]) == 2
    assert time.perf_counter() - t0 < 5.0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and len(err) <= 330, err
    assert err.startswith("roboctrl simulate: error: reference.expressions[0]: "), err
