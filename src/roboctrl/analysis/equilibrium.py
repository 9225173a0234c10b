"""Equilibria of PD under gravity and the closed loop's linearisation (formulary §8).

- :func:`pd_equilibrium` — where plain PD settles under gravity, :math:`K_P(q_d - q) = g(q)`,
  unique when :math:`\\lambda_{min}(K_P) > \\alpha`.
- :func:`closed_loop_jacobian` — the linearisation of the closed loop at an equilibrium,
  by central differences of :func:`roboctrl.simulation.closed_loop_dynamics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_gain, as_vector, describe
from ..errors import InfeasibleError, ParameterError
from ..models.base import matvec
from .gravity import _alpha_of, _gravity_jacobian_fn

__all__ = ["PDEquilibrium", "pd_equilibrium", "closed_loop_jacobian"]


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


def pd_equilibrium(model: Any, Kp: ArrayLike, q_d: ArrayLike, *, q0: ArrayLike | None = None,
                   alpha: Any = None, tol: float = 1e-12,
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
# linearisation
# ---------------------------------------------------------------------------------------
def closed_loop_jacobian(robot: Any, controller: Any, q: ArrayLike, dq: ArrayLike | None = None,
                         z: ArrayLike | None = None, *, t: float = 0.0,
                         step: float = 1e-6, disturbance: Any = None) -> np.ndarray:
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
