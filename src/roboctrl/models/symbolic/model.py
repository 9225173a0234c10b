"""Symbolic modelling: from a Denavit–Hartenberg table to M, S, g, the regressor and code.

:func:`derive` takes a serial arm of revolute and prismatic joints (standard DH,
:mod:`roboctrl.models.robots` conventions) and returns a frozen :class:`SymbolicModel`
holding, in SymPy form, the inertia matrix (formulary §8, kinetic energy
:math:`T = \\tfrac12 \\dot q^T M(q) \\dot q`), the Christoffel symbols and the
factorisation (formulary §9; corrections "Planar 2R")

.. math::

    c_{ijk} = \\tfrac12\\Big(\\frac{\\partial M_{ij}}{\\partial q_k}
        + \\frac{\\partial M_{ik}}{\\partial q_j} - \\frac{\\partial M_{jk}}{\\partial q_i}\\Big),
    \\qquad S_{ij}(q, \\dot q) = \\sum_k c_{ijk}\\,\\dot q_k ,

the gravity torque :math:`g(q) = (\\partial U_g/\\partial q)^T` with
:math:`U_g = -\\sum_i m_i\\, g_0^T p_{ci}(q)`, the direct kinematics :math:`p(q)`, the
Jacobian :math:`J = \\partial p/\\partial q` and :math:`\\dot J(q, \\dot q)`, and the linear
parametrisation (formulary §12)

.. math::

    Y(q, \\dot q, \\dot q_r, \\ddot q_r)\\, a = M(q)\\ddot q_r + S(q, \\dot q)\\dot q_r + g(q)
        [+ F_v \\dot q_r]

with a **minimal** vector :math:`a` of dynamic coefficients, each an explicit polynomial in
the physical parameters (for the planar 2R of the course: :math:`a_1 \\dots a_5`).

How it is derived (fast: the UR5 takes seconds)
-----------------------------------------------
Every kinematic quantity is a polynomial in :math:`s_i = \\sin q_i`, :math:`c_i = \\cos q_i`
(revolute) or :math:`q_i` (prismatic), kept reduced modulo :math:`s_i^2 + c_i^2 = 1`
(:math:`s_i^2 \\to 1 - c_i^2`), so that distinct monomials are linearly independent
functions. The dynamics are linear in the barycentric parameters of each link
:math:`(m_i,\\ m_i r_{ci},\\ I_{O,i} = I_{c,i} + m_i(r^T r E - r r^T))`, expressed in the
frame of the link, and :math:`M = \\sum_i m_i J_{Oi}^T J_{Oi} + 2\\,\\mathrm{sym}(J_{Oi}^T
R_i S(m_i r_{ci})^T R_i^T J_{\\omega i}) + J_{\\omega i}^T R_i I_{O,i} R_i^T J_{\\omega i}`.
The coefficients of the monomials of :math:`M` (upper triangle, row by row) and of
:math:`g` are polynomials in the physical parameters; a maximal linearly independent
subset of them (exact rational elimination, in that order) is the coefficient vector
:math:`a`, and every entry is rewritten as :math:`M = \\sum_k a_k M_k(q)`,
:math:`g = \\sum_k a_k g_k(q)`. Because the monomials are independent functions and
:math:`(M, g)` determine the dynamics, the columns of :math:`Y` are linearly independent:
the vector is minimal.

Numbers in the table are made exact: lengths become decimal rationals, angles become
rational points of the unit circle (exact multiples of :math:`\\pi/2` exactly, others to
:math:`10^{-16}`), so cancellations are exact. Numeric link data become *parameters*
(symbols ``m1``, ``cx1``, ``Izz1`` … with default values); entries that are zero stay
structural zeros. A numeric gravity vector becomes :math:`g_0 u` with the unit direction
:math:`u` fixed and :math:`g_0` a parameter.

Kinematics: :attr:`SymbolicModel.p` / ``forward_kinematics`` is the origin of the last DH
frame, ``(x, y)`` for a *planar chain* (all joints revolute about axes parallel to the base
z, like :class:`~roboctrl.models.Planar2R`) and ``(x, y, z)`` otherwise; ``pose`` and
``geometric_jacobian`` give the full frame and :math:`[v; \\omega]` in the base frame.

Code generation
---------------
:meth:`SymbolicModel.numeric` generates Python source with common-subexpression
elimination (``sympy.cse``): vectorised numpy functions (leading batch axes) for the model
protocol, and scalar kernels (``math`` only, numba-compatible, outputs preallocated) for
the compiled fast path, see :meth:`GeneratedModel.compiled_kernels`. The physical
parameters travel in a vector ``p``. The source is cached on disk (directory
``$ROBOCTRL_CACHE``, default ``~/.cache/roboctrl``) under a hash of the model's structure,
so another process (or another parameter set of the same structure) does not derive again.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import math
import os
import re
import sys
import tempfile
import types
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from types import MappingProxyType

import numpy as np
import sympy as sp
from sympy import QQ
from sympy.polys.rings import ring as _poly_ring
from sympy.printing.pycode import PythonCodePrinter

from ..._validate import check_finite
from ...errors import DimensionError, ModelError, ParameterError
from ..base import ModelBase
from ..robots import CATALOG, DHRow, Link, RobotData

__all__ = [
    "derive",
    "derive_robot",
    "planar",
    "SymbolicModel",
    "GeneratedModel",
    "cache_dir",
    "DERIVATIONS",
]

_VERSION = "1"
DERIVATIONS = [0]
"""Number of symbolic derivations run in this process (a one-element list; for tests)."""

_RESERVED_PREFIXES = ("s_", "c_", "qp_", "dq_", "dqr_", "ddqr_", "pi_", "a_")


# ---------------------------------------------------------------------------------------
# input parsing
# ---------------------------------------------------------------------------------------
def _exact_number(x) -> sp.Expr:
    """A float or SymPy number as an exact rational (decimal expansion of its repr)."""
    if isinstance(x, sp.Basic):
        if x.is_Rational:
            return x
        x = float(x)
    x = float(x)
    if not math.isfinite(x):
        raise ModelError(f"expected finite numbers in the DH table, got {x!r}")
    return sp.Rational(repr(x))


def _length(name: str, x) -> sp.Expr:
    if isinstance(x, sp.Basic) and x.free_symbols:
        return sp.sympify(x)
    try:
        return _exact_number(x)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a number or a SymPy expression, got {x!r}") from exc


def _angle(name: str, x) -> tuple[sp.Rational, sp.Rational]:
    """Exact (cos, sin) of a numeric angle, as a rational point on the unit circle."""
    if isinstance(x, sp.Basic) and x.free_symbols:
        raise ModelError(
            f"{name}: expected a numeric angle (twists and joint offsets must be numbers), "
            f"got the symbolic {x}"
        )
    try:
        th = float(x)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a numeric angle, got {x!r}") from exc
    if not math.isfinite(th):
        raise ModelError(f"{name}: expected a finite angle, got {x!r}")
    k = th / (math.pi / 2)
    if abs(k - round(k)) < 1e-12:
        return [(1, 0), (0, 1), (-1, 0), (0, -1)][int(round(k)) % 4]
    th = math.remainder(th, 2 * math.pi)
    if abs(abs(th) - math.pi) < 1e-3:  # tan(th/2) large: use the complement
        c, s = _angle(name, th - math.copysign(math.pi, th))
        return (-c, -s)
    t = Fraction(math.tan(th / 2)).limit_denominator(10**16)
    t = sp.Rational(t.numerator, t.denominator)
    return ((1 - t**2) / (1 + t**2), 2 * t / (1 + t**2))


@dataclass(frozen=True)
class _Row:
    kind: str
    a: sp.Expr
    cos_alpha: sp.Rational
    sin_alpha: sp.Rational
    d: sp.Expr
    cos_theta: sp.Rational
    sin_theta: sp.Rational


def _parse_row(i: int, row) -> _Row:
    where = f"dh_table row {i + 1}"
    if isinstance(row, DHRow):
        vals = (row.joint_type, row.a, row.alpha, row.d, row.theta)
    elif isinstance(row, dict):
        unknown = set(row) - {"joint_type", "type", "a", "alpha", "d", "theta"}
        if unknown:
            raise ModelError(
                f"{where}: unknown key(s) {sorted(unknown)}; expected joint_type, a, alpha, "
                f"d, theta"
            )
        kind = row.get("joint_type", row.get("type"))
        try:
            vals = (kind, row["a"], row["alpha"], row["d"], row.get("theta", 0))
        except KeyError as exc:
            raise ModelError(f"{where}: missing key {exc}; expected joint_type, a, alpha, d"
                             f"[, theta]") from exc
    elif isinstance(row, (tuple, list)):
        if len(row) not in (4, 5):
            raise ModelError(
                f"{where}: expected (joint_type, a, alpha, d[, theta]) with 4 or 5 entries, "
                f"got {len(row)} entries: {tuple(row)!r}"
            )
        vals = tuple(row) + ((0,) if len(row) == 4 else ())
    else:
        raise ModelError(
            f"{where}: expected a DHRow, a dict or a tuple (joint_type, a, alpha, d[, theta]), "
            f"got {row!r}"
        )
    kind = vals[0].upper() if isinstance(vals[0], str) else vals[0]
    if kind not in ("R", "P"):
        raise ModelError(
            f"{where}: unknown joint type {vals[0]!r}; expected 'R' (revolute) or 'P' "
            f"(prismatic)"
        )
    ca, sa = _angle(f"{where}: alpha", vals[2])
    ct, st = _angle(f"{where}: theta", vals[4])
    return _Row(kind, _length(f"{where}: a", vals[1]), sp.S(ca), sp.S(sa),
                _length(f"{where}: d", vals[3]), sp.S(ct), sp.S(st))


@dataclass(frozen=True)
class _LinkSpec:
    mass: sp.Expr
    com: tuple[sp.Expr, sp.Expr, sp.Expr]
    inertia: tuple[tuple[sp.Expr, ...], ...]
    damping: sp.Expr


def _symbolic_link(i: int, friction: bool) -> _LinkSpec:
    k = i + 1
    m = sp.Symbol(f"m{k}")
    com = tuple(sp.Symbol(f"c{ax}{k}") for ax in "xyz")
    I = {n: sp.Symbol(f"I{n}{k}") for n in ("xx", "xy", "xz", "yy", "yz", "zz")}
    inertia = ((I["xx"], I["xy"], I["xz"]), (I["xy"], I["yy"], I["yz"]),
               (I["xz"], I["yz"], I["zz"]))
    return _LinkSpec(m, com, inertia, sp.Symbol(f"fv{k}") if friction else sp.S.Zero)


def _param(value, name: str, defaults: dict, structural_zeros: bool, what: str):
    """A link quantity: SymPy expressions stay; numbers become a named parameter."""
    if isinstance(value, sp.Basic) and value.free_symbols:
        return sp.sympify(value)
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what}: expected a number or a SymPy expression, got {value!r}") from exc
    if not math.isfinite(v):
        raise ModelError(f"{what}: expected a finite number, got {value!r}")
    if v == 0.0 and structural_zeros:
        return sp.S.Zero
    s = sp.Symbol(name)
    defaults[s] = v
    return s


def _parse_link(i: int, link, defaults: dict, structural_zeros: bool, friction) -> _LinkSpec:
    k, where = i + 1, f"links[{i}]"
    if isinstance(link, Link):
        mass, com, inertia, damping = link.mass, link.com, link.inertia, link.damping
    elif isinstance(link, dict):
        unknown = set(link) - {"mass", "com", "inertia", "damping"}
        if unknown:
            raise ModelError(f"{where}: unknown key(s) {sorted(unknown)}; expected mass, com, "
                             f"inertia, damping")
        sym = _symbolic_link(i, bool(friction))
        mass = link.get("mass", sym.mass)
        com = link.get("com", sym.com)
        inertia = link.get("inertia", sym.inertia)
        damping = link.get("damping", sym.damping)
    else:
        raise ModelError(f"{where}: expected a Link or a dict(mass=, com=, inertia=, damping=), "
                         f"got {link!r}")
    com = tuple(com) if isinstance(com, (tuple, list, sp.MatrixBase, np.ndarray)) else None
    if com is None or len(com) != 3:
        raise ModelError(f"{where}: com: expected 3 coordinates, got {link!r}")
    inertia = sp.Matrix(inertia) if not isinstance(inertia, sp.MatrixBase) else inertia
    if inertia.shape == (3, 1) or inertia.shape == (1, 3):
        inertia = sp.diag(*inertia)
    if inertia.shape != (3, 3):
        raise ModelError(f"{where}: inertia: expected a 3×3 tensor or 3 principal moments, got "
                         f"shape {inertia.shape}")
    def asym(r, c):
        dif = sp.simplify(sp.sympify(inertia[r, c] - inertia[c, r]))
        if dif.free_symbols:
            return True
        scale = max((abs(float(x)) for x in inertia if not sp.sympify(x).free_symbols),
                    default=0.0) or 1.0
        return abs(float(dif)) > 1e-12 * scale

    if any(asym(r, c) for r in range(3) for c in range(r)):
        raise ModelError(f"{where}: inertia: expected a symmetric tensor, got {inertia.tolist()}")
    m = _param(mass, f"m{k}", defaults, structural_zeros, f"{where}: mass")
    c = tuple(_param(x, f"c{ax}{k}", defaults, structural_zeros, f"{where}: com")
              for ax, x in zip("xyz", com))
    names = {(0, 0): "xx", (0, 1): "xy", (0, 2): "xz", (1, 1): "yy", (1, 2): "yz", (2, 2): "zz"}
    Iv = {rc: _param(inertia[rc], f"I{nm}{k}", defaults, structural_zeros, f"{where}: inertia")
          for rc, nm in names.items()}
    I = tuple(tuple(Iv[(min(r, cc), max(r, cc))] for cc in range(3)) for r in range(3))
    if friction is False:
        fv = sp.S.Zero
    else:
        fv = _param(damping, f"fv{k}", defaults, friction is None, f"{where}: damping")
    return _LinkSpec(m, c, I, fv)


def _parse_gravity(gravity, defaults: dict) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    try:
        vec = list(gravity)
    except TypeError as exc:
        raise ModelError(f"gravity: expected 3 components, got {gravity!r}") from exc
    if len(vec) != 3:
        raise ModelError(f"gravity: expected 3 components, got {len(vec)}: {gravity!r}")
    if any(isinstance(v, sp.Basic) and v.free_symbols for v in vec):
        return tuple(sp.sympify(v) for v in vec)
    g = check_finite("gravity", np.asarray(vec, dtype=float))
    norm = float(np.linalg.norm(g))
    if norm == 0.0:
        return (sp.S.Zero,) * 3
    g0 = sp.Symbol("g0")
    defaults[g0] = norm
    return tuple(g0 * _exact_number(x / norm) for x in g)


# ---------------------------------------------------------------------------------------
# polynomial machinery
# ---------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------
# the derivation proper
# ---------------------------------------------------------------------------------------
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


# ---------------------------------------------------------------------------------------
# code generation
# ---------------------------------------------------------------------------------------
class _Printer(PythonCodePrinter):
    """Plain Python arithmetic (no module functions are ever needed: polynomials only)."""

    def _print_Rational(self, expr):
        if abs(expr.p) >= 2**53 or expr.q >= 2**53:  # keep literals within int64 (numba)
            return repr(float(expr))
        return f"({expr.p}/{expr.q})" if expr.q != 1 else f"{expr.p}.0"

    def _print_Integer(self, expr):
        return repr(float(expr)) if abs(expr.p) >= 2**53 else f"{int(expr)}.0"


_PR = _Printer({"order": "none"})


def _code(expr) -> str:
    return _PR.doprint(expr)


@functools.lru_cache(maxsize=64)
def _cse(exprs):
    if not exprs:
        return [], []
    return sp.cse(list(exprs), symbols=sp.numbered_symbols("t"), optimizations=None,
                  order="none")


def _emit(name, args, targets, *, coefs, style, out_shape, shape_args):
    """Source of one function evaluating ``targets`` (list of (index, expr)).

    ``style`` is ``"kernel"`` (scalar ``math``, writes into a preallocated ``out``) or
    ``"numpy"`` (broadcasting over leading axes, returns a new array).
    """
    exprs = [e for _, e in targets]
    used = set().union(*[e.free_symbols for e in exprs]) if exprs else set()
    used_a = sorted((s for s in used if s.name.startswith("a_")), key=lambda s: int(s.name[2:]))
    a_exprs = [coefs[int(s.name[2:]) - 1] for s in used_a]
    used_p = set().union(used, *[e.free_symbols for e in a_exprs])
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
        lines.append(f"    {s.name} = {_code(e)}")
    repl, red = _cse(tuple(exprs))
    for s, e in repl:
        lines.append(f"    {s} = {_code(e)}")
    if style == "numpy":
        shp = ", ".join(f"{a}.shape[:-1]" for a in shape_args)
        lines.append(f"    shape = np.broadcast_shapes({shp})")
        lines.append(f"    out = np.zeros(shape + {tuple(out_shape)!r})")
        for (idx, _), e in zip(targets, red):
            if e != 0:
                sub = ", ".join(["..."] + [str(i) for i in idx])
                lines.append(f"    out[{sub}] = {_code(e)}")
        lines.append("    return out")
    else:
        for (idx, _), e in zip(targets, red):
            sub = ", ".join(str(i) for i in idx) or "0"
            lines.append(f"    out[{sub}] = {_code(e)}")
        lines.append("    return out")
    return "\n".join(lines) + "\n"


def cache_dir() -> Path:
    """Directory of the generated-code cache: ``$ROBOCTRL_CACHE`` or ``~/.cache/roboctrl``."""
    return Path(os.environ.get("ROBOCTRL_CACHE") or Path.home() / ".cache" / "roboctrl")


_MODULES: dict[str, object] = {}


def _import_file(path: Path, key: str):
    modname = f"roboctrl_generated_{key}"
    spec = importlib.util.spec_from_file_location(modname, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod  # numba and pickling look the module up by name
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------------------------------
# the symbolic model
# ---------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    """Hash of this file: a change of the generator invalidates the cached code."""
    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]


def _restore(path: str, key: str, values: tuple) -> GeneratedModel:
    """Unpickle a :class:`GeneratedModel` (e.g. in a dask worker): re-import its code."""
    mod = _MODULES.get(key)
    if mod is None:
        mod = _MODULES[key] = _import_file(Path(path), key)
    return GeneratedModel(mod, values)


def _canonical(x) -> str:
    """A stable text form of nested tuples, dataclasses and SymPy objects (for hashing)."""
    if isinstance(x, sp.Basic):
        return sp.srepr(x)
    if dataclasses.is_dataclass(x):
        return f"{type(x).__name__}(" + ",".join(
            _canonical(getattr(x, f.name)) for f in dataclasses.fields(x)) + ")"
    if isinstance(x, (tuple, list)):
        return "(" + ",".join(_canonical(v) for v in x) + ")"
    return repr(x)


def _display_map(kinds):
    out = {}
    for i, kind in enumerate(kinds, 1):
        q = sp.Symbol(f"q_{i}")
        if kind == "R":
            out[sp.Symbol(f"s_{i}")] = sp.sin(q)
            out[sp.Symbol(f"c_{i}")] = sp.cos(q)
        else:
            out[sp.Symbol(f"qp_{i}")] = q
        out[sp.Symbol(f"dq_{i}")] = sp.Symbol(f"qdot_{i}")
        out[sp.Symbol(f"dqr_{i}")] = sp.Symbol(f"qdot_r{i}")
        out[sp.Symbol(f"ddqr_{i}")] = sp.Symbol(f"qddot_r{i}")
    return out


@dataclass(frozen=True)
class SymbolicModel:
    """A serial arm derived symbolically; build it with :func:`derive`.

    Attributes
    ----------
    name : str
        A label (the robot's name when built from :class:`~roboctrl.models.robots.RobotData`).
    joint_types : tuple of str
        ``"R"`` or ``"P"`` per joint.
    parameters : tuple of sympy.Symbol
        The physical parameters (the entries of the vector ``p`` of the generated code).
    defaults : dict
        Default numeric value of each parameter that came with numbers, by name.

    The symbolic terms (SymPy, in :math:`q_i` and the coefficients :math:`a_k`) are
    derived on first use and then kept: :attr:`M`, :attr:`christoffel`, :attr:`S`,
    :attr:`c`, :attr:`g`, :attr:`kinetic_energy`, :attr:`potential_energy`, :attr:`p`,
    :attr:`J`, :attr:`J_dot`, :attr:`pose`, :attr:`geometric_jacobian`, :attr:`Y` and
    :attr:`coefficients` (each :math:`a_k` as its expression in the physical parameters).

    Examples
    --------
    >>> model = planar(2)
    >>> model.coefficients[sp.Symbol("a_2")]
    dc2*l1*m2
    >>> model.M[0, 1]
    a_2*cos(q_2) + a_3
    """

    name: str
    rows: tuple = field(repr=False)
    links: tuple = field(repr=False)
    gravity: tuple = field(repr=False)
    friction: tuple = field(repr=False)
    parameters: tuple = ()
    defaults: dict = field(default_factory=dict, compare=False)
    simplify: bool = field(default=True, repr=False)

    @classmethod
    def from_robot_data(cls, data: RobotData, **kw) -> SymbolicModel:
        """Derive from published robot data, e.g. ``SymbolicModel.from_robot_data(ur5())``.

        Same as :func:`derive` (keywords are passed on).
        """
        if not isinstance(data, RobotData):
            raise ModelError(f"data: expected a RobotData, got {type(data).__name__}")
        return derive(data, **kw)

    # -- structure -----------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.rows)

    @property
    def joint_types(self) -> tuple[str, ...]:
        return tuple(r.kind for r in self.rows)

    @functools.cached_property
    def key(self) -> str:
        """Hash of the structure (the cache key of the generated code; values excluded)."""
        parts = (self.rows, self.links, self.gravity, self.friction, self.parameters)
        h = hashlib.sha256((_VERSION + _source_hash() + _canonical(parts)).encode())
        return h.hexdigest()[:20]

    @functools.cached_property
    def _d(self) -> _Derivation:
        return _run_derivation(list(self.rows), list(self.links), self.gravity,
                               self.parameters, list(self.friction))

    def _show(self, expr):
        out = sp.sympify(expr).xreplace(_display_map(self.joint_types))
        if self.simplify and self.n <= 3:
            out = out.applyfunc(sp.trigsimp) if isinstance(out, sp.MatrixBase) else sp.trigsimp(out)
        return out

    # -- the symbols ---------------------------------------------------------------
    @property
    def q(self) -> tuple:
        """Joint coordinates :math:`q_i` as used in the displayed expressions."""
        return tuple(sp.Symbol(f"q_{i}") for i in range(1, self.n + 1))

    @property
    def dq(self) -> tuple:
        return tuple(sp.Symbol(f"qdot_{i}") for i in range(1, self.n + 1))

    @property
    def dq_r(self) -> tuple:
        return tuple(sp.Symbol(f"qdot_r{i}") for i in range(1, self.n + 1))

    @property
    def ddq_r(self) -> tuple:
        return tuple(sp.Symbol(f"qddot_r{i}") for i in range(1, self.n + 1))

    @property
    def coefficient_symbols(self) -> tuple:
        """The symbols :math:`a_k` (friction coefficients are the physical ``fv`` symbols)."""
        r = len(self._d.coef_exprs) - len(self.friction)
        return tuple(sp.Symbol(f"a_{k}") for k in range(1, r + 1)) + tuple(
            fv for _, fv in self.friction)

    # -- the terms -----------------------------------------------------------------
    @functools.cached_property
    def coefficients(self) -> dict:
        """The minimal dynamic coefficients: ``{a_k: expression in the physical parameters}``."""
        def tidy(e):  # g0*(dc1*m1 + l1*m2), but not 1569*(…)/40000000
            f = sp.factor_terms(e)
            return f if f.as_coeff_Mul()[0].is_Integer else sp.expand(e)

        return {s: tidy(e) for s, e in zip(self.coefficient_symbols, self._d.coef_exprs)}

    @functools.cached_property
    def M(self) -> sp.Matrix:
        """Inertia matrix :math:`M(q) = \\sum_k a_k M_k(q)`."""
        return self._show(self._d.M)

    @functools.cached_property
    def christoffel(self) -> sp.Array:
        """Christoffel symbols :math:`c_{ijk}` as an ``n×n×n`` array (index order i, j, k)."""
        return sp.Array([[[self._show(e) for e in rk] for rk in rj] for rj in self._d.christoffel])

    @functools.cached_property
    def S(self) -> sp.Matrix:
        """:math:`S(q, \\dot q)` with :math:`S_{ij} = \\sum_k c_{ijk}\\dot q_k`."""
        return self._show(self._d.S)

    @functools.cached_property
    def c(self) -> sp.Matrix:
        """Coriolis/centrifugal vector :math:`c(q, \\dot q) = S(q, \\dot q)\\dot q`."""
        return self._show(sp.expand(self._d.S * sp.Matrix(
            [sp.Symbol(f"dq_{i}") for i in range(1, self.n + 1)])))

    @functools.cached_property
    def g(self) -> sp.Matrix:
        """Gravity vector :math:`g(q)`."""
        return self._show(self._d.g)

    @functools.cached_property
    def kinetic_energy(self) -> sp.Expr:
        """:math:`T = \\tfrac12 \\dot q^T M(q)\\dot q`."""
        dq = sp.Matrix(self.dq)
        return sp.expand((dq.T * self.M * dq)[0, 0] / 2)

    @functools.cached_property
    def potential_energy(self) -> sp.Expr:
        """:math:`U_g(q)` in the physical parameters (zero at the base configuration of the masses)."""
        return self._show(self._d.U)

    @functools.cached_property
    def p(self) -> sp.Matrix:
        """Direct kinematics: origin of the last DH frame ((x, y) for planar chains)."""
        return self._show(self._d.p)

    @functools.cached_property
    def J(self) -> sp.Matrix:
        """Analytic Jacobian :math:`J(q) = \\partial p/\\partial q`."""
        return self._show(self._d.J)

    @functools.cached_property
    def J_dot(self) -> sp.Matrix:
        """:math:`\\dot J(q, \\dot q) = \\sum_k \\partial J/\\partial q_k\\,\\dot q_k`."""
        return self._show(self._d.Jdot)

    @functools.cached_property
    def pose(self) -> sp.Matrix:
        """Homogeneous transform :math:`T^0_n(q)` of the last DH frame."""
        return self._show(self._d.pose)

    @functools.cached_property
    def geometric_jacobian(self) -> sp.Matrix:
        """:math:`[J_v; J_\\omega]` (6×n) of the last DH frame, in the base frame."""
        return self._show(self._d.geo_jac)

    @functools.cached_property
    def Y(self) -> sp.Matrix:
        """Regressor :math:`Y(q, \\dot q, \\dot q_r, \\ddot q_r)`.

        Its columns are in the order of :attr:`coefficients`.
        """
        return self._show(self._d.Y)

    @property
    def planar_chain(self) -> bool:
        """All joints revolute about axes parallel to the base z: :attr:`p` is (x, y)."""
        return self._d.planar

    def in_parameters(self, expr):
        """Substitute every coefficient :math:`a_k` by its expression in the physical parameters."""
        return sp.sympify(expr).xreplace(dict(zip(self.coefficient_symbols, self._d.coef_exprs)))

    # -- output --------------------------------------------------------------------
    def _terms(self):
        """(title, [(left-hand side in LaTeX, expression), …]) for every term."""
        L = sp.latex
        a = [(L(k), v) for k, v in self.coefficients.items()]
        chris = [(f"c_{{{i + 1}{j + 1}{k + 1}}}", self.christoffel[i, j, k])
                 for i in range(self.n) for j in range(self.n) for k in range(j, self.n)
                 if self.christoffel[i, j, k] != 0]
        return [
            ("Dynamic coefficients", a),
            ("Inertia matrix M(q)", [("M(q)", self.M)]),
            ("Christoffel symbols (non-zero, j ≤ k; c_ijk = c_ikj)", chris),
            ("Factorisation S(q, q̇)", [(r"S(q, \dot q)", self.S)]),
            ("Gravity vector g(q)", [("g(q)", self.g)]),
            ("Kinetic energy T", [("T", self.kinetic_energy)]),
            ("Potential energy U", [("U", self.potential_energy)]),
            ("Direct kinematics p(q)", [("p(q)", self.p)]),
            ("Jacobian J(q)", [("J(q)", self.J)]),
            ("Jacobian derivative J̇(q, q̇)", [(r"\dot J(q, \dot q)", self.J_dot)]),
            ("Regressor Y(q, q̇, q̇_r, q̈_r)",
             [(r"Y(q, \dot q, \dot q_r, \ddot q_r)", self.Y)]),
        ]

    def to_latex(self) -> str:
        """Every term as LaTeX (``align*`` environments), for lecture notes and exam checks."""
        out = [f"% {self.name}: symbolic model (roboctrl)"]
        for title, items in self._terms():
            out += [f"% {title}", "\\begin{align*}"]
            out.append(" \\\\\n".join(f"{lhs} &= {sp.latex(rhs)}" for lhs, rhs in items)
                       or "&\\text{(none)}")
            out.append("\\end{align*}")
        return "\n".join(out) + "\n"

    def to_markdown(self) -> str:
        """Every term as Markdown with ``$$…$$`` math blocks."""
        out = [f"# {self.name}: symbolic model", ""]
        for title, items in self._terms():
            out += [f"## {title}", ""]
            if not items:
                out += ["(none)", ""]
            for lhs, rhs in items:
                out += ["$$", f"{lhs} = {sp.latex(rhs)}", "$$", ""]
        return "\n".join(out)

    # -- code ----------------------------------------------------------------------
    def generate_source(self) -> str:
        """Python source of the generated module (numpy functions ``v_*``, kernels ``k_*``)."""
        d = self._d
        n, kinds = self.n, self.joint_types
        pmap = {s: sp.Symbol(f"p{j}") for j, s in enumerate(self.parameters)}
        coefs = [sp.sympify(e).xreplace(pmap) for e in d.coef_exprs]
        r = len(coefs)
        # friction coefficients sit after the a_k: give them a_ names too
        fmap = {fv: sp.Symbol(f"a_{len(coefs) - len(self.friction) + c + 1}")
                for c, (_, fv) in enumerate(self.friction)}
        Y = d.Y.xreplace(pmap)
        mat = lambda A: [((i, j), A[i, j]) for i in range(A.shape[0]) for j in range(A.shape[1])]
        vec = lambda v: [((i,), v[i]) for i in range(len(v))]
        dq = sp.Matrix([sp.Symbol(f"dq_{i + 1}") for i in range(n)])
        fr = sp.zeros(n, 1)
        for i, fv in self.friction:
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
        meta = {
            "version": _VERSION,
            "key": self.key,
            "name": self.name,
            "joint_types": kinds,
            "parameters": tuple(str(s) for s in self.parameters),
            "coefficients": tuple(str(s).replace("_", "") for s in self.coefficient_symbols),
            "coefficient_expressions": tuple(str(e) for e in d.coef_exprs),
            "friction": tuple((i, str(fv)) for i, fv in self.friction),
            "task_dim": int(d.p.shape[0]),
            "planar": bool(d.planar),
        }
        src = [f'"""Generated by roboctrl.models.symbolic for {self.name!r}; do not edit."""',
               "import math", "", "import numpy as np", "", f"META = {meta!r}", ""]
        for nm, (args, targets, shape, shape_args) in specs.items():
            for style, prefix in (("numpy", "v_"), ("kernel", "k_")):
                src.append(_emit(prefix + nm, args, targets, coefs=coefs, style=style,
                                 out_shape=shape, shape_args=shape_args))
        return "\n".join(src)

    def _module(self):
        key = self.key
        mod = _MODULES.get(key)
        if mod is not None:
            return mod
        path = cache_dir() / f"roboctrl_sym_{key}.py"
        if not path.exists():
            source = self.generate_source()
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
                with os.fdopen(fd, "w") as fh:
                    fh.write(source)
                os.replace(tmp, path)  # atomic: concurrent writers are harmless
            except OSError:  # read-only cache: keep the code in memory for this process
                mod = types.ModuleType(f"roboctrl_generated_{key}")
                mod.__file__ = ""
                exec(compile(source, f"<roboctrl generated {key}>", "exec"), mod.__dict__)
                _MODULES[key] = mod
                return mod
        try:
            mod = _import_file(path, key)
        except Exception:  # a broken cache file: remove it so that the next call regenerates
            path.unlink(missing_ok=True)
            raise
        _MODULES[key] = mod
        return mod

    def numeric(self, **parameter_values) -> GeneratedModel:
        """The numeric model (protocol :class:`~roboctrl.models.RobotModel`) for given values.

        Keywords are parameter names (``str`` of the symbols in :attr:`parameters`); the
        defaults that came with numeric data fill the rest. The generated code is loaded
        from (or written to) the on-disk cache, see :func:`cache_dir`.
        """
        names = [str(s) for s in self.parameters]
        unknown = set(parameter_values) - set(names)
        if unknown:
            raise ParameterError(f"numeric: unknown parameter(s) {sorted(unknown)}; expected "
                                 f"some of {names}")
        values = {**self.defaults, **parameter_values}
        missing = [nm for nm in names if nm not in values]
        if missing:
            raise ParameterError(f"numeric: missing value(s) for parameter(s) {missing}")
        return GeneratedModel(self._module(), tuple(_value(nm, values[nm]) for nm in names))


# ---------------------------------------------------------------------------------------
# the numeric model
# ---------------------------------------------------------------------------------------
def _value(name: str, v) -> float:
    """One physical value: a finite real number, named in the error otherwise."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a finite number, got {v!r}") from None
    if not math.isfinite(x):
        raise ParameterError(f"{name}: expected a finite number, got {v!r}")
    return x


