"""Input of :func:`~roboctrl.models.symbolic.derive`: DH rows, link data and gravity.

Numbers in the table are made exact: lengths become decimal rationals, angles become
rational points of the unit circle (exact multiples of :math:`\\pi/2` exactly, others to
:math:`10^{-16}`), so that cancellations in the derivation are exact. Numeric link data
become *parameters* (symbols ``m1``, ``cx1``, ``Izz1`` … with default values); entries that
are zero stay structural zeros. A numeric gravity vector becomes :math:`g_0 u` with the
unit direction :math:`u` fixed and :math:`g_0` a parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import sympy as sp

from ..._validate import check_finite
from ...errors import ModelError
from ..robots import DHRow, Link

#: prefixes of the generated code's own names (state, coefficients, barycentric parameters)
_RESERVED_PREFIXES = ("s_", "c_", "qp_", "dq_", "dqr_", "ddqr_", "pi_", "a_")


def _real(what: str, x, expected: str, finite: str) -> float:
    """``float(x)``; a :class:`~roboctrl.errors.ModelError` ``what: expected …`` when it is
    not a number (``expected``) or not finite (``finite``)."""
    try:
        v = float(x)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{what}: expected {expected}, got {x!r}") from exc
    if not math.isfinite(v):
        raise ModelError(f"{what}: expected {finite}, got {x!r}")
    return v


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
    th = _real(name, x, "a numeric angle", "a finite angle")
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
    v = _real(what, value, "a number or a SymPy expression", "a finite number")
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

