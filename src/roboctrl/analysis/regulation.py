"""Regulation analyses: the gravity-gradient bound, PD equilibria, sufficient conditions (§8–9).

- :func:`gravity_gradient_bound` — :math:`\\alpha = \\max_q \\|\\partial g/\\partial q\\|_2` for
  any model of the protocol, with the closed form when the model offers one.
- :func:`pd_equilibrium` — where plain PD settles under gravity, :math:`K_P(q_d - q) = g(q)`.
- :func:`check_regulation` — the sufficient stability conditions of a regulation or
  iterative-learning law, with the numbers, as a :class:`ConditionReport`.
- :func:`closed_loop_jacobian` — the linearisation of the closed loop at an equilibrium,
  by central differences of :func:`roboctrl.simulation.closed_loop_dynamics`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize
from scipy.stats import qmc

from .._validate import as_array, as_gain, as_vector, check_finite, describe
from ..errors import DimensionError, InfeasibleError, ModelError, ParameterError
from ..models.base import matvec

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
# the gravity-gradient bound α
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class GravityBound:
    """The gravity-gradient bound :math:`\\alpha` and its companions.

    Attributes
    ----------
    alpha : float
        :math:`\\max_q \\|\\partial g/\\partial q(q)\\|_2` found by the search [N m/rad].
    maximiser : numpy.ndarray, shape (n,)
        The configuration where the maximum is attained.
    closed_form : float or None
        The model's own closed-form value (``model.gravity_gradient_bound()``), if any.
    triangle : float
        :math:`\\sum_{ij} \\max_q |\\partial g_i/\\partial q_j|` — the triangle inequality over
        the entries, an upper bound of :math:`\\alpha`.
    entrywise : float
        :math:`\\|B\\|_2` with :math:`B_{ij} = \\max_q |\\partial g_i/\\partial q_j|`, an upper
        bound (the spectral norm is monotone on non-negative matrices).
    frobenius : float
        :math:`\\max_q \\|\\partial g/\\partial q\\|_F \\ge \\alpha`.
    samples : int
        Number of configurations of the multistart search.
    assumptions : tuple of str
        What the search assumed (ranges of the coordinates, prismatic joints).
    """

    alpha: float
    maximiser: np.ndarray
    closed_form: float | None
    triangle: float
    entrywise: float
    frobenius: float
    samples: int
    assumptions: tuple[str, ...] = ()

    def __float__(self) -> float:
        return float(self.alpha)

    def to_text(self) -> str:
        lines = [f"alpha = {self.alpha:.10g} at q = {describe(self.maximiser)}"]
        if self.closed_form is not None:
            lines.append(f"closed form = {self.closed_form:.10g}")
        lines.append(
            f"upper bounds: entrywise {self.entrywise:.6g}, Frobenius {self.frobenius:.6g}, "
            f"triangle {self.triangle:.6g}"
        )
        lines += [f"assumption: {a}" for a in self.assumptions]
        return "\n".join(lines)


def _gravity_jacobian_fn(model):
    gj = getattr(model, "gravity_jacobian", None)
    if callable(gj):
        return gj
    grav = getattr(model, "gravity", None)
    if not callable(grav):
        raise ModelError(
            f"model: expected an object with gravity(q) or gravity_jacobian(q); "
            f"{type(model).__name__} has neither"
        )

    def fd(q, step=1e-3):  # fourth-order central differences: error ~ 1e-12 relative
        q = np.asarray(q, float)
        cols = []
        for j in range(q.shape[-1]):
            d = np.zeros(q.shape[-1])
            d[j] = step
            cols.append((8 * (grav(q + d) - grav(q - d)) - (grav(q + 2 * d) - grav(q - 2 * d)))
                        / (12 * step))
        return np.stack(cols, -1)

    return fd


def _spectral(A: np.ndarray) -> np.ndarray:
    """‖A‖₂ of a batch of (nearly) symmetric matrices: max |eigenvalue| of the symmetric part."""
    S = 0.5 * (A + np.swapaxes(A, -1, -2))
    return np.abs(np.linalg.eigvalsh(S)).max(axis=-1)


def _joint_types(model) -> tuple[str, ...]:
    n = int(model.n)
    jt = tuple(getattr(model, "joint_types", None) or ("R",) * n)
    if len(jt) != n or any(j not in ("R", "P") for j in jt):
        raise ModelError(f"model.joint_types: expected {n} entries 'R' or 'P', got {jt!r}")
    return jt


def gravity_gradient_bound(
    model,
    *,
    bounds=None,
    samples: int = 2048,
    refine: int = 6,
    seed: int = 0,
) -> GravityBound:
    """The bound :math:`\\alpha = \\max_q \\|\\partial g/\\partial q\\|_2` (corrections §8).

    .. math::

        \\Big\\|\\frac{\\partial g}{\\partial q}(q)\\Big\\|_2 \\le \\alpha \\quad \\forall q,
        \\qquad \\frac{\\partial g}{\\partial q} = \\frac{\\partial^2 U_g}{\\partial q^2}
        \\ \\text{(symmetric, so the 2-norm is the largest } |\\lambda|\\text{)}.

    Revolute coordinates range over the torus :math:`[-\\pi, \\pi)` (``g`` is
    :math:`2\\pi`-periodic in them). A scrambled Sobol sample of ``samples`` configurations
    is evaluated in one batch, and the ``refine`` best are polished by Nelder–Mead; the best
    polished point is the reported maximiser.

    Prismatic coordinates are not periodic and :math:`\\partial g/\\partial q` may grow with
    them (a radial prismatic link on a revolute base). Give their range in ``bounds``;
    without it the function *assumes* that :math:`\\partial g/\\partial q` does not depend on
    them (true for a Cartesian robot, and whenever gravity acts along the prismatic axes
    only through a constant), checks that assumption at a few far offsets, and raises
    :class:`~roboctrl.errors.ParameterError` when it fails.

    Parameters
    ----------
    model : RobotModel
        Needs ``n``, ``joint_types`` and ``gravity_jacobian(q)`` (or ``gravity(q)``, then
        differentiated centrally).
    bounds : sequence of n pairs (lo, hi) or None, optional
        Ranges of the coordinates (``None`` entries: the default for that joint).
    samples, refine, seed : int
        Size of the multistart sample, number of local refinements, RNG seed.

    Returns
    -------
    GravityBound

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> b = gravity_gradient_bound(Planar2R())
    >>> round(b.alpha, 6), round(b.closed_form, 6)
    (21.105115, 21.105115)
    """
    try:  # models are constant: a bound once found is reused (frozen result)
        key = (model, None if bounds is None else tuple(
            None if x is None else tuple(np.asarray(x, float).tolist()) for x in bounds),
            int(samples), int(refine), int(seed))
        hash(key)
    except (TypeError, ValueError):
        key = None
    if key is not None and key in _BOUND_CACHE:
        return _BOUND_CACHE[key]
    out = _gravity_gradient_bound(model, bounds, samples, refine, seed)
    if key is not None:
        if len(_BOUND_CACHE) >= 64:
            _BOUND_CACHE.pop(next(iter(_BOUND_CACHE)))
        _BOUND_CACHE[key] = out
    return out


_BOUND_CACHE: dict = {}


def _gravity_gradient_bound(model, bounds, samples, refine, seed) -> GravityBound:
    n = int(getattr(model, "n", 0) or 0)
    if n <= 0:
        raise ModelError(f"model: expected a robot model with n ≥ 1 joints, got {model!r}")
    jt = _joint_types(model)
    gj = _gravity_jacobian_fn(model)
    if int(samples) < 1 or int(refine) < 0:
        raise ParameterError(f"samples, refine: expected samples ≥ 1 and refine ≥ 0, got "
                             f"{samples!r}, {refine!r}")

    lo = np.full(n, -np.pi)
    hi = np.full(n, np.pi)
    given = np.zeros(n, bool)
    if bounds is not None:
        if len(bounds) != n:
            raise DimensionError(f"bounds: expected {n} pairs (lo, hi) or None, got {len(bounds)}")
        for j, b in enumerate(bounds):
            if b is None:
                continue
            b = check_finite(f"bounds[{j}]", as_array(f"bounds[{j}]", b))
            if b.shape != (2,) or not b[0] < b[1]:
                raise ParameterError(f"bounds[{j}]: expected a pair lo < hi, got {describe(b)}")
            lo[j], hi[j], given[j] = b[0], b[1], True

    assumptions = []
    free_p = [j for j in range(n) if jt[j] == "P" and not given[j]]
    revolute_free = [j for j in range(n) if jt[j] == "R" and not given[j]]
    if revolute_free:
        assumptions.append(f"revolute joints {[j + 1 for j in revolute_free]} range over [-π, π)")
    if any(given):
        fixed = [j + 1 for j in range(n) if given[j]]
        assumptions.append(f"joints {fixed} range over the given bounds")
    if free_p:
        # assume ∂g/∂q independent of the free prismatic coordinates; check it
        lo[free_p] = hi[free_p] = 0.0
        rng = np.random.default_rng(seed)
        base = rng.uniform(-np.pi, np.pi, (8, n))
        base[:, free_p] = 0.0
        A0 = np.asarray(gj(base), float)
        for scale in (1.0, 10.0, 100.0):
            shifted = base.copy()
            shifted[:, free_p] = rng.uniform(-scale, scale, (8, len(free_p)))
            A1 = np.asarray(gj(shifted), float)
            if not np.allclose(A0, A1, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(A0).max())):
                raise ParameterError(
                    f"bounds: ∂g/∂q depends on the prismatic coordinate(s) "
                    f"{[j + 1 for j in free_p]}, so α is finite only over a bounded range; "
                    f"expected bounds=[...] with a pair (lo, hi) for joint(s) "
                    f"{[j + 1 for j in free_p]}, got {bounds!r}"
                )
        assumptions.append(
            f"∂g/∂q does not depend on the prismatic joint(s) {[j + 1 for j in free_p]} "
            f"(checked at offsets up to ±100)"
        )

    span = hi - lo
    vary = span > 0
    m = int(vary.sum())
    if m:
        sob = qmc.Sobol(d=m, scramble=True, seed=seed)
        k = max(1, int(math.ceil(math.log2(int(samples)))))
        u = sob.random_base2(k)
        Q = np.tile(lo, (u.shape[0], 1))
        Q[:, vary] = lo[vary] + u * span[vary]
    else:
        Q = lo[None, :].copy()
    A = np.asarray(gj(Q), float)
    norms = _spectral(A)

    def clip(x):
        return np.clip(x, lo, hi)

    def neg(x, fn):
        qv = lo.copy()
        qv[vary] = x
        qv = clip(qv)
        return -float(fn(np.asarray(gj(qv), float)[None])[0])

    def polish(fn, starts):
        best_q, best_v = None, -np.inf
        for q_s in starts:
            if m == 0:
                v = -neg(np.zeros(0), fn)
                res_x = q_s[vary]
            else:
                bnds = list(zip(lo[vary], hi[vary])) if np.any(given[vary]) else None
                scale = max(1.0, -neg(q_s[vary], fn))
                res = minimize(neg, q_s[vary], args=(fn,), method="Nelder-Mead", bounds=bnds,
                               options=dict(xatol=1e-11, fatol=1e-15 * scale,
                                            maxiter=4000 * m, maxfev=8000 * m))
                res_x, v = res.x, -float(res.fun)
                # a gradient polish: exact at a maximiser on a bound, harmless elsewhere
                res2 = minimize(neg, res_x, args=(fn,), method="L-BFGS-B",
                                bounds=list(zip(lo[vary], hi[vary])) if bnds else None,
                                options=dict(ftol=1e-16, gtol=1e-12, maxiter=200))
                if -float(res2.fun) > v:
                    res_x, v = res2.x, -float(res2.fun)
                if bnds:  # a maximiser on a bound: snap coordinates that are almost there
                    lo_v, hi_v = lo[vary], hi[vary]
                    near = np.minimum(res_x - lo_v, hi_v - res_x) < 1e-6 * (hi_v - lo_v)
                    snap = np.where(near & (res_x - lo_v < hi_v - res_x), lo_v,
                                    np.where(near, hi_v, res_x))
                    if -neg(snap, fn) > v:
                        res_x, v = snap, -neg(snap, fn)
            if v > best_v:
                qv = lo.copy()
                qv[vary] = res_x
                best_q, best_v = clip(qv), v
        return best_q, best_v

    order = np.argsort(norms)[::-1]
    starts = [Q[i] for i in order[: max(1, int(refine))]] if refine else []
    if starts:
        q_star, alpha = polish(_spectral, starts)
        if norms[order[0]] > alpha:  # the polish never loses the best sample
            q_star, alpha = Q[order[0]].copy(), float(norms[order[0]])
    else:
        q_star, alpha = Q[order[0]].copy(), float(norms[order[0]])
    for j in revolute_free:  # wrap to [-π, π)
        q_star[j] = (q_star[j] + np.pi) % (2 * np.pi) - np.pi

    fro = np.linalg.norm(A, axis=(-2, -1))
    fro_best = float(fro.max())
    if refine:
        _, fro_ref = polish(lambda B: np.linalg.norm(B, axis=(-2, -1)), [Q[int(np.argmax(fro))]])
        fro_best = max(fro_best, fro_ref)
    Aq = np.asarray(gj(q_star[None]), float)
    B = np.maximum(np.abs(A).max(axis=0), np.abs(Aq[0]))
    triangle = float(B.sum())
    entrywise = float(np.linalg.norm(B, 2))

    cf = getattr(model, "gravity_gradient_bound", None)
    closed = float(cf()) if callable(cf) and not any(given) else None
    q_star.setflags(write=False)
    return GravityBound(
        alpha=float(alpha), maximiser=q_star, closed_form=closed,
        triangle=max(triangle, float(alpha)), entrywise=max(entrywise, float(alpha)),
        frobenius=max(fro_best, float(alpha)), samples=int(Q.shape[0]),
        assumptions=tuple(assumptions),
    )


def _alpha_of(model, alpha):
    """α from an explicit number, a GravityBound, or the model (closed form preferred)."""
    if alpha is not None:
        a = float(getattr(alpha, "alpha", alpha))
        if not np.isfinite(a) or a < 0:
            raise ParameterError(f"alpha: expected a non-negative finite bound, got {alpha!r}")
        return a, "given"
    cf = getattr(model, "gravity_gradient_bound", None)
    if callable(cf):
        return float(cf()), "closed form"
    return gravity_gradient_bound(model).alpha, "numerical search"


# ---------------------------------------------------------------------------------------
# equilibria of PD under gravity
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PDEquilibrium:
    """Where PD control settles under gravity: :math:`K_P(q_d - q) = g(q)`.

    Attributes
    ----------
    q : numpy.ndarray, shape (..., n)
        The equilibrium configuration :math:`q_{eq}`.
    error : numpy.ndarray, shape (..., n)
        The residual regulation error :math:`q_d - q_{eq} = K_P^{-1} g(q_{eq})`.
    error_norm : numpy.ndarray, shape (...)
        :math:`\\|q_d - q_{eq}\\|_2`.
    residual : float
        :math:`\\max \\|K_P(q_d - q_{eq}) - g(q_{eq})\\|_2` (solver accuracy).
    unique : bool
        Whether :math:`\\lambda_{min}(K_P) > \\alpha` guarantees this is the only one.
    iterations : int
    """

    q: np.ndarray
    error: np.ndarray
    error_norm: np.ndarray
    residual: float
    unique: bool
    iterations: int


def pd_equilibrium(model, Kp, q_d, *, q0=None, alpha=None, tol: float = 1e-12,
                   max_iter: int = 100) -> PDEquilibrium:
    """Solve :math:`K_P(q_d - q) = g(q)` for the rest point of PD control (corrections §8).

    .. math::

        F(q) = K_P(q - q_d) + g(q) = 0,\\qquad
        \\frac{\\partial F}{\\partial q} = K_P + \\frac{\\partial g}{\\partial q}
        \\succeq (\\lambda_{min}(K_P) - \\alpha) I.

    When :math:`\\lambda_{min}(K_P) > \\alpha`, :math:`F` is strongly monotone, so the root
    is unique (and :math:`q \\mapsto q_d - K_P^{-1}g(q)` is a contraction). Newton's method
    with a backtracking line search on :math:`\\|F\\|` is used from ``q0`` (default
    :math:`q_d`). Gains and set-points may carry leading batch axes.

    Parameters
    ----------
    model : RobotModel
    Kp : scalar, (n,) or (..., n, n)
        Symmetric positive definite proportional gain.
    q_d : array, shape (..., n)
    q0 : array, optional
        Initial guess (matters only when the root is not unique).
    alpha : float or GravityBound, optional
        The gravity bound (default: computed from the model).
    tol, max_iter : float, int
        Residual tolerance (relative to the largest entry of :math:`K_P`) and iteration cap.

    Raises
    ------
    InfeasibleError
        When Newton's method has not met ``tol`` after ``max_iter`` iterations (no
        half-converged point is returned).

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> eq = pd_equilibrium(Planar2R(), Kp=100.0, q_d=[0.0, 0.0])
    >>> eq.unique, bool(eq.residual < 1e-10)
    (True, True)
    """
    n = int(model.n)
    Kp = as_gain("Kp", Kp, n)
    q_d = as_vector("q_d", q_d, n)
    shape = np.broadcast_shapes(Kp.shape[:-2], q_d.shape[:-1])
    q = np.broadcast_to(q_d if q0 is None else as_vector("q0", q0, n), shape + (n,)).copy()
    gj = _gravity_jacobian_fn(model)

    def F(x):
        return matvec(Kp, x - q_d) + np.asarray(model.gravity(x), float)

    if int(max_iter) != max_iter or max_iter < 1:
        raise ParameterError(f"max_iter: expected an integer ≥ 1, got {max_iter!r}")
    r = F(q)
    it = 0
    done = tol * max(1.0, float(np.abs(Kp).max()))
    for _ in range(int(max_iter)):
        nr = np.linalg.norm(r, axis=-1)
        if np.all(nr <= done):
            break
        it += 1
        J = Kp + np.asarray(gj(q), float)
        step = np.linalg.solve(J, -r[..., None])[..., 0]
        t = np.ones(shape + (1,))
        for _ in range(30):  # backtracking per batch member
            trial = q + t * step
            rt = F(trial)
            worse = np.linalg.norm(rt, axis=-1) > (1 - 1e-4 * t[..., 0]) * nr
            if not np.any(worse):
                break
            t = np.where(worse[..., None], 0.5 * t, t)
        q, r = trial, rt
    res = float(np.max(np.linalg.norm(r, axis=-1)))
    if not res <= done:
        raise InfeasibleError(
            f"pd_equilibrium: Newton's method did not solve K_P(q_d − q) = g(q) within "
            f"max_iter = {max_iter} iterations; expected a residual ≤ {done:.3g}, got "
            f"{res:.3g} at q = {describe(q)} (raise max_iter, or give q0 near a root)"
        )
    a, _ = _alpha_of(model, alpha)
    unique = bool(np.all(np.linalg.eigvalsh(Kp)[..., 0] > a))
    err = q_d - q
    for arr in (q, err):
        arr.setflags(write=False)
    return PDEquilibrium(q=q, error=err, error_norm=np.linalg.norm(err, axis=-1),
                         residual=res, unique=unique,
                         iterations=it)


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


def check_regulation(controller, model=None, *, alpha=None) -> ConditionReport:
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


# ---------------------------------------------------------------------------------------
# linearisation
# ---------------------------------------------------------------------------------------
def closed_loop_jacobian(robot, controller, q, dq=None, z=None, *, t: float = 0.0,
                         step: float = 1e-6, disturbance=None) -> np.ndarray:
    """:math:`\\partial f/\\partial x` of the closed loop at :math:`x = (q, \\dot q, z)`.

    Central differences of :func:`roboctrl.simulation.closed_loop_dynamics`; its
    eigenvalues decide local stability of an equilibrium. Shape ``(N, N)`` with
    :math:`N = 2n + ` ``state_size``.

    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.control import PDGravityCancellation
    >>> robot = Planar2R()
    >>> law = PDGravityCancellation(robot, Kp=4.0, Kd=3.0, q_d=[0.0, 0.0])
    >>> A = closed_loop_jacobian(robot, law, [0.0, 0.0])
    >>> bool(np.linalg.eigvals(A).real.max() < 0)
    True
    """
    from ..simulation import closed_loop_dynamics

    n = int(robot.n)
    size = int(getattr(controller, "state_size", 0))
    q = as_vector("q", q, n, batch=False)
    dq = np.zeros(n) if dq is None else as_vector("dq", dq, n, batch=False)
    z = np.zeros(size) if z is None else as_vector("z", z, size, batch=False)
    x0 = np.concatenate([q, dq, z])
    f = closed_loop_dynamics(robot, controller, disturbance=disturbance)
    N = x0.size
    cols = []
    for j in range(N):
        d = np.zeros(N)
        d[j] = step
        cols.append((f(t, x0 + d)[0] - f(t, x0 - d)[0]) / (2 * step))
    return np.stack(cols, -1)
