"""Holonomic constraints on a robot and its constrained dynamics (formulary §14, corrections §14).

A robot whose motion must satisfy :math:`m` holonomic constraints :math:`h(q) = 0`, with
:math:`A(q) = \\partial h/\\partial q` of full rank :math:`m`, obeys

.. math::

    M(q)\\ddot q + n(q, \\dot q) = u + A^T(q)\\lambda,\\qquad A\\ddot q + \\dot A\\dot q = 0.

- :class:`Constraint` holds :math:`h`, :math:`A` and :math:`\\dot A` (analytic callables,
  finite differences, or exact from SymPy expressions);
- :func:`constrained_dynamics` solves for :math:`(\\ddot q, \\lambda)` with the corrected
  formulas.

They are the model's dynamics on the constraint manifold, used by the constrained
simulation (:func:`roboctrl.simulation.environment.simulate_constrained`) and by the reduced
model of :mod:`roboctrl.analysis.constrained`, which re-exports both names.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_vector, describe
from ..errors import DimensionError, InfeasibleError, ModelError
from .base import condition_number, matvec

__all__ = ["Constraint", "check_constraint", "constrained_dynamics"]


def _T(a):
    return np.swapaxes(a, -1, -2)


def _stack_lambdified(fns, shape, *args):
    """Evaluate a grid of scalar lambdified functions with broadcasting over batch axes."""
    vals = [np.asarray(f(*args), dtype=float) for f in fns]
    b = np.broadcast_shapes(*[v.shape for v in vals])
    out = np.stack([np.broadcast_to(v, b) for v in vals], -1)
    return out.reshape(b + shape)


class Constraint:
    """Holonomic constraints :math:`h(q) = 0`, :math:`h: \\mathbb R^N \\to \\mathbb R^m` (§14).

    Parameters
    ----------
    h : callable ``q (..., N) -> (..., m)``
        The constraint function, vectorised over leading axes.
    n : int
        Number of joints :math:`N`.
    jacobian : callable ``q -> (..., m, N)``, optional
        :math:`A(q) = \\partial h/\\partial q`. Without it, central differences
        (step :math:`10^{-6}`, error :math:`\\sim 10^{-10}` relative).
    jacobian_dot : callable ``(q, dq) -> (..., m, N)``, optional
        :math:`\\dot A(q, \\dot q)`. Without it: a central difference of ``jacobian`` along
        :math:`\\dot q` when ``jacobian`` is given (error :math:`\\sim 10^{-9}`), else the mixed
        second difference :math:`\\partial^2 h/\\partial q_j\\partial \\hat v` of ``h``
        (steps :math:`10^{-4}`, error :math:`\\sim 10^{-7}`).

    Examples
    --------
    >>> import numpy as np
    >>> c = Constraint(lambda q: q[..., :1] + q[..., 1:] - 1.0, 2)
    >>> c.m, np.round(c.jacobian([0.3, 0.2]), 8).tolist()
    (1, [[1.0, 1.0]])
    """

    def __init__(self, h: Callable[..., Any], n: int, *, jacobian: Callable[..., Any] | None = None,
                 jacobian_dot: Callable[..., Any] | None = None, name: str = "h"):
        if not callable(h):
            raise ModelError(f"h: expected a callable q -> h(q), got {h!r}")
        self._h, self.n, self.name = h, int(n), name
        self._A, self._Adot = jacobian, jacobian_dot
        probe = np.atleast_1d(np.asarray(h(np.zeros(self.n)), dtype=float))
        if probe.ndim != 1:
            raise DimensionError(f"h: expected h(q) of shape (m,) for q of shape ({n},), "
                                 f"got shape {probe.shape}")
        self.m = probe.shape[0]
        if self.m >= self.n:
            raise DimensionError(f"h: expected fewer constraints than joints (m < N = {n}), "
                                 f"got m = {self.m}")
        self.symbolic = None

    # -- construction from SymPy -----------------------------------------------------
    @classmethod
    def from_sympy(cls, exprs: Any, q_symbols: Any, name: str = "h") -> Constraint:
        """Exact :math:`h`, :math:`A` and :math:`\\dot A` from SymPy expressions in ``q_symbols``.

        >>> import sympy as sp
        >>> q1, q2 = sp.symbols("q1 q2")
        >>> c = Constraint.from_sympy([sp.cos(q1) + sp.cos(q1 + q2) - 1], [q1, q2])
        >>> c.symbolic["A"]
        Matrix([[-sin(q1) - sin(q1 + q2), -sin(q1 + q2)]])
        """
        import sympy as sp

        q = list(q_symbols)
        N = len(q)
        dq = sp.symbols(f"dq1:{N + 1}")
        h = sp.Matrix(list(exprs))
        A = h.jacobian(q)
        Adot = sp.zeros(*A.shape)
        for i in range(N):
            Adot += A.diff(q[i]) * dq[i]
        m = h.shape[0]
        fh = [sp.lambdify([q], e, "numpy") for e in h]
        fA = [sp.lambdify([q], e, "numpy") for e in A]
        fAd = [sp.lambdify([q, dq], e, "numpy") for e in Adot]

        def unpack(x):
            x = np.asarray(x, float)
            return [x[..., i] for i in range(N)]

        obj = cls(
            lambda x: _stack_lambdified(fh, (m,), unpack(x)),
            N,
            jacobian=lambda x: _stack_lambdified(fA, (m, N), unpack(x)),
            jacobian_dot=lambda x, v: _stack_lambdified(fAd, (m, N), unpack(x), unpack(v)),
            name=name,
        )
        obj.symbolic = {"h": h, "A": A, "Adot": sp.simplify(Adot), "q": q, "dq": list(dq)}
        return obj

    # -- evaluation --------------------------------------------------------------------
    def __call__(self, q) -> np.ndarray:
        """:math:`h(q)`, shape ``(..., m)``."""
        q = as_vector("q", q, self.n)
        return np.asarray(self._h(q), dtype=float).reshape(q.shape[:-1] + (self.m,))

    def jacobian(self, q: ArrayLike) -> np.ndarray:
        """:math:`A(q) = \\partial h/\\partial q`, shape ``(..., m, N)``."""
        q = as_vector("q", q, self.n)
        if self._A is not None:
            return np.asarray(self._A(q), dtype=float).reshape(q.shape[:-1] + (self.m, self.n))
        eps = 1e-6 * np.maximum(1.0, np.abs(q))
        cols = []
        for j in range(self.n):
            d = np.zeros_like(q)
            d[..., j] = eps[..., j]
            cols.append((self(q + d) - self(q - d)) / (2 * eps[..., j : j + 1]))
        return np.stack(cols, -1)

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`\\dot A = \\sum_i \\partial A/\\partial q_i\\,\\dot q_i`, shape ``(..., m, N)``."""
        q, dq = as_vector("q", q, self.n), as_vector("dq", dq, self.n)
        if self._Adot is not None:
            out = np.asarray(self._Adot(q, dq), dtype=float)
            return out.reshape(np.broadcast_shapes(q.shape, dq.shape)[:-1] + (self.m, self.n))
        nrm = np.linalg.norm(dq, axis=-1, keepdims=True)
        v = dq / np.where(nrm > 0, nrm, 1.0)
        if self._A is not None:
            b = 1e-6
            dA = (self.jacobian(q + b * v) - self.jacobian(q - b * v)) / (2 * b)
            return dA * nrm[..., None]
        a = b = 1e-4
        cols = []
        for j in range(self.n):
            e = np.zeros(self.n)
            e[j] = a
            hpp, hpm = self(q + e + b * v), self(q + e - b * v)
            hmp, hmm = self(q - e + b * v), self(q - e - b * v)
            cols.append((hpp - hpm - hmp + hmm) / (4 * a * b))
        return np.stack(cols, -1) * nrm[..., None]

    def jacobian_dot_dq(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`\\dot A(q, \\dot q)\\dot q`, shape ``(..., m)``."""
        return matvec(self.jacobian_dot(q, dq), as_vector("dq", dq, self.n))

    def __repr__(self):
        return f"Constraint(name={self.name!r}, n={self.n}, m={self.m})"


def check_constraint(model: Any, constraint: Any) -> None:
    """Refuse ``constraint`` unless it is a :class:`Constraint` on ``model``'s joints."""
    if not isinstance(constraint, Constraint):
        raise ModelError(f"constraint: expected a Constraint, got {type(constraint).__name__}")
    if constraint.n != model.n:
        raise DimensionError(f"constraint: expected a constraint on {model.n} joints, got one "
                             f"on {constraint.n}")


def _multiplier(M, nvec, A, gamma, u, q):
    """λ solving A M⁻¹(u − n + Aᵀλ) = −γ, with M⁻¹Aᵀ and the free acceleration
    M⁻¹(u − n) (batched): ``(lam, MinvAT, a0)``. One solve with M for both,
    :math:`\\lambda = (AM^{-1}A^T)^{-1}(-\\gamma - A M^{-1}(u - n))`."""
    m = A.shape[-2]
    f = u - nvec
    AT = _T(A)
    if not A.shape[:-2] == f.shape[:-1] == M.shape[:-2]:  # a batch of torques or of states
        batch = np.broadcast_shapes(M.shape[:-2], A.shape[:-2], f.shape[:-1])
        AT, f = np.broadcast_to(AT, batch + AT.shape[-2:]), np.broadcast_to(f, batch + f.shape[-1:])
    rhs = np.concatenate([AT, f[..., None]], axis=-1)
    X = np.linalg.solve(M, rhs)
    MinvAT, a0 = X[..., :m], X[..., m]
    AMA = A @ MinvAT
    if not np.isfinite(AMA).all():
        raise InfeasibleError(f"constraint: A M⁻¹ Aᵀ is not finite at q = {describe(q)} (a "
                              f"non-finite model term or constraint Jacobian there)")
    cond = condition_number(AMA)
    if np.any(~np.isfinite(cond)) or np.any(cond > 1e12):
        raise InfeasibleError(
            f"constraint: A M⁻¹ Aᵀ is singular (A loses rank) at q = {describe(q)}; "
            f"condition number {describe(cond)}"
        )
    lam = np.linalg.solve(AMA, (-gamma - matvec(A, a0))[..., None])[..., 0]
    return lam, MinvAT, a0


def constrained_dynamics(model: Any, constraint: Constraint, q: ArrayLike, dq: ArrayLike,
                         tau: ArrayLike, *, stabilization: tuple[float, float] = (0.0, 0.0)
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Joint accelerations and multipliers of the constrained robot (corrections §14).

    .. math::

        M\\ddot q = \\left[I - A^T (A_M^\\#)^T\\right](u - n) - M A_M^\\# \\dot A\\dot q,\\qquad
        \\lambda = (A_M^\\#)^T (n - u) - (A M^{-1} A^T)^{-1}\\dot A\\dot q,

    :math:`A_M^\\# = M^{-1}A^T(AM^{-1}A^T)^{-1}`, :math:`n = c + g + F_v\\dot q`, so that
    :math:`M\\ddot q + n = u + A^T\\lambda` and :math:`A\\ddot q + \\dot A\\dot q = 0`. (The
    formulary puts :math:`\\dot A\\dot q` inside the projector, where it is annihilated, and
    flips the sign of the projection.) They are computed as the same equations solved with
    one factorisation of :math:`M`: :math:`\\ddot q = a_0 + M^{-1}A^T\\lambda` with the free
    acceleration :math:`a_0 = M^{-1}(u - n)` and :math:`\\lambda = (AM^{-1}A^T)^{-1}
    (-\\dot A\\dot q - A a_0)` (``tests/test_constrained.py`` checks them against the
    projector form).

    ``stabilization = (alpha, beta)`` replaces :math:`\\ddot h = 0` by the Baumgarte law
    :math:`\\ddot h + 2\\alpha\\dot h + \\beta^2 h = 0` (:math:`\\dot A\\dot q \\to
    \\dot A\\dot q + 2\\alpha A\\dot q + \\beta^2 h`), used by simulations against drift.

    Parameters
    ----------
    model : RobotModel
    constraint : Constraint
    q, dq, tau : array (..., N)

    Returns
    -------
    ddq : array (..., N)
    lam : array (..., m)
        The multipliers; :math:`A^T\\lambda` is the constraint reaction torque.

    Examples
    --------
    >>> import numpy as np
    >>> from roboctrl.models import Planar2R
    >>> c = Constraint(lambda q: q[..., :1] + q[..., 1:], 2)   # q1 + q2 = 0
    >>> ddq, lam = constrained_dynamics(Planar2R(), c, [0.1, -0.1], [0.0, 0.0], [0.0, 0.0])
    >>> bool(abs(ddq.sum()) < 1e-6)
    True
    """
    check_constraint(model, constraint)
    n = model.n
    q, dq, u = as_vector("q", q, n), as_vector("dq", dq, n), as_vector("tau", tau, n)
    M = model.inertia(q)
    nvec = model.bias(q, dq)
    A = constraint.jacobian(q)
    gamma = constraint.jacobian_dot_dq(q, dq)
    alpha, beta = stabilization
    if alpha or beta:
        gamma = gamma + 2 * alpha * matvec(A, dq) + beta**2 * constraint(q)
    lam, MinvAT, a0 = _multiplier(M, nvec, A, gamma, u, q)
    # the projector form's acceleration, M⁻¹(u − n + Aᵀλ): the free one plus the reaction's
    return a0 + matvec(MinvAT, lam), lam
