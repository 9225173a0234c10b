"""Constrained and reduced dynamics of a robot in contact (formulary §14, corrections §14).

A robot whose motion must satisfy :math:`m` holonomic constraints :math:`h(q) = 0`, with
:math:`A(q) = \\partial h/\\partial q` of full rank :math:`m`, obeys

.. math::

    M(q)\\ddot q + n(q, \\dot q) = u + A^T(q)\\lambda,\\qquad A\\ddot q + \\dot A\\dot q = 0.

- :class:`Constraint` holds :math:`h`, :math:`A` and :math:`\\dot A` (analytic callables,
  finite differences, or exact from SymPy expressions) and :func:`constrained_dynamics`
  solves for :math:`(\\ddot q, \\lambda)` with the corrected formulas (both defined in
  :mod:`roboctrl.models.constrained`, with the model's dynamics);
- :class:`ReducedDynamics` is the ten-step reduced model in pseudo-velocities
  :math:`v = D(q)\\dot q` (numeric, any model) and :class:`SymbolicReducedDynamics` its
  SymPy twin, printable as a worked solution;
- :func:`simulate_reduced` integrates the reduced model (the constrained full model is
  integrated by :func:`roboctrl.simulation.environment.simulate_constrained`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_positive, as_vector, describe
from ..errors import DimensionError, InfeasibleError, ModelError, SimulationError
from ..models.base import condition_number, matvec
from ..models.constrained import Constraint, check_constraint, constrained_dynamics
from ..simulation.environment import check_run_options

if TYPE_CHECKING:
    from ..simulation import SimulationResult

__all__ = [
    "Constraint",
    "constrained_dynamics",
    "ReducedDynamics",
    "ReducedStep",
    "simulate_reduced",
    "SymbolicReducedDynamics",
    "planar2r_symbolic",
]


def _T(a):
    return np.swapaxes(a, -1, -2)


# ---------------------------------------------------------------------------------------
# reduced dynamics (ten steps)
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ReducedStep:
    """Every intermediate of the reduced model at one state (arrays with batch axes).

    ``A, D, AD = [A; D], E, F`` (steps 3–5), ``v`` (step 6), ``dq = F v`` and
    ``Adot, Ddot, Fdot = -(E Ȧ + F Ḋ) F`` (step 7), ``M, nvec`` (step 8), ``Mr = FᵀMF``,
    ``rhs = Fᵀ(u − n − MḞv)``, ``dv`` (step 9), ``ddq = F v̇ + Ḟ v`` and ``lam`` (step 10).
    """

    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    A: np.ndarray
    D: np.ndarray
    AD: np.ndarray
    E: np.ndarray
    F: np.ndarray
    dq: np.ndarray
    Adot: np.ndarray
    Ddot: np.ndarray
    Fdot: np.ndarray
    M: np.ndarray
    nvec: np.ndarray
    Mr: np.ndarray
    rhs: np.ndarray
    dv: np.ndarray
    ddq: np.ndarray
    lam: np.ndarray


class ReducedDynamics:
    """The reduced dynamic model in pseudo-velocities, numerically (formulary §14, corrected).

    The ten steps: (1) :math:`M\\ddot q + n = u`; (2) :math:`h(q) = 0`; (3)
    :math:`A = \\partial h/\\partial q`; (4) :math:`D(q)` with :math:`[A; D]` nonsingular;
    (5) :math:`[A; D]^{-1} = [E\\ F]`; (6) :math:`v = D\\dot q`; (7) :math:`\\dot q = Fv`,
    :math:`\\ddot q = F\\dot v + \\dot F v`, :math:`\\dot F = -(E\\dot A + F\\dot D)F`;
    (8) :math:`M\\ddot q + n = u + A^T\\lambda`; (9)
    :math:`(F^TMF)\\dot v = F^T(u - n - M\\dot F v)`; (10)
    :math:`\\lambda = E^T(MF\\dot v + M\\dot F v + n - u)`.

    Parameters
    ----------
    model : RobotModel
    constraint : Constraint
    D : callable ``q -> (..., N-m, N)``, array ``(N-m, N)`` or None
        The complement of :math:`A`. ``None`` picks the rows of the identity (a subset of
        joints as pseudo-velocities) that make :math:`[A; D]` best conditioned at ``q_ref``.
    D_dot : callable ``(q, dq) -> (..., N-m, N)``, optional
        :math:`\\dot D`; zero for a constant D, else a central difference along :math:`\\dot q`.
    q_ref : array (N,), optional
        Configuration used to choose the automatic D (default zeros).
    cond_limit : float
        :math:`[A; D]` counts as singular when its condition number exceeds this; then
        :class:`~roboctrl.errors.InfeasibleError` names the configuration.
    """

    def __init__(self, model: Any, constraint: Constraint, D: Any = None, *, D_dot: Any = None,
                 q_ref: ArrayLike | None = None,
                 cond_limit: float = 1e8):
        check_constraint(model, constraint)
        self.model, self.constraint = model, constraint
        self.n, self.m = model.n, constraint.m
        self.k = self.n - self.m
        self.cond_limit = float(as_positive("cond_limit", cond_limit, shape=()))
        if D is None:
            q_ref = np.zeros(self.n) if q_ref is None else as_vector("q_ref", q_ref, self.n, batch=False)
            A0 = constraint.jacobian(q_ref)
            best, best_c = None, np.inf
            for rows in itertools.combinations(range(self.n), self.k):
                Dc = np.eye(self.n)[list(rows)]
                c = np.linalg.cond(np.vstack([A0, Dc]))
                if c < best_c:
                    best, best_c = Dc, c
            if not best_c < cond_limit:
                raise InfeasibleError(
                    f"q_ref: A(q_ref) has rank < m at q_ref = {describe(q_ref)}, so no D "
                    f"completes [A; D]; pass another q_ref or an explicit D"
                )
            D = best
        if callable(D):
            self._D, self._Ddot = D, D_dot
            self.D_constant = None
        else:
            Dm = np.asarray(D, dtype=float)
            if Dm.shape != (self.k, self.n):
                raise DimensionError(f"D: expected shape ({self.k}, {self.n}) (N - m rows), got "
                                     f"shape {Dm.shape}")
            Dm.setflags(write=False)
            self.D_constant = Dm
            self._D = lambda q: np.broadcast_to(Dm, np.shape(q)[:-1] + Dm.shape)
            self._Ddot = lambda q, dq: np.zeros(np.broadcast_shapes(np.shape(q), np.shape(dq))[:-1]
                                                + Dm.shape)

    def D(self, q: ArrayLike) -> np.ndarray:
        q = as_vector("q", q, self.n)
        out = np.asarray(self._D(q), dtype=float)
        want = q.shape[:-1] + (self.k, self.n)
        if out.size != int(np.prod(want)):
            raise DimensionError(f"D: expected D(q) of shape {want} (N - m = {self.k} rows of "
                                 f"{self.n}), got shape {out.shape}")
        return out.reshape(want)

    def D_dot(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        q, dq = as_vector("q", q, self.n), as_vector("dq", dq, self.n)
        if self._Ddot is not None:
            return np.asarray(self._Ddot(q, dq), dtype=float)
        b = 1e-6
        return (self.D(q + b * dq) - self.D(q - b * dq)) / (2 * b)

    def matrices(self, q: ArrayLike) -> tuple[np.ndarray, ...]:
        """Steps 3–5: ``(A, D, [A; D], E, F)``; raises where :math:`[A; D]` is singular."""
        q = as_vector("q", q, self.n)
        A, D = self.constraint.jacobian(q), self.D(q)
        AD = np.concatenate([A, D], axis=-2)
        if not np.isfinite(AD).all():
            raise InfeasibleError(f"D: [A; D] is not finite at q = {describe(q)} (a non-finite "
                                  f"constraint Jacobian or D(q) there)")
        cond = condition_number(AD)
        bad = ~np.isfinite(cond) | (cond > self.cond_limit)
        if np.any(bad):
            qb = q[bad] if q.ndim > 1 else q
            raise InfeasibleError(
                f"D: [A; D] is singular (condition number {describe(cond[bad] if q.ndim > 1 else cond)}"
                f" > {self.cond_limit:g}) at q = {describe(qb)}; choose another D(q)"
            )
        inv = np.linalg.inv(AD)
        return A, D, AD, inv[..., :, : self.m], inv[..., :, self.m :]

    def pseudo_velocity(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """Step 6: :math:`v = D(q)\\dot q`."""
        return matvec(self.D(q), as_vector("dq", dq, self.n))

    def evaluate(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> ReducedStep:
        """All ten steps at :math:`(q, v)` under the torque ``tau``."""
        q = as_vector("q", q, self.n)
        v, u = as_vector("v", v, self.k), as_vector("tau", tau, self.n)
        return self._evaluate(q, v, u, self.matrices(q))

    def _evaluate(self, q, v, u, matrices) -> ReducedStep:
        """:meth:`evaluate` on checked arrays, with the :meth:`matrices` of ``q`` (a
        simulation's stage has them already: it needed F for the law's :math:`\\dot q`)."""
        A, D, AD, E, F = matrices
        dq = matvec(F, v)
        Adot = self.constraint.jacobian_dot(q, dq)
        Ddot = self.D_dot(q, dq)
        Fdot = -(E @ Adot + F @ Ddot) @ F
        M = self.model.inertia(q)
        nvec = self.model.bias(q, dq)
        Mr = _T(F) @ M @ F
        MFdv = matvec(M @ Fdot, v)
        rhs = matvec(_T(F), u - nvec - MFdv)
        dv = np.linalg.solve(Mr, rhs[..., None])[..., 0]
        ddq = matvec(F, dv) + matvec(Fdot, v)
        lam = matvec(_T(E), matvec(M @ F, dv) + MFdv + nvec - u)
        return ReducedStep(q=q, v=v, u=u, A=A, D=D, AD=AD, E=E, F=F, dq=dq, Adot=Adot,
                           Ddot=Ddot, Fdot=Fdot, M=M, nvec=nvec, Mr=Mr, rhs=rhs, dv=dv,
                           ddq=ddq, lam=lam)

    def __repr__(self):
        return f"ReducedDynamics(N={self.n}, m={self.m}, model={type(self.model).__name__})"


def simulate_reduced(reduced: ReducedDynamics, controller: Any, t_final: float, q0: ArrayLike,
                     v0: ArrayLike | None = None, *,
                     dt: float = 1e-3, method: str = "rk4", rtol: float = 1e-9,
                     atol: float = 1e-11) -> SimulationResult:
    """Integrate the reduced model: state :math:`(q, v, z)`, :math:`\\dot q = F(q)v`, step 9.

    The law sees :math:`(q, \\dot q = Fv)`. Returns a
    :class:`~roboctrl.simulation.SimulationResult` with ``dq = F v`` and extras ``"v"``
    (T, ..., N-m), ``"lambda"`` (T, ..., m, from step 10) and ``"constraint_violation"``
    (:math:`\\|h(q)\\|`, T, ...). Stops with :class:`~roboctrl.errors.SimulationError`
    (time and configuration) where :math:`[A; D]` becomes singular: at a stage whose
    condition number exceeds ``reduced.cond_limit``, or, after the run, where
    :math:`\\det[A; D]` changes sign between two samples (a crossing the steps jumped over).
    """
    from ..simulation import core

    if not isinstance(reduced, ReducedDynamics):
        raise ModelError(f"reduced: expected a ReducedDynamics, got {type(reduced).__name__}")
    t_final, dt = check_run_options(t_final, dt, method)
    n, k = reduced.n, reduced.k
    size = core._check_controller(controller, n)
    q0 = as_vector("q0", q0, n)
    v0 = np.zeros(q0.shape[:-1] + (k,)) if v0 is None else as_vector("v0", v0, k)
    z0 = np.asarray(controller.initial_state(), dtype=float)
    batch = np.broadcast_shapes(q0.shape[:-1], v0.shape[:-1], z0.shape[:-1])
    x0 = np.concatenate([np.broadcast_to(q0, batch + (n,)), np.broadcast_to(v0, batch + (k,)),
                         np.broadcast_to(z0, batch + (size,))], axis=-1)

    def f(t, x):
        q, v, z = x[..., :n], x[..., n : n + k], x[..., n + k :]
        try:
            mats = reduced.matrices(q)
        except InfeasibleError as err:
            raise SimulationError(f"reduced simulation stopped at t = {t:.6g} s: {err}",
                                  time=float(t), state=np.array(x)) from None
        dq = matvec(mats[4], v)
        u = np.asarray(controller.torque(t, q, dq, z), dtype=float)
        u = np.broadcast_to(u, np.broadcast_shapes(u.shape, q.shape))
        st = reduced._evaluate(q, v, as_vector("tau", u, n), mats)
        parts = [st.dq, st.dv]
        if size:
            parts.append(np.asarray(controller.state_derivative(t, q, dq, z), dtype=float))
        b = st.dq.shape[:-1]
        return np.concatenate([np.broadcast_to(p, b + p.shape[-1:]) for p in parts], -1), u

    opts = dict(state_bound=1e6, torque_bound=None)
    if method == "rk4":
        out = core._rk4(f, x0, t_final, dt, n, **opts)
    else:
        out = core._adaptive(f, x0, t_final, dt, n, rtol=rtol, atol=atol, **opts)
    X = out["x"]
    q, v, z = X[..., :n], X[..., n : n + k], X[..., n + k :]
    A = reduced.constraint.jacobian(q)
    det = np.linalg.det(np.concatenate([A, reduced.D(q)], axis=-2))
    flips = np.nonzero(np.any(np.sign(det[1:]) != np.sign(det[:-1]), axis=tuple(range(1, det.ndim))))[0]
    if flips.size:
        i = int(flips[0])
        raise SimulationError(
            f"reduced simulation: [A; D] became singular (det changed sign) between "
            f"t = {out['t'][i]:.6g} s and {out['t'][i + 1]:.6g} s, near q = {describe(q[i + 1])}; "
            f"choose another D(q)", time=float(out["t"][i + 1]), state=np.array(X[i + 1]))
    st = reduced.evaluate(q, v, out["u"])
    full = dict(out)
    full["x"] = np.concatenate([q, st.dq, z], axis=-1)
    res = core._finish(reduced.model, controller, full, method, "numpy", None)
    res.extras.update({"v": v, "lambda": st.lam,
                       "constraint_violation": np.linalg.norm(reduced.constraint(q), axis=-1)})
    return res


# ---------------------------------------------------------------------------------------
# symbolic
# ---------------------------------------------------------------------------------------
def planar2r_symbolic(robot: Any = None) -> tuple[Any, Any, list[Any], list[Any]]:
    """SymPy :math:`M(q)` and :math:`n(q, \\dot q) = c + g` of the planar 2R (closed form).

    With ``robot`` (a :class:`~roboctrl.models.Planar2R`) the coefficients
    :math:`a_1 \\dots a_5` are its numbers, else symbols. Returns ``(M, n, q, dq)``.

    >>> M, n, q, dq = planar2r_symbolic()
    >>> M[0, 1]
    a2*cos(q2) + a3
    """
    import sympy as sp

    q = list(sp.symbols("q1 q2"))
    dq = list(sp.symbols("dq1 dq2"))
    if robot is None:
        a1, a2, a3, a4, a5 = sp.symbols("a1:6", positive=True)
    else:
        a1, a2, a3, a4, a5 = [sp.nsimplify(v) for v in robot.coefficients.values()]
    c2, s2 = sp.cos(q[1]), sp.sin(q[1])
    M = sp.Matrix([[a1 + 2 * a2 * c2, a3 + a2 * c2], [a3 + a2 * c2, a3]])
    c = sp.Matrix([-a2 * s2 * (2 * dq[0] + dq[1]) * dq[1], a2 * s2 * dq[0] ** 2])
    g = sp.Matrix([a4 * sp.cos(q[0]) + a5 * sp.cos(q[0] + q[1]), a5 * sp.cos(q[0] + q[1])])
    if robot is not None and any(robot.fv):
        c += sp.Matrix([sp.nsimplify(robot.fv[0]) * dq[0], sp.nsimplify(robot.fv[1]) * dq[1]])
    return M, c + g, q, dq


class SymbolicReducedDynamics:
    """The ten steps of the reduced model in SymPy, as a worked solution (§14, corrected).

    Parameters
    ----------
    M : sympy.Matrix (N, N)
        Inertia matrix in ``q``.
    n : sympy.Matrix (N, 1)
        :math:`n(q, \\dot q) = c + g (+ F_v\\dot q)` in ``q``, ``dq``.
    h : list of sympy expressions
        The constraints :math:`h(q) = 0`.
    q, dq : lists of sympy symbols
    D : sympy.Matrix (N - m, N)
        The chosen complement of :math:`A` (may depend on q).
    simplify : bool or "full"
        ``True`` simplifies A, E, F, Ȧ, Ḋ, Ḟ and FᵀMF; ``"full"`` also the reduced
        equation and λ (slow: tens of seconds for the 2R); ``False`` nothing.

    Attributes
    ----------
    A, AD, E, F, Adot, Ddot, Fdot, Mr, reduced_equation, lam, det_AD : sympy objects
        ``Fdot`` is in :math:`(q, \\dot q)`; the reduced equation and :math:`\\lambda` are in
        :math:`(q, v, \\dot v, u)` with :math:`\\dot q = Fv` substituted.
    v, dv, u : lists of symbols
    steps : list of (title, latex)

    Examples
    --------
    >>> import sympy as sp
    >>> M, n, q, dq = planar2r_symbolic()
    >>> red = SymbolicReducedDynamics(M, n, [q[0] + q[1]], q, dq, sp.Matrix([[0, 1]]))
    >>> red.F.T
    Matrix([[-1, 1]])
    >>> red.det_AD
    1
    """

    def __init__(self, M: Any, n: Any, h: Any, q: Any, dq: Any, D: Any, *, simplify: bool = True):
        import sympy as sp

        simp = sp.simplify if simplify else (lambda e: e)
        # the composed reduced equation and λ are costly to simplify: only on request
        simp_final = sp.simplify if simplify == "full" else (lambda e: e)
        self.q, self.dq = list(q), list(dq)
        N = len(self.q)
        self.M, self.n_vec = sp.Matrix(M), sp.Matrix(n)
        self.h = sp.Matrix(list(h))
        m = self.h.shape[0]
        self.D = sp.Matrix(D)
        if self.D.shape != (N - m, N):
            raise DimensionError(f"D: expected shape ({N - m}, {N}), got shape {self.D.shape}")
        k = N - m
        self.v = list(sp.symbols(f"v1:{k + 1}"))
        self.dv = list(sp.symbols(f"dv1:{k + 1}"))
        self.u = list(sp.symbols(f"u1:{N + 1}"))
        tdiff = lambda X: sum((X.diff(self.q[i]) * self.dq[i] for i in range(N)), sp.zeros(*X.shape))
        self.A = simp(self.h.jacobian(self.q))
        self.AD = self.A.col_join(self.D)
        self.det_AD = simp(self.AD.det())
        if self.det_AD == 0:
            raise InfeasibleError(f"D: [A; D] is singular for every q (det = 0) with A = {self.A}, "
                                  f"D = {self.D}")
        inv = simp(self.AD.inv())
        self.E, self.F = inv[:, :m], inv[:, m:]
        self.Adot, self.Ddot = simp(tdiff(self.A)), simp(tdiff(self.D))
        self.Fdot = simp(-(self.E * self.Adot + self.F * self.Ddot) * self.F)
        vv, dvv, uu = sp.Matrix(self.v), sp.Matrix(self.dv), sp.Matrix(self.u)
        sub = dict(zip(self.dq, list(self.F * vv)))
        Fdot_v = self.Fdot.subs(sub)
        n_v = self.n_vec.subs(sub)
        self.Mr = simp(self.F.T * self.M * self.F)
        self.reduced_rhs = simp_final(self.F.T * (uu - n_v - self.M * Fdot_v * vv))
        self.reduced_equation = sp.Eq(self.Mr * dvv, self.reduced_rhs)
        self.lam = simp_final(self.E.T * (self.M * self.F * dvv + self.M * Fdot_v * vv
                                          + n_v - uu))
        self.steps = self._steps(sp, dvv, vv, uu)

    @classmethod
    def from_model(cls, model: Any, h: Any, D: Any, **kw: Any) -> SymbolicReducedDynamics:
        """From a symbolic model (e.g. :func:`roboctrl.models.symbolic.derive`): any object
        with SymPy ``M``, ``c``, ``g`` and symbols ``q``, ``dq``; :math:`n = c + g`.

        ``h`` is a list of expressions in ``model.q``, or a callable ``q -> list``.
        """
        import sympy as sp

        for attr in ("M", "c", "g", "q", "dq"):
            if not hasattr(model, attr):
                raise ModelError(f"model: expected a symbolic model with M, c, g, q, dq; "
                                 f"{type(model).__name__} has no {attr!r}")
        q, dq = list(model.q), list(model.dq)
        exprs = h(q) if callable(h) else h
        nvec = sp.Matrix(model.c) + sp.Matrix(model.g)
        return cls(sp.Matrix(model.M), nvec, exprs, q, dq, D, **kw)

    def singular_configurations(self) -> list[Any]:
        """Solutions of :math:`\\det[A; D] = 0` for the first joint variable it contains (SymPy
        ``solve``, a list of dicts; ``[]`` when :math:`[A; D]` is never singular)."""
        import sympy as sp

        qs = [x for x in self.q if x in self.det_AD.free_symbols]
        if not qs:
            return []
        return sp.solve(self.det_AD, qs[0], dict=True)

    def _steps(self, sp, dvv, vv, uu):
        L = sp.latex
        dq_ = sp.Matrix(self.dq)
        return [
            ("Dynamic model", L(self.M) + r"\ddot q + " + L(self.n_vec) + " = u"),
            ("Constraints", L(self.h) + " = 0"),
            ("Constraint Jacobian", r"A(q) = \frac{\partial h}{\partial q} = " + L(self.A)),
            ("Choice of D", r"D(q) = " + L(self.D) + r",\quad \det\begin{bmatrix}A\\D\end{bmatrix} = "
             + L(self.det_AD)),
            ("E and F", r"\begin{bmatrix}A\\D\end{bmatrix}^{-1} = [E\ F],\quad E = " + L(self.E)
             + r",\quad F = " + L(self.F)),
            ("Pseudo-velocities", r"v = D\dot q = " + L(self.D * dq_)),
            ("Inverse relation", r"\dot q = F v,\quad \ddot q = F\dot v + \dot F v,\quad "
             r"\dot F = -(E\dot A + F\dot D)F = " + L(self.Fdot)),
            ("Constrained model", r"M\ddot q + n = u + A^T\lambda"),
            ("Reduced model", r"F^T M F = " + L(self.Mr) + r",\quad (F^TMF)\dot v = F^T(u - n - M\dot F v)"
             r"\;\Rightarrow\; " + L(self.Mr * dvv) + " = " + L(self.reduced_rhs)),
            ("Multipliers", r"\lambda = E^T(MF\dot v + M\dot F v + n - u) = " + L(self.lam)),
        ]

    def to_latex(self) -> str:
        """The worked solution as a LaTeX ``enumerate`` list (one item per step)."""
        items = "\n".join(f"  \\item \\textbf{{{t}}}: $\\displaystyle {x}$" for t, x in self.steps)
        return "\\begin{enumerate}\n" + items + "\n\\end{enumerate}"

    def to_markdown(self) -> str:
        """The worked solution in Markdown with display math, step by step."""
        return "\n\n".join(f"**Step {i}. {t}**\n\n$$\n{x}\n$$" for i, (t, x) in
                           enumerate(self.steps, 1))

    def lambdify(self) -> dict[str, Any]:
        """Numeric callables ``{"E": f(q), "F": f(q), "Fdot": f(q, dq), "Mr": f(q)}``."""
        import sympy as sp

        return {
            "E": sp.lambdify([self.q], self.E, "numpy"),
            "F": sp.lambdify([self.q], self.F, "numpy"),
            "Fdot": sp.lambdify([self.q, self.dq], self.Fdot, "numpy"),
            "Mr": sp.lambdify([self.q], self.Mr, "numpy"),
            "dv": sp.lambdify([self.q, self.v, self.u],
                              self.Mr.LUsolve(self.reduced_rhs), "numpy"),
            "lam": sp.lambdify([self.q, self.v, self.dv, self.u], self.lam, "numpy"),
        }