_KERNEL_NAMES = ("inertia", "coriolis_matrix", "gravity", "friction", "forward_kinematics",
                 "jacobian", "jacobian_dot", "regressor")


_NON_NEGATIVE = re.compile(r"^(m|I|Ixx|Iyy|Izz|fv)\d+$")


def _check_physical_values(names, vals) -> None:
    """Masses, principal inertias and damping non-negative; each link's tensor PSD."""
    bad = [f"{nm} = {v:g}" for nm, v in zip(names, vals) if _NON_NEGATIVE.match(nm) and v < 0]
    if bad:
        raise ParameterError(f"values: expected non-negative masses, inertias and damping, "
                             f"got {', '.join(bad)}")
    byname = dict(zip(names, vals))
    links = {nm[3:] for nm in names if re.match(r"^I(xx|yy|zz|xy|xz|yz)\d+$", nm)}
    for k in sorted(links):
        T = np.array([[byname.get(f"I{a}{b}{k}" if f"I{a}{b}{k}" in byname else f"I{b}{a}{k}",
                                  0.0) for b in "xyz"] for a in "xyz"])
        lam = np.linalg.eigvalsh(T)
        if lam[0] < -1e-12 * max(1.0, float(np.abs(lam).max())):
            raise ParameterError(f"values: expected a positive semi-definite inertia tensor of "
                                 f"link {k}, got {T.tolist()} with eigenvalues {lam.tolist()}")


