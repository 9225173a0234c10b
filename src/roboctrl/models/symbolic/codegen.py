"""Code generation: the generated module's source from a derivation.

Common-subexpression elimination (``sympy.cse``) over the terms of each function, printed
twice: vectorised numpy functions ``v_*`` (leading batch axes, returning a new array) for
the model protocol, and scalar kernels ``k_*`` (``math`` only, writing a preallocated
``out``) for the compiled path. The physical parameters travel in a vector ``p``; the
numpy functions compute the coefficients :math:`a_k` from it at their top, while the
kernels read them from ``p`` itself: a kernel's ``p`` is the physical values followed by
:math:`a_1 … a_r` (from ``k_coefficients``, once per parameter vector; ``META["hoisted"]``
is where they start), so no parameter-only arithmetic is repeated at a call. One more
kernel, ``k_dynamics``, evaluates the plant's :math:`M(q)` and :math:`S(q,\\dot q)\\dot q +
g(q)` together (one common-subexpression elimination over all their terms): each distinct
sine and cosine of the joint angles once, where the three separate kernels call them apart
(a UR5: 10 calls instead of 28). The kernels are eliminated with SymPy's subtraction pass
(``a - b`` taken as ``a + (-1)b``, so terms that differ in sign share their products): a
UR5's k_dynamics prints 828 products instead of 1213, and its forward dynamics take 11–13 % less
time.

The kernels are straight-line code in the subset that
:func:`~roboctrl.models._straightline.compile_function` translates to LLVM (assignments,
``+ - *``, ``math.sin``/``math.cos``, float constants): a rational constant is printed as
the float it evaluates to (``0.425``, the value Python's constant folding gives
``(17/40)``) and an integer power as a parenthesised product (:math:`x^2` as ``(x*x)``,
what LLVM makes of ``x**2.0``), so the compiled kernels compute what the interpreted ones
do, in the same order (bit for bit, unless the products are contracted into fused
multiply–adds, see :mod:`.generated`).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import sympy as sp
from sympy.printing.precedence import PRECEDENCE
from sympy.printing.pycode import PythonCodePrinter

#: version of the generated module's layout (part of the cache key)
_VERSION = "5"


class _Printer(PythonCodePrinter):
    """Plain Python arithmetic (no module functions are ever needed: polynomials only)."""

    def _print_Rational(self, expr):
        if abs(expr.p) >= 2**53 or expr.q >= 2**53:  # keep literals within int64 (numba)
            return repr(float(expr))
        return f"({expr.p}/{expr.q})" if expr.q != 1 else f"{expr.p}.0"

    def _print_Integer(self, expr):
        return repr(float(expr)) if abs(expr.p) >= 2**53 else f"{int(expr)}.0"


class _KernelPrinter(_Printer):
    """The kernels' arithmetic: float constants and products only (module notes)."""

    def _print_Rational(self, expr):
        if abs(expr.p) >= 2**53 or expr.q >= 2**53:
            x = float(expr)
        else:
            x = expr.p / expr.q  # as Python folds the literal (p/q)
        return f"({x!r})" if x < 0 else repr(x)

    def _print_Integer(self, expr):
        return self._print_Rational(expr)

    def _print_Pow(self, expr, rational=False):
        e = expr.exp
        if not (e.is_Integer and e > 0):
            raise ValueError(f"kernel code: expected a positive integer power, got {expr}")
        base = self.parenthesize(expr.base, PRECEDENCE["Mul"])
        return "(" + "*".join([base] * int(e)) + ")"


_PR = {"numpy": _Printer({"order": "none"}), "kernel": _KernelPrinter({"order": "none"})}


def _code(expr, style: str = "numpy") -> str:
    return _PR[style].doprint(expr)


@functools.lru_cache(maxsize=64)
def _cse(exprs, regroup=False):
    """``sympy.cse`` of ``exprs``; with ``regroup``, SymPy's subtraction pass first (``a - b``
    as ``a + (-1)b`` while eliminating, so products that differ in sign are shared: a UR5's
    k_dynamics prints 828 products instead of 1213, in 0.4 s instead of 0.3; SymPy's full
    "basic" set adds ``factor_terms``, seven times the time for little more)."""
    if not exprs:
        return [], []
    from sympy.simplify import cse_opts

    opts = [(cse_opts.sub_pre, cse_opts.sub_post)] if regroup else None
    return sp.cse(list(exprs), symbols=sp.numbered_symbols("t"), optimizations=opts,
                  order="none")


