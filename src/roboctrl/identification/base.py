"""Base (identifiable) parameters: the minimal combinations the torque depends on.

Every model's dynamics are linear in its parameter vector :math:`a` (formulary §12):
:math:`\\tau = Y(q, \\dot q, \\ddot q)\\, a` with :math:`Y = Y(q, \\dot q, \\dot q, \\ddot q)`
the regressor at :math:`\\dot q_r = \\dot q`, :math:`\\ddot q_r = \\ddot q`. Some columns of
:math:`Y` are zero or linear combinations of others at *every* state (a URDF robot's ten
standard parameters per link are never all identifiable), so :math:`a` is not determined by
torques; the combinations that are form the *base parameters* (Gautier and Khalil,
"Direct calculation of minimum set of inertial parameters of serial robots", IEEE Trans.
Robotics and Automation 6(3), 1990; Gautier, "Numerical calculation of the base inertial
parameters of robots", J. Robotic Systems 8(4), 1991).

Numerically: stack :math:`Y` at random states into :math:`W` (``Nn × p``), scale every
column to unit norm (so the decision does not depend on units; a column of norm at most
:data:`ZERO_RTOL` times the largest is rounding noise and counts as zero), and factor
:math:`W P = Q R` with column pivoting (``scipy.linalg.qr(pivoting=True)``). The rank
:math:`r` is the number of diagonal entries with :math:`|R_{kk}| > \\mathrm{rtol}\\,|R_{11}|`
(``rtol`` stated, default :data:`RANK_RTOL`). The first :math:`r` pivoted columns are the
independent set :math:`B`, the rest :math:`D`, and :math:`W_D = W_B K` with
:math:`K = R_{11}^{-1} R_{12}` (unscaled back), so that

.. math::

    Y a = Y_B a_B + Y_D a_D = Y_B\\,(a_B + K a_D) = Y_B\\, \\beta,\\qquad
    \\beta = T a,\\quad T = [\\,I\\ \\ K\\,] \\text{ (columns in the order } B, D).

Symbolically, a model derived by :func:`~roboctrl.models.symbolic.derive` already has a
minimal vector: its coefficients :math:`a_k` are the base parameters, each an explicit
expression in the physical parameters (:func:`symbolic_base`); for the 2R they are
:math:`a_1 \\dots a_5`. :func:`span_ranks` compares two regressors' column spaces.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, ModelError, ParameterError

__all__ = ["RANK_RTOL", "BaseParameters", "base_parameters", "random_states", "stack_regressor",
           "span_ranks", "symbolic_base"]

#: the rank tolerance: a pivot counts when |R_kk| > RANK_RTOL |R_11| (unit-norm columns)
RANK_RTOL = 1e-8
#: a column whose norm is at most ZERO_RTOL times the largest column's is zero
ZERO_RTOL = 1e-10


def random_states(model: Any, count: int, rng: np.random.Generator | int | None = 0
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``count`` random states :math:`(q, \\dot q, \\ddot q)`, each of shape ``(count, n)``:
    revolute joints uniform in :math:`[-\\pi, \\pi]`, prismatic in :math:`[-1, 1]`,
    velocities and accelerations standard normal."""
    rng = np.random.default_rng(rng)
    n = int(model.n)
    kinds = tuple(getattr(model, "joint_types", ("R",) * n))
    span = np.array([np.pi if k == "R" else 1.0 for k in kinds])
    q = rng.uniform(-1.0, 1.0, (count, n)) * span
    return q, rng.standard_normal((count, n)), rng.standard_normal((count, n))


