"""The polynomial ring of the derivation: polynomials in :math:`s_i = \\sin q_i`,
:math:`c_i = \\cos q_i` (revolute joints) and :math:`q_i` (prismatic), kept reduced modulo
:math:`s_i^2 + c_i^2 = 1` (:math:`s_i^2 \\to 1 - c_i^2`), so that distinct monomials are
linearly independent functions; their derivatives in :math:`q`; and their grouping into
SymPy expressions for code generation.
"""

from __future__ import annotations

import math

import sympy as sp


class _Trig:
    """Reduction and differentiation of polynomials in (s_i, c_i, q_i) of one ring."""

    def __init__(self, R, kinds, offset=0):
        self.R = R
        self.kinds = kinds
        # indices in the ring's generators: revolute i -> (s, c); prismatic -> (q,)
        self.idx = []
        k = offset
        for kind in kinds:
            if kind == "R":
                self.idx.append((k, k + 1))
                k += 2
            else:
                self.idx.append((k,))
                k += 1
        self.rev = [ix for ix in self.idx if len(ix) == 2]

    def reduce(self, f):
        """Rewrite every :math:`s_i^2` as :math:`1 - c_i^2` (canonical form)."""
        R = self.R
        if not any(m[s] >= 2 for m in f for s, _ in self.rev):
            return f
        out = {}
        for mon, coef in f.items():
            terms = {mon: coef}
            for s, c in self.rev:
                if mon[s] < 2:
                    continue
                new = {}
                for m2, c2 in terms.items():
                    e = m2[s]
                    base = list(m2)
                    base[s] = e % 2
                    # (1 - c^2)^(e//2) expanded by the binomial theorem
                    kk = e // 2
                    for j in range(kk + 1):
                        mm = list(base)
                        mm[c] += 2 * j
                        mm = tuple(mm)
                        val = c2 * math.comb(kk, j) * (-1) ** j
                        new[mm] = new.get(mm, 0) + val
                terms = new
            for m2, c2 in terms.items():
                out[m2] = out.get(m2, 0) + c2
        return R({m: v for m, v in out.items() if v != 0})

    def dq(self, f, j):
        """:math:`\\partial f/\\partial q_j` (chain rule through s_j, c_j)."""
        ix = self.idx[j]
        gens = self.R.gens
        if len(ix) == 1:
            return f.diff(gens[ix[0]])
        s, c = gens[ix[0]], gens[ix[1]]
        return self.reduce(f.diff(s) * c - f.diff(c) * s)


def _grouped_expr(f, syms, levels):
    """SymPy expression of a ring element, factored by the generators of ``levels``.

    ``levels`` are lists of generator indices; terms are grouped by their exponents of the
    first list (e.g. the velocities), then of the next (the coefficients :math:`a_k`):
    sum over velocity monomials of (sum over coefficient monomials of P(s, c)),
    faster to print, to CSE and to evaluate than the expanded sum.
    """
    def build(items, lv):
        if not lv:
            return sp.Add(*[sp.Mul(sp.Rational(int(c.numerator), int(c.denominator)),
                                   *[syms[i] ** e for i, e in enumerate(m) if e])
                            for m, c in items])
        idx = lv[0]
        groups = {}
        for m, c in items:
            key = tuple(m[i] for i in idx)
            rest = list(m)
            for i in idx:
                rest[i] = 0
            groups.setdefault(key, []).append((tuple(rest), c))
        out = []
        for key, sub in groups.items():
            mono = sp.Mul(*[syms[i] ** e for i, e in zip(idx, key) if e])
            out.append(mono * build(sub, lv[1:]))
        return sp.Add(*out)

    return build(list(f.items()), list(levels)) if f else sp.S.Zero


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u, v):
    return [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]


def _matT_vec(Rm, v):
    return [Rm[0][i] * v[0] + Rm[1][i] * v[1] + Rm[2][i] * v[2] for i in range(3)]

