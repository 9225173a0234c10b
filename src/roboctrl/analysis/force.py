"""Force control in the Laplace domain (formulary §15, corrections §15).

A force loop with unity feedback on the contact force :math:`F_c`:

.. math::

    P(s) = \\frac{F_c(s)}{F(s)},\\quad C(s) = \\frac{F(s)}{F_e(s)},\\quad
    W(s) = \\frac{F_c}{F_d} = \\frac{PC}{1 + PC},\\quad
    W_e(s) = \\frac{F_e}{F_d} = \\frac{1}{1 + PC},

:math:`F_e = F_d - F_c`. For a step :math:`F_d` the final value theorem gives
:math:`F_{e,\\infty} = \\lim_{s\\to 0} s\\,W_e(s)F_d/s = W_e(0)F_d` — only when every
closed-loop pole has :math:`\\mathrm{Re} < 0`; :meth:`ForceLoop.steady_state_error` refuses
otherwise. With :math:`C = K_P`: :math:`F_{e,\\infty} = F_d/(1 + K_P P(0))`; with
:math:`C = K_P + K_I/s` it is zero.

Everything is SymPy (parameters may be symbols: the Routh–Hurwitz conditions and the
stable gain range are then symbolic); numbers go through python-control.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import sympy as sp
from numpy.typing import ArrayLike

from .._validate import as_array, check_finite
from ..errors import InfeasibleError, ParameterError

__all__ = [
    "s",
    "mass_spring_plant",
    "two_mass_plant",
    "p_control",
    "pi_control",
    "routh_array",
    "routh_hurwitz_conditions",
    "ForceLoop",
]

#: the Laplace variable
s = sp.Symbol("s")


def _fmt(p) -> str:
    """Poles as a readable list (complex entries kept)."""
    return "[" + ", ".join(f"{complex(z).real:.4g}{complex(z).imag:+.4g}j" for z in p) + "]"


def _sym(x):
    if isinstance(x, str):
        if x == "s":
            raise ParameterError("parameter name 's': reserved for the Laplace variable; "
                                 "choose another name")
        return sp.Symbol(x, positive=True)
    return sp.sympify(x)


def _physical(strict, loose, values):
    """SymPy values of plant parameters; numbers must be positive (``strict``) or ≥ 0."""
    out = []
    for name, x in values.items():
        v = _sym(x)
        if v.is_number:
            if not (v.is_real and v.is_finite) or (v <= 0 if name in strict else v < 0):
                want = "a positive" if name in strict else "a non-negative"
                raise ParameterError(f"{name}: expected {want} finite number, got {x!r}")
        out.append(v)
    return out


def mass_spring_plant(m: str | float | sp.Expr = "m", k_e: str | float | sp.Expr = "k_e",
                      d: str | float | sp.Expr = "d", d_e: str | float | sp.Expr = 0) -> sp.Expr:
    """Single mass on a compliant environment: :math:`P(s) = F_c/F` (§15).

    The robot (a mass :math:`m` with viscous friction :math:`d`, driven by the force
    :math:`F`) presses on a spring–damper :math:`(k_e, d_e)`; the measured force is
    :math:`F_c = k_e x + d_e\\dot x`:

    .. math::

        m\\ddot x + d\\dot x + k_e x + d_e\\dot x = F \\;\\Rightarrow\\;
        P(s) = \\frac{d_e s + k_e}{m s^2 + (d + d_e)s + k_e},\\qquad P(0) = 1.

    Arguments are numbers, SymPy expressions, or names (positive symbols).

    >>> mass_spring_plant()
    k_e/(d*s + k_e + m*s**2)
    """
    m, k_e, d, d_e = _physical(("m", "k_e"), ("d", "d_e"),
                               {"m": m, "k_e": k_e, "d": d, "d_e": d_e})
    return sp.cancel((d_e * s + k_e) / (m * s**2 + (d + d_e) * s + k_e))


def two_mass_plant(m1: str | float | sp.Expr = "m_1", m2: str | float | sp.Expr = "m_2",
                   k: str | float | sp.Expr = "k", k_e: str | float | sp.Expr = "k_e",
                   d: str | float | sp.Expr = "d", d_e: str | float | sp.Expr = 0,
                   d1: str | float | sp.Expr = 0) -> sp.Expr:
    """Two masses: the robot :math:`m_1` drives, through a spring :math:`k` (damper :math:`d`),
    the tool :math:`m_2` that touches the environment :math:`(k_e, d_e)`.

    .. math::

        m_1\\ddot x_1 + d_1\\dot x_1 + d(\\dot x_1 - \\dot x_2) + k(x_1 - x_2) = F,\\quad
        m_2\\ddot x_2 + d(\\dot x_2 - \\dot x_1) + k(x_2 - x_1) + d_e\\dot x_2 + k_e x_2 = 0,

    and :math:`F_c = k_e x_2 + d_e\\dot x_2`; :math:`P(0) = 1`.

    >>> sp.factor(two_mass_plant(d=0))
    k*k_e/(k*k_e + k*m_1*s**2 + k*m_2*s**2 + k_e*m_1*s**2 + m_1*m_2*s**4)
    """
    m1, m2, k, k_e, d, d_e, d1 = _physical(
        ("m1", "m2", "k", "k_e"), ("d", "d_e", "d1"),
        {"m1": m1, "m2": m2, "k": k, "k_e": k_e, "d": d, "d_e": d_e, "d1": d1})
    X1, X2, F = sp.symbols("X1 X2 F")
    sol = sp.solve(
        [(m1 * s**2 + (d1 + d) * s + k) * X1 - (d * s + k) * X2 - F,
         -(d * s + k) * X1 + (m2 * s**2 + (d + d_e) * s + k + k_e) * X2],
        [X1, X2], dict=True)[0]
    return sp.cancel((d_e * s + k_e) * sol[X2] / F)


def p_control(Kp: str | float | sp.Expr = "K_P") -> sp.Expr:
    """:math:`C(s) = K_P`."""
    return _sym(Kp)


def pi_control(Kp: str | float | sp.Expr = "K_P", Ki: str | float | sp.Expr = "K_I") -> sp.Expr:
    """:math:`C(s) = K_P + K_I/s` (PI on the force error)."""
    return _sym(Kp) + _sym(Ki) / s


def _routh(poly):
    """The Routh array and whether the ε device was needed (a first-column zero)."""
    c = sp.Poly(sp.expand(poly), s).all_coeffs()
    deg = len(c) - 1
    cols = (deg // 2) + 1
    R = sp.zeros(deg + 1, cols)
    for j, a in enumerate(c[0::2]):
        R[0, j] = a
    for j, a in enumerate(c[1::2]):
        R[1, j] = a
    eps = sp.Symbol("epsilon", positive=True)
    replaced = False
    for i in range(2, deg + 1):
        if sp.simplify(R[i - 1, 0]) == 0:
            R[i - 1, 0] = eps
            replaced = True
        for j in range(cols - 1):
            R[i, j] = sp.simplify(
                (R[i - 1, 0] * R[i - 2, j + 1] - R[i - 2, 0] * R[i - 1, j + 1]) / R[i - 1, 0])
    return R, replaced


def routh_array(poly: Any) -> sp.Matrix:
    """The Routh array of a polynomial in :data:`s` (coefficients may be symbolic).

    A first-column entry that vanishes identically is replaced by a small positive
    :math:`\\varepsilon` (symbol ``epsilon``), the classical device for counting the roots
    in the right half-plane. Such a polynomial is never Hurwitz (it has roots on the
    imaginary axis or in the right half-plane): :func:`routh_hurwitz_conditions` says so.

    >>> routh_array(s**3 + 2*s**2 + 3*s + 4)[:, 0].T
    Matrix([[1, 2, 1, 4]])
    """
    return _routh(poly)[0]


def routh_hurwitz_conditions(poly: Any) -> list:
    """Conditions ``expr > 0`` (as expressions) for all roots of ``poly`` in Re < 0.

    The first column of the Routh array divided by the leading coefficient: the polynomial
    is Hurwitz iff every returned expression is positive. A first-column entry that
    vanishes identically (whatever the parameters) means a root with
    :math:`\\mathrm{Re} \\ge 0`; the answer is then the single condition ``0`` (never
    satisfied), not the conditions of the :math:`\\varepsilon` device.

    >>> routh_hurwitz_conditions(s**2 + 1)            # roots ±j: not Hurwitz
    [0]
    """
    R, replaced = _routh(poly)
    if replaced:
        return [sp.S.Zero]
    col = R[:, 0]
    lead = col[0]
    out = []
    for e in col[1:]:
        e = sp.simplify(e / lead) if lead != 1 else e
        if e.is_positive is True:
            continue
        out.append(e)
    return out


class ForceLoop:
    """A unity-feedback force loop :math:`P(s)`, :math:`C(s)` (formulary §15, corrected).

    Parameters
    ----------
    P : sympy expression in :data:`s`
        The plant :math:`F_c/F`, e.g. :func:`mass_spring_plant`.
    C : sympy expression in :data:`s`
        The controller :math:`F/F_e`, e.g. :func:`p_control`, :func:`pi_control`.

    Examples
    --------
    >>> loop = ForceLoop(mass_spring_plant(1, 100, 10), p_control(4))
    >>> loop.steady_state_error(F_d=10.0)        # F_d/(1 + K_P P(0)) = 10/5
    2.0
    """

    def __init__(self, P: Any, C: Any):
        self.P, self.C = sp.sympify(P), sp.sympify(C)
        # the characteristic polynomial n_P n_C + d_P d_C keeps any pole of P that C's zeros
        # would cancel in P·C: internal stability, not only the input–output map
        nP, dP = sp.fraction(sp.cancel(sp.together(self.P)))
        nC, dC = sp.fraction(sp.cancel(sp.together(self.C)))
        self.open_loop = sp.cancel(sp.together(self.P * self.C))
        self.characteristic_polynomial = sp.expand(nP * nC + dP * dC)
        self.W = sp.cancel(nP * nC / self.characteristic_polynomial)
        self.We = sp.cancel(dP * dC / self.characteristic_polynomial)

    # -- parameters --------------------------------------------------------------------
    @property
    def parameters(self) -> set:
        """The free symbols other than :data:`s`."""
        return (self.P.free_symbols | self.C.free_symbols) - {s}

    def _values(self, values) -> dict:
        byname = {str(x): x for x in self.parameters}
        unknown = set(values) - set(byname)
        if unknown:
            raise ParameterError(f"values: unknown parameter(s) {sorted(unknown)}; the loop has "
                                 f"{sorted(byname)}")
        return {byname[k]: sp.sympify(v) for k, v in values.items()}

    def subs(self, **values: Any) -> ForceLoop:
        """The loop with some parameters given numbers (or expressions)."""
        v = self._values(values)
        return ForceLoop(self.P.subs(v), self.C.subs(v))

    def _numeric(self, values):
        loop = self.subs(**values) if values else self
        if loop.parameters:
            raise ParameterError(f"values: give numbers for {sorted(map(str, loop.parameters))}")
        return loop

    # -- stability ---------------------------------------------------------------------
    def poles(self, **values: Any) -> np.ndarray:
        """Closed-loop poles (roots of the characteristic polynomial :math:`n_L + d_L`)."""
        loop = self._numeric(values)
        coeffs = [float(c) for c in sp.Poly(loop.characteristic_polynomial, s).all_coeffs()]
        return np.roots(coeffs)

    def is_stable(self, **values: Any) -> bool:
        """Asymptotic stability: every closed-loop pole with :math:`\\mathrm{Re} < 0`.

        Decided exactly (Routh–Hurwitz on the characteristic polynomial with its numbers
        made rational), not from the signs of numerically computed poles: a loop with poles
        on the imaginary axis is not stable even when round-off puts them at
        :math:`\\mathrm{Re} = -10^{-16}`.
        """
        return self.stability(**values)["stable"]

    def routh_conditions(self) -> list:
        """Routh–Hurwitz conditions (expressions that must be > 0) on the parameters."""
        return routh_hurwitz_conditions(self.characteristic_polynomial)

    def stable_range(self, symbol: Any, **values: Any) -> Any:
        """The set of values of ``symbol`` (a name or Symbol) making the loop stable.

        The other parameters take ``values``; the answer is a SymPy set, from the Routh
        conditions solved as inequalities (``symbol`` assumed real).

        >>> ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, "K_I")).stable_range("K_I")
        Interval.open(0, 50)
        """
        loop = self.subs(**values) if values else self
        name = str(symbol)
        syms = {str(x): x for x in loop.parameters}
        if name not in syms:
            raise ParameterError(f"symbol: {name!r} is not a parameter of the loop "
                                 f"({sorted(syms)})")
        x = syms[name]
        xr = sp.Symbol(name, real=True)
        region = sp.S.Reals
        for cond in loop.routh_conditions():
            c = sp.simplify(cond.subs(x, xr))
            if c.free_symbols - {xr}:
                raise ParameterError(f"values: give numbers for "
                                     f"{sorted(map(str, c.free_symbols - {xr}))} to get a range")
            region = region & sp.solveset(c > 0, xr, domain=sp.S.Reals)
        if x.is_positive:
            region = region & sp.Interval.open(0, sp.oo)
        return region

    def stability(self, **values: Any) -> dict:
        """``{"poles": ..., "stable": bool, "verdict": str}`` for reports."""
        loop = self._numeric(values)
        p = loop.poles()
        exact = sp.nsimplify(loop.characteristic_polynomial, rational=True)
        st = all(bool(c > 0) for c in routh_hurwitz_conditions(exact))
        # the poles that break it (Re ≥ 0 up to the round-off of the root finder)
        tol = 1e-9 * max(1.0, float(np.abs(p).max(initial=0.0)))
        worst = p[p.real >= -tol]
        worst = np.where(np.abs(worst.real) < tol, 1j * worst.imag, worst)
        verdict = ("asymptotically stable: every closed-loop pole has Re < 0" if st else
                   f"not asymptotically stable: pole(s) {_fmt(worst if worst.size else p)} "
                   f"with Re ≥ 0")
        return {"poles": p, "stable": st, "verdict": verdict}

    # -- steady state and responses ----------------------------------------------------
    def steady_state_error(self, F_d: float = 1.0, **values: Any) -> float:
        """:math:`F_{e,\\infty} = \\lim_{s\\to0} s\\,W_e(s)\\,F_d/s = W_e(0)F_d` for a step :math:`F_d`.

        Raises
        ------
        InfeasibleError
            When the closed loop is not asymptotically stable: the final value theorem
            does not apply (the error has no limit).
        """
        F_d = float(check_finite("F_d", as_array("F_d", F_d)))
        loop = self._numeric(values)
        st = loop.stability()
        if not st["stable"]:
            raise InfeasibleError(
                f"steady_state_error: the closed loop is {st['verdict']}; the final value "
                f"theorem does not apply (poles {_fmt(st['poles'])})"
            )
        return float(sp.limit(s * loop.We * sp.sympify(F_d) / s, s, 0))

    def steady_state_error_symbolic(self) -> sp.Expr:
        """:math:`W_e(0)` as an expression, valid only where :meth:`routh_conditions` hold."""
        return sp.simplify(sp.limit(self.We, s, 0))

    def to_control(self, which: str = "W", **values: Any) -> Any:
        """The transfer function ``"W"``, ``"We"``, ``"P"``, ``"C"`` or ``"L"`` as a
        :class:`control.TransferFunction`."""
        import control

        loop = self._numeric(values)
        exprs = {"W": loop.W, "We": loop.We, "P": loop.P, "C": loop.C, "L": loop.open_loop}
        if which not in exprs:
            raise ParameterError(f"which: expected one of {sorted(exprs)}, got {which!r}")
        num, den = sp.fraction(sp.cancel(exprs[which]))
        nc = [float(c) for c in sp.Poly(num, s).all_coeffs()]
        dc = [float(c) for c in sp.Poly(den, s).all_coeffs()]
        return control.tf(nc, dc)

    def step_response(self, t: ArrayLike, F_d: float = 1.0, which: str = "W",
                      **values: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(t, y)``: the response of ``which`` (``"W"`` → :math:`F_c`, ``"We"`` →
        :math:`F_e`) to the step :math:`F_d` (python-control)."""
        import control

        t = np.asarray(t, dtype=float)
        res = control.step_response(self.to_control(which, **values), T=t)
        return res.time, float(F_d) * np.asarray(res.outputs).reshape(-1)

    # -- frequency domain and root locus (figures: roboctrl.analysis.frequency) ----------
    def locus_system(self, gain: str | None = None, **values: Any) -> dict:
        """The root locus of the loop over one gain :math:`k`.

        The characteristic polynomial, linear in :math:`k`, is split as
        :math:`a(s) + k\\,b(s)`: the closed-loop poles solve :math:`1 + kG(s) = 0` with
        :math:`G = b/a`. ``gain=None`` scales the controller, :math:`C \\to kC` (then
        :math:`G = L = PC` and the design is :math:`k = 1`); a parameter name is that
        parameter, the others given by ``values`` (its own value there, if any, is the
        design). Returns ``{"G": control.TransferFunction, "name", "design",
        "routh": (lo, hi)}`` — the stable range of :math:`k` from the Routh conditions
        (:meth:`stable_range`), the interval holding the design when there is one.
        """
        import control

        if gain is None:
            k = sp.Symbol("k", positive=True)
            loop, design, name = ForceLoop(self._numeric(values).P, k * self.C.subs(
                self._values(values))), 1.0, "k"
        else:
            name = str(gain)
            design = values.pop(name, None)
            design = None if design is None else float(design)
            loop = self.subs(**values) if values else self
            k = {str(x): x for x in loop.parameters}.get(name)
            if k is None:
                raise ParameterError(f"gain: {name!r} is not a parameter of the loop "
                                     f"({sorted(map(str, self.parameters))})")
            if loop.parameters - {k}:
                raise ParameterError(f"values: give numbers for "
                                     f"{sorted(map(str, loop.parameters - {k}))}")
        poly = sp.Poly(loop.characteristic_polynomial, k)
        if poly.degree() != 1:
            raise ParameterError(f"gain: the characteristic polynomial is of degree "
                                 f"{poly.degree()} in {name}; a root locus needs degree 1")
        b, a = (sp.Poly(c, s).all_coeffs() for c in poly.all_coeffs())
        G = control.tf([float(c) for c in b], [float(c) for c in a])
        region = loop.stable_range(name)
        parts = list(region.args) if isinstance(region, sp.Union) else [region]
        parts = [r for r in parts if isinstance(r, sp.Interval)]
        hit = [r for r in parts if design is not None and r.contains(design) is sp.true]
        r = (hit or parts or [sp.Interval.open(0, 0)])[0]
        routh = (float(r.start), float(r.end))
        return {"G": G, "name": name, "design": design, "routh": routh}

    def margins(self, **values: Any) -> dict:
        """Gain and phase margins of :math:`L = PC` and their crossover frequencies
        (:func:`roboctrl.analysis.frequency.margins_of`, python-control
        ``stability_margins``); the gain margin is the Routh limit of :math:`k` in
        :math:`C \\to kC` (:meth:`locus_system`)."""
        from .frequency import margins_of

        return margins_of(self.to_control("L", **values))

    def locus_crossings(self, gain: str | None = None, **values: Any) -> list:
        """The gains where the root locus over ``gain`` (:meth:`locus_system`) crosses the
        imaginary axis, from python-control's poles refined by bisection."""
        from .frequency import locus_crossings

        ls = self.locus_system(gain, **values)
        ends = [x for x in ls["routh"] if np.isfinite(x) and x > 0]
        return locus_crossings(ls["G"], 10.0 * max([*ends, ls["design"] or 1.0, 1.0]))

    def bode(self, ax: Any = None, **values: Any) -> Any:
        """Bode plot of :math:`L(j\\omega)` with the margins (a matplotlib Figure; ``ax`` a
        pair of axes, magnitude and phase)."""
        from .frequency import draw_bode

        return draw_bode(self.to_control("L", **values), ax)

    def nyquist(self, ax: Any = None, **values: Any) -> Any:
        """Nyquist plot of :math:`L(j\\omega)` (a matplotlib Figure)."""
        from .frequency import draw_nyquist

        return draw_nyquist(self.to_control("L", **values), ax)

    def root_locus(self, ax: Any = None, gain: str | None = None, **values: Any) -> Any:
        """Root locus over ``gain`` (:meth:`locus_system`) with the Routh range and the
        design marked (a matplotlib Figure)."""
        from .frequency import draw_root_locus

        ls = self.locus_system(gain, **values)
        return draw_root_locus(ls["G"], design=ls["design"], routh=ls["routh"],
                               crossings=self.locus_crossings(gain, **values), name=ls["name"],
                               ax=ax)

    def __repr__(self):
        return f"ForceLoop(P={self.P}, C={self.C})"

    def _terms(self) -> list[tuple[str, Any]]:
        """(name, expression) of the displayed transfer functions."""
        return [("P(s)", self.P), ("C(s)", self.C), ("W(s)", self.W), ("W_e(s)", self.We),
                ("n_L + d_L", self.characteristic_polynomial)]

    def _repr_latex_(self) -> str:
        """:math:`P`, :math:`C`, :math:`W`, :math:`W_e` and the characteristic polynomial."""
        rows = " \\\\ ".join(f"{k.replace('W_e', 'W_{e}')} &= {sp.latex(v)}"
                              for k, v in self._terms())
        return f"$$\\begin{{aligned}}{rows}\\end{{aligned}}$$"

    def _repr_html_(self) -> str:
        """The transfer functions as MathML and, when every parameter is a number, the
        closed-loop verdict (notebooks)."""
        import html

        from .._display import mathml

        out = ["<p><b>Force loop</b> (unity feedback, formulary §15)</p>"]
        out += [mathml(v, k) for k, v in self._terms()]
        if not self.parameters:
            out.append(f"<p>{html.escape(self.stability()['verdict'])}</p>")
        else:
            out.append(f"<p>parameters: {', '.join(sorted(map(str, self.parameters)))}</p>")
        return "".join(out)
