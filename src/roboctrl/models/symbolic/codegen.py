"""Code generation: the generated module's source from a derivation.

Common-subexpression elimination (``sympy.cse``) over the terms of each function, printed
twice: vectorised numpy functions ``v_*`` (leading batch axes, returning a new array) for
the model protocol, and scalar kernels ``k_*`` (``math`` only, writing a preallocated
``out``) for the compiled path. The physical parameters travel in a vector ``p``; the
numpy functions compute the coefficients :math:`a_k` from it at their top, while the
kernels read them from ``p`` itself: a kernel's ``p`` is the physical values followed by
:math:`a_1 … a_r` and the parameter-only quantities of the Newton–Euler terms (both from
``k_coefficients``, once per parameter vector; ``META["hoisted"]`` is where they start,
``META["hoisted_quantities"]`` counts the second), so no parameter-only arithmetic is
repeated at a call. One more kernel, ``k_dynamics``, evaluates the plant's :math:`M(q)`
and :math:`h = S(q,\\dot q)\\dot q + g(q)` together, each sine and cosine of the joint
angles once (where the three separate kernels compute them apart): :math:`M` from its
closed form, eliminated with SymPy's subtraction pass (``a - b`` taken as ``a + (-1)b``, so
terms that differ in sign share their products), and :math:`h` by the recursive
Newton–Euler algorithm on the DH chain (:func:`_newton_euler`), whose operations
are fewer than those of the sum of the Christoffel terms. A UR5's k_dynamics prints 664
products and 453 sums (the Christoffel form 828 and 705; its plain elimination 1213 and
734): 206 ns instead of 340 a call, its forward dynamics 270 ns instead of 431. The same
recursion with :math:`\\ddot q` is ``k_inverse_dynamics(q, dq, ddq, p, out)``,
:math:`\\tau = M\\ddot q + S\\dot q + g` in one pass (a UR5: 358 products, 262 sums), which
feedback linearisation uses when the plant does not reuse its M and h.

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
_VERSION = "6"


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
def _cse(exprs, regroup=False, prefix="t"):
    """``sympy.cse`` of ``exprs`` (temporaries ``<prefix>0``, ``<prefix>1``, …); with
    ``regroup``, SymPy's subtraction pass first (``a - b`` as ``a + (-1)b`` while
    eliminating, so products that differ in sign are shared: a UR5's M and Christoffel h
    printed 828 products instead of 1213, in 0.4 s instead of 0.3; SymPy's full "basic" set
    adds ``factor_terms``, seven times the time for little more)."""
    if not exprs:
        return [], []
    from sympy.simplify import cse_opts

    opts = [(cse_opts.sub_pre, cse_opts.sub_post)] if regroup else None
    return sp.cse(list(exprs), symbols=sp.numbered_symbols(prefix), optimizations=opts,
                  order="none")


def _emit(name, args, targets, *, coefs, style, out_shape, shape_args, hoisted=None,
          statements=()):
    """Source of one function evaluating ``targets`` (list of (index, expr)).

    ``style`` is ``"kernel"`` (scalar ``math``, writes into a preallocated ``out``) or
    ``"numpy"`` (broadcasting over leading axes, returns a new array). With ``hoisted``
    (the number of physical parameters) a kernel reads each coefficient ``a_k`` from
    ``p[hoisted + k - 1]`` (computed once per parameter vector, module notes) instead of
    computing it from the physical parameters. A kernel's terms are eliminated with
    SymPy's subtraction pass (:func:`_cse`), the numpy functions' without. ``statements``
    (``(symbol, expression)`` pairs, a kernel's) are eliminated apart and printed after the
    targets' common subexpressions; the targets may name their symbols.
    """
    exprs = [e for _, e in targets]
    used = set().union(*[e.free_symbols for e in exprs]) if exprs else set()
    if statements:
        used |= set().union(*[e.free_symbols for _, e in statements])
    used_a = sorted((s for s in used if s.name.startswith("a_")), key=lambda s: int(s.name[2:]))
    if hoisted is not None:
        a_exprs = [hoisted + int(s.name[2:]) - 1 for s in used_a]  # items of p
    else:
        a_exprs = [coefs[int(s.name[2:]) - 1] for s in used_a]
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
        elif nm.startswith("ddq_"):
            lines.append(f"    {nm} = ddq{ix.format(int(nm[4:]) - 1)}")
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
    if statements:  # their own elimination (temporaries u0, u1, …), each just before use
        rs, rr = _cse(tuple(e for _, e in statements), True, "u")
        rank = {sym: k for k, (sym, _) in enumerate(rs)}
        shared, done = dict(rs), set()

        def need(expr):
            for sym in sorted((x for x in expr.free_symbols if x in rank), key=rank.get):
                if sym not in done:
                    need(shared[sym])
                    done.add(sym)
                    lines.append(f"    {sym} = {_code(shared[sym], style)}")

        for (sym, _), e in zip(statements, rr):
            need(e)
            lines.append(f"    {sym} = {_code(e, style)}")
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



def _newton_euler(rows, links, gravity, pmap, param, ddq=None) -> tuple[list, list]:
    """:math:`h(q, \\dot q) = S(q, \\dot q)\\dot q + g(q)` by the recursive Newton–Euler
    algorithm with :math:`\\ddot q = 0` (or the whole inverse dynamics with ``ddq``, below;
    Siciliano et al., *Robotics*, 2009, §7.5, in the frames of the DH table), as
    straight-line statements: ``(statements, h)`` with
    ``statements`` a list of ``(symbol, expression)`` in the kernels' symbols
    (``s_i``, ``c_i``, ``qp_i``, ``dq_i``, ``p<j>``) and ``h`` the n expressions.

    Frame :math:`i` is link :math:`i`'s; joint :math:`i` turns or slides along
    :math:`\\hat z` of frame :math:`i-1`, :math:`R_i` and :math:`p_i` (in frame
    :math:`i-1`) place frame :math:`i`, :math:`r_i = R_i^Tp_i = (a_i, d_i\\sin\\alpha_i,
    d_i\\cos\\alpha_i)`. Outwards, from :math:`\\omega_0 = \\dot\\omega_0 = 0` and the
    base accelerating at :math:`-g_0`: for a revolute joint
    :math:`\\omega_i = R_i^T(\\omega_{i-1} + \\dot q_i\\hat z)`,
    :math:`\\dot\\omega_i = R_i^T(\\dot\\omega_{i-1} + \\dot q_i\\,\\omega_{i-1}\\times\\hat z)`,
    :math:`a_i = R_i^Ta_{i-1} + \\dot\\omega_i\\times r_i + \\omega_i\\times(\\omega_i\\times r_i)`;
    for a prismatic one the rotation is the parent's and
    :math:`a_i = R_i^T[a_{i-1} + \\dot\\omega_{i-1}\\times p_i + \\omega_{i-1}\\times
    (\\omega_{i-1}\\times p_i) + 2\\dot q_i\\,\\omega_{i-1}\\times\\hat z]`. With the barycentric
    parameters of link :math:`i` in its frame (mass :math:`m`, first moment :math:`h = mc`,
    inertia :math:`I_O` about the frame's origin), its force and moment there are
    :math:`f = ma_i + \\dot\\omega_i\\times h + \\omega_i\\times(\\omega_i\\times h)`,
    :math:`n = I_O\\dot\\omega_i + \\omega_i\\times I_O\\omega_i + h\\times a_i`. Inwards,
    :math:`F_i = f_i + R_{i+1}F_{i+1}`, :math:`N_i = n_i + R_{i+1}N_{i+1} + p_{i+1}\\times
    R_{i+1}F_{i+1}`, and the joint's force along its axis :math:`R_i^T\\hat z = (0,
    \\sin\\alpha_i, \\cos\\alpha_i)`: :math:`h_i = R_i^T\\hat z\\cdot(N_i + r_i\\times F_i)`
    (revolute) or :math:`R_i^T\\hat z\\cdot F_i` (prismatic).

    ``param(expr)`` names a parameter-only quantity (a barycentric parameter, a DH length
    or the gravity): the kernels read it from their parameter vector, computed once. With
    ``ddq`` (the symbols of :math:`\\ddot q`) the recursion is the whole inverse dynamics
    :math:`\\tau = M(q)\\ddot q + S(q, \\dot q)\\dot q + g(q)`: :math:`\\ddot q_i\\hat z` joins
    :math:`\\dot\\omega` (revolute) or the acceleration (prismatic) before the rotation.
    """
    stmts: list = []

    def let(e):
        e = sp.sympify(e)
        if e.is_Atom:
            return e
        sym = sp.Symbol(f"ne{len(stmts)}")
        stmts.append((sym, e))
        return sym

    def lets(v):
        return [let(x) for x in v]

    def cross(a, b):
        return lets([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])

    def add(*vs):
        return lets([sum((v[k] for v in vs), sp.S.Zero) for k in range(3)])

    def scale(c, v):
        return lets([c * x for x in v])

    def matvec(R, v):
        return lets([sum((R[r][k] * v[k] for k in range(3)), sp.S.Zero) for r in range(3)])

    def tmatvec(R, v):
        return lets([sum((R[k][r] * v[k] for k in range(3)), sp.S.Zero) for r in range(3)])

    z, zero = [sp.S.Zero, sp.S.Zero, sp.S.One], [sp.S.Zero] * 3
    n = len(rows)
    R, P, r_in = [], [], []
    for i, row in enumerate(rows, 1):
        ca, sa = sp.sympify(row.cos_alpha), sp.sympify(row.sin_alpha)
        a, d = param(sp.sympify(row.a).xreplace(pmap)), param(sp.sympify(row.d).xreplace(pmap))
        if row.kind == "R":
            si, ci = sp.Symbol(f"s_{i}"), sp.Symbol(f"c_{i}")
            ct = let(ci * row.cos_theta - si * row.sin_theta)
            st = let(si * row.cos_theta + ci * row.sin_theta)
        else:
            ct, st = sp.sympify(row.cos_theta), sp.sympify(row.sin_theta)
            d = let(sp.Symbol(f"qp_{i}") + d)
        R.append([[ct, let(-st * ca), let(st * sa)], [st, let(ct * ca), let(-ct * sa)],
                  [sp.S.Zero, sa, ca]])
        P.append([let(a * ct), let(a * st), d])
        r_in.append([a, let(d * sa), let(d * ca)])
    g0 = [param(sp.sympify(x).xreplace(pmap)) for x in gravity]
    w, dw, acc = zero, zero, lets([-x for x in g0])
    fs, ns = [], []
    for i, (row, link) in enumerate(zip(rows, links)):
        dq = sp.Symbol(f"dq_{i + 1}")
        kick = zero if ddq is None else scale(ddq[i], z)  # q̈_i ẑ
        if row.kind == "R":
            w_new = tmatvec(R[i], add(w, scale(dq, z)))
            dw_new = tmatvec(R[i], add(dw, kick, scale(dq, cross(w, z))))
            acc = add(tmatvec(R[i], acc), cross(dw_new, r_in[i]),
                      cross(w_new, cross(w_new, r_in[i])))
        else:
            w_new, dw_new = tmatvec(R[i], w), tmatvec(R[i], dw)
            acc = tmatvec(R[i], add(acc, cross(dw, P[i]), cross(w, cross(w, P[i])),
                                    scale(2 * dq, cross(w, z)), kick))
        w, dw = w_new, dw_new
        m = sp.sympify(link.mass).xreplace(pmap)
        c = [sp.sympify(x).xreplace(pmap) for x in link.com]
        Ic = [[sp.sympify(link.inertia[r][k]).xreplace(pmap) for k in range(3)] for r in range(3)]
        cc = sum((x * x for x in c), sp.S.Zero)
        h = [param(sp.expand(m * x)) for x in c]
        IO = [[param(sp.expand(Ic[r][k] + m * ((cc if r == k else 0) - c[r] * c[k])))
               for k in range(3)] for r in range(3)]
        m = param(m)
        fs.append(add(scale(m, acc), cross(dw, h), cross(w, cross(w, h))))
        ns.append(add(matvec(IO, dw), cross(w, matvec(IO, w)), cross(h, acc)))
    F, N, out = zero, zero, [None] * n
    for i in range(n - 1, -1, -1):
        if i == n - 1:
            F, N = fs[i], ns[i]
        else:
            RF = matvec(R[i + 1], F)
            F, N = add(fs[i], RF), add(ns[i], matvec(R[i + 1], N), cross(P[i + 1], RF))
        axis = [sp.S.Zero, R[i][2][1], R[i][2][2]]
        moment = add(N, cross(r_in[i], F)) if rows[i].kind == "R" else F
        out[i] = sum((axis[k] * moment[k] for k in range(3)), sp.S.Zero)
    return stmts, out


def module_source(d: Any, *, name: str, key: str, joint_types: Sequence[str],
                  parameters: Sequence[sp.Symbol], friction: Sequence[tuple[int, sp.Symbol]],
                  coefficient_symbols: Sequence[sp.Symbol], chain: tuple) -> str:
    """Python source of the generated module of the derivation ``d`` (a
    :class:`~.derivation._Derivation`): ``META``, numpy functions ``v_*`` and kernels
    ``k_*`` of every term, in the physical ``parameters`` (the vector ``p``); ``chain``
    is ``(rows, links, gravity)`` of the DH chain, for the Newton–Euler kernels."""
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
    hoist = {}  # parameter-only quantities: named a_{r+1}, a_{r+2}, …

    def param(e):
        if e.is_number:
            return e
        if e not in hoist:
            hoist[e] = sp.Symbol(f"a_{r + len(hoist) + 1}")
        return hoist[e]

    # the plant's terms in one kernel (shared sines and cosines): M(q) row-major in
    # out[0:n*n] from its closed form, h = S(q, dq) dq + g(q) in out[n*n:n*n+n] by
    # Newton–Euler (fewer operations than the sum of the Christoffel terms); and
    # τ = M q̈ + S q̇ + g (no friction) by one Newton–Euler pass (both recursions run here,
    # so their parameter-only quantities are hoisted before k_coefficients is written)
    statements, h = _newton_euler(*chain, pmap, param)
    inverse = _newton_euler(*chain, pmap, param, [sp.Symbol(f"ddq_{i + 1}") for i in range(n)])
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
        "hoisted_quantities": len(hoist),
    }
    src = [f'"""Generated by roboctrl.models.symbolic for {name!r}; do not edit."""',
           "import math", "", "import numpy as np", "", f"META = {meta!r}", ""]
    P = len(parameters)
    for nm, (args, targets, shape, shape_args) in specs.items():
        for style, prefix in (("numpy", "v_"), ("kernel", "k_")):
            hoisted = P if style == "kernel" and nm != "coefficients" else None
            if style == "kernel" and nm == "coefficients":  # then the hoisted quantities
                targets = targets + [((r + k,), e) for k, e in enumerate(hoist)]
                shape = (r + len(hoist),)
            src.append(_emit(prefix + nm, args, targets, coefs=coefs, style=style,
                             out_shape=shape, shape_args=shape_args, hoisted=hoisted))
    src.append(_emit("k_dynamics", ["q", "dq", "p"], dynamics, coefs=coefs, style="kernel",
                     out_shape=(n * n + n,), shape_args=[], hoisted=P, statements=statements))
    stmts, tau = inverse
    src.append(_emit("k_inverse_dynamics", ["q", "dq", "ddq", "p"],
                     [((i,), tau[i]) for i in range(n)], coefs=coefs, style="kernel",
                     out_shape=(n,), shape_args=[], hoisted=P, statements=stmts))
    return "\n".join(src)
