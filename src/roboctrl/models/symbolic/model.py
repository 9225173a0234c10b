"""The model classes: :class:`SymbolicModel` and the entry points :func:`derive`,
:func:`planar` and :func:`derive_robot` (overview: :mod:`roboctrl.models.symbolic`).

A :class:`SymbolicModel` holds the parsed input (:mod:`.parsing`); its terms are derived on
first use (:mod:`.derivation`), shown in the course's symbols (:math:`q_i`,
:math:`\\dot q_i`, :math:`a_k`), printed as LaTeX or Markdown, and generated as code
(:mod:`.codegen`) into the numeric :class:`~.generated.GeneratedModel`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import sympy as sp

from ..._cache import generated_module
from ...errors import ModelError, ParameterError
from ..robots import CATALOG, RobotData
from .codegen import _VERSION, module_source
from .derivation import _Derivation, _run_derivation
from .generated import GeneratedModel, _value
from .parsing import (
    _RESERVED_PREFIXES,
    _parse_gravity,
    _parse_link,
    _parse_row,
    _symbolic_link,
)

__all__ = ["derive", "derive_robot", "planar", "SymbolicModel"]

# the modules whose text determines a generated module (its cache key hashes them)
_GENERATOR = ("parsing.py", "ring.py", "derivation.py", "codegen.py", "model.py")


@functools.lru_cache(maxsize=1)
def _source_hash() -> str:
    """Hash of the generator's modules: a change of the generator invalidates cached code."""
    here = Path(__file__).parent
    h = hashlib.sha256()
    for name in _GENERATOR:
        h.update((here / name).read_bytes())
    return h.hexdigest()[:12]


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
    def from_robot_data(cls, data: RobotData, **kw: Any) -> SymbolicModel:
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

    def in_parameters(self, expr: Any) -> sp.Expr:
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

    def to_pretty(self, unicode: bool = True) -> str:
        """Every term drawn by SymPy's pretty printer (Unicode by default), for a terminal."""
        from ..._display import plain_lhs, pretty_equation

        out = [f"{self.name}: symbolic model"]
        for title, items in self._terms():
            out += ["", title, "-" * len(title)]
            out += [pretty_equation(plain_lhs(lhs), rhs, unicode=unicode) for lhs, rhs in items]
            out += [] if items else ["(none)"]
        return "\n".join(out) + "\n"

    #: the terms a notebook shows (the full model: :meth:`to_latex`, :meth:`to_pretty`)
    _DISPLAYED = ("Dynamic coefficients", "Inertia matrix M(q)", "Gravity vector g(q)")

    def _repr_latex_(self) -> str:
        """Coefficients, :math:`M(q)` and :math:`g(q)` in one ``aligned`` block (notebooks)."""
        rows = [f"{lhs} &= {sp.latex(rhs)}" for title, items in self._terms()
                if title in self._DISPLAYED for lhs, rhs in items]
        return "$$\\begin{aligned}" + " \\\\ ".join(rows) + "\\end{aligned}$$"

    def _repr_html_(self) -> str:
        """Coefficients, :math:`M(q)` and :math:`g(q)` as MathML (typeset with no script)."""
        import html

        from ..._display import mathml, plain_lhs

        out = [f"<p><b>{html.escape(self.name)}</b>: symbolic model, {self.n} joints "
               f"({''.join(self.joint_types)})</p>"]
        for title, items in self._terms():
            if title in self._DISPLAYED:
                out.append(f"<p>{html.escape(title)}</p>")
                out += [mathml(rhs, plain_lhs(lhs)) for lhs, rhs in items]
        return "".join(out)

    # -- code ----------------------------------------------------------------------
    def generate_source(self) -> str:
        """Python source of the generated module (numpy functions ``v_*``, kernels ``k_*``)."""
        return module_source(self._d, name=self.name, key=self.key,
                             joint_types=self.joint_types, parameters=self.parameters,
                             friction=self.friction,
                             coefficient_symbols=self.coefficient_symbols,
                             chain=(self.rows, self.links, self.gravity))

    def _module(self):
        """The generated module, from the on-disk cache (:mod:`roboctrl._cache`) under the
        structural :attr:`key`: a warm cache neither derives nor generates."""
        return generated_module("roboctrl_sym", self.generate_source, key=self.key)

    def numeric(self, **parameter_values: float) -> GeneratedModel:
        """The numeric model (protocol :class:`~roboctrl.models.RobotModel`) for given values.

        Keywords are parameter names (``str`` of the symbols in :attr:`parameters`); the
        defaults that came with numeric data fill the rest. The generated code is loaded
        from (or written to) the on-disk cache, see :func:`~roboctrl._cache.cache_dir`.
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


def derive(dh_table: Any, links: Any = None, gravity: Any = _UNSET, *, friction: bool | None = None,
           structural_zeros: bool = True, simplify: bool = True,
           name: str | None = None) -> SymbolicModel:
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


def planar(n: int, *, gravity: bool = True, friction: bool = False, **kw: Any) -> SymbolicModel:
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


def derive_robot(name: str, **kw: Any) -> SymbolicModel:
    """Derive one of the robots of :data:`roboctrl.models.robots.CATALOG` (``"2r"``, ``"3r"``, ``"ur5"``)."""
    key = str(name).lower()
    if key not in CATALOG:
        raise ModelError(f"derive_robot: unknown robot {name!r}; expected one of "
                         f"{sorted(CATALOG)}")
    return derive(CATALOG[key](), **kw)

