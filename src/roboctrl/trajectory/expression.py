"""References written as math expressions of ``t``, read by a restricted parser.

The text is parsed with :mod:`ast` and only a whitelist of nodes is turned into a SymPy
expression: numbers, the variable ``t``, the constants ``pi`` and ``e``, ``+ - * / **``,
unary minus and the functions below. Nothing is ever passed to ``eval``. Derivatives
are exact (SymPy; ``abs`` is differentiated almost everywhere, :math:`d|x|/dt =
\\operatorname{sign}(x)\\,\\dot x`, the impulse at a kink dropped).

A formula must stay a finite real number: every constant part of it (``1e400``, ``1/0``,
``10**400``, ``pi**1000``, ``exp(800)``) is checked, innermost first, before SymPy
computes the next (``9**9**9`` would take minutes), and :class:`ExpressionReference`
refuses a value or derivative that is not finite at the times it is asked for (``1/t``
at ``t = 0``). The symbolic work is bounded: the formulas are differentiated one order at
a time, and a derivative whose expression tree would exceed :data:`MAX_OPERATIONS` nodes
is refused before it is formed (``sin(sin(…(t)…))`` nested 40 deep has a third
derivative of 760,000 nodes).

:class:`ExpressionReference` generates a module once per set of formulas (in the cache
of :mod:`roboctrl._cache`, named by a hash of the formulas): vectorised NumPy code of the
derivatives of orders 0 … 3 for its :meth:`~ExpressionReference.derivatives`, and a
scalar ``math`` kernel of the same terms for the compiled loop
(:meth:`~ExpressionReference.kernel`). With the module in the cache, a reference is
built without SymPy.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from .base import Reference, check_order

if TYPE_CHECKING:
    import sympy as sp

    from ..kernel import ReferenceKernel

__all__ = ["parse_expression", "ExpressionReference", "FUNCTIONS", "MAX_OPERATIONS"]

FUNCTIONS = ("sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "sinh", "cosh", "atan", "abs")
_MAX_LEN = 500
_MAX_LOG10 = 300.0  # |a**b| of two numbers may not exceed 1e300
_MAX_FLOAT_LOG10 = 308.0  # a constant part beyond 1e308 is not a float
#: the largest expression tree (nodes: operations, functions, numbers, symbols) of any
#: derivative of a formula
MAX_OPERATIONS = 20_000
_KERNEL_ORDER = 3  # the orders of the generated module: r, ṙ, r̈, r⃛ (the kernel protocol)
_VERSION = "1"  # layout of the generated module (part of its cache key)


def _elide(text: str, width: int = 60) -> str:
    """``text``, elided in the middle beyond ``width`` characters."""
    if len(text) <= width:
        return text
    return f"{text[: width // 2 - 1]}…{text[-(width // 2 - 1):]}"


def _shown(text: str, width: int = 60) -> str:
    """``repr(text)``, elided in the middle beyond ``width`` characters."""
    return _elide(repr(text), width)


def _sympy() -> Any:
    """SymPy, imported on first use (a reference found in the cache never needs it)."""
    import sympy as sp

    return sp


@functools.cache
def _real_functions() -> tuple[Any, Any]:
    """``(Abs, sign)`` of a real argument, in the formulas' SymPy expressions."""
    sp = _sympy()

    class Abs(sp.Abs):
        """:math:`|x|` of a real :math:`x`: :math:`d|x|/dt = \\operatorname{sign}(x)\\,\\dot x`
        (SymPy's ``Abs`` differentiates an argument not known to be real through its real
        and imaginary parts)."""

        def _eval_derivative(self, x):
            return sign(self.args[0]) * sp.diff(self.args[0], x)

    class sign(sp.sign):  # noqa: N801 (named as SymPy's sign, which the printers know)
        """:math:`\\operatorname{sign}(x)`, of derivative zero almost everywhere."""

        def _eval_derivative(self, x):
            return sp.S.Zero

    return Abs, sign


