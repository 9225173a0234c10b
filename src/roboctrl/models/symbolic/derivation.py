"""The derivation proper: kinematics, M, S, g, the minimal coefficients and the regressor.

Every kinematic quantity is a polynomial of the ring of :mod:`.ring`. The dynamics are
linear in the barycentric parameters of each link :math:`(m_i,\\ m_i r_{ci},\\ I_{O,i} =
I_{c,i} + m_i(r^T r E - r r^T))`, expressed in the frame of the link, and

.. math::

    M = \\sum_i m_i J_{Oi}^T J_{Oi} + 2\\,\\mathrm{sym}(J_{Oi}^T R_i S(m_i r_{ci})^T R_i^T
        J_{\\omega i}) + J_{\\omega i}^T R_i I_{O,i} R_i^T J_{\\omega i}

(formulary §8). The coefficients of the monomials of :math:`M` (upper triangle, row by row)
and of :math:`g` are polynomials in the physical parameters; a maximal linearly independent
subset of them (exact rational elimination, in that order) is the coefficient vector
:math:`a`, and every entry is rewritten as :math:`M = \\sum_k a_k M_k(q)`,
:math:`g = \\sum_k a_k g_k(q)`. The Christoffel symbols, :math:`S` (formulary §9) and the
regressor :math:`Y` (formulary §12) follow by exact differentiation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import sympy as sp
from sympy import QQ
from sympy.polys.rings import ring as _poly_ring

from ...errors import ModelError
from .ring import _cross, _dot, _grouped_expr, _matT_vec, _Trig

DERIVATIONS = [0]
"""Number of symbolic derivations run in this process (a one-element list; for tests)."""


@dataclass(frozen=True)
class _Derivation:
    """Everything :func:`derive` computes, as SymPy expressions in internal symbols."""

    coef_exprs: tuple  # a_k in physical parameters
    M: sp.Matrix  # in a_k and s_i, c_i, qp_i
    christoffel: tuple  # c[i][j][k]
    S: sp.Matrix
    g: sp.Matrix
    dg: sp.Matrix
    Y: sp.Matrix
    U: sp.Expr  # in physical parameters
    pose: sp.Matrix
    geo_jac: sp.Matrix
    p: sp.Matrix
    J: sp.Matrix
    Jdot: sp.Matrix
    planar: bool
    c: sp.Matrix = None


def _state_names(kinds):
    names = []
    for i, kind in enumerate(kinds, 1):
        names += [f"s_{i}", f"c_{i}"] if kind == "R" else [f"qp_{i}"]
    return names


def _run_derivation(rows, links, gravity, phys, friction_syms):
    DERIVATIONS[0] += 1
    n = len(rows)
    kinds = [r.kind for r in rows]
    state = [sp.Symbol(s) for s in _state_names(kinds)]
    # -- barycentric parameters per link (expressions in the physical symbols)
    pis, pi_syms = [], []
    for i, L in enumerate(links):
        m, c = L.mass, sp.Matrix(L.com)
        Ic = sp.Matrix(L.inertia)
        h = m * c
        Io = Ic + m * ((c.T * c)[0, 0] * sp.eye(3) - c * c.T)
        vals = {"m": m, "hx": h[0], "hy": h[1], "hz": h[2]}
        for (r, cc), nm in {(0, 0): "xx", (0, 1): "xy", (0, 2): "xz", (1, 1): "yy",
                            (1, 2): "yz", (2, 2): "zz"}.items():
            vals["I" + nm] = Io[r, cc]
        entry = {}
        for nm, v in vals.items():
            v = sp.expand(v)
            if v != 0:
                s = sp.Symbol(f"pi_{nm}{i + 1}")
                entry[nm] = s
                pis.append((s, v))
                pi_syms.append(s)
        links[i] = entry
    theta = sorted({s for r in rows for e in (r.a, r.d) for s in e.free_symbols}
                   | {s for g in gravity for s in sp.sympify(g).free_symbols}, key=str)
    D, *_ = _poly_ring(state + theta + pi_syms, QQ)
    T = _Trig(D, kinds)
    Dg = dict(zip(state + theta + pi_syms, D.gens))

    def lift(expr):
        try:
            return D.from_expr(sp.sympify(expr)) if expr != 0 else D.zero
        except (ValueError, sp.PolificationFailed, sp.CoercionFailed) as exc:
            raise ModelError(f"expected a polynomial in the parameters, got {expr}") from exc

    def pi_of(i, nm):
        s = links[i].get(nm)
        return Dg[s] if s is not None else D.zero

    # -- forward kinematics, frame by frame
    Rm = [[D.one, D.zero, D.zero], [D.zero, D.one, D.zero], [D.zero, D.zero, D.one]]
    o = [D.zero, D.zero, D.zero]
    frames = [(Rm, o)]
    for i, r in enumerate(rows):
        if r.kind == "R":
            s, c = D.gens[T.idx[i][0]], D.gens[T.idx[i][1]]
            ct = c * r.cos_theta - s * r.sin_theta
            st = s * r.cos_theta + c * r.sin_theta
            d = lift(r.d)
        else:
            ct, st = D(r.cos_theta), D(r.sin_theta)
            d = D.gens[T.idx[i][0]] + lift(r.d)
        a, ca, sa = lift(r.a), r.cos_alpha, r.sin_alpha
        A = [[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [D.zero, D(sa), D(ca)]]
        pA = [a * ct, a * st, d]
        Rn = [[T.reduce(sum((Rm[x][k] * A[k][y] for k in range(3)), D.zero)) for y in range(3)]
              for x in range(3)]
        on = [T.reduce(o[x] + sum((Rm[x][k] * pA[k] for k in range(3)), D.zero))
              for x in range(3)]
        Rm, o = Rn, on
        frames.append((Rm, o))
    # -- inertia matrix, link by link, in the link frame
    Mm = [[D.zero] * n for _ in range(n)]
    U = D.zero
    gvec = [lift(gc) for gc in gravity]
    for i in range(n):
        Ri, oi = frames[i + 1]
        Jv, Jw = [], []
        for j in range(i + 1):
            Rz, oz = frames[j]
            z = [Rz[0][2], Rz[1][2], Rz[2][2]]
            if kinds[j] == "R":
                Jv.append([T.reduce(x) for x in _cross(z, [oi[k] - oz[k] for k in range(3)])])
                Jw.append(z)
            else:
                Jv.append(z)
                Jw.append([D.zero] * 3)
        vl = [[T.reduce(x) for x in _matT_vec(Ri, v)] for v in Jv]
        wl = [[T.reduce(x) for x in _matT_vec(Ri, w)] for w in Jw]
        m = pi_of(i, "m")
        h = [pi_of(i, "hx"), pi_of(i, "hy"), pi_of(i, "hz")]
        Io = [[pi_of(i, "I" + "xyz"[min(r, c)] + "xyz"[max(r, c)]) for c in range(3)]
              for r in range(3)]
        wxh = [_cross(w, h) for w in wl]
        Iw = [[sum((Io[r][c] * w[c] for c in range(3)), D.zero) for r in range(3)] for w in wl]
        for j in range(i + 1):
            for k in range(j, i + 1):
                e = m * _dot(vl[j], vl[k]) + _dot(vl[j], wxh[k]) + _dot(vl[k], wxh[j])
                e += _dot(wl[j], Iw[k])
                Mm[j][k] = T.reduce(Mm[j][k] + e)
        # potential energy -g^T (m o + R h)
        Rh = [sum((Ri[x][k] * h[k] for k in range(3)), D.zero) for x in range(3)]
        U -= sum((gvec[x] * (m * oi[x] + Rh[x]) for x in range(3)), D.zero)
    U = T.reduce(U)
    gq = [T.dq(U, j) for j in range(n)]
    for j in range(n):
        for k in range(j):
            Mm[j][k] = Mm[k][j]

    # -- coefficient forms: split each entry into (state monomial) x (parameter polynomial)
    phys_syms = list(phys)
    P, *_ = _poly_ring(phys_syms, QQ) if phys_syms else _poly_ring([sp.Symbol("_none")], QQ)
    Pg = dict(zip(phys_syms, P.gens))
    nst = len(state)
    par_gens_P = []
    for s in theta:
        par_gens_P.append(Pg[s] if s in Pg else P.from_expr(s))
    for _s, v in pis:
        par_gens_P.append(P.from_expr(v) if v.free_symbols else P(v))

    cache_pow = {}

    def param_poly(expo):
        key = expo
        if key not in cache_pow:
            val = P.one
            for g_, e in zip(par_gens_P, expo):
                if e:
                    val = val * g_**e
            cache_pow[key] = val
        return cache_pow[key]

    def split(f):
        out = {}
        for mon, coef in f.items():
            sm, pm = mon[:nst], mon[nst:]
            out[sm] = out.get(sm, P.zero) + param_poly(pm) * coef
        return {k: v for k, v in out.items() if v != 0}

    entries = [("M", j, k) for j in range(n) for k in range(j, n)] + [("g", j, 0) for j in range(n)]
    splits = {}
    cand = []
    for e in entries:
        f = Mm[e[1]][e[2]] if e[0] == "M" else gq[e[1]]
        sp_ = split(f)
        splits[e] = sp_
        for mon in sorted(sp_, key=lambda m: (sum(m), tuple(-x for x in m))):
            cand.append((e, mon, sp_[mon]))
    # exact elimination: basis vectors with pivot monomial and their combination in a_k
    basis = []  # (pivot, vec dict, comb dict k->coef)
    coef_polys = []
    beta = {}

    def reduce_vec(v):
        v = dict(v)
        comb = {}
        for piv, b, bc in basis:
            x = v.get(piv)
            if x:
                for mm, val in b.items():
                    nv = v.get(mm, 0) - x * val
                    if nv:
                        v[mm] = nv
                    else:
                        v.pop(mm, None)
                for kk, val in bc.items():
                    comb[kk] = comb.get(kk, 0) + x * val
        return v, comb

    for e, mon, poly in cand:
        v, comb = reduce_vec(dict(poly.items()))
        if not v:
            beta[(e, mon)] = comb
            continue
        # new coefficient: the form itself, positive leading term; integer forms lose
        # their content (2 m2 l1 dc2 -> a2 = m2 l1 dc2); long rationals (inexact data)
        # are scaled to a unit largest coefficient
        vals = list(poly.values())
        sign = 1 if poly.LC > 0 else -1
        if all(x.denominator == 1 for x in vals):
            scale = QQ(math.gcd(*[int(x) for x in vals])) * sign
        else:
            scale = QQ(sign)
            big = max(abs(x) for x in vals)
            if not QQ(1, 10**6) <= big <= 10**6 or max(x.denominator for x in vals) > 10**12:
                scale = big * sign
        k = len(coef_polys)
        coef_polys.append(poly * (1 / scale) if scale != 1 else poly)
        # basis vector: residual v = poly - sum comb a  ==  scale a_k - sum comb a
        comb_new = {kk: -val for kk, val in comb.items()}
        comb_new[k] = comb_new.get(k, 0) + scale
        piv = max(v, key=lambda mm: (mm != (), mm))
        pv = v[piv]
        basis.append((piv, {mm: val / pv for mm, val in v.items()},
                      {kk: val / pv for kk, val in comb_new.items() if val}))
        beta[(e, mon)] = {k: scale}
    r = len(coef_polys)
    a_syms = [sp.Symbol(f"a_{k + 1}") for k in range(r)]
    nf = len(friction_syms)
    dq = [sp.Symbol(f"dq_{i + 1}") for i in range(n)]
    dqr = [sp.Symbol(f"dqr_{i + 1}") for i in range(n)]
    ddqr = [sp.Symbol(f"ddqr_{i + 1}") for i in range(n)]
    theta_dh = sorted({s for rr in rows for e in (rr.a, rr.d) for s in e.free_symbols}, key=str)
    E, *_ = _poly_ring(state + dq + dqr + ddqr + a_syms + theta_dh, QQ)
    TE = _Trig(E, kinds)
    Eg = dict(zip(state + dq + dqr + ddqr + a_syms + theta_dh, E.gens))
    Ea = [Eg[s] for s in a_syms]

    def rebuild(e):
        f = E.zero
        pad = (0,) * (len(E.gens) - nst)
        for mon in splits[e]:
            comb = beta[(e, mon)]
            term = E({mon + pad: QQ(1)})
            f += term * sum((Ea[kk] * val for kk, val in comb.items()), E.zero)
        return f

    Ma = [[None] * n for _ in range(n)]
    for j in range(n):
        for k in range(j, n):
            Ma[j][k] = Ma[k][j] = rebuild(("M", j, k))
    ga = [rebuild(("g", j, 0)) for j in range(n)]
    dM = [[[TE.dq(Ma[i][j], k) for k in range(n)] for j in range(n)] for i in range(n)]
    half = QQ(1, 2)
    chris = [[[(dM[i][j][k] + dM[i][k][j] - dM[j][k][i]) * half for k in range(n)]
              for j in range(n)] for i in range(n)]
    Edq = [Eg[s] for s in dq]
    Edqr = [Eg[s] for s in dqr]
    Eddqr = [Eg[s] for s in ddqr]
    Sm = [[sum((chris[i][j][k] * Edq[k] for k in range(n)), E.zero) for j in range(n)]
          for i in range(n)]
    tau = [sum((Ma[i][j] * Eddqr[j] + Sm[i][j] * Edqr[j] for j in range(n)), E.zero) + ga[i]
           for i in range(n)]
    Y = [[tau[i].diff(Ea[k]) for k in range(r)] for i in range(n)]
    dg = [[TE.dq(ga[i], j) for j in range(n)] for i in range(n)]

    # -- kinematics in E
    def to_E(f):
        out = E.zero
        names = [str(g_) for g_ in D.gens]
        pos = {str(g_): ix for ix, g_ in enumerate(E.gens)}
        for mon, coef in f.items():
            mm = [0] * len(E.gens)
            for ix, ex in enumerate(mon):
                if ex:
                    mm[pos[names[ix]]] += ex
            out += E({tuple(mm): coef})
        return out

    Rn, on = frames[-1]
    planar = all(k == "R" for k in kinds) and all(
        Rz[0][2] == 0 and Rz[1][2] == 0 for Rz, _ in frames)
    planar = planar and all(f == D.zero or all(m[:nst] == (0,) * nst for m in f)
                            for f in [on[2]])
    pos_E = [to_E(x) for x in on]
    pvec = pos_E[:2] if planar else pos_E
    Jm = [[TE.dq(x, j) for j in range(n)] for x in pvec]
    Jd = [[sum((TE.dq(Jm[i][j], k) * Edq[k] for k in range(n)), E.zero) for j in range(n)]
          for i in range(len(pvec))]
    geo = [[None] * n for _ in range(6)]
    for j in range(n):
        Rz, oz = frames[j]
        z = [Rz[0][2], Rz[1][2], Rz[2][2]]
        if kinds[j] == "R":
            v = [T.reduce(x) for x in _cross(z, [on[k] - oz[k] for k in range(3)])]
            w = z
        else:
            v, w = z, [D.zero] * 3
        for x in range(3):
            geo[x][j] = to_E(v[x])
            geo[3 + x][j] = to_E(w[x])
    pose = [[to_E(Rn[x][y]) for y in range(3)] + [to_E(on[x])] for x in range(3)]
    pose.append([E.zero, E.zero, E.zero, E.one])

    Esyms = list(E.symbols)
    vel = [ix for ix, g_ in enumerate(Esyms) if g_.name.startswith(("dq_", "dqr_", "ddqr_"))]
    coef_ix = [ix for ix, g_ in enumerate(Esyms) if g_.name.startswith("a_")]
    ex = lambda f: _grouped_expr(f, Esyms, [vel, coef_ix])
    cvec = [sum((Sm[i][j] * Edq[j] for j in range(n)), E.zero) for i in range(n)]
    mat = lambda rows_: sp.Matrix([[ex(f) for f in row] for row in rows_])
    coef_exprs = tuple(cp.as_expr() for cp in coef_polys)
    Y_m = mat(Y)
    if nf:
        fcols = sp.zeros(n, nf)
        for col, (i, _) in enumerate(friction_syms):
            fcols[i, col] = sp.Symbol(f"dqr_{i + 1}")
        Y_m = Y_m.row_join(fcols)
        coef_exprs = coef_exprs + tuple(fv for _, fv in friction_syms)
    # potential energy in physical parameters
    Uphys = sp.S.Zero
    for mon, coef in U.items():
        term = sp.Mul(*[g_**e for g_, e in zip(state, mon[:nst]) if e])
        Uphys += term * param_poly(mon[nst:]).as_expr() * coef
    return _Derivation(
        coef_exprs=coef_exprs,
        M=mat(Ma),
        christoffel=tuple(tuple(tuple(ex(f) for f in rowk) for rowk in rowj) for rowj in chris),
        S=mat(Sm),
        c=sp.Matrix([ex(f) for f in cvec]),
        g=sp.Matrix([ex(f) for f in ga]),
        dg=mat(dg),
        Y=Y_m,
        U=sp.expand(Uphys),
        pose=mat(pose),
        geo_jac=mat(geo),
        p=sp.Matrix([ex(f) for f in pvec]),
        J=mat(Jm),
        Jdot=mat(Jd),
        planar=planar,
    )

