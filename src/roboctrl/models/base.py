"""The robot-model protocol shared by every backend.

A model is a constant: it holds parameters only; the state ``q, dq`` is always passed in
(Principle 1 of the design). Every method accepts leading batch axes: ``q`` of shape
``(..., n)`` gives ``M`` of shape ``(..., n, n)``.

The dynamics are the Euler–Lagrange equations (formulary, sections 8–12)

.. math::

    M(q)\\ddot q + S(q, \\dot q)\\dot q + g(q) + F_v \\dot q = \\tau,

with :math:`S` a factorisation of the Coriolis/centrifugal vector built from the
Christoffel symbols, so that :math:`\\dot M - 2S` is skew-symmetric, and the linear
parametrisation used by adaptive control (section 12)

.. math::

    Y(q, \\dot q, \\dot q_r, \\ddot q_r)\\, a
      = M(q)\\ddot q_r + S(q, \\dot q)\\dot q_r + g(q) + F_v \\dot q_r .
"""

from __future__ import annotations

import abc
import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_vector

__all__ = ["RobotModel", "ModelBase", "matvec", "batch_shape", "condition_number"]


def matvec(A: ArrayLike, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Batched matrix–vector product ``A @ x`` over leading axes: ``(..., m, n) × (..., n)``."""
    return np.matmul(A, x[..., None])[..., 0]


def condition_number(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """The 2-norm condition number :math:`\\sigma_{max}/\\sigma_{min}` of the square
    matrices ``A`` (..., k, k), as :func:`numpy.linalg.cond` (inf for a singular matrix;
    NaN for a non-finite one, which that function refuses). For k ≤ 2 in closed form, in
    a tenth of the time of the singular value decomposition (a constrained simulation
    asks at every stage): 1 for a nonzero scalar, and for
    :math:`A = \\begin{pmatrix} a & b \\\\ c & e \\end{pmatrix}` scaled by its largest entry,
    with :math:`\\rho = \\|(a + e, c - b)\\|` and :math:`\\eta = \\|(a - e, c + b)\\|`
    (so that :math:`\\sigma_{1,2} = (\\rho \\pm \\eta)/2`),

    .. math:: \\kappa = \\frac{(\\rho + \\eta)^2}{4|\\det A|},

    where only the determinant can cancel (as it does for the decomposition: the result
    agrees with it to a few ulps times κ, at any scale).
    """
    A = np.asarray(A, dtype=float)
    k = A.shape[-1]
    if k > 2 or A.shape[-2] != k:
        bad = ~np.isfinite(A).all(axis=(-2, -1))  # (the decomposition refuses them)
        if not bad.any():
            return np.linalg.cond(A)
        return np.where(bad, np.nan, np.linalg.cond(np.where(bad[..., None, None],
                                                             np.eye(k), A)))
    if A.ndim == 2:  # one matrix: on floats
        return np.float64(_condition_number_one(A.ravel().tolist()))
    return np.array([_condition_number_one(m) for m in A.reshape(-1, k * k).tolist()]
                    ).reshape(A.shape[:-2])


def _condition_number_one(x: list[float]) -> float:
    """:func:`condition_number` of one 1×1 or 2×2 matrix given row-major as floats."""
    if not all(map(math.isfinite, x)):
        return math.nan
    if len(x) == 1:
        return math.inf if x[0] == 0.0 else 1.0
    big = max(map(abs, x))
    if big == 0.0:
        return math.inf
    a, b, c, e = (v / big for v in x)
    det = abs(a * e - b * c)
    if det == 0.0:
        return math.inf
    rho, eta = math.hypot(a + e, c - b), math.hypot(a - e, c + b)
    return (rho + eta) ** 2 / (4.0 * det)


def batch_shape(x: ArrayLike) -> tuple[int, ...]:
    """Leading (batch) axes of a state array of shape ``(..., n)``."""
    return np.shape(x)[:-1]


@runtime_checkable
class RobotModel(Protocol):
    """What a control law may ask of a robot. Every backend satisfies it.

    Attributes
    ----------
    n : int
        Number of joints.
    joint_types : tuple of str
        ``"R"`` (revolute) or ``"P"`` (prismatic) per joint.
    parameters : numpy.ndarray, shape (p,)
        Dynamic coefficients ``a`` of the linear parametrisation.
    parameter_names : tuple of str
        Names of the entries of ``parameters``.
    """

    n: int

    def inertia(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]: ...
    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]: ...
    def gravity(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def gravity_jacobian(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def friction(self, dq: ArrayLike) -> NDArray[np.float64]: ...
    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> NDArray[np.float64]: ...
    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]: ...
    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]: ...
    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]: ...
    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]: ...
    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]: ...
    def with_parameters(self, **changes: Any) -> RobotModel: ...


class ModelBase(abc.ABC):
    """Shared implementation of the protocol from a few primitives.

    A backend implements :meth:`inertia`, :meth:`coriolis_matrix`, :meth:`gravity`,
    :meth:`potential_energy`, :meth:`forward_kinematics`, :meth:`jacobian`,
    :meth:`jacobian_dot`, :meth:`regressor` and :meth:`with_parameters`, and sets ``n``,
    ``joint_types``, ``fv`` (viscous friction, shape ``(n,)``), ``parameters`` and
    ``parameter_names``. The rest follows here.
    """

    n: int
    joint_types: tuple[str, ...]

    # -- the primitives ------------------------------------------------------------
    @abc.abstractmethod
    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        """Inertia matrix :math:`M(q)`, symmetric positive definite, shape ``(..., n, n)``."""

    @abc.abstractmethod
    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """Christoffel factorisation :math:`S(q, \\dot q)`.

        :math:`S\\dot q = c` and :math:`\\dot M - 2S` is skew-symmetric.
        """

    @abc.abstractmethod
    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """Gravity torque :math:`g(q) = (\\partial U_g/\\partial q)^T`, shape ``(..., n)``."""

    @abc.abstractmethod
    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        """Gravitational potential energy :math:`U_g(q)`, shape ``(...)``."""

    @abc.abstractmethod
    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        """End-effector position :math:`p(q)`, shape ``(..., m)``."""

    @abc.abstractmethod
    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        """Analytic Jacobian :math:`J(q) = \\partial p/\\partial q`, shape ``(..., m, n)``."""

    @abc.abstractmethod
    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """Time derivative :math:`\\dot J(q, \\dot q)`, shape ``(..., m, n)``."""

    @abc.abstractmethod
    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]:
        """Slotine–Li regressor :math:`Y(q, \\dot q, \\dot q_r, \\ddot q_r)`, shape ``(..., n, p)``."""

    @abc.abstractmethod
    def with_parameters(self, **changes: Any) -> ModelBase:
        """A copy with some physical parameters changed (e.g. a wrong nominal model)."""

    # -- derived -------------------------------------------------------------------
    def _q(self, q, name: str = "q") -> np.ndarray:
        return as_vector(name, q, self.n)

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """Coriolis and centrifugal torque :math:`c(q, \\dot q) = S(q, \\dot q)\\dot q`."""
        dq = self._q(dq, "dq")
        return matvec(self.coriolis_matrix(q, dq), dq)

    def friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        """Viscous friction torque :math:`F_v \\dot q` (``fv`` is the diagonal of :math:`F_v`)."""
        return self.fv * self._q(dq, "dq")

    def gravity_jacobian(self, q: ArrayLike, *, step: float = 1e-6) -> NDArray[np.float64]:
        """:math:`\\partial g/\\partial q` (the Hessian of :math:`U_g`), shape ``(..., n, n)``.

        This default uses central differences; backends override it with the exact form.
        """
        q = self._q(q)
        cols = []
        for j in range(self.n):
            dqj = np.zeros(self.n)
            dqj[j] = step
            cols.append((self.gravity(q + dqj) - self.gravity(q - dqj)) / (2 * step))
        return np.stack(cols, axis=-1)

    def bias(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`n(q, \\dot q) = c(q, \\dot q) + g(q) + F_v\\dot q`."""
        return self.coriolis(q, dq) + self.gravity(q) + self.friction(dq)

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\tau = M(q)\\ddot q + c(q, \\dot q) + g(q) + F_v\\dot q`."""
        ddq = self._q(ddq, "ddq")
        return matvec(self.inertia(q), ddq) + self.bias(q, dq)

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\ddot q = M(q)^{-1}(\\tau - c(q, \\dot q) - g(q) - F_v\\dot q)`."""
        tau = self._q(tau, "tau")
        rhs = tau - self.bias(q, dq)
        return np.linalg.solve(self.inertia(q), rhs[..., None])[..., 0]

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`T = \\tfrac12 \\dot q^T M(q) \\dot q`."""
        dq = self._q(dq, "dq")
        return 0.5 * np.einsum("...i,...i->...", dq, matvec(self.inertia(q), dq))

    def total_energy(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`E = T + U_g`."""
        return self.kinetic_energy(q, dq) + self.potential_energy(q)

    def jacobian_dot_dq(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\dot J(q, \\dot q)\\dot q`, the velocity-product acceleration of the end effector."""
        return matvec(self.jacobian_dot(q, dq), self._q(dq, "dq"))

    @property
    def task_dim(self) -> int:
        """Dimension ``m`` of the end-effector position returned by :meth:`forward_kinematics`."""
        return int(np.shape(self.forward_kinematics(np.zeros(self.n)))[-1])
