"""References written as math expressions of ``t``, read by a restricted parser.

The text is parsed with :mod:`ast` and only a whitelist of nodes is turned into a SymPy
expression: numbers, the variable ``t``, the constants ``pi`` and ``e``, ``+ - * / **``,
unary minus and the functions below. Nothing is ever passed to ``eval``. Derivatives
of any order are exact (SymPy) and evaluated with NumPy.

A formula must stay a finite real number: a constant that is not a finite float
(``1e400``, ``1/0``, ``10**400``) is refused when it is parsed, before SymPy computes
it (``9**9**9`` would take minutes), and :class:`ExpressionReference` refuses a value or
derivative that is not finite at the times it is asked for (``1/t`` at ``t = 0``).
"""

from __future__ import annotations

import ast
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from .base import Reference, check_order

if TYPE_CHECKING:
    import sympy as sp

__all__ = ["parse_expression", "ExpressionReference", "FUNCTIONS"]

FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "atan", "abs")
_MAX_LEN = 500
_MAX_LOG10 = 300.0  # |a**b| of two numbers may not exceed 1e300


def _log10_abs(x) -> float:
    """log10 |x| of a SymPy number, without converting a huge integer to float."""
    if x.is_Rational:
        p, q = abs(int(x.p)), int(x.q)
        return math.log10(p) - math.log10(q) if p else -math.inf
    v = abs(float(x))
    return math.log10(v) if v > 0 else -math.inf


def parse_expression(text: str, variables: Sequence[str] = ("t",)) -> sp.Expr:
    """A SymPy expression from ``text`` built by walking its syntax tree.

    >>> parse_expression("0.5*sin(2*pi*t) + t**2")
    t**2 + 0.5*sin(2*pi*t)
    >>> parse_expression("__import__('os')")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    roboctrl.errors.ParameterError: expression "__import__('os')": unknown function ...
    """
    import sympy as sp

    if not isinstance(text, str | int | float) or isinstance(text, bool):
        raise ParameterError(f"expression: expected a string, got {text!r}")
    text = str(text)
    if len(text) > _MAX_LEN:
        raise ParameterError(f"expression: longer than {_MAX_LEN} characters")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ParameterError(f"expression {text!r}: not a valid formula ({exc.msg})") from None
    syms = {v: sp.Symbol(v, real=True) for v in variables}
    consts = {"pi": sp.pi, "e": sp.E}
    funcs = {name: getattr(sp, "Abs" if name == "abs" else name) for name in FUNCTIONS}
    ops = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}

    def bad(what):
        raise ParameterError(f"expression {text!r}: {what}")

    def power(a, b):
        if a.is_Number and b.is_Number and a != 0 and b.is_finite:
            size = float(b) * _log10_abs(a) if abs(a) != 1 else 0.0
            if size > _MAX_LOG10:
                bad(f"the constant {a}**{b} is too large (about 10^{size:.3g}); expected "
                    f"a finite number")
            if size < -_MAX_LOG10:  # a tiny constant: in floating point (an exact
                return sp.Float(a) ** b  # rational power would have huge digits)
        return a**b

    def real(v):
        if v.has(sp.oo, -sp.oo, sp.zoo, sp.nan):
            bad("not a finite number (a division by zero or an overflow)")
        if not v.free_symbols and v.is_real is False:
            bad(f"the constant {v} is not a real number")
        return v

    def walk(node):
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                bad(f"unsupported constant {node.value!r}")
            return sp.Float(node.value) if isinstance(node.value, float) else sp.Integer(node.value)
        if isinstance(node, ast.Name):
            if node.id in syms:
                return syms[node.id]
            if node.id in consts:
                return consts[node.id]
            bad(f"unknown name {node.id!r}; allowed: {', '.join(list(syms) + list(consts))}")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            return real(power(walk(node.left), walk(node.right)))
        if isinstance(node, ast.BinOp) and type(node.op) in ops:
            return ops[type(node.op)](walk(node.left), walk(node.right))
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub | ast.UAdd):
            v = walk(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.Call):
            name = node.func.id if isinstance(node.func, ast.Name) else None
            if name not in funcs:
                bad(f"unknown function {name or ast.dump(node.func)!r}; allowed: "
                    f"{', '.join(FUNCTIONS)}")
            if node.keywords or len(node.args) != 1:
                bad(f"{name}() takes exactly one argument")
            return real(funcs[name](walk(node.args[0])))
        bad(f"unsupported syntax {type(node).__name__}")

    expr = walk(tree)
    if expr.has(sp.oo, -sp.oo, sp.zoo, sp.nan):
        bad("not a finite number (a division by zero or an overflow)")
    for x in expr.atoms(sp.Number):
        size = _log10_abs(x)
        if size > 308:  # (a tiny constant is a float 0: harmless)
            bad(f"the constant {x} is not a finite float")
    return expr


class ExpressionReference(Reference):
    """A reference :math:`q_{d,i}(t)` given by one formula per coordinate.

    >>> r = ExpressionReference(["0.5*sin(t)", "t**2"])
    >>> r.evaluate(0.0)[1]
    array([0.5, 0. ])
    """

    def __init__(self, expressions: str | Sequence[str], space: str = "joint") -> None:
        import sympy as sp

        if isinstance(expressions, str):
            expressions = [expressions]
        self.expressions = tuple(str(e) for e in expressions)
        if not self.expressions:
            raise ParameterError("expressions: expected at least one formula")
        self.n = len(self.expressions)
        if space not in ("joint", "task"):
            raise ParameterError(f"space: expected 'joint' or 'task', got {space!r}")
        self.space = space
        self._t = sp.Symbol("t", real=True)
        self._exprs = [parse_expression(e) for e in self.expressions]
        self._fns = []
        self._lambdify(3)

    def _lambdify(self, order: int):
        """Compile the derivatives up to ``order`` (once each; higher orders on demand)."""
        import sympy as sp

        for k in range(len(self._fns), order + 1):
            # abs: derivatives almost everywhere (sign(t); the impulse at a kink is dropped)
            ders = [sp.diff(e, self._t, k).replace(sp.DiracDelta, lambda *a: sp.S.Zero)
                    for e in self._exprs]
            self._fns.append(sp.lambdify(self._t, ders, "numpy"))

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        self._lambdify(order)
        out = []
        for k in range(order + 1):
            with np.errstate(all="ignore"):
                vals = np.stack([np.broadcast_to(np.asarray(v), t.shape)
                                 for v in self._fns[k](t)], -1)
            if np.iscomplexobj(vals):  # (-1)**t: complex where the formula is not real
                vals = np.where(vals.imag == 0, vals.real, np.nan)
            vals = vals.astype(float)
            if not np.all(np.isfinite(vals)):
                i, where = self._first_bad(vals, t)
                what = "value" if k == 0 else f"derivative of order {k}"
                raise ParameterError(f"expressions[{i}]: {self.expressions[i]!r} has a "
                                     f"non-finite or non-real {what} at t = {where:g}; "
                                     f"expected a formula with real, finite derivatives at "
                                     f"every time of the run")
            out.append(vals)
        return out

    @staticmethod
    def _first_bad(vals, t):
        bad = ~np.isfinite(vals)
        j = np.argwhere(bad)[0]
        return int(j[-1]), float(np.broadcast_to(t, vals.shape[:-1])[tuple(j[:-1])])

    def __repr__(self) -> str:
        return f"ExpressionReference({list(self.expressions)})"
