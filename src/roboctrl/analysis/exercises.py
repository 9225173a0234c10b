"""The formulary's worked-exercise tools ("Formule utili"): exact small computations.

- :func:`time_scaling`: the torque-limited uniform time scaling of a joint trajectory.
- :func:`max_contact_force`: the largest end-effector force under torque bounds (LP).
- :func:`rest_to_rest_duration`: the shortest rest-to-rest polynomial motion under
  velocity, acceleration and jerk bounds (closed form).
- :func:`lyapunov_along`: a law's Lyapunov function and its derivative along a run.

Each returns a result object with ``to_text()`` and ``to_markdown()`` (a worked solution).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._deprecated import moved, warn_moved
from .._validate import as_positive, as_vector
from ..errors import InfeasibleError, ModelError, ParameterError
from ..models.base import matvec

__all__ = [
    "TimeScaling", "time_scaling", "ContactForce", "max_contact_force",
    "rest_to_rest_duration", "LyapunovTrace", "lyapunov_along",
]


def _md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# torque-limited time scaling (exercise "15/07/20 ex.4")
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TimeScaling:
    """The slowest-necessary uniform time scaling :math:`t \\to t/k` of a trajectory.

    Attributes
    ----------
    k : float
        The smallest feasible factor (the new duration is :math:`kT`; :math:`k < 1` speeds up).
    duration : float
        :math:`kT`.
    binding_joint : int
        The joint whose bound becomes active (0-based).
    binding_s : float
        The instant of the original trajectory where it does (scaled time ``k * binding_s``).
    t, tau : arrays (N,), (N, n)
        The scaled time grid and the torque profile :math:`\\tau_k(t)`.
    tau_max : array (n,)
    peak_ratio : array (n,)
        :math:`\\max_t |\\tau_{k,i}|/\\tau_{max,i}` per joint (1 on the binding joint).
    """

    k: float
    duration: float
    binding_joint: int
    binding_s: float
    t: np.ndarray
    tau: np.ndarray
    tau_max: np.ndarray
    peak_ratio: np.ndarray
    original_duration: float
    original_peak_ratio: np.ndarray

    def to_text(self) -> str:
        lines = [f"smallest uniform time scaling k = {self.k:.6g} (duration {self.original_duration:g} s"
                 f" → {self.duration:.6g} s)",
                 f"binding joint {self.binding_joint + 1} at s = {self.binding_s:.6g} s of the "
                 f"original motion (t = {self.k * self.binding_s:.6g} s scaled)"]
        for i, (r0, r) in enumerate(zip(self.original_peak_ratio, self.peak_ratio)):
            lines.append(f"joint {i + 1}: peak |τ|/τ_max {r0:.4f} (k = 1) → {r:.6f}")
        return "\n".join(lines)

    def to_markdown(self) -> str:
        rows = [[i + 1, f"{self.tau_max[i]:g}", f"{r0:.4f}", f"{r:.6f}"]
                for i, (r0, r) in enumerate(zip(self.original_peak_ratio, self.peak_ratio))]
        return "\n".join([
            "### Torque-limited time scaling",
            "",
            "With $q_k(t) = q(t/k)$: $\\dot q_k = q'/k$, $\\ddot q_k = q''/k^2$, and since "
            "$c$ is quadratic in the velocity,",
            "$$\\tau_k = \\frac{M(q)q'' + c(q, q')}{k^2} + \\frac{F_v q'}{k} + g(q).$$",
            "With $x = 1/k$ each bound $|a_i x^2 + b_i x + g_i| \\le \\tau_{max,i}$ holds on an "
            "interval around $x = 0$ (if gravity alone is feasible); the largest common $x$ "
            "gives the smallest $k$.",
            "",
            f"**k = {self.k:.6g}**, duration {self.original_duration:g} s → "
            f"{self.duration:.6g} s; binding joint {self.binding_joint + 1} at "
            f"s = {self.binding_s:.6g} s.",
            "",
            _md_table(["joint", "τ_max", "peak ratio at k = 1", "peak ratio at k"], rows),
        ])


def _first_exit(a, b, g, tau, x_hi):
    """Smallest x > 0 where |a x² + b x + g| reaches tau (∞ when never), per element."""
    out = np.full(np.shape(a), np.inf)
    for sign in (1.0, -1.0):
        # a x² + b x + (g − sign τ) = 0
        c = g - sign * tau
        with np.errstate(divide="ignore", invalid="ignore"):
            disc = b * b - 4 * a * c
            sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
            quad = np.abs(a) > 1e-300
            r1 = np.where(quad, (-b - sq) / (2 * a), np.where(np.abs(b) > 1e-300, -c / b, np.nan))
            r2 = np.where(quad, (-b + sq) / (2 * a), np.nan)
        for r in (r1, r2):
            ok = np.isfinite(r) & (r > 0)
            out = np.where(ok & (r < out), r, out)
    return np.minimum(out, x_hi)


def time_scaling(model: Any, reference: Any, tau_max: ArrayLike, *, duration: float | None = None,
                 t0: float | None = None, samples: int = 4001,
                 tol: float = 1e-12) -> TimeScaling:
    """The smallest uniform time scaling that keeps :math:`|\\tau_i| \\le \\tau_{max,i}`.

    .. math::

        \\tau_k(t) = \\frac{M(q)q'' + c(q, q')}{k^2} + \\frac{F_v q'}{k} + g(q),
        \\qquad q = q(t/k)

    Parameters
    ----------
    model : RobotModel
    reference : Reference
        The joint trajectory :math:`q(s)`, :math:`s \\in [t_0, t_0 + T]`.
    tau_max : array (n,)
        Torque bounds, positive.
    duration, t0 : float, optional
        The span of the motion (default: the reference's ``T`` and ``t0``, or its waypoint times).

    Raises
    ------
    InfeasibleError
        When gravity alone violates a bound somewhere (no k, however large, helps).

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.trajectory import Quintic
    >>> sol = time_scaling(Planar2R(), Quintic([0.0, 0.0], [1.0, 1.0], T=1.0), [60.0, 30.0])
    >>> round(float(sol.peak_ratio.max()), 6)
    1.0
    """
    n = model.n
    tau_max = as_positive("tau_max", as_vector("tau_max", tau_max, n, batch=False))
    if t0 is None:
        t0 = float(getattr(reference, "t0", getattr(reference, "times", [0.0])[0]))
    if duration is None:
        if hasattr(reference, "T"):
            duration = float(reference.T)
        elif hasattr(reference, "times"):
            duration = float(reference.times[-1] - reference.times[0])
        else:
            raise ParameterError("duration: the reference has no T or times; pass duration=")
    duration = float(as_positive("duration", duration, shape=()))

    def terms(s):
        q, dq, ddq = reference.evaluate(np.atleast_1d(s))
        a = matvec(model.inertia(q), ddq) + model.coriolis(q, dq)
        return a, model.friction(dq), model.gravity(q)

    s = np.linspace(t0, t0 + duration, samples)
    a, b, g = terms(s)
    over = np.abs(g) > tau_max
    if np.any(over):
        j, i = np.argwhere(over)[0]
        raise InfeasibleError(
            f"tau_max: gravity alone needs |g_{i + 1}| = {abs(g[j, i]):.6g} > τ_max,{i + 1} = "
            f"{tau_max[i]:g} at s = {s[j]:.6g} s (q = {np.round(reference.evaluate(s[j])[0], 6).tolist()}); "
            f"no time scaling is feasible")
    x = _first_exit(a, b, g, tau_max, np.inf)
    if not np.isfinite(x).any():  # a static trajectory: every speed is feasible
        raise InfeasibleError("reference: the motion exerts no dynamic torque; any k > 0 is feasible")
    j, i = np.unravel_index(np.argmin(x), x.shape)

    from scipy.optimize import brentq, minimize_scalar  # on use: `import roboctrl.analysis` stays light

    # refine the binding instant on the continuous trajectory: maximise the ratio near s[j]
    def ratio(sv, xv):
        av, bv, gv = terms(sv)
        return abs(av[0, i] * xv**2 + bv[0, i] * xv + gv[0, i]) / tau_max[i]

    xk = float(x[j, i])
    lo, hi = s[max(j - 1, 0)], s[min(j + 1, samples - 1)]
    s_star = s[j]
    for _ in range(30):
        opt = minimize_scalar(lambda sv, xv=xk: -ratio(sv, xv), bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-13})
        s_star = float(opt.x) if -opt.fun > ratio(s_star, xk) else s_star
        if ratio(s_star, xk) <= 1 + tol:
            break
        xk = brentq(lambda xv, sv=s_star: ratio(sv, xv) - 1.0, 0.0, xk, xtol=1e-15)
    k = 1.0 / xk
    tau = a * xk**2 + b * xk + g
    t_scaled = (s - t0) * k
    return TimeScaling(k=k, duration=k * duration, binding_joint=int(i), binding_s=float(s_star),
                       t=t_scaled, tau=tau, tau_max=tau_max,
                       peak_ratio=np.abs(tau).max(0) / tau_max, original_duration=duration,
                       original_peak_ratio=np.abs(a + b + g).max(0) / tau_max)


# ---------------------------------------------------------------------------------------------
# maximum contact force under torque bounds (exercise "27/10/14 ex.2")
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ContactForce:
    """The largest end-effector force satisfying :math:`|g(q) + J^T F| \\le \\tau_{max}`.

    ``force`` is the optimal force vector, ``magnitude`` its norm, ``binding_joint`` the
    joint at its bound (0-based), ``tau`` the joint torques :math:`g + J^T F` at the optimum.
    """

    force: np.ndarray
    magnitude: float
    direction: np.ndarray | None
    binding_joint: int
    tau: np.ndarray
    tau_max: np.ndarray
    q: np.ndarray

    def to_text(self) -> str:
        what = ("in the direction " + str(np.round(self.direction, 6).tolist())
                if self.direction is not None else "of any direction")
        return (f"largest force {what}: |F| = {self.magnitude:.6g}, F = "
                f"{np.round(self.force, 6).tolist()}; binding joint {self.binding_joint + 1} "
                f"(τ = {self.tau[self.binding_joint]:.6g}, bound ±{self.tau_max[self.binding_joint]:g})")

    def to_markdown(self) -> str:
        rows = [[i + 1, f"{t:.6g}", f"{m:g}", "**yes**" if i == self.binding_joint else ""]
                for i, (t, m) in enumerate(zip(self.tau, self.tau_max))]
        return "\n".join([
            "### Maximum contact force under torque bounds",
            "",
            "Static balance: the torque that makes the end effector push with force $F$ is "
            "$\\tau = g(q) + J^T(q) F$; the bounds $-\\tau_{max} \\le g + J^T F \\le \\tau_{max}$ "
            "are linear in $F$, so a direction gives a linear program in the magnitude, and the "
            "largest force of any direction sits at a vertex of the feasible polytope.",
            "",
            self.to_text(),
            "",
            _md_table(["joint", "τ = g + JᵀF", "τ_max", "binding"], rows),
        ])


def max_contact_force(model: Any, q: ArrayLike, tau_max: ArrayLike,
                      direction: ArrayLike | None = None) -> ContactForce:
    """The largest force the end effector can exert at ``q`` under torque bounds.

    With a ``direction`` :math:`d` it solves the linear program

    .. math:: \\max_f f \\quad\\text{s.t.}\\quad -\\tau_{max} \\le g(q) + f J^T d \\le \\tau_{max}

    with :func:`scipy.optimize.linprog`; without one, the largest :math:`\\|F\\|` over the
    polytope :math:`\\{F: |g + J^TF| \\le \\tau_{max}\\}`, found exactly at its vertices.

    >>> from roboctrl.models import Planar2R
    >>> sol = max_contact_force(Planar2R(), [0.0, 1.5707963], [50.0, 30.0], direction=[0.0, -1.0])
    >>> sol.binding_joint, round(sol.magnitude, 4)
    (0, 64.715)
    """
    n = model.n
    q = as_vector("q", q, n, batch=False)
    tau_max = as_positive("tau_max", as_vector("tau_max", tau_max, n, batch=False))
    g = model.gravity(q)
    if np.any(np.abs(g) > tau_max):
        i = int(np.argmax(np.abs(g) - tau_max))
        raise InfeasibleError(f"tau_max: gravity alone needs |g_{i + 1}| = {abs(g[i]):.6g} > "
                              f"{tau_max[i]:g}; the arm cannot even hold q")
    J = model.jacobian(q)
    m = J.shape[0]
    A = J.T  # τ = g + A F
    if direction is not None:
        d = as_vector("direction", direction, m, batch=False)
        nd = np.linalg.norm(d)
        if nd == 0:
            raise ParameterError("direction: expected a non-zero vector")
        d = d / nd
        col = A @ d
        from scipy.optimize import linprog  # on use: `import roboctrl.analysis` stays light

        res = linprog(c=[-1.0], A_ub=np.concatenate([col, -col])[:, None],
                      b_ub=np.concatenate([tau_max - g, tau_max + g]), bounds=[(0, None)],
                      method="highs")
        if res.status == 3:
            raise InfeasibleError("direction: the force is unbounded in this direction "
                                  "(Jᵀd = 0: a singular configuration)")
        f = float(res.x[0])
        F = f * d
    else:
        F, f, d = _max_norm_vertex(A, g, tau_max), None, None
        f = float(np.linalg.norm(F))
    tau = g + A @ F
    slack = tau_max - np.abs(tau)
    return ContactForce(force=F, magnitude=f, direction=d, binding_joint=int(np.argmin(slack)),
                        tau=tau, tau_max=tau_max, q=q)


def _max_norm_vertex(A, g, tau_max):
    """Vertex of {F: |g + A F| ≤ τ} with the largest norm (exact enumeration)."""
    n, m = A.shape
    if np.linalg.matrix_rank(A) < m:
        raise InfeasibleError("q: Jᵀ has a null space here (singular configuration): the force "
                              "is unbounded along it")
    rows = np.concatenate([A, -A])
    rhs = np.concatenate([tau_max - g, tau_max + g])
    best, best_norm = None, -1.0
    for idx in itertools.combinations(range(2 * n), m):
        sub = rows[list(idx)]
        if abs(np.linalg.det(sub)) < 1e-12:
            continue
        F = np.linalg.solve(sub, rhs[list(idx)])
        if np.all(rows @ F <= rhs + 1e-9) and np.linalg.norm(F) > best_norm:
            best, best_norm = F, float(np.linalg.norm(F))
    return best


# ---------------------------------------------------------------------------------------------
# rest-to-rest polynomials under velocity/acceleration/jerk bounds (exercise "06/06/17 ex.1")
# ---------------------------------------------------------------------------------------------
def rest_to_rest_duration(delta: float, *, v_max: float | None = None, a_max: float | None = None,
                          j_max: float | None = None, degree: int = 5) -> dict:
    """The shortest duration of a rest-to-rest polynomial of ``degree`` under bounds.

    With the normalised law's peaks :math:`c_v, c_a, c_j` (closed form; see
    :meth:`roboctrl.trajectory.Polynomial.peaks`) and :math:`\\Delta = |q_f - q_0|`:

    .. math:: T = \\max\\left(\\frac{c_v\\Delta}{v_{max}},
                  \\sqrt{\\frac{c_a\\Delta}{a_{max}}},
                  \\sqrt[3]{\\frac{c_j\\Delta}{j_{max}}}\\right)

    Returns a dict with ``T``, the ``binding`` quantity and the candidate durations.

    >>> out = rest_to_rest_duration(1.0, v_max=1.0, a_max=10.0, j_max=100.0, degree=5)
    >>> out["binding"], round(out["T"], 6)
    ('velocity', 1.875)
    """
    from ..trajectory import Polynomial

    delta = float(abs(as_vector("delta", np.atleast_1d(delta), 1, batch=False)[0]))
    peaks = Polynomial([0.0], [1.0], 1.0, degree=degree).peaks()
    cand = {}
    for name, bound, power in (("velocity", v_max, 1), ("acceleration", a_max, 2),
                               ("jerk", j_max, 3)):
        if bound is not None:
            b = float(as_positive(name[0] + "_max", bound, shape=()))
            cand[name] = (float(peaks[name][0]) * delta / b) ** (1.0 / power)
    if not cand:
        raise ParameterError("v_max, a_max, j_max: give at least one bound")
    binding = max(cand, key=cand.get)
    return {"T": cand[binding], "binding": binding, "candidates": cand,
            "peaks": {k: float(v[0]) for k, v in peaks.items()}, "degree": degree}


# ---------------------------------------------------------------------------------------------
# Lyapunov functions along a run
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LyapunovTrace:
    """:math:`V(t)` of a law along a simulated run, its numerical derivative and a verdict."""

    law: str
    expression: str
    t: np.ndarray
    V: np.ndarray
    dV: np.ndarray
    max_increase: float
    tolerance: float
    notes: tuple = field(default_factory=tuple)

    @property
    def non_increasing(self) -> bool:
        return bool(self.max_increase <= self.tolerance)

    def to_text(self) -> str:
        return (f"{self.law}: V = {self.expression}; V(0) = {self.V[0]:.6g}, V(T) = "
                f"{self.V[-1]:.6g}; largest increase {self.max_increase:.3g} "
                f"(tolerance {self.tolerance:.1g}) → "
                f"{'non-increasing' if self.non_increasing else 'INCREASES'}")

    def to_markdown(self) -> str:
        return f"$$V = {self.expression}$$\n\n{self.to_text()}"

    def plot(self, ax: Any = None) -> Any:
        """Deprecated: :func:`roboctrl.plot.plot_lyapunov` draws :math:`V` and :math:`\\dot V`."""
        from ..plot.lyapunov import plot_lyapunov  # the deprecation shim (tests/test_layers.py)

        warn_moved("LyapunovTrace.plot()", "roboctrl.plot.plot_lyapunov(trace)")
        return plot_lyapunov(self, ax=ax)


def _quad(x, K):
    return 0.5 * np.einsum("...i,...i->...", x, matvec(K, x))


def lyapunov_along(result: Any, robot: Any = None, *,
                   tolerance: float | None = None) -> LyapunovTrace:
    """The Lyapunov function of the run's law evaluated along it (true robot's M).

    ===========================  =========================================================
    law                          V
    ===========================  =========================================================
    PD + g(q)                    ½q̇ᵀMq̇ + ½eᵀK_Pe                      (§8)
    PD + g(q_d), PD (g(q_d)=0)   ½q̇ᵀMq̇ + ½eᵀK_Pe + U(q) − U(q_d) + eᵀg(q_d)   (§8)
    FeedbackLinearization        ½ėᵀė + ½eᵀK_Pe (exact model: V̇ = −ėᵀK_Dė)   (§10)
    PadenPanja                   ½ėᵀMė + ½eᵀK_Pe                      (§10)
    SlotineLi                    ½sᵀMs + ½ãᵀΓ⁻¹ã, ã = â − a          (§12)
    Cartesian FL                 ½ėᵀė + ½eᵀK_Pe in the task space      (§13)
    ===========================  =========================================================
    """
    law = result.controller
    robot = robot if robot is not None else result.robot
    known = ("PDGravityCancellation", "PDGravityCompensation", "PD", "FeedbackLinearization",
             "CartesianFeedbackLinearization", "PadenPanja", "SlotineLi")
    name = next((c.__name__ for c in type(law).__mro__ if c.__name__ in known), type(law).__name__)
    q, dq = result.q, result.dq
    notes = []
    if name in ("PDGravityCancellation",):
        e = result.e
        V = robot.kinetic_energy(q, dq) + _quad(e, law.Kp)
        expr = r"\tfrac12\dot q^TM\dot q + \tfrac12 e^TK_Pe"
    elif name in ("PDGravityCompensation", "PD"):
        e = result.e
        q_d = law.q_d
        g_d = robot.gravity(q_d)
        V = (robot.kinetic_energy(q, dq) + _quad(e, law.Kp) + robot.potential_energy(q)
             - robot.potential_energy(q_d) + np.einsum("...i,i->...", e, g_d))
        expr = r"\tfrac12\dot q^TM\dot q + \tfrac12 e^TK_Pe + U(q) - U(q_d) + e^Tg(q_d)"
        if name == "PD" and np.abs(g_d).max() > 1e-9:
            notes.append("g(q_d) ≠ 0: PD uses no g(q_d); V is that of PD + g(q_d), so it "
                         "need not decrease")
    elif name in ("FeedbackLinearization", "CartesianFeedbackLinearization"):
        e, de = result.e, result.de
        V = 0.5 * np.einsum("...i,...i->...", de, de) + _quad(e, law.Kp)
        expr = r"\tfrac12\dot e^T\dot e + \tfrac12 e^TK_Pe"
    elif name == "PadenPanja":
        e, de = result.e, result.de
        V = 0.5 * np.einsum("...i,...i->...", de, matvec(robot.inertia(q), de)) + _quad(e, law.Kp)
        expr = r"\tfrac12\dot e^TM\dot e + \tfrac12 e^TK_Pe"
    elif name == "SlotineLi":
        e, de = result.e, result.de
        Lam = law.Lambda
        s = de + matvec(Lam, e)  # s = q̇_r − q̇ = ė + Λe
        a_true = np.asarray(robot.parameters, float)
        if result.z.shape[-1] != a_true.shape[0]:
            raise ModelError("lyapunov_along: the estimate and the robot's parameters differ in "
                             "length; pass the robot whose parameters â estimates")
        at = result.z - a_true
        V = (0.5 * np.einsum("...i,...i->...", s, matvec(robot.inertia(q), s))
             + _quad(at, np.linalg.inv(law.Gamma)))
        expr = r"\tfrac12 s^TMs + \tfrac12\tilde a^T\Gamma^{-1}\tilde a"
    else:
        raise ModelError(f"lyapunov_along: no Lyapunov function is recorded for {name}")
    t = result.t
    dV = np.gradient(V, t, axis=0)
    inc = np.diff(V, axis=0)
    scale = max(float(np.abs(V).max()), 1e-12)
    tol = tolerance if tolerance is not None else 1e-8 * scale
    return LyapunovTrace(law=name, expression=expr, t=t, V=V, dV=dV,
                         max_increase=float(max(inc.max(), 0.0)) if inc.size else 0.0,
                         tolerance=tol, notes=tuple(notes))


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..scenario import exercises

    return exercises


__getattr__ = moved(__name__, ("time_scaling_file", "contact_force_file"), _new_home)
