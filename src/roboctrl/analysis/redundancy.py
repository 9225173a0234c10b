"""Redundancy resolution: pseudo-inverse, null-space projector, damped least squares and
task priority for two tasks at velocity and acceleration level (formulary §13 and its
"exercises with null space"; corrections §13).

For a task :math:`\\dot x = J(q)\\dot q` with :math:`J` of shape ``(m, n)``, ``m < n``:

.. math::

    J^{\\#} = J^T(JJ^T)^{-1},\\qquad P = I - J^{\\#}J,\\qquad
    J^{\\#}_{\\lambda} = J^T(JJ^T + \\lambda^2 I)^{-1}.

Two tasks with priority (Nakamura; Siciliano–Slotine), :math:`\\tilde J_2 = J_2 P_1`:

.. math::

    \\dot q = J_1^{\\#}\\dot x_1 + \\tilde J_2^{\\#}(\\dot x_2 - J_2 J_1^{\\#}\\dot x_1)
              + (P_1 - \\tilde J_2^{\\#}\\tilde J_2)\\dot q_0,

    \\ddot q = J_1^{\\#}(\\ddot x_1 - \\dot J_1\\dot q)
      + \\tilde J_2^{\\#}\\bigl(\\ddot x_2 - \\dot J_2\\dot q
      - J_2 J_1^{\\#}(\\ddot x_1 - \\dot J_1\\dot q)\\bigr)
      + (P_1 - \\tilde J_2^{\\#}\\tilde J_2)\\ddot q_0 .

Because the range of :math:`\\tilde J_2^{\\#}` (damped or not) lies in the null space of
:math:`J_1`, the secondary task never disturbs the primary one; the secondary is met
exactly when :math:`\\tilde J_2` has full row rank, and in the least-squares sense
otherwise. All functions accept leading batch axes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._deprecated import moved
from .._validate import as_array, as_positive, check_finite, describe
from ..control.cartesian import _damped_gains
from ..errors import DimensionError, ParameterError

__all__ = [
    "pseudo_inverse",
    "null_space_projector",
    "damped_least_squares",
    "manipulability",
    "TaskPriorityResult",
    "task_priority_velocity",
    "task_priority_acceleration",
    "planar_task",
    "solve_redundancy",
]


def _matrix(name, J) -> np.ndarray:
    J = check_finite(name, as_array(name, J))
    if J.ndim < 2:
        raise DimensionError(f"{name}: expected a matrix of shape (..., m, n), got shape {J.shape}")
    return J


def _vec(name, x, m) -> np.ndarray:
    x = check_finite(name, as_array(name, x))
    if x.ndim == 0 and m == 1:
        x = x[None]
    if x.ndim == 0 or x.shape[-1] != m:
        raise DimensionError(f"{name}: expected shape (..., {m}), got shape {x.shape}")
    return x


def _mv(A, x):
    return np.matmul(A, x[..., None])[..., 0]


def pseudo_inverse(J: ArrayLike, *, weight: ArrayLike | None = None,
                   rcond: float = 1e-12) -> np.ndarray:
    """Moore–Penrose pseudo-inverse :math:`J^{\\#}` (weighted: :math:`W^{-1}J^T(JW^{-1}J^T)^{-1}`).

    For full row rank this is :math:`J^T(JJ^T)^{-1}`, the minimum-norm (or minimum
    :math:`\\dot q^T W\\dot q`) solution of :math:`J\\dot q = \\dot x`. Computed by SVD;
    singular values below ``rcond`` × the largest are treated as zero, so a rank-deficient
    :math:`J` gives the least-squares minimum-norm inverse (and unbounded gains near, not at,
    a singularity — see :func:`damped_least_squares`).

    >>> pseudo_inverse([[1.0, 1.0]])
    array([[0.5],
           [0.5]])
    """
    J = _matrix("J", J)
    if weight is None:
        return np.linalg.pinv(J, rcond=rcond)
    n = J.shape[-1]
    W = check_finite("weight", as_array("weight", weight))
    if W.ndim == 1:
        W = np.diag(W)
    if W.shape[-2:] != (n, n):
        raise DimensionError(f"weight: expected an {n}×{n} matrix or {n} diagonal entries, "
                             f"got shape {W.shape}")
    if not np.allclose(W, np.swapaxes(W, -1, -2), rtol=1e-10, atol=1e-12):
        # Cholesky reads one triangle only: a non-symmetric W would be used silently
        raise DimensionError(
            f"weight: expected a symmetric positive definite matrix, got {describe(W)} "
            f"(not symmetric)"
        )
    try:
        L = np.linalg.cholesky(W)
    except np.linalg.LinAlgError:
        raise DimensionError(
            f"weight: expected a symmetric positive definite matrix, got {describe(W)}"
        ) from None
    Linv_T = np.swapaxes(np.linalg.inv(L), -1, -2)  # W⁻¹ = L⁻ᵀL⁻¹
    return Linv_T @ np.linalg.pinv(J @ Linv_T, rcond=rcond)


def null_space_projector(J: ArrayLike, *, J_pinv: ArrayLike | None = None) -> np.ndarray:
    """:math:`P = I - J^{\\#}J`: :math:`JP = 0`; :math:`P` symmetric idempotent for the Moore–Penrose inverse.

    >>> null_space_projector([[1.0, 1.0]])
    array([[ 0.5, -0.5],
           [-0.5,  0.5]])
    """
    J = _matrix("J", J)
    Jp = pseudo_inverse(J) if J_pinv is None else _matrix("J_pinv", J_pinv)
    return np.eye(J.shape[-1]) - Jp @ J


def damped_least_squares(J: ArrayLike, damping: float, *, threshold: float | None = None) -> np.ndarray:
    """Damped least-squares inverse :math:`J^T(JJ^T + \\lambda^2 I)^{-1}`.

    It minimises :math:`\\|J\\dot q - \\dot x\\|^2 + \\lambda^2\\|\\dot q\\|^2`; its gain is
    :math:`\\sigma_i/(\\sigma_i^2 + \\lambda^2) \\le 1/(2\\lambda)` for every singular value, so
    it stays bounded through a singularity. With ``threshold`` :math:`\\varepsilon` the
    damping is variable, :math:`\\lambda^2 = \\lambda_{max}^2(1 - (\\sigma_{min}/\\varepsilon)^2)`
    below the threshold and 0 above it (the exact pseudo-inverse away from singularities).

    >>> np.round(damped_least_squares([[1.0, 0.0], [0.0, 0.0]], 0.5), 3)
    array([[0.8, 0. ],
           [0. , 0. ]])
    """
    J = _matrix("J", J)
    lam = float(as_positive("damping", damping, shape=(), strict=False))
    eps = None if threshold is None else float(as_positive("threshold", threshold, shape=()))
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    _, f = _damped_gains(s, s[..., -1], eps, lam)
    return np.swapaxes(Vt, -1, -2) @ (f[..., :, None] * np.swapaxes(U, -1, -2))


def manipulability(J: ArrayLike) -> np.ndarray:
    """Yoshikawa's manipulability :math:`w = \\sqrt{\\det(JJ^T)}` (the product of the singular values).

    >>> float(manipulability([[2.0, 0.0, 0.0], [0.0, 3.0, 0.0]]))
    6.0
    """
    J = _matrix("J", J)
    return np.prod(np.linalg.svd(J, compute_uv=False), axis=-1)


# ------------------------------------------------------------------------ task priority
@dataclass(frozen=True)
class TaskPriorityResult:
    """Solution of a two-task priority problem and its worked steps.

    Attributes
    ----------
    level : {"velocity", "acceleration"}
    solution : array (..., n)
        :math:`\\dot q` or :math:`\\ddot q`.
    J1, J2, J1_pinv, P1, J2_tilde, J2_tilde_pinv : arrays
        The intermediate matrices of the formula.
    primary_target, secondary_target : arrays
        :math:`\\dot x_i` (velocity) or :math:`\\ddot x_i - \\dot J_i\\dot q` (acceleration).
    primary_residual, secondary_residual : arrays (...)
        :math:`\\|J_i\\,\\text{solution} - \\text{target}_i\\|`.
    secondary_feasible : bool array (...)
        Whether :math:`\\tilde J_2` has full row rank (the secondary can be met exactly).
    damping : float
        :math:`\\lambda` used on :math:`\\tilde J_2` (0: the exact pseudo-inverse).
    """

    level: str
    solution: np.ndarray
    J1: np.ndarray
    J2: np.ndarray
    J1_pinv: np.ndarray
    P1: np.ndarray
    J2_tilde: np.ndarray
    J2_tilde_pinv: np.ndarray
    primary_target: np.ndarray
    secondary_target: np.ndarray
    primary_residual: np.ndarray
    secondary_residual: np.ndarray
    secondary_feasible: np.ndarray
    damping: float = 0.0
    extras: dict = field(default_factory=dict)

    def to_text(self) -> str:
        """A short plain-text summary (single problem)."""
        name = "dq" if self.level == "velocity" else "ddq"
        return "\n".join([
            f"task priority ({self.level} level): {name} = "
            f"{np.array2string(np.asarray(self.solution), precision=6, separator=', ')}",
            f"primary residual {float(np.max(self.primary_residual)):.3e}; secondary residual "
            f"{float(np.max(self.secondary_residual)):.3e} "
            "(" + ("feasible" if bool(np.all(self.secondary_feasible))
                   else "least squares: J2 P1 is rank deficient") + ")",
        ])

    def to_markdown(self, *, digits: int = 4) -> str:
        """A worked solution in Markdown (LaTeX matrices), for one problem (no batch axes)."""
        if self.solution.ndim != 1:
            raise DimensionError(
                f"to_markdown: expected a single problem, got batch shape {self.solution.shape[:-1]}"
            )
        M = lambda A: _latex(A, digits)
        v = "\\dot q" if self.level == "velocity" else "\\ddot q"
        x1 = "\\dot x_1" if self.level == "velocity" else "\\ddot x_1 - \\dot J_1\\dot q"
        x2 = "\\dot x_2" if self.level == "velocity" else "\\ddot x_2 - \\dot J_2\\dot q"
        inv2 = ("\\tilde J_2^{\\#}" if self.damping == 0
                else f"\\tilde J_2^T(\\tilde J_2\\tilde J_2^T + {self.damping:g}^2 I)^{{-1}}")
        lines = [
            f"## Task-priority redundancy resolution ({self.level} level)",
            "",
            f"Primary task ${x1} = {M(self.primary_target)}$, with "
            f"$J_1 = {M(self.J1)}$ ($J_1$ is {self.J1.shape[0]}×{self.J1.shape[1]}).",
            "",
            f"Secondary task ${x2} = {M(self.secondary_target)}$, with $J_2 = {M(self.J2)}$.",
            "",
            "1. Pseudo-inverse of the primary Jacobian: "
            f"$J_1^{{\\#}} = J_1^T(J_1J_1^T)^{{-1}} = {M(self.J1_pinv)}$.",
            f"2. Null-space projector: $P_1 = I - J_1^{{\\#}}J_1 = {M(self.P1)}$.",
            f"3. Restricted secondary Jacobian: $\\tilde J_2 = J_2P_1 = {M(self.J2_tilde)}$"
            + ("" if bool(self.secondary_feasible) else
               " — not of full row rank: the secondary task is met only in the least-squares "
               "sense"),
            f"4. Its inverse: ${inv2} = {M(self.J2_tilde_pinv)}$.",
            f"5. Solution: ${v} = J_1^{{\\#}}({x1}) + \\tilde J_2^{{\\#}}\\bigl({x2} - "
            f"J_2J_1^{{\\#}}({x1})\\bigr) = {M(self.solution)}$.",
            "",
            "Check:",
            "",
            f"- primary residual $\\|J_1{v} - ({x1})\\| = {float(self.primary_residual):.3e}$",
            f"- secondary residual $\\|J_2{v} - ({x2})\\| = {float(self.secondary_residual):.3e}$",
        ]
        return "\n".join(lines) + "\n"


def _latex(A, digits):
    A = np.asarray(A, float)
    fmt = lambda x: f"{x:.{digits}g}" if abs(x) > 10 ** (-digits - 6) else "0"
    if A.ndim == 1:
        A = A[:, None]
    rows = " \\\\ ".join(" & ".join(fmt(x) for x in r) for r in A)
    return f"\\begin{{bmatrix}} {rows} \\end{{bmatrix}}"


def _priority(level, J1, t1, J2, t2, extra0, damping, rcond):
    J1, J2 = _matrix("J1", J1), _matrix("J2", J2)
    n = J1.shape[-1]
    if J2.shape[-1] != n:
        raise DimensionError(f"J2: expected {n} columns like J1, got shape {J2.shape}")
    t1, t2 = _vec("primary target", t1, J1.shape[-2]), _vec("secondary target", t2, J2.shape[-2])
    lam = float(as_positive("damping", damping, shape=(), strict=False))
    J1p = pseudo_inverse(J1, rcond=rcond)
    P1 = np.eye(n) - J1p @ J1
    J2t = J2 @ P1
    J2tp = pseudo_inverse(J2t, rcond=rcond) if lam == 0 else damped_least_squares(J2t, lam)
    s1 = _mv(J1p, t1)
    sol = s1 + _mv(J2tp, t2 - _mv(J2, s1))
    if extra0 is not None:
        z = _vec("q0 term", extra0, n)
        sol = sol + _mv(P1 - J2tp @ J2t, z)
    sv = np.linalg.svd(J2t, compute_uv=False)
    feasible = sv[..., -1] > 1e-9 * np.maximum(1.0, sv[..., 0])
    return TaskPriorityResult(
        level=level, solution=sol, J1=J1, J2=J2, J1_pinv=J1p, P1=P1, J2_tilde=J2t,
        J2_tilde_pinv=J2tp, primary_target=t1, secondary_target=t2,
        primary_residual=np.linalg.norm(_mv(J1, sol) - t1, axis=-1),
        secondary_residual=np.linalg.norm(_mv(J2, sol) - t2, axis=-1),
        secondary_feasible=feasible, damping=lam,
    )


def task_priority_velocity(J1: ArrayLike, dx1: ArrayLike, J2: ArrayLike, dx2: ArrayLike, *,
                           dq0: ArrayLike | None = None, damping: float = 0.0,
                           rcond: float = 1e-12) -> TaskPriorityResult:
    """Two tasks with priority at velocity level.

    .. math::

        \\dot q = J_1^{\\#}\\dot x_1 + \\tilde J_2^{\\#}(\\dot x_2 - J_2J_1^{\\#}\\dot x_1)
                  + (P_1 - \\tilde J_2^{\\#}\\tilde J_2)\\dot q_0,\\quad \\tilde J_2 = J_2P_1.

    ``damping`` > 0 uses the damped inverse of :math:`\\tilde J_2` (bounded through
    algorithmic singularities, primary task still exact). ``dq0`` is an optional further
    joint velocity projected onto the null space of both tasks.

    >>> from roboctrl.models import PlanarArm
    >>> arm, q = PlanarArm(l=(1.0, 1.0, 1.0)), [0.3, 0.6, 0.9]
    >>> res = task_priority_velocity(arm.jacobian(q), [0.1, 0.0], [[1.0, 1.0, 1.0]], [0.0])
    >>> bool(res.primary_residual < 1e-12), bool(res.secondary_residual < 1e-12)
    (True, True)
    """
    return _priority("velocity", J1, dx1, J2, dx2, dq0, damping, rcond)


def task_priority_acceleration(J1: ArrayLike, dJ1_dq: ArrayLike, ddx1: ArrayLike, J2: ArrayLike,
                               dJ2_dq: ArrayLike, ddx2: ArrayLike, *,
                               ddq0: ArrayLike | None = None,
                               damping: float = 0.0, rcond: float = 1e-12) -> TaskPriorityResult:
    """Two tasks with priority at acceleration level.

    .. math::

        \\ddot q = J_1^{\\#}(\\ddot x_1 - \\dot J_1\\dot q)
          + \\tilde J_2^{\\#}\\bigl(\\ddot x_2 - \\dot J_2\\dot q - J_2J_1^{\\#}(\\ddot x_1
          - \\dot J_1\\dot q)\\bigr) + (P_1 - \\tilde J_2^{\\#}\\tilde J_2)\\ddot q_0 .

    ``dJ1_dq``, ``dJ2_dq`` are the products :math:`\\dot J_i\\dot q` at the current state
    (e.g. ``model.jacobian_dot_dq(q, dq)``); then :math:`J_i\\ddot q + \\dot J_i\\dot q =
    \\ddot x_i` for the primary always and for the secondary where feasible. ``ddq0`` is,
    e.g., joint damping :math:`-K_0\\dot q` of the remaining self-motion.
    """
    J1, J2 = _matrix("J1", J1), _matrix("J2", J2)
    t1 = _vec("ddx1", ddx1, J1.shape[-2]) - _vec("dJ1_dq", dJ1_dq, J1.shape[-2])
    t2 = _vec("ddx2", ddx2, J2.shape[-2]) - _vec("dJ2_dq", dJ2_dq, J2.shape[-2])
    return _priority("acceleration", J1, t1, J2, t2, ddq0, damping, rcond)


# ------------------------------------------------------------------ on a planar arm
_TASKS = ("position", "orientation", "point")


def planar_task(arm: Any, task: str, q: ArrayLike, dq: ArrayLike | None = None, *,
                link: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Jacobian :math:`J` and :math:`\\dot J\\dot q` of a named task of a planar arm.

    ``task`` is ``"position"`` (the tip, 2 rows), ``"orientation"`` (the tip angle
    :math:`\\sum q_i`, 1 row) or ``"point"`` (the distal end of link ``link``, 2 rows), for a
    :class:`~roboctrl.models.PlanarArm` (or any model with the same methods).
    """
    q = check_finite("q", as_array("q", q))
    if q.ndim == 0:
        raise DimensionError(f"q: expected shape (..., n), got shape {q.shape}")
    n = q.shape[-1]
    dq = np.zeros_like(q) if dq is None else check_finite("dq", as_array("dq", dq))
    if dq.shape[-1:] != (n,):
        raise DimensionError(f"dq: expected shape (..., {n}) like q, got shape {dq.shape}")
    if task == "position":
        J, Jd = arm.jacobian(q), arm.jacobian_dot(q, dq)
    elif task == "orientation":
        J = np.broadcast_to(np.ones((1, n)), q.shape[:-1] + (1, n))
        Jd = np.zeros_like(J)
    elif task == "point":
        if link is None:
            raise ParameterError("link: the 'point' task needs the link index (1 … n)")
        J, Jd = arm.point_jacobian(q, link), arm.point_jacobian_dot(q, dq, link)
    else:
        raise ParameterError(f"task: expected one of {_TASKS}, got {task!r}")
    return J, _mv(Jd, dq)


def solve_redundancy(arm: Any, q: ArrayLike, primary: dict, secondary: dict, *, level: str = "velocity",
                     dq: ArrayLike | None = None, damping: float = 0.0) -> TaskPriorityResult:
    """Two named tasks with priority on a planar arm (a worked exercise in one call).

    ``primary`` and ``secondary`` are dicts ``{"task": ..., "target": ..., "link": ...}``
    with ``target`` the task velocity (``level="velocity"``) or acceleration
    (``"acceleration"``, which needs the joint velocity ``dq``).

    >>> from roboctrl.models import PlanarArm
    >>> res = solve_redundancy(PlanarArm(l=(1.0, 1.0, 1.0)), [0.3, 0.6, 0.9],
    ...                        {"task": "position", "target": [0.1, 0.0]},
    ...                        {"task": "orientation", "target": [0.0]})
    >>> bool(res.secondary_feasible), bool(res.primary_residual < 1e-12)
    (True, True)
    """
    if level not in ("velocity", "acceleration"):
        raise ParameterError(f"level: expected 'velocity' or 'acceleration', got {level!r}")
    if level == "acceleration" and dq is None:
        raise ParameterError("dq: the acceleration level needs the joint velocity dq")
    tasks = []
    for name, spec in (("primary", primary), ("secondary", secondary)):
        unknown = set(spec) - {"task", "target", "link"}
        if unknown or "task" not in spec or "target" not in spec:
            raise ParameterError(
                f"{name}: expected keys 'task', 'target' (and 'link' for a point), got "
                f"{sorted(spec)}"
            )
        J, Jdq = planar_task(arm, spec["task"], q, dq, link=spec.get("link"))
        tasks.append((J, Jdq, spec["target"]))
    (J1, J1dq, x1), (J2, J2dq, x2) = tasks
    if level == "velocity":
        return task_priority_velocity(J1, x1, J2, x2, damping=damping)
    return task_priority_acceleration(J1, J1dq, x1, J2, J2dq, x2, damping=damping)


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..scenario import exercises

    return exercises


__getattr__ = moved(__name__, ("redundancy_file",), _new_home)
