"""References written as math expressions of ``t``, read by a restricted parser.

The text is parsed with :mod:`ast` and only a whitelist of nodes is turned into a SymPy
expression: numbers, the variable ``t``, the constants ``pi`` and ``e``, ``+ - * / **``,
unary minus and the functions below. Nothing is ever passed to ``eval``. Derivatives
of any order are exact (SymPy) and evaluated with NumPy.
"""

from __future__ import annotations

import ast

import numpy as np

from ..errors import ParameterError
from .base import Reference, check_order

__all__ = ["parse_expression", "ExpressionReference", "FUNCTIONS"]

FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "atan", "abs")
_MAX_LEN = 500


def parse_expression(text: str, variables=("t",)):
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
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b,
           ast.Pow: lambda a, b: a**b}

    def bad(what):
        raise ParameterError(f"expression {text!r}: {what}")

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
            return funcs[name](walk(node.args[0]))
        bad(f"unsupported syntax {type(node).__name__}")

    return walk(tree)


class ExpressionReference(Reference):
    """A reference :math:`q_{d,i}(t)` given by one formula per coordinate.

    >>> r = ExpressionReference(["0.5*sin(t)", "t**2"])
    >>> r.evaluate(0.0)[1]
    array([0.5, 0. ])
    """

    def __init__(self, expressions, space: str = "joint"):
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
            self._fns.append(sp.lambdify(
                self._t, [sp.diff(e, self._t, k) for e in self._exprs], "numpy"))

    def derivatives(self, t, order):
        order = check_order(order)
        self._lambdify(order)
        out = []
        for k in range(order + 1):
            vals = self._fns[k](t)
            out.append(np.stack([np.broadcast_to(np.asarray(v, float), t.shape) for v in vals], -1))
        return out

    def __repr__(self):
        return f"ExpressionReference({list(self.expressions)})"
