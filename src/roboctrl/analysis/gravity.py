"""The gravity-gradient bound :math:`\\alpha = \\max_q \\|\\partial g/\\partial q\\|_2` (formulary §8–9).

:func:`gravity_gradient_bound` searches any model of the protocol (multistart, polished),
reports the model's closed form when it offers one, and upper bounds (entrywise,
Frobenius, triangle) as a :class:`GravityBound`. The regulation conditions
(:mod:`roboctrl.analysis.regulation`) and the PD equilibria
(:mod:`roboctrl.analysis.equilibrium`) take :math:`\\alpha` from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import minimize

from .._validate import as_array, check_finite, describe
from ..errors import DimensionError, ModelError, ParameterError

__all__ = ["GravityBound", "gravity_gradient_bound"]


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
    model: Any,
    *,
    bounds: Any = None,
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
    :math:`2\\pi`-periodic in them). A low-discrepancy sample of ``samples`` configurations
    (:func:`_low_discrepancy`, rounded up to a power of two) is evaluated in one batch, and
    the ``refine`` best are polished by Nelder–Mead; the best polished point is the
    reported maximiser.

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


def _low_discrepancy(n: int, d: int, seed: int) -> np.ndarray:
    """``n`` points of :math:`[0, 1)^d` spread evenly: the Halton sequence, coordinate
    :math:`j` the radical inverse of :math:`k = 0 \\ldots n-1` in the :math:`j`-th prime
    base (the base-:math:`b` digits of :math:`k` mirrored about the point), shifted modulo 1
    by a random vector drawn from ``seed`` (a Cranley–Patterson rotation). Every coordinate
    is stratified: of the first :math:`b^m` points, one falls in each interval
    :math:`[i, i+1)/b^m` shifted by that coordinate of the vector (modulo 1).

    It takes the place of a scrambled Sobol sample (``scipy.stats.qmc``), whose import
    alone costs half a second, for a multistart that only needs its starts spread out."""
    primes: list[int] = []
    p = 2
    while len(primes) < d:
        if all(p % r for r in primes):
            primes.append(p)
        p += 1
    u = np.empty((n, d))
    for j, base in enumerate(primes):
        k, x, scale = np.arange(n), np.zeros(n), 1.0
        while k.any():
            scale /= base
            x += scale * (k % base)
            k //= base
        u[:, j] = x
    return (u + np.random.default_rng(seed).random(d)) % 1.0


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
        k = max(1, int(math.ceil(math.log2(int(samples)))))
        u = _low_discrepancy(2**k, m, seed)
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