def _emit(name, args, targets, *, coefs, style, out_shape, shape_args, hoisted=None):
    """Source of one function evaluating ``targets`` (list of (index, expr)).

    ``style`` is ``"kernel"`` (scalar ``math``, writes into a preallocated ``out``) or
    ``"numpy"`` (broadcasting over leading axes, returns a new array). With ``hoisted``
    (the number of physical parameters) a kernel reads each coefficient ``a_k`` from
    ``p[hoisted + k - 1]`` (computed once per parameter vector, module notes) instead of
    computing it from the physical parameters. A kernel's terms are eliminated with
    SymPy's subtraction pass (:func:`_cse`), the numpy functions' without.
    """
    exprs = [e for _, e in targets]
    used = set().union(*[e.free_symbols for e in exprs]) if exprs else set()
    used_a = sorted((s for s in used if s.name.startswith("a_")), key=lambda s: int(s.name[2:]))
    a_exprs = [coefs[int(s.name[2:]) - 1] for s in used_a]
    if hoisted is not None:
        a_exprs = [hoisted + int(s.name[2:]) - 1 for s in used_a]  # items of p
    used_p = set().union(used, *[e.free_symbols for e in a_exprs if hoisted is None])
    ix = "[..., {}]" if style == "numpy" else "[{}]"
    lines = []
    sig = ", ".join(args + (["out"] if style == "kernel" else []))
    lines.append(f"def {name}({sig}):")
    for s in sorted(used_p, key=lambda s: s.name):
        nm = s.name
        if nm.startswith(("s_", "c_")):
            j = int(nm[2:]) - 1
            fn = ("np." if style == "numpy" else "math.") + ("sin" if nm[0] == "s" else "cos")
            lines.append(f"    {nm} = {fn}(q{ix.format(j)})")
        elif nm.startswith("qp_"):
            lines.append(f"    {nm} = q{ix.format(int(nm[3:]) - 1)}")
        elif nm.startswith("ddqr_"):
            lines.append(f"    {nm} = ddqr{ix.format(int(nm[5:]) - 1)}")
        elif nm.startswith("dqr_"):
            lines.append(f"    {nm} = dqr{ix.format(int(nm[4:]) - 1)}")
        elif nm.startswith("dq_"):
            lines.append(f"    {nm} = dq{ix.format(int(nm[3:]) - 1)}")
        elif nm.startswith("p") and nm[1:].isdigit():
            lines.append(f"    {nm} = p{ix.format(int(nm[1:]))}")
    for s, e in zip(used_a, a_exprs):
        if hoisted is None:
            lines.append(f"    {s.name} = {_code(e, style)}")
        else:
            lines.append(f"    {s.name} = p{ix.format(e)}")
    repl, red = _cse(tuple(exprs), style == "kernel")
    for s, e in repl:
        lines.append(f"    {s} = {_code(e, style)}")
    if style == "numpy":
        shp = ", ".join(f"{a}.shape[:-1]" for a in shape_args)
        lines.append(f"    shape = np.broadcast_shapes({shp})")
        lines.append(f"    out = np.zeros(shape + {tuple(out_shape)!r})")
        for (idx, _), e in zip(targets, red):
            if e != 0:
                sub = ", ".join(["..."] + [str(i) for i in idx])
                lines.append(f"    out[{sub}] = {_code(e, style)}")
        lines.append("    return out")
    else:
        for (idx, _), e in zip(targets, red):
            sub = ", ".join(str(i) for i in idx) or "0"
            lines.append(f"    out[{sub}] = {_code(e, style)}")
        lines.append("    return out")
    return "\n".join(lines) + "\n"