@dataclass(frozen=True)
class GeneratedModel(ModelBase):
    """A model of the robot-model protocol running generated code (see :meth:`SymbolicModel.numeric`).

    Parameters
    ----------
    module : module
        The generated module (functions ``v_*`` batched numpy, ``k_*`` scalar kernels).
    values : tuple of float
        Values of the physical parameters, in the order of ``physical_parameter_names``.

    Every method accepts leading batch axes. ``parameters`` is the minimal coefficient
    vector :math:`a` (``parameter_names`` ``a1, a2, …`` then the friction ``fv``).
    """

    module: object = field(repr=False, compare=False)
    values: tuple = ()
    n: int = field(default=0, init=False, repr=False)
    joint_types: tuple = field(default=(), init=False, repr=False)
    structure: str = field(default="", init=False, repr=False)

    def __post_init__(self):
        meta = self.module.META
        object.__setattr__(self, "structure", meta["key"])
        names = meta["parameters"]
        vals = check_finite("values", np.asarray(self.values, dtype=float))
        if vals.shape != (len(names),):
            raise DimensionError(f"values: expected {len(names)} physical parameters "
                                 f"{list(names)}, got shape {vals.shape}")
        _check_physical_values(names, vals)
        object.__setattr__(self, "values", tuple(float(v) for v in vals))
        object.__setattr__(self, "n", len(meta["joint_types"]))
        object.__setattr__(self, "joint_types", tuple(meta["joint_types"]))

    def __reduce__(self):
        return _restore, (self.module.__file__, self.structure, self.values)

    # -- parameters ----------------------------------------------------------------
    @property
    def p(self) -> np.ndarray:
        """The physical parameter vector (float64) passed to the generated functions."""
        return np.array(self.values, dtype=float)

    @property
    def physical_parameter_names(self) -> tuple[str, ...]:
        return tuple(self.module.META["parameters"])

    @property
    def physical_parameters(self) -> dict[str, float]:
        return dict(zip(self.physical_parameter_names, self.values))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(self.module.META["coefficients"])

    @property
    def parameters(self) -> np.ndarray:
        """Minimal dynamic coefficients :math:`a`.

        :math:`Y a = M\\ddot q_r + S\\dot q_r + g + F_v \\dot q_r`.
        """
        return self.module.v_coefficients(self.p)

    @property
    def fv(self) -> np.ndarray:
        return self.module.v_friction(np.ones(self.n), self.p)

    @property
    def planar(self) -> bool:
        return bool(self.module.META["planar"])

    def with_parameters(self, **changes) -> GeneratedModel:
        """A copy with physical parameters changed by name, e.g. ``with_parameters(m2=1.5)``."""
        names = self.physical_parameter_names
        unknown = set(changes) - set(names)
        if unknown:
            raise ParameterError(
                f"with_parameters: unknown parameter(s) {sorted(unknown)}; expected some of "
                f"{list(names)} (zero entries of numeric data are structural: derive with "
                f"structural_zeros=False to vary them)")
        vals = dict(zip(names, self.values))
        vals.update({k: _value(k, v) for k, v in changes.items()})
        return GeneratedModel(self.module, tuple(vals[k] for k in names))

    def compiled_kernels(self):
        """``(kernels, p)`` for the compiled fast path.

        ``kernels`` maps ``inertia(q, p, out)``, ``coriolis_matrix(q, dq, p, out)``,
        ``gravity(q, p, out)``, ``friction(dq, p, out)``, ``forward_kinematics(q, p, out)``,
        ``jacobian(q, p, out)``, ``jacobian_dot(q, dq, p, out)`` and
        ``regressor(q, dq, dqr, ddqr, p, out)`` to plain Python functions (scalar ``math``,
        array indexing, numba-jittable) that fill preallocated outputs; ``p`` is the float64
        vector of physical parameters (it is an argument, so one compiled function serves
        every parameter set). Extra kernels: ``coriolis``, ``gravity_jacobian``,
        ``coefficients(p, out)``, ``pose``, ``geometric_jacobian``.
        """
        extra = ("coriolis", "gravity_jacobian", "coefficients", "pose", "geometric_jacobian")
        kernels = {k: getattr(self.module, "k_" + k) for k in _KERNEL_NAMES + extra}
        return kernels, self.p

    def _eval(self, name, shape, *args):
        """Generated function ``name``: the scalar kernel for one state, numpy for batches."""
        if all(a.ndim == 1 for a in args):
            out = np.empty(shape(self))
            getattr(self.module, "k_" + name)(*args, self.p, out)
            return out
        return getattr(self.module, "v_" + name)(*args, self.p)

    # -- protocol --------------------------------------------------------------------
    def inertia(self, q):
        return self._eval("inertia", lambda s: (s.n, s.n), self._q(q))

    def coriolis_matrix(self, q, dq):
        return self._eval("coriolis_matrix", lambda s: (s.n, s.n), self._q(q), self._q(dq, "dq"))

    def coriolis(self, q, dq):
        return self._eval("coriolis", lambda s: (s.n,), self._q(q), self._q(dq, "dq"))

    def gravity(self, q):
        return self._eval("gravity", lambda s: (s.n,), self._q(q))

    def gravity_jacobian(self, q):
        """Exact :math:`\\partial g/\\partial q`, shape ``(..., n, n)``."""
        return self.module.v_gravity_jacobian(self._q(q), self.p)

    def friction(self, dq):
        return self.module.v_friction(self._q(dq, "dq"), self.p)

    def potential_energy(self, q):
        return self.module.v_potential_energy(self._q(q), self.p)

    def forward_kinematics(self, q):
        """Origin of the last DH frame: (x, y) for a planar chain, else (x, y, z)."""
        return self.module.v_forward_kinematics(self._q(q), self.p)

    def jacobian(self, q):
        return self.module.v_jacobian(self._q(q), self.p)

    def jacobian_dot(self, q, dq):
        return self.module.v_jacobian_dot(self._q(q), self._q(dq, "dq"), self.p)

    def pose(self, q):
        """Homogeneous transform of the last DH frame in the base frame, shape ``(..., 4, 4)``."""
        return self.module.v_pose(self._q(q), self.p)

    def geometric_jacobian(self, q):
        """:math:`[v; \\omega] = J_g(q)\\dot q` in the base frame, shape ``(..., 6, n)``."""
        return self.module.v_geometric_jacobian(self._q(q), self.p)

    def regressor(self, q, dq, dq_r, ddq_r):
        return self.module.v_regressor(self._q(q), self._q(dq, "dq"), self._q(dq_r, "dq_r"),
                                       self._q(ddq_r, "ddq_r"), self.p)