def _as_real_functions(expr):
    """``expr`` with SymPy's own ``Abs``/``sign`` (which its simplifications create) in
    their real-argument form."""
    sp = _sympy()
    Abs, sign = _real_functions()
    for _ in range(8):
        found = [a for a in expr.atoms(sp.Abs, sp.sign, sp.DiracDelta)
                 if type(a) in (sp.Abs, sp.sign, sp.DiracDelta)]
        if not found:
            break
        expr = expr.xreplace({a: sp.S.Zero if isinstance(a, sp.DiracDelta) else (
            Abs if isinstance(a, sp.Abs) else sign)(a.args[0]) for a in found})
    return expr


def _log10_abs(x) -> float:
    """log10 |x| of a SymPy constant whose parts are bounded, without converting a huge
    integer to float (``nan`` when it cannot be evaluated)."""
    sp = _sympy()
    if x.is_Rational:
        p, q = abs(int(x.p)), int(x.q)
        return math.log10(p) - math.log10(q) if p else -math.inf
    try:
        v = abs(sp.N(x, 20))
        if v == 0:
            return -math.inf
        return float(sp.log(v, 10).evalf(15))
    except (TypeError, ValueError, ArithmeticError):
        return math.nan


def _bounded_constants(expr, bad, memo: dict, *, real: bool = True) -> None:
    """Call ``bad(message)`` for the innermost constant part of ``expr`` (a subexpression
    free of ``t``, or the ``t``-free factor of a product or term of a sum) beyond the float
    range, or (with ``real``) not real; parts are checked before the whole, so no huge value
    is formed."""
    sp = _sympy()
    stack = [(expr, False)]
    while stack:
        e, ready = stack.pop()
        if e in memo:
            continue
        if e.is_Atom:
            memo[e] = True
            if e.is_Number:
                _check_constant(e, bad, real)
            continue
        if not ready:
            stack.append((e, True))
            stack.extend((a, False) for a in e.args if a not in memo)
            continue
        memo[e] = True
        if e.free_symbols:
            if isinstance(e, sp.Add | sp.Mul):
                part = e.func(*[a for a in e.args if not a.free_symbols])
                if not part.is_Atom:
                    _check_constant(part, bad, real)
            continue
        _check_constant(e, bad, real)


def _check_constant(v, bad, real) -> None:
    sp = _sympy()
    if v.has(sp.oo, -sp.oo, sp.zoo, sp.nan):
        bad("not a finite number (a division by zero or an overflow)")
    if real and (v.is_real is False or v.has(sp.I)):
        bad(f"the constant {_elide(str(v))} is not a real number")
    if isinstance(v, sp.Pow):  # bound a**b from log10|a| before forming it
        size = _log10_abs(v.base) * float(v.exp) if v.exp.is_real else 0.0
    else:
        size = _log10_abs(v)
    if size > _MAX_FLOAT_LOG10:
        bad(f"the constant {_elide(str(v))} is not a finite float (about "
            f"10^{size:.3g})")


