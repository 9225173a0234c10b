"""Regulation analyses: the gravity-gradient bound, PD equilibria, sufficient conditions (§8–9).

- :func:`gravity_gradient_bound` — :math:`\\alpha = \\max_q \\|\\partial g/\\partial q\\|_2` for
  any model of the protocol, with the closed form when the model offers one.
- :func:`pd_equilibrium` — where plain PD settles under gravity, :math:`K_P(q_d - q) = g(q)`.
- :func:`check_regulation` — the sufficient stability conditions of a regulation or
  iterative-learning law, with the numbers, as a :class:`ConditionReport`.
- :func:`closed_loop_jacobian` — the linearisation of the closed loop at an equilibrium,
  by central differences of :func:`roboctrl.simulation.closed_loop_dynamics`.

The bound lives in :mod:`roboctrl.analysis.gravity`, the equilibria and the linearisation in
:mod:`roboctrl.analysis.equilibrium`; their names are importable from here as well.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import describe
from ..errors import DimensionError, ModelError
from .equilibrium import PDEquilibrium, closed_loop_jacobian, pd_equilibrium
from .gravity import GravityBound, _alpha_of, _gravity_jacobian_fn, gravity_gradient_bound

__all__ = [
    "GravityBound",
    "gravity_gradient_bound",
    "PDEquilibrium",
    "pd_equilibrium",
    "Condition",
    "ConditionReport",
    "check_regulation",
    "closed_loop_jacobian",
]


# ---------------------------------------------------------------------------------------
# sufficient conditions
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Condition:
    """One sufficient condition with its numbers.

    ``required`` conditions make the verdict; the others are listed for information (e.g.
    the formulary's form of a theorem when a weaker condition suffices).
    """

    name: str
    statement: str
    value: float
    threshold: float | None
    satisfied: bool
    required: bool = True
    detail: str = ""

    def _cells(self):
        val = f"{self.value:.6g}"
        thr = "" if self.threshold is None else f"{self.threshold:.6g}"
        verdict = "yes" if self.satisfied else "NO"
        if not self.required:
            verdict += " (info)"
        return [self.name, self.statement, val, thr, verdict]


@dataclass(frozen=True)
class ConditionReport:
    """The sufficient conditions of a law on a robot and the overall verdict.

    Attributes
    ----------
    law : str
        Class name of the law.
    equation : str
        The law's LaTeX equation.
    conditions : tuple of Condition
    alpha : float or None
        The gravity bound used, with ``alpha_source``.
    notes : tuple of str
        Scope of the verdict (global/local, model exactness, equilibrium, …).
    """

    law: str
    equation: str
    conditions: tuple[Condition, ...]
    alpha: float | None = None
    alpha_source: str = ""
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def satisfied(self) -> bool:
        """True when every required condition holds (the stability claim is guaranteed)."""
        return all(c.satisfied for c in self.conditions if c.required)

    def __bool__(self) -> bool:
        return self.satisfied

    def __getitem__(self, name: str) -> Condition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"no condition named {name!r}; have {[c.name for c in self.conditions]}")

    def _header(self):
        verdict = "satisfied" if self.satisfied else "NOT guaranteed"
        a = "" if self.alpha is None else f"; alpha = {self.alpha:.6g} ({self.alpha_source})"
        return f"{self.law}: {verdict}{a}"

    def to_text(self) -> str:
        """A plain-text table of the conditions."""
        rows = [["condition", "statement", "value", "threshold", "holds"]]
        rows += [c._cells() for c in self.conditions]
        widths = [max(len(r[i]) for r in rows) for i in range(5)]
        fmt = lambda r: "  ".join(s.ljust(w) for s, w in zip(r, widths)).rstrip()
        lines = [self._header(), fmt(rows[0]), fmt(["-" * w for w in widths])]
        lines += [fmt(r) for r in rows[1:]]
        lines += [f"note: {s}" for s in self.notes]
        return "\n".join(lines)

    def to_markdown(self) -> str:
        """A Markdown table of the conditions (for reports)."""
        lines = [f"**{self._header()}**", "", f"$${self.equation}$$" if self.equation else "",
                 "", "| condition | statement | value | threshold | holds |",
                 "|---|---|---|---|---|"]
        lines += ["| " + " | ".join(c._cells()) + " |" for c in self.conditions]
        if self.notes:
            lines.append("")
            lines += [f"- {s}" for s in self.notes]
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.to_text()

    def __repr__(self) -> str:
        held = sum(c.satisfied for c in self.conditions)
        return f"ConditionReport({self._header()}; {held} of {len(self.conditions)} conditions hold)"

    def _repr_html_(self) -> str:
        """The verdict, the law's equation (MathML) and the conditions as a table (notebooks)."""
        from .._display import report_html

        return report_html(self._header(), ["condition", "statement", "value", "threshold",
                                            "holds"], [c._cells() for c in self.conditions],
                           equation=self.equation, notes=self.notes)


def _lam_min(K) -> float:
    return float(np.min(np.linalg.eigvalsh(np.asarray(K, float))))


def _batch_note(law):
    b = tuple(getattr(law, "batch_shape", ()) or ())
    return [f"batch of gain sets {b}: the worst member is reported"] if b else []


def _spd(name, K) -> Condition:
    lam = _lam_min(K)
    sym = bool(np.allclose(K, np.swapaxes(K, -1, -2)))
    return Condition(name=f"{name} SPD", statement=f"{name} = {name}ᵀ, λ_min({name}) > 0",
                     value=lam, threshold=0.0, satisfied=sym and lam > 0)


def _kp_alpha(law_kp, alpha, label="λ_min(Kp) > α", factor=1.0, required=True) -> Condition:
    lam = factor * _lam_min(law_kp)
    return Condition(name=label, statement=label, value=lam, threshold=alpha,
                     satisfied=lam > alpha, required=required)


def _gravity_gap(law_model, model, n, q=None, seed=0):
    """max ‖ĝ(q) − g(q)‖ over seeded samples (or at the given q)."""
    if q is None:
        q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (64, n))
    gap = np.asarray(law_model.gravity(q), float) - np.asarray(model.gravity(q), float)
    scale = max(1.0, float(np.abs(model.gravity(q)).max()))
    return float(np.max(np.linalg.norm(gap, axis=-1))), scale


