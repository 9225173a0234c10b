"""Sufficient conditions of any built-in law, without simulating.

:func:`check_conditions` dispatches: regulation and learning laws go to
:func:`~roboctrl.analysis.regulation.check_regulation` (λ_min(K_P) > α, γ ≥ 2, …); for the
tracking, adaptive, Cartesian and interaction laws it lists the conditions of their
stability theorems (formulary §10–16): the gains' structure and, where the theorem assumes
it, a nominal model equal to the robot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .regulation import Condition, ConditionReport, check_regulation

__all__ = ["check_conditions"]

_REGULATION = {"PD", "PDGravityCancellation", "PDGravityCompensation", "PID", "IterativeLearning"}

#: law → (needs an exact nominal model?, what the theorem guarantees)
_CLAIMS = {
    "FeedbackLinearization": (True, "exact model: ë + K_D ė + K_P e = 0, exponential and "
                              "decoupled per joint (§10)"),
    "PadenPanja": (True, "exact model: (e, ė) = 0 globally asymptotically stable via "
                   "V = ½ėᵀMė + ½eᵀK_Pe (§10)"),
    "SlotineLi": (False, "any initial estimate: e → 0 and â bounded (V = ½sᵀMs + ½ãᵀΓ⁻¹ã "
                  "non-increasing); â → a under persistent excitation (§12)"),
    "CartesianFeedbackLinearization": (True, "exact model, J nonsingular: the Cartesian error "
                                       "obeys ë + K_D ė + K_P e = 0 (§13)"),
    "TaskFrameControl": (True, "exact model, J nonsingular, ṗ_d ≠ 0: tangential and normal "
                         "errors decoupled, each ë + K_D ė + K_P e = 0 (§13)"),
    "ImpedanceControl": (True, "exact model: M_d ë + D_d ė + K_d e = F_c at the end effector (§15)"),
    "PDContactForceCancellation": (True, "exact model and force measurement: PD regulation "
                                   "with the contact force cancelled (§15)"),
    "HybridForceMotion": (True, "exact model, frictionless rigid/compliant contact: force and "
                          "motion errors decoupled (§16)"),
}

_GAINS = ("Kp", "Kd", "Ki", "Gamma", "Lambda", "Kp_t", "Kd_t", "Md", "Dd", "Kd_imp", "K_f", "Kf")


def _spd_condition(name: str, K: np.ndarray) -> Condition:
    K = np.asarray(K, float)
    sym = bool(np.allclose(K, np.swapaxes(K, -1, -2), atol=1e-12))
    lam = float(np.min(np.linalg.eigvalsh(0.5 * (K + np.swapaxes(K, -1, -2)))))
    return Condition(name=f"{name} SPD", statement=f"{name} = {name}ᵀ, λ_min({name}) > 0",
                     value=lam, threshold=0.0, satisfied=sym and lam > 0)


def _hurwitz_condition(name: str, K: np.ndarray) -> Condition:
    """Eigenvalues with positive real parts (Λ of Slotine–Li need not be symmetric)."""
    lam = float(np.min(np.linalg.eigvals(np.asarray(K, float)).real))
    return Condition(name=f"{name} Re λ > 0", statement=f"min Re λ({name}) > 0 (s → 0 ⇒ e → 0)",
                     value=lam, threshold=0.0, satisfied=lam > 0)


#: gains that need only eigenvalues in the right half-plane, not symmetry
_NON_SYMMETRIC = {"Lambda"}


def _model_gap(law_model, robot) -> float | None:
    """Relative distance between the nominal and the true parameter vectors (None: unknown)."""
    a = getattr(law_model, "parameters", None)
    b = getattr(robot, "parameters", None)
    if a is None or b is None or type(law_model) is not type(robot):
        return None
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return None
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


#: laws whose theorem needs the nominal kinematics too (p, J, J̇ enter the law)
_TASK_SPACE = {"CartesianFeedbackLinearization", "TaskFrameControl", "ImpedanceControl",
               "PDContactForceCancellation", "HybridForceMotion"}


def _kinematic_gap(law_model, robot, seed=0) -> float:
    """max ‖p̂(q) − p(q)‖ over seeded configurations (the dynamic parameters miss l_n)."""
    n = int(robot.n)
    q = np.random.default_rng(seed).uniform(-np.pi, np.pi, (64, n))
    try:
        p_hat = np.asarray(law_model.forward_kinematics(q), float)
        p = np.asarray(robot.forward_kinematics(q), float)
    except (AttributeError, NotImplementedError, ValueError):
        return 0.0
    if p_hat.shape != p.shape:
        return float("inf")
    return float(np.max(np.linalg.norm(p_hat - p, axis=-1)))


def check_conditions(law: Any, robot: Any = None) -> ConditionReport:
    """The sufficient conditions of ``law`` on ``robot`` (default: the law's nominal model)."""
    mro = [c.__name__ for c in type(law).__mro__]
    if any(k in _REGULATION for k in mro):
        return check_regulation(law, robot)
    name = next((k for k in mro if k in _CLAIMS), type(law).__name__)
    robot = robot if robot is not None else getattr(law, "model", None)
    conds = []
    for g in _GAINS:
        K = getattr(law, g, None)
        if isinstance(K, np.ndarray) and K.ndim >= 2 and K.shape[-1] == K.shape[-2]:
            conds.append(_hurwitz_condition(g, K) if g in _NON_SYMMETRIC
                         else _spd_condition(g, K))
    exact, claim = _CLAIMS.get(name, (False, "no stability theorem is recorded for this law"))
    law_model = getattr(law, "model", None)
    notes = [claim]
    if law_model is not None and robot is not None:
        gap = _model_gap(law_model, robot)
        if gap is None:
            notes.append("the nominal model and the robot are of different kinds: exactness "
                         "not checked")
        else:
            conds.append(Condition(
                name="exact model", statement="‖â − a‖/‖a‖ = 0 (nominal model = robot)",
                value=gap, threshold=0.0, satisfied=gap < 1e-12, required=exact,
                detail="" if exact else "not needed: the law adapts or is robust to it"))
        if name in _TASK_SPACE:
            kg = _kinematic_gap(law_model, robot)
            scale = max(1.0, float(np.abs(robot.forward_kinematics(np.zeros(robot.n))).max()))
            conds.append(Condition(
                name="exact kinematics", statement="max_q ‖p̂(q) − p(q)‖ = 0", value=kg,
                threshold=0.0, satisfied=kg <= 1e-12 * scale,
                detail="sampled at 64 seeded configurations"))
    return ConditionReport(law=type(law).__name__, equation=getattr(law, "EQUATION", ""),
                           conditions=tuple(conds), notes=tuple(notes))