# ---------------------------------------------------------------------------------------
# entry points
# ---------------------------------------------------------------------------------------
_UNSET = object()


def _ordered_symbols(exprs) -> list:
    seen, out = set(), []
    for e in exprs:
        for s in sorted(sp.sympify(e).free_symbols, key=str):
            if s not in seen:
                seen.add(s)
                out.append(s)
    return out


def derive(dh_table, links=None, gravity=_UNSET, *, friction=None, structural_zeros=True,
           simplify=True, name=None) -> SymbolicModel:
    """Derive the dynamic model of a serial arm from a standard DH table.

    Parameters
    ----------
    dh_table : RobotData or sequence
        A :class:`~roboctrl.models.robots.RobotData` (then ``links`` and ``gravity`` default
        to its own), or rows: :class:`~roboctrl.models.robots.DHRow`, tuples
        ``(joint_type, a, alpha, d[, theta])`` or dicts with those keys. ``joint_type`` is
        ``"R"`` or ``"P"``; ``a``, ``d`` numbers or SymPy expressions; ``alpha``, ``theta``
        numbers (for a prismatic joint ``d`` is the offset added to :math:`q_i`).
    links : sequence or None
        Per link a :class:`~roboctrl.models.robots.Link` or a dict with ``mass``, ``com``
        (3 coordinates in DH frame :math:`i`), ``inertia`` (3×3 about the centre of mass,
        or 3 principal moments) and ``damping`` (viscous friction of joint :math:`i`);
        missing entries and ``links=None`` mean symbols ``m1, cx1, …, Ixx1, …``.
    gravity : 3 components, optional
        Gravity acceleration in the base frame. Numbers become :math:`g_0 u` with
        :math:`g_0` a parameter; default: the data's, else :math:`(0, 0, -g_0)` symbolic;
        ``None`` means no gravity.
    friction : bool or None
        ``True``: viscous friction parameters ``fv_i`` on every joint; ``False``: none;
        ``None``: where the data give a non-zero damping.
    structural_zeros : bool
        Numeric zeros in link data stay zeros (smaller expressions); ``False`` turns every
        numeric entry into a parameter.
    simplify : bool
        Apply ``trigsimp`` to the displayed terms of arms with up to 3 joints.

    Returns
    -------
    SymbolicModel
        Frozen; the symbolic terms are derived on first use.

    Examples
    --------
    >>> from roboctrl.models.robots import planar_2r
    >>> model = derive(planar_2r())
    >>> len(model.coefficients)
    5
    >>> model.numeric().inertia([0.0, 0.0]).round(4)
    array([[2.6667, 0.8333],
           [0.8333, 0.3333]])
    """
    defaults: dict = {}
    if isinstance(dh_table, RobotData):
        data = dh_table
        name = name or data.name
        rows_in = data.dh
        links = data.links if links is None else links
        gravity = data.gravity if gravity is _UNSET else gravity
    else:
        rows_in = dh_table
    try:
        rows_in = list(rows_in)
    except TypeError as exc:
        raise ModelError(f"dh_table: expected a RobotData or a sequence of rows, got "
                         f"{dh_table!r}") from exc
    if not rows_in:
        raise ModelError("dh_table: expected at least one row, got an empty table")
    rows = tuple(_parse_row(i, r) for i, r in enumerate(rows_in))
    n = len(rows)
    if links is None:
        lspecs = [_symbolic_link(i, bool(friction)) for i in range(n)]
    else:
        links = list(links)
        if len(links) != n:
            raise ModelError(f"links: expected {n} links (one per DH row), got {len(links)}")
        lspecs = [_parse_link(i, L, defaults, structural_zeros, friction)
                  for i, L in enumerate(links)]
    if gravity is _UNSET:
        grav = (sp.S.Zero, sp.S.Zero, -sp.Symbol("g0"))
    elif gravity is None:
        grav = (sp.S.Zero,) * 3
    else:
        grav = _parse_gravity(gravity, defaults)
    fric = tuple((i, L.damping) for i, L in enumerate(lspecs) if L.damping != 0)
    exprs = [e for r in rows for e in (r.a, r.d)] + list(grav)
    for L in lspecs:
        exprs += [L.mass, *L.com, *[x for row in L.inertia for x in row], L.damping]
    params = _ordered_symbols(exprs)
    for s in params:
        if s.name.startswith(_RESERVED_PREFIXES) or not s.name:
            raise ModelError(f"parameter {s}: names starting with {_RESERVED_PREFIXES} are "
                             f"reserved for the state and the coefficients")
    return SymbolicModel(
        name=name or f"serial_{''.join(r.kind for r in rows)}",
        rows=rows,
        links=tuple(lspecs),
        gravity=tuple(sp.sympify(x) for x in grav),
        friction=fric,
        parameters=tuple(params),
        defaults=MappingProxyType({str(k): v for k, v in defaults.items()}),
        simplify=simplify,
    )


