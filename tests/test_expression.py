"""Expression references: the restricted parser against NumPy, its refusals, scenario use."""

import re
import time
import tomllib

import numpy as np
import pytest

from roboctrl.cli.main import main
from roboctrl.errors import ParameterError
from roboctrl.scenario import ScenarioError, build_scenario
from roboctrl.trajectory import Circle, ExpressionReference, parse_expression
from roboctrl.trajectory.expression import FUNCTIONS

T = np.linspace(0.05, 0.9, 7)
NUMPY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
         "sqrt": np.sqrt, "tanh": np.tanh, "sinh": np.sinh, "cosh": np.cosh, "atan": np.arctan,
         "abs": np.abs}


def _fd(f, t, h=1e-5):
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("name", FUNCTIONS)
def test_each_function_is_the_numpy_function_and_its_derivatives(name):
    """A function mapped to the wrong SymPy function (tan → tanh, …) or a wrong derivative
    would fail: values against NumPy, derivatives against finite differences of NumPy."""
    c = -0.4 if name == "abs" else 0.3  # abs: across its kink (t ≈ 0.36)
    f = lambda t: NUMPY[name](1.1 * t + c)
    d = ExpressionReference([f"{name}(1.1*t + {c})"]).derivatives(T, 2)
    np.testing.assert_allclose(d[0][:, 0], f(T), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d[1][:, 0], _fd(f, T), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d[2][:, 0], _fd(lambda t: _fd(f, t), T, 1e-3), rtol=1e-4,
                               atol=1e-4)


def test_operators_and_constants_match_python_arithmetic():
    text = "2*t - 3/(t + 2) + (t + 1)**2.5 - -t + pi*e**(t/2) - +t/4"
    py = lambda t: 2 * t - 3 / (t + 2) + (t + 1) ** 2.5 + t + np.pi * np.e ** (t / 2) - t / 4
    q = ExpressionReference([text]).evaluate(T)[0][:, 0]
    np.testing.assert_allclose(q, py(T), rtol=1e-13)


@pytest.mark.parametrize("text, pattern", [
    ("1e400", "not a finite number"),
    ("1/0", "not a finite number"),
    ("0**-1", "not a finite number"),
    ("10**400", r"the constant 10\*\*400 is too large"),
    ("9**9**9", r"too large \(about 10\^3.7e\+08\)"),   # SymPy would compute it for minutes
    ("t*1e308*10", "is not a finite float"),
    ("sqrt(-1)*t", "the constant I is not a real number"),
    ("(-8)**(1/3)", "is not a real number"),
    ("log(-2) + t", "is not a real number"),
])
def test_constants_that_are_not_finite_reals_are_refused_quickly(text, pattern):
    t0 = time.perf_counter()
    with pytest.raises(ParameterError, match=re.escape(f"expression {text!r}: ") + ".*" + pattern):
        parse_expression(text)
    assert time.perf_counter() - t0 < 2.0


def test_tiny_constants_are_zero_not_huge_rationals():
    t0 = time.perf_counter()
    assert float(parse_expression("(1/3)**(9**9)")) == 0.0
    assert time.perf_counter() - t0 < 2.0


@pytest.mark.parametrize("text, t, what", [
    ("1/t", 0.0, "value"), ("sqrt(t - 2)", 1.0, "value"), ("(-1)**t", 0.5, "value"),
    ("sqrt(t)", 0.0, "derivative of order 1"),
])
def test_non_finite_values_are_refused_not_returned(text, t, what):
    ref = ExpressionReference(["sin(t)", text])
    with pytest.raises(ParameterError, match=rf"expressions\[1\]: .* non-finite or non-real "
                                             rf"{what} at t = {t:g}"):
        ref.evaluate(np.array([2.0, t]))


def test_abs_is_differentiated_almost_everywhere():
    """abs(t − 0.5) used to fail with NameError: DiracDelta in its second derivative."""
    q, dq, ddq = ExpressionReference(["abs(t - 0.5)"]).evaluate(np.array([0.2, 0.8]))
    np.testing.assert_allclose(q[:, 0], [0.3, 0.3])
    np.testing.assert_allclose(dq[:, 0], [-1.0, 1.0])
    np.testing.assert_allclose(ddq[:, 0], [0.0, 0.0])


EXPR_CIRCLE = """
[robot]
model = "2r"
[law]
type = "CartesianFeedbackLinearization"
Kp = 100.0
Kd = 20.0
[reference]
type = "expression"
expressions = ["1.0 + 0.3*cos(2*t)", "0.5 + 0.3*sin(2*t)"]
space = "task"
[simulation]
t_final = 0.2
q0 = [0.3, 1.2]
"""


def test_a_task_space_expression_drives_a_cartesian_law_from_a_scenario():
    """A Cartesian law refused every expression reference (no way to say space = "task")."""
    sc = build_scenario(tomllib.loads(EXPR_CIRCLE))
    assert sc.reference.space == "task"
    circle = Circle([1.0, 0.5], 0.3, omega=2.0)
    for a, b in zip(sc.reference.derivatives(T, 3), circle.derivatives(T, 3)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    res = sc.run()
    ref = build_scenario(tomllib.loads(EXPR_CIRCLE.replace(
        'type = "expression"\nexpressions = ["1.0 + 0.3*cos(2*t)", "0.5 + 0.3*sin(2*t)"]\n'
        'space = "task"', 'type = "circle"\ncenter = [1.0, 0.5]\nradius = 0.3\nomega = 2.0')))
    np.testing.assert_allclose(res.q, ref.run().q, atol=1e-9)
    with pytest.raises(ScenarioError, match=r"reference\.space: expected 'joint' or 'task', "
                                            r"got 'cartesian'"):
        build_scenario(tomllib.loads(EXPR_CIRCLE.replace('"task"', '"cartesian"')))
    with pytest.raises(ScenarioError, match=r"reference\.space: expected a string, got 3"):
        build_scenario(tomllib.loads(EXPR_CIRCLE.replace('"task"', "3")))


@pytest.mark.parametrize("expr", ["1/0", "10**400", "sqrt(-1)"])
def test_cli_bad_expression_is_one_line_exit_2(expr, tmp_path, capsys):
    """These went through as KeyError / OverflowError / TypeError tracebacks."""
    f = tmp_path / "e.toml"
    f.write_text(EXPR_CIRCLE.replace("1.0 + 0.3*cos(2*t)", expr))
    assert main(["simulate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("roboctrl simulate: error: reference."
                                                   "expressions[0]: "), err


def test_scenario_expression_not_finite_over_the_run_fails_before_running(tmp_path, capsys):
    """1/(t − 0.1) passed the build and failed mid-run without the key path."""
    f = tmp_path / "e.toml"
    f.write_text(EXPR_CIRCLE.replace("1.0 + 0.3*cos(2*t)", "1/(t - 0.1)"))
    assert main(["simulate", str(f)]) == 2
    err = capsys.readouterr().err
    assert re.search(r"error: reference\.expressions\[0\]: '1/\(t - 0\.1\)' has a non-finite "
                     r"or non-real value at t = 0\.1", err), err