def parse_expression(text: str, variables: Sequence[str] = ("t",)) -> sp.Expr:
    """A SymPy expression from ``text`` built by walking its syntax tree.

    >>> parse_expression("0.5*sin(2*pi*t) + t**2")
    t**2 + 0.5*sin(2*pi*t)
    >>> parse_expression("__import__('os')")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    roboctrl.errors.ParameterError: expression "__import__('os')": unknown function ...
    """
    if not isinstance(text, str | int | float) or isinstance(text, bool):
        raise ParameterError(f"expression: expected a string, got {_shown(repr(text))}")
    text = str(text)
    if len(text) > _MAX_LEN:
        raise ParameterError(f"expression {_shown(text)}: longer than {_MAX_LEN} characters")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ParameterError(f"expression {_shown(text)}: not a valid formula ({exc.msg})") from None
    except (RecursionError, MemoryError):
        raise ParameterError(f"expression {_shown(text)}: nested too deeply") from None
    sp = _sympy()
    syms = {v: sp.Symbol(v, real=True) for v in variables}
    consts = {"pi": sp.pi, "e": sp.E}
    funcs = {name: getattr(sp, name) for name in FUNCTIONS if name != "abs"}
    funcs["abs"] = _real_functions()[0]
    ops = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b,
           ast.Mult: lambda a, b: a * b, ast.Div: lambda a, b: a / b}
    memo: dict = {}

    def bad(what):
        raise ParameterError(f"expression {_shown(text)}: {what}")

    def power(a, b):
        if not a.free_symbols and not b.free_symbols and a != 0 and b.is_finite \
                and b.is_real:
            size = float(b) * _log10_abs(a) if abs(a) != 1 else 0.0
            if size > _MAX_LOG10:
                bad(f"the constant {_elide(str(a))}**{_elide(str(b))} is too "
                    f"large (about 10^{size:.3g}); expected a finite number")
            if size < -_MAX_LOG10 and a.is_Number:  # a tiny constant: in floating point
                return sp.Float(a) ** b  # (an exact rational power would have huge digits)
        return a**b

    def real(v):
        if v.has(sp.oo, -sp.oo, sp.zoo, sp.nan):
            bad("not a finite number (a division by zero or an overflow)")
        if not v.free_symbols and v.is_real is False:
            bad(f"the constant {_elide(str(v))} is not a real number")
        _bounded_constants(v, bad, memo)
        return v

    def walk(node):
        if isinstance(node, ast.Expression):
            return walk(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, int | float):
                bad(f"unsupported constant {_shown(repr(node.value))}")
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
            return real(ops[type(node.op)](walk(node.left), walk(node.right)))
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

    try:
        expr = walk(tree)
    except RecursionError:
        bad("nested too deeply")
    if expr.has(sp.oo, -sp.oo, sp.zoo, sp.nan):
        bad("not a finite number (a division by zero or an overflow)")
    _bounded_constants(expr, bad, memo)  # (a tiny constant is a float 0: harmless)
    return _as_real_functions(expr)


# ---------------------------------------------------------------------------------------
# derivatives under a size budget, and the generated module
# ---------------------------------------------------------------------------------------
def _tree(e, memo: dict) -> tuple[int, int]:
    """``(size, height)`` of the expression tree of ``e`` (a shared subexpression counted
    at every use, as printing and differentiating it costs), in time linear in the number
    of distinct subexpressions."""
    stack = [e]
    while stack:
        x = stack[-1]
        if x in memo:
            stack.pop()
            continue
        todo = [a for a in x.args if a not in memo]
        if todo:
            stack.extend(todo)
            continue
        stack.pop()
        kids = [memo[a] for a in x.args]
        memo[x] = (1 + sum(s for s, _ in kids), 1 + max((h for _, h in kids), default=0))
    return memo[e]


def _derivatives(expr, t, order: int, where: str, text: str, memo: dict) -> list:
    """``[expr, expr', …, expr^(order)]``, one order at a time, refusing (before it is
    formed) a derivative whose tree would exceed :data:`MAX_OPERATIONS` nodes.

    The product and chain rules give a derivative of at most about ``size · height``
    nodes (the tree's size and height; two to five times the actual size in practice):
    an order whose bound exceeds the budget is not attempted, and one formed is measured
    and refused above it."""
    sp = _sympy()
    out = [expr]
    for k in range(1, order + 1):
        size, height = _tree(out[-1], memo)
        if size * height > MAX_OPERATIONS or size > MAX_OPERATIONS:
            _too_large(where, text, k, order, f"would have up to about {size * height:,}"
                       if size <= MAX_OPERATIONS else f"would have more than {size:,}")
        d = _as_real_functions(sp.diff(out[-1], t))
        size = _tree(d, memo)[0]
        if size > MAX_OPERATIONS:
            _too_large(where, text, k, order, f"has {size:,}")

        def bad(what, k=k):
            raise ParameterError(f"{where}: {_shown(text)}: its derivative of order {k} is "
                                 f"{what}")

        _bounded_constants(d, bad, {}, real=False)  # ((-1)**t: real at integer t)
        out.append(d)
    return out