def stack_regressor(model: Any, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> NDArray[np.float64]:
    """:math:`Y(q, \\dot q, \\dot q, \\ddot q)` at every sample, shape ``(N, n, p)``."""
    q = np.atleast_2d(check_finite("q", as_array("q", q)))
    dq = np.atleast_2d(check_finite("dq", as_array("dq", dq)))
    ddq = np.atleast_2d(check_finite("ddq", as_array("ddq", ddq)))
    if not (q.shape == dq.shape == ddq.shape) or q.shape[-1] != model.n:
        raise DimensionError(f"q, dq, ddq: expected equal shapes (N, {model.n}), got "
                             f"{q.shape}, {dq.shape}, {ddq.shape}")
    return np.asarray(model.regressor(q, dq, dq, ddq), dtype=float)


def _flat(W: ArrayLike) -> NDArray[np.float64]:
    W = np.asarray(W, dtype=float)
    if W.ndim == 3:
        W = W.reshape(-1, W.shape[-1])
    if W.ndim != 2:
        raise DimensionError(f"W: expected a stacked regressor of shape (N, n, p) or (N n, p), "
                             f"got shape {W.shape}")
    return W


@dataclass(frozen=True)
class BaseParameters:
    """The base set of a regressor (module formula).

    Attributes
    ----------
    names : tuple of str
        The standard parameters (columns of the full regressor).
    independent, dependent : tuple of int
        Indices :math:`B` (ascending) and :math:`D` of the columns.
    K : numpy.ndarray, shape (r, p - r)
        :math:`W_D = W_B K`.
    rank : int
    rtol : float
        The tolerance the rank was decided with.
    pivots : numpy.ndarray
        :math:`|R_{kk}|/|R_{11}|` in pivot order (the gap at ``rank`` shows the decision's margin).
    residual : float
        :math:`\\|W_D - W_B K\\|/\\|W\\|` on the states used.
    zero_columns : tuple of int
        Columns that are zero at every state used (parameters with no effect).
    """

    names: tuple[str, ...]
    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    K: NDArray[np.float64]
    rank: int
    rtol: float
    pivots: NDArray[np.float64]
    residual: float
    zero_columns: tuple[int, ...] = ()

    @property
    def size(self) -> int:
        """:math:`p`, the number of standard parameters."""
        return len(self.names)

    @property
    def T(self) -> NDArray[np.float64]:
        """The map :math:`\\beta = T a` from standard to base parameters, shape ``(r, p)``."""
        T = np.zeros((self.rank, self.size))
        T[:, list(self.independent)] = np.eye(self.rank)
        if self.dependent:
            T[:, list(self.dependent)] = self.K
        return T

    def beta(self, a: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\beta = a_B + K a_D` of a standard vector ``a`` (shape ``(..., p)``)."""
        a = check_finite("a", as_array("a", a))
        if a.shape[-1] != self.size:
            raise DimensionError(f"a: expected {self.size} standard parameters, got shape {a.shape}")
        return a @ self.T.T

    def standard(self, beta: ArrayLike, prior: ArrayLike | None = None) -> NDArray[np.float64]:
        """Standard parameters with base set ``beta``, nearest to ``prior`` (default zero):
        :math:`a = a_0 + T^+(\\beta - T a_0)`, so :math:`T a = \\beta` and the directions
        the torque does not see keep the prior's values (e.g. a CAD model's)."""
        beta = check_finite("beta", as_array("beta", beta))
        if beta.shape != (self.rank,):
            raise DimensionError(f"beta: expected shape ({self.rank},), got shape {beta.shape}")
        a0 = np.zeros(self.size) if prior is None else check_finite("prior", as_array("prior", prior))
        if a0.shape != (self.size,):
            raise DimensionError(f"prior: expected shape ({self.size},), got shape {a0.shape}")
        T = self.T
        return a0 + np.linalg.pinv(T) @ (beta - T @ a0)

    def regressor(self, Y: ArrayLike) -> NDArray[np.float64]:
        """:math:`Y_B`, the base columns of a full regressor (shape ``(..., n, p)``)."""
        Y = np.asarray(Y, dtype=float)
        if Y.shape[-1] != self.size:
            raise DimensionError(f"Y: expected {self.size} columns, got shape {Y.shape}")
        return Y[..., list(self.independent)]

    @property
    def base_names(self) -> tuple[str, ...]:
        """Each base parameter as its combination, e.g. ``"Izz2 + 0.5 m2"``."""
        out = []
        for row, k in enumerate(self.independent):
            terms = [self.names[k]]
            for col, j in enumerate(self.dependent):
                c = self.K[row, col]
                if abs(c) > 1e-12 * max(1.0, np.abs(self.K[row]).max()):
                    sign = "-" if c < 0 else "+"
                    mag = abs(c)
                    coef = "" if abs(mag - 1.0) < 1e-12 else f"{mag:.6g} "
                    terms.append(f"{sign} {coef}{self.names[j]}")
            out.append(" ".join(terms))
        return tuple(out)

    @property
    def unidentifiable(self) -> tuple[str, ...]:
        """Standard parameters that do not act on the torque at all (zero columns)."""
        return tuple(self.names[j] for j in self.zero_columns)


def base_parameters(model: Any = None, *, W: ArrayLike | None = None, samples: int = 64,
                    rtol: float = RANK_RTOL, rng: np.random.Generator | int | None = 0,
                    names: tuple[str, ...] | None = None) -> BaseParameters:
    """The base parameters of ``model``'s regressor (or of a stacked regressor ``W``).

    Parameters
    ----------
    model : RobotModel, optional
        Any model with ``regressor(q, dq, dq_r, ddq_r)`` and ``parameter_names``; its
        regressor is stacked at ``samples`` random states (:func:`random_states`).
    W : array (N, n, p) or (N n, p), optional
        A stacked regressor instead (then ``names`` default to ``p0 … p{p-1}``).
    rtol : float
        Rank tolerance relative to the largest pivot (columns scaled to unit norm).

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> base = base_parameters(Planar2R())
    >>> base.rank, base.dependent
    (5, ())
    """
    if not (0.0 < float(rtol) < 1.0):
        raise ParameterError(f"rtol: expected a tolerance in (0, 1), got {rtol!r}")
    if W is None:
        if model is None:
            raise ParameterError("model: expected a model or a stacked regressor W, got neither")
        q, dq, ddq = random_states(model, samples, rng)
        W = stack_regressor(model, q, dq, ddq)
        names = tuple(model.parameter_names) if names is None else names
    W = check_finite("W", _flat(W))
    p = W.shape[1]
    names = tuple(f"p{k}" for k in range(p)) if names is None else tuple(names)
    if len(names) != p:
        raise DimensionError(f"names: expected {p} names (one per column), got {len(names)}")
    if W.shape[0] < p:
        raise DimensionError(f"W: expected at least {p} rows (one per column), got {W.shape[0]}")
    from scipy.linalg import qr, solve_triangular

    scale = np.linalg.norm(W, axis=0)
    # a column at rounding level (a parameter that acts through cancelling terms only)
    # is zero: scaled to unit norm, its rounding noise would look independent
    tiny = scale <= ZERO_RTOL * scale.max()
    zero = tuple(int(j) for j in np.flatnonzero(tiny))
    W = np.where(tiny, 0.0, W)
    scale[tiny] = 1.0
    _, R, piv = qr(W / scale, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    if d[0] == 0:
        raise ModelError("W: every column is zero; nothing acts on the torque")
    ratios = d / d[0]
    r = int(np.sum(ratios > rtol))
    Ks = solve_triangular(R[:r, :r], R[:r, r:]) if r < p else np.zeros((r, 0))
    B, D = piv[:r], piv[r:]
    K = Ks / scale[B][:, None] * scale[D][None, :]
    order = np.argsort(B)
    B, K = B[order], K[order]
    Wn = np.linalg.norm(W)
    res = float(np.linalg.norm(W[:, D] - W[:, B] @ K) / Wn) if len(D) else 0.0
    return BaseParameters(names=names, independent=tuple(int(x) for x in B),
                          dependent=tuple(int(x) for x in D), K=K, rank=r, rtol=float(rtol),
                          pivots=ratios, residual=res, zero_columns=zero)


def span_ranks(W1: ArrayLike, W2: ArrayLike, rtol: float = RANK_RTOL) -> tuple[int, int, int]:
    """Ranks of :math:`W_1`, :math:`W_2` and :math:`[W_1\\ W_2]` (same rows, unit-norm
    columns, a column of norm at most :data:`ZERO_RTOL` of the largest left out, singular
    values above ``rtol`` times the largest): the column spaces are equal
    when all three agree, and :math:`\\mathrm{span}\\,W_1 \\subseteq \\mathrm{span}\\,W_2`
    when the last two do."""
    A, B = _flat(W1), _flat(W2)
    if A.shape[0] != B.shape[0]:
        raise DimensionError(f"W2: expected {A.shape[0]} rows like W1, got {B.shape[0]}")

    def rank(M):
        nrm = np.linalg.norm(M, axis=0)
        keep = nrm > ZERO_RTOL * nrm.max(initial=0.0)  # rounding-level columns are zero
        M = M[:, keep] / nrm[keep]
        s = np.linalg.svd(M, compute_uv=False)
        return int(np.sum(s > rtol * s[0])) if s.size else 0

    return rank(A), rank(B), rank(np.hstack([A, B]))


def symbolic_base(model: Any) -> dict:
    """The symbolic base parameters of a :class:`~roboctrl.models.symbolic.SymbolicModel`:
    ``{a_k: expression in the physical parameters}`` (its coefficients, minimal by
    construction; :mod:`roboctrl.models.symbolic`)."""
    coefficients = getattr(model, "coefficients", None)
    if not isinstance(coefficients, dict) or not hasattr(model, "Y"):
        raise ModelError(f"model: expected a SymbolicModel (from derive), got {type(model).__name__}")
    return dict(coefficients)