def module_source(d: Any, *, name: str, key: str, joint_types: Sequence[str],
                  parameters: Sequence[sp.Symbol], friction: Sequence[tuple[int, sp.Symbol]],
                  coefficient_symbols: Sequence[sp.Symbol]) -> str:
    """Python source of the generated module of the derivation ``d`` (a
    :class:`~.derivation._Derivation`): ``META``, numpy functions ``v_*`` and kernels
    ``k_*`` of every term, in the physical ``parameters`` (the vector ``p``)."""
    n, kinds = len(joint_types), tuple(joint_types)
    pmap = {s: sp.Symbol(f"p{j}") for j, s in enumerate(parameters)}
    coefs = [sp.sympify(e).xreplace(pmap) for e in d.coef_exprs]
    r = len(coefs)
    # friction coefficients sit after the a_k: give them a_ names too
    fmap = {fv: sp.Symbol(f"a_{len(coefs) - len(friction) + c + 1}")
            for c, (_, fv) in enumerate(friction)}
    Y = d.Y.xreplace(pmap)
    mat = lambda A: [((i, j), A[i, j]) for i in range(A.shape[0]) for j in range(A.shape[1])]
    vec = lambda v: [((i,), v[i]) for i in range(len(v))]
    dq = sp.Matrix([sp.Symbol(f"dq_{i + 1}") for i in range(n)])
    fr = sp.zeros(n, 1)
    for i, fv in friction:
        fr[i] = fmap[fv] * dq[i]
    specs = {
        # name: (args, targets, out_shape, shape_args)
        "coefficients": (["p"], [((k,), sp.Symbol(f"a_{k + 1}")) for k in range(r)], (r,),
                         ["p"]),
        "inertia": (["q", "p"], mat(d.M), (n, n), ["q", "p"]),
        "coriolis_matrix": (["q", "dq", "p"], mat(d.S), (n, n), ["q", "dq", "p"]),
        "coriolis": (["q", "dq", "p"], vec(d.c), (n,), ["q", "dq", "p"]),
        "gravity": (["q", "p"], vec(d.g), (n,), ["q", "p"]),
        "gravity_jacobian": (["q", "p"], mat(d.dg), (n, n), ["q", "p"]),
        "friction": (["dq", "p"], vec(fr), (n,), ["dq", "p"]),
        "potential_energy": (["q", "p"], [((), d.U.xreplace(pmap))], (), ["q", "p"]),
        "forward_kinematics": (["q", "p"], vec(d.p.xreplace(pmap)), (d.p.shape[0],),
                               ["q", "p"]),
        "jacobian": (["q", "p"], mat(d.J.xreplace(pmap)), d.J.shape, ["q", "p"]),
        "jacobian_dot": (["q", "dq", "p"], mat(d.Jdot.xreplace(pmap)), d.Jdot.shape,
                         ["q", "dq", "p"]),
        "pose": (["q", "p"], mat(d.pose.xreplace(pmap)), (4, 4), ["q", "p"]),
        "geometric_jacobian": (["q", "p"], mat(d.geo_jac.xreplace(pmap)), (6, n),
                               ["q", "p"]),
        "regressor": (["q", "dq", "dqr", "ddqr", "p"], mat(Y), (n, r),
                      ["q", "dq", "dqr", "ddqr", "p"]),
    }
    # the plant's terms in one kernel (shared sines, cosines and subexpressions): M(q)
    # row-major in out[0:n*n], S(q, dq) dq + g(q) in out[n*n:n*n+n] (S dq as a sum of the
    # products S_ij dq_j: the expanded c(q, dq) takes more operations)
    h = [sp.Add(*[sp.Mul(d.S[i, j], dq[j], evaluate=False) for j in range(n)], d.g[i])
         for i in range(n)]
    dynamics = ([((i * n + j,), d.M[i, j]) for i in range(n) for j in range(n)]
                + [((n * n + i,), h[i]) for i in range(n)])
    meta = {
        "version": _VERSION,
        "key": key,
        "name": name,
        "joint_types": kinds,
        "parameters": tuple(str(s) for s in parameters),
        "coefficients": tuple(str(s).replace("_", "") for s in coefficient_symbols),
        "coefficient_expressions": tuple(str(e) for e in d.coef_exprs),
        "friction": tuple((i, str(fv)) for i, fv in friction),
        "task_dim": int(d.p.shape[0]),
        "planar": bool(d.planar),
        "hoisted": len(parameters),
    }
    src = [f'"""Generated by roboctrl.models.symbolic for {name!r}; do not edit."""',
           "import math", "", "import numpy as np", "", f"META = {meta!r}", ""]
    P = len(parameters)
    for nm, (args, targets, shape, shape_args) in specs.items():
        for style, prefix in (("numpy", "v_"), ("kernel", "k_")):
            hoisted = P if style == "kernel" and nm != "coefficients" else None
            src.append(_emit(prefix + nm, args, targets, coefs=coefs, style=style,
                             out_shape=shape, shape_args=shape_args, hoisted=hoisted))
    src.append(_emit("k_dynamics", ["q", "dq", "p"], dynamics, coefs=coefs, style="kernel",
                     out_shape=(n * n + n,), shape_args=[], hoisted=P))
    return "\n".join(src)