def _too_large(where, text, k, order, size) -> None:
    raise ParameterError(f"{where}: {_shown(text)}: its derivative of order {k} {size} "
                         f"operations, more than the limit of {MAX_OPERATIONS:,}; expected a "
                         f"formula whose derivatives up to order {order} stay within it")


@functools.cache
def _printers() -> tuple[Any, Any]:
    """``(numpy printer, math printer)``: SymPy's code printers, with every float printed
    exactly (``repr``) and integers beyond 2**53 as floats (numba's integers are 64-bit)."""
    from sympy.printing.numpy import NumPyPrinter
    from sympy.printing.pycode import PythonCodePrinter

    class Exact:
        def _print_Float(self, e):
            return repr(float(e))

        def _print_Integer(self, e):
            return repr(float(e)) if abs(e.p) >= 2**53 else str(int(e))

        def _print_Rational(self, e):
            if abs(e.p) >= 2**53 or e.q >= 2**53:
                return repr(float(e))
            return f"({e.p}/{e.q})"

    class NumPy(Exact, NumPyPrinter):
        pass

    class Math(Exact, PythonCodePrinter):
        pass

    settings = {"fully_qualified_modules": True}
    return NumPy(settings), Math(settings)


@functools.cache
def _own_hash() -> str:
    """Hash of this module's source: the checks and the code a generated module passed."""
    try:
        with open(__file__, "rb") as fh:
            return hashlib.sha256(fh.read()).hexdigest()
    except OSError:
        return _VERSION


def _module_key(expressions: Sequence[str]) -> str:
    """The generated module's name: a hash of the formulas and of the code that checked
    and differentiated them (a changed check is never skipped by an old module)."""
    text = "\n".join((_VERSION, _own_hash(), *expressions))
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _symbolic(expressions: Sequence[str], order: int) -> tuple[Any, list[list]]:
    """``(t, ders)``: ``ders[k][i]`` the derivative of order ``k`` of formula ``i``."""
    sp = _sympy()
    t = sp.Symbol("t", real=True)
    chains, memo = [], {}
    for i, text in enumerate(expressions):
        where = f"expressions[{i}]"
        try:
            expr = parse_expression(text)
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        chains.append(_derivatives(expr, t, order, where, text, memo))
    return t, [list(row) for row in zip(*chains)]


def _module_source(expressions: Sequence[str]) -> str:
    """The generated module of ``expressions``: ``v_derivatives(t)`` (NumPy; the lists of
    the coordinates' derivatives of orders 0 … 3) and ``k_reference(t, P, out)`` (scalar
    ``math``, writing them into ``out[0:4n]``), over one common-subexpression
    elimination."""
    sp = _sympy()
    _, ders = _symbolic(expressions, _KERNEL_ORDER)
    n = len(expressions)
    flat = [e for row in ders for e in row]
    complex_ = next((f"expressions[{j % n}]" for j, e in enumerate(flat) if e.has(sp.I)), "")
    subs, red = sp.cse(flat, symbols=sp.numbered_symbols("x"), order="none")
    npr, mpr = _printers()
    v = ["def v_derivatives(t):"] + [f"    {s} = {npr.doprint(e)}" for s, e in subs]
    rows = ", ".join("[" + ", ".join(npr.doprint(e) for e in red[k * n:(k + 1) * n]) + "]"
                     for k in range(_KERNEL_ORDER + 1))
    v.append(f"    return [{rows}]")
    k = ["def k_reference(t, P, out):"] + [f"    {s} = {mpr.doprint(e)}" for s, e in subs]
    k += [f"    out[{j}] = {mpr.doprint(e)}" for j, e in enumerate(red)]
    reason = (f"the formula {complex_} takes complex values (the compiled kernel is real)"
              if complex_ else "")
    meta = {"version": _VERSION, "expressions": tuple(expressions), "order": _KERNEL_ORDER,
            "no_kernel": reason}
    head = [f'"""Generated by roboctrl.trajectory.expression: the derivatives of orders 0 … '
            f'{_KERNEL_ORDER} of {n} formula(s) of t (do not edit)."""', "",
            "import math  # noqa: F401", "", "import numpy  # noqa: F401", "",
            f"META = {meta!r}", "", ""]
    return "\n".join(head + v + ["", ""] + k) + "\n"