def _pid_linearization(model, Kp, Ki, Kd, q_d):
    """Closed-loop Jacobian of PID at :math:`(q_d, 0, z^*)`, state (δq, δq̇, δz)."""
    n = int(model.n)
    M = np.asarray(model.inertia(q_d), float)
    G = np.asarray(_gravity_jacobian_fn(model)(q_d), float)
    Fv = np.diag(np.broadcast_to(np.asarray(getattr(model, "fv", np.zeros(n)), float), (n,)))
    Minv = np.linalg.inv(M)
    Z, I = np.zeros((n, n)), np.eye(n)
    return np.block([
        [Z, I, Z],
        [-Minv @ (Kp + G), -Minv @ (Kd + Fv), Minv @ Ki],
        [-I, Z, Z],
    ])


def check_regulation(controller: Any, model: Any = None, *, alpha: Any = None) -> ConditionReport:
    """The sufficient stability conditions of a regulation or learning law (§8–9).

    =========================  ==============================================================
    law                        required conditions (corrections §8, §9)
    =========================  ==============================================================
    ``PD``                     :math:`g(q_d) = 0`; :math:`K_P, K_D` SPD;
                               :math:`\\lambda_{min}(K_P) > \\alpha`
    ``PDGravityCancellation``  :math:`K_P, K_D` SPD; :math:`\\hat g = g` (exact model)
    ``PDGravityCompensation``  :math:`K_P, K_D` SPD; :math:`\\lambda_{min}(K_P) > \\alpha`;
                               :math:`\\hat g(q_d) = g(q_d)`
    ``PID``                    local: every eigenvalue of the closed-loop linearisation at
                               :math:`(q_d, 0)` in the open left half-plane; per joint the
                               1-DOF Routh condition :math:`(K_{D,i} + F_{v,i})(K_{P,i} +
                               \\partial g_i/\\partial q_i) > M_{ii} K_{I,i}` (the
                               corrections' frictionless form when :math:`F_v = 0`)
    ``IterativeLearning``      :math:`K_P, K_D` SPD; contraction
                               :math:`\\gamma\\lambda_{min}(K_P) > 2\\alpha`
                               (:math:`\\rho < 1`); the formulary's
                               :math:`\\lambda_{min}(K_P) > \\alpha` and
                               :math:`\\gamma \\ge 2` are listed (info)
    =========================  ==============================================================

    For ILC the formulary's theorem asks (a) :math:`\\lambda_{min}(K_P) > \\alpha` and (b)
    :math:`\\gamma \\ge 2`; together they imply the contraction
    :math:`\\gamma\\lambda_{min}(K_P) > 2\\alpha`, which alone suffices (each trial is a PD
    with constant feedforward, GAS for :math:`\\gamma\\lambda_{min}(K_P) > \\alpha`, and
    :math:`\\gamma K_P e_i = g(q_i) - g(q_{i-1})` gives :math:`\\|e_i\\| \\le
    \\rho\\|e_{i-1}\\|`). So (a) and (b) are listed for information and the verdict rests
    on the contraction (corrections §9).

    Parameters
    ----------
    controller : PD, PDGravityCancellation, PDGravityCompensation, PID or IterativeLearning
    model : RobotModel, optional
        The robot the law runs on (default: the law's own nominal model, if it has one).
    alpha : float or GravityBound, optional
        Gravity bound of ``model`` (default: its closed form, else
        :func:`gravity_gradient_bound`).

    Returns
    -------
    ConditionReport

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.control import PDGravityCompensation
    >>> robot = Planar2R()
    >>> law = PDGravityCompensation(robot, Kp=30.0, Kd=10.0, q_d=[0.5, 0.5])
    >>> rep = check_regulation(law, robot)
    >>> rep.satisfied, round(rep["λ_min(Kp) > α"].threshold, 4)
    (True, 21.1051)
    """
    kind = type(controller).__name__
    known = ("PD", "PDGravityCancellation", "PDGravityCompensation", "PID", "IterativeLearning")
    mro = [c.__name__ for c in type(controller).__mro__]
    kind = next((k for k in mro if k in known), None)
    if kind is None:
        raise ModelError(
            f"controller: expected one of {list(known)}, got {type(controller).__name__}; "
            f"no sufficient conditions are known for it"
        )
    if model is None:
        model = getattr(controller, "model", None)
        if model is None:
            raise ModelError(
                f"model: {kind} holds no model, so the robot to check it on must be given: "
                f"check_regulation(law, robot)"
            )
    n = int(model.n)
    if int(getattr(controller, "n", n)) != n:
        raise DimensionError(
            f"model: expected a robot with {controller.n} joints (the law's size), got n = {n}"
        )
    a, source = _alpha_of(model, alpha)
    Kp, Kd = np.asarray(controller.Kp), np.asarray(controller.Kd)
    q_d = np.asarray(controller.q_d, float)
    conds, notes = [], _batch_note(controller)
    eq = getattr(controller, "EQUATION", "")

    if kind == "PD":
        gd = float(np.linalg.norm(np.asarray(model.gravity(q_d), float)))
        scale = max(1.0, float(np.abs(model.gravity(np.zeros(n))).max()))
        conds += [
            Condition("g(q_d) = 0", "‖g(q_d)‖ = 0 (q_d an unforced equilibrium)", gd, 0.0,
                      gd <= 1e-9 * scale),
            _spd("Kp", Kp), _kp_alpha(Kp, a), _spd("Kd", Kd),
        ]
        if conds[2].satisfied:
            e = pd_equilibrium(model, Kp, q_d, alpha=a)
            notes.append(
                f"PD settles at the unique q_eq = {describe(e.q)} "
                f"(residual error ‖q_d − q_eq‖ = {np.max(e.error_norm):.4g})"
            )
        notes.append("global asymptotic stability of (q_d, 0); the conditions are sufficient only")
    elif kind == "PDGravityCancellation":
        gap, scale = _gravity_gap(controller.model, model, n)
        conds += [
            _spd("Kp", Kp), _spd("Kd", Kd),
            Condition("exact gravity", "max_q ‖ĝ(q) − g(q)‖ = 0", gap, 0.0, gap <= 1e-9 * scale,
                      detail="sampled at 64 seeded configurations"),
        ]
        notes.append("GAS for any SPD Kp, Kd, but only with the exact gravity model ĝ = g")
    elif kind == "PDGravityCompensation":
        gap, scale = _gravity_gap(controller.model, model, n, q=q_d)
        conds += [
            _spd("Kp", Kp), _spd("Kd", Kd), _kp_alpha(Kp, a),
            Condition("exact g(q_d)", "‖ĝ(q_d) − g(q_d)‖ = 0", gap, 0.0, gap <= 1e-9 * scale),
        ]
        notes.append("global asymptotic stability of (q_d, 0); the conditions are sufficient only")
    elif kind == "PID":
        Ki = np.asarray(controller.Ki)
        conds += [_spd("Kp", Kp), _spd("Kd", Kd)]
        ref = controller.reference
        from ..trajectory import is_constant

        if not is_constant(ref):
            notes.append("the reference moves: the check is at q_d(0) as for a set-point")
        Kps = Kp.reshape((-1, n, n))
        Kis = np.broadcast_to(Ki, Kp.shape[:-2] + (n, n)).reshape((-1, n, n))
        Kds = np.broadcast_to(Kd, Kp.shape[:-2] + (n, n)).reshape((-1, n, n))
        M = np.asarray(model.inertia(q_d), float)
        G = np.asarray(_gravity_jacobian_fn(model)(q_d), float)
        fv = np.broadcast_to(np.asarray(getattr(model, "fv", np.zeros(n)), float), (n,))
        worst_re, worst_margin = -np.inf, np.inf
        for P, I_, D in zip(Kps, Kis, Kds):
            A = _pid_linearization(model, P, I_, D, q_d)
            eig = np.linalg.eigvals(A)
            if np.allclose(I_, 0):  # no integral action: z does not feed back
                eig = np.linalg.eigvals(A[: 2 * n, : 2 * n])
            worst_re = max(worst_re, float(eig.real.max()))
            margin = (np.diag(D) + fv) * (np.diag(P) + np.diag(G)) - np.diag(M) * np.diag(I_)
            worst_margin = min(worst_margin, float(margin.min()))
        conds += [
            Condition("linearisation Hurwitz", "max Re λ(A) < 0 at (q_d, 0, z*)", worst_re, 0.0,
                      worst_re < 0, detail="A = ∂f/∂(q, q̇, z) with z* = Ki⁻¹ g(q_d)"),
            Condition("Routh per joint",
                      "min_i (K_D,i + F_v,i)(K_P,i + ∂g_i/∂q_i) − M_ii K_I,i > 0 "
                      "(1-DOF, decoupled)",
                      worst_margin, 0.0, worst_margin > 0, required=n == 1),
        ]
        notes.append("PID stability is local (linearisation at q_d); for n > 1 the per-joint "
                     "Routh test ignores coupling and is informative only")
    else:  # IterativeLearning
        gamma = float(np.min(controller.gamma))
        lam = _lam_min(Kp)
        gl = float(np.min(np.asarray(controller.gamma) * np.linalg.eigvalsh(Kp)[..., 0]))
        rho = a / (gl - a) if gl > a else math.inf
        conds += [
            _spd("Kp", Kp), _spd("Kd", Kd),
            Condition("(a) λ_min(Kp) > α", "λ_min(Kp) > α", lam, a, lam > a, required=False),
            Condition("(b) γ ≥ 2", "γ ≥ 2", gamma, 2.0, gamma >= 2.0, required=False),
            Condition("contraction γλ_min(Kp) > 2α", "γ λ_min(Kp) > 2α  (ρ < 1)", gl, 2 * a,
                      gl > 2 * a, detail=f"ρ = α/(γλ_min(Kp) − α) = {rho:.6g}"),
        ]
        notes.append(f"ρ = α/(γλ_min(Kp) − α) = {rho:.6g}; ‖e_i‖ ≤ ρ‖e_(i−1)‖ for i ≥ 2")
        notes.append("(a) and (b) are the formulary's theorem and imply the contraction")
    return ConditionReport(law=type(controller).__name__, equation=eq, conditions=tuple(conds),
                           alpha=a, alpha_source=source, notes=tuple(notes))