def planar(n: int, *, gravity: bool = True, friction: bool = False, **kw) -> SymbolicModel:
    """A planar nR arm with the course's symbols (formulary, "Robot 2R").

    Link :math:`i` has length ``l_i``, mass ``m_i``, centre of mass at ``dc_i`` from joint
    :math:`i` on the link axis and barycentric inertia ``I_i`` about the normal to the
    plane; gravity :math:`g_0` along :math:`-y` (``gravity=False``: horizontal plane).

    >>> for a, expr in planar(2).coefficients.items():
    ...     print(a, "=", expr)
    a_1 = I1 + I2 + dc1**2*m1 + dc2**2*m2 + l1**2*m2
    a_2 = dc2*l1*m2
    a_3 = I2 + dc2**2*m2
    a_4 = g0*(dc1*m1 + l1*m2)
    a_5 = dc2*g0*m2
    """
    if int(n) != n or n < 1:
        raise ModelError(f"n: expected a positive number of joints, got {n!r}")
    n = int(n)
    rows, links = [], []
    for i in range(1, n + 1):
        li, mi, di, Ii = sp.symbols(f"l{i} m{i} dc{i} I{i}")
        rows.append(("R", li, 0, 0, 0))
        links.append({"mass": mi, "com": (di - li, 0, 0), "inertia": (0, 0, Ii),
                      "damping": sp.Symbol(f"fv{i}") if friction else 0})
    g = (0, -sp.Symbol("g0"), 0) if gravity else None
    return derive(rows, links, g, friction=friction, name=kw.pop("name", f"planar_{n}r"), **kw)


def derive_robot(name: str, **kw) -> SymbolicModel:
    """Derive one of the robots of :data:`roboctrl.models.robots.CATALOG` (``"2r"``, ``"3r"``, ``"ur5"``)."""
    key = str(name).lower()
    if key not in CATALOG:
        raise ModelError(f"derive_robot: unknown robot {name!r}; expected one of "
                         f"{sorted(CATALOG)}")
    return derive(CATALOG[key](), **kw)