def _expression_kernel(module) -> Any:
    """The jitted ``k_reference`` of a generated module (once per process)."""
    from .._cache import source_hash
    from ..kernel import jit, kernel_key, memo

    key = kernel_key(_expression_kernel, module.__name__, source_hash(module))
    on_disk = bool(getattr(module, "__file__", ""))  # numba caches functions of a file
    return memo(key, lambda: jit(module.k_reference, cache=on_disk)), key


class ExpressionReference(Reference):
    """A reference :math:`q_{d,i}(t)` given by one formula per coordinate.

    The derivatives of orders 0 … 3 are generated code (see the module notes), higher
    orders are differentiated on demand; the compiled form is :meth:`kernel`.

    >>> r = ExpressionReference(["0.5*sin(t)", "t**2"])
    >>> r.evaluate(0.0)[1]
    array([0.5, 0. ])
    """

    def __init__(self, expressions: str | Sequence[str], space: str = "joint") -> None:
        from .._cache import generated_module

        if isinstance(expressions, str):
            expressions = [expressions]
        self.expressions = tuple(str(e) for e in expressions)
        if not self.expressions:
            raise ParameterError("expressions: expected at least one formula")
        self.n = len(self.expressions)
        if space not in ("joint", "task"):
            raise ParameterError(f"space: expected 'joint' or 'task', got {_shown(space)}")
        self.space = space
        exprs = self.expressions
        self._module = generated_module("roboctrl_expr", lambda: _module_source(exprs),
                                        key=_module_key(exprs))
        self._higher: list = []  # numpy functions of the orders above 3, made on demand
        self._kernel = None

    def __reduce__(self):
        return type(self), (list(self.expressions), self.space)

    def _higher_orders(self, order: int) -> list:
        """The NumPy functions of the derivatives of orders 4 … ``order`` (SymPy)."""
        if len(self._higher) < order - _KERNEL_ORDER:
            sp = _sympy()
            t, ders = _symbolic(self.expressions, order)
            npr = _printers()[0]
            self._higher = [sp.lambdify(t, row, modules="numpy", printer=npr)
                            for row in ders[_KERNEL_ORDER + 1:]]
        return self._higher[: order - _KERNEL_ORDER]

    def derivatives(self, t: NDArray[np.float64], order: int) -> list[NDArray[np.float64]]:
        order = check_order(order)
        t = np.asarray(t, dtype=float)
        with np.errstate(all="ignore"):
            rows = self._module.v_derivatives(t)[: order + 1]
            rows += [f(t) for f in self._higher_orders(order)]
        out = []
        for k, row in enumerate(rows):
            vals = np.stack([np.broadcast_to(np.asarray(v), t.shape) for v in row], -1)
            if np.iscomplexobj(vals):  # (-1)**t: complex where the formula is not real
                vals = np.where(vals.imag == 0, vals.real, np.nan)
            vals = vals.astype(float)
            if not np.all(np.isfinite(vals)):
                i, where = self._first_bad(vals, t)
                what = "value" if k == 0 else f"derivative of order {k}"
                raise ParameterError(f"expressions[{i}]: {_shown(self.expressions[i])} has a "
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

    def kernel(self) -> ReferenceKernel:
        """The compiled form: the generated scalar kernel ``k_reference(t, P, out)``
        (no parameters: the formulas' numbers are in its code), the same terms as
        :meth:`derivatives`; keyed by the generated module's name and source hash, so
        the loop that calls it is cached on disk across processes. A formula with
        complex values somewhere (``(-1)**t``) has none."""
        if self._kernel is None:
            from ..kernel import NoKernel, ReferenceKernel

            reason = self._module.META["no_kernel"]
            if reason:
                raise NoKernel(reason)
            fn, key = _expression_kernel(self._module)
            self._kernel = ReferenceKernel(n=self.n, fn=fn, key=key, order=_KERNEL_ORDER)
        return self._kernel

    def __repr__(self) -> str:
        return f"ExpressionReference({list(self.expressions)})"
