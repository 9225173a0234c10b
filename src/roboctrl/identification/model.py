"""The identified model: the base estimate handed straight to a control law.

An estimate :math:`\\hat\\beta` of the base parameters determines the whole dynamics,
because :math:`Y_B(q, \\dot q, \\dot q_r, \\ddot q_r)\\,\\hat\\beta = \\hat M(q)\\ddot q_r +
\\hat S(q, \\dot q)\\dot q_r + \\hat g(q) + \\hat F_v\\dot q_r` (formulary §12) is linear in
:math:`\\dot q_r, \\ddot q_r` for fixed :math:`q, \\dot q`. :class:`IdentifiedModel` reads the
terms off the regressor of a *template* (a model of the same structure: its kinematics,
its regressor; its own parameter values are never used), with :math:`e_j` the unit vectors:

.. math::

    \\hat g(q) = Y_B(q, 0, 0, 0)\\hat\\beta,\\quad
    \\hat M(q)e_j = Y_B(q, 0, 0, e_j)\\hat\\beta - \\hat g(q),\\quad
    \\hat F_v e_j = Y_B(q, 0, e_j, 0)\\hat\\beta - \\hat g(q),

    \\hat S(q, \\dot q)e_j = Y_B(q, \\dot q, e_j, 0)\\hat\\beta - Y_B(q, 0, e_j, 0)\\hat\\beta,

and :math:`U_g(q) = \\int_0^1 \\hat g(sq)^T q\\, ds` (Gauss–Legendre, 16 nodes; zero at
:math:`q = 0`). For the closed-form 2R the base set is :math:`a_1 \\dots a_5`
(:func:`identified_planar2r`), which the 2R's own formulas and compiled kernel take as
they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, check_finite
from ..errors import DimensionError, ModelError, ParameterError
from ..models.base import ModelBase
from ..models.planar2r import Planar2R
from .base import BaseParameters

__all__ = ["IdentifiedModel", "IdentifiedPlanar2R", "identified_planar2r"]

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(16)


class IdentifiedModel(ModelBase):
    """A model whose dynamics are the base estimate ``beta`` on ``template``'s regressor.

    Parameters
    ----------
    template : RobotModel
        The structure: its regressor, kinematics, ``n`` and ``joint_types``.
    base : BaseParameters
        The base set of ``template``'s regressor.
    beta : array (r,)
        The base parameters (an estimate, or :meth:`BaseParameters.beta` of true values).
    """

    def __init__(self, template: Any, base: BaseParameters, beta: ArrayLike) -> None:
        beta = check_finite("beta", as_array("beta", beta))
        if beta.shape != (base.rank,):
            raise DimensionError(f"beta: expected shape ({base.rank},), got shape {beta.shape}")
        if len(base.names) != len(template.parameter_names):
            raise ModelError(f"base: expected the base set of the template's {len(template.parameter_names)} "
                             f"parameters, got one of {len(base.names)}")
        self.template, self.base = template, base
        self.beta = beta.copy()
        self.beta.setflags(write=False)
        self.n = int(template.n)
        self.joint_types = tuple(template.joint_types)
        self._cols = list(base.independent)
        self._fv: NDArray[np.float64] | None = None

    @property
    def parameters(self) -> NDArray[np.float64]:
        """:math:`\\hat\\beta`."""
        return self.beta

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.base.base_names

    @property
    def fv(self) -> NDArray[np.float64]:
        """Diagonal of :math:`\\hat F_v` (zero when the template regresses no friction)."""
        if self._fv is None:
            zero = np.zeros(self.n)
            cols = self._with_unit(zero, "dqr") - self.gravity(zero)[..., None, :]
            self._fv = np.diagonal(cols, axis1=-2, axis2=-1).copy()
            self._fv.setflags(write=False)
        return self._fv

    def regressor(self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
                  ) -> NDArray[np.float64]:
        """:math:`Y_B`, the base columns of the template's regressor."""
        return np.asarray(self.template.regressor(q, dq, dq_r, ddq_r))[..., self._cols]

    def _tau(self, q, dq, dqr, ddqr) -> NDArray[np.float64]:
        return self.regressor(q, dq, dqr, ddqr) @ self.beta

    def _with_unit(self, q, slot: str, dq=None) -> NDArray[np.float64]:
        """:math:`Y_B(\\cdot)\\hat\\beta` with :math:`e_j` in ``slot``, shape ``(..., n_j, n_i)``."""
        q = self._q(q)
        E = np.eye(self.n)
        shape = q.shape[:-1] + (self.n, self.n)
        qb = np.broadcast_to(q[..., None, :], shape)
        dqb = np.zeros(shape) if dq is None else np.broadcast_to(self._q(dq, "dq")[..., None, :], shape)
        z = np.zeros(shape)
        eb = np.broadcast_to(E, shape)
        if slot == "ddqr":
            return self._tau(qb, dqb, z, eb)
        return self._tau(qb, dqb, eb, z)

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        z = np.zeros_like(q)
        return self._tau(q, z, z, z)

    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        cols = self._with_unit(q, "ddqr") - self.gravity(q)[..., None, :]
        M = np.swapaxes(cols, -1, -2)
        return 0.5 * (M + np.swapaxes(M, -1, -2))

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        cols = self._with_unit(q, "dqr", dq) - self._with_unit(q, "dqr")
        return np.swapaxes(cols, -1, -2)

    def friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        return self.fv * self._q(dq, "dq")

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> NDArray[np.float64]:
        """:math:`Y_B(q, \\dot q, \\dot q, \\ddot q)\\hat\\beta`, one regressor evaluation."""
        q, dq, ddq = self._q(q), self._q(dq, "dq"), self._q(ddq, "ddq")
        return self._tau(q, dq, dq, ddq)

    def bias(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`Y_B(q, \\dot q, \\dot q, 0)\\hat\\beta = c + g + F_v\\dot q`."""
        q, dq = self._q(q), self._q(dq, "dq")
        return self._tau(q, dq, dq, np.zeros_like(dq))

    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        q = self._q(q)
        s = 0.5 * (_NODES + 1.0)
        g = self.gravity(s[:, None] * q[..., None, :])  # (..., 16, n)
        return 0.5 * np.einsum("k,...ki,...i->...", _WEIGHTS, g, q)

    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.template.forward_kinematics(q)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.template.jacobian(q)

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.template.jacobian_dot(q, dq)

    def with_parameters(self, **changes: Any) -> IdentifiedModel:
        """A copy with other base parameters: ``with_parameters(beta=...)``."""
        unknown = set(changes) - {"beta"}
        if unknown:
            raise ParameterError(f"with_parameters: unknown parameter(s) {sorted(unknown)}; "
                                 f"expected 'beta'")
        return IdentifiedModel(self.template, self.base, changes.get("beta", self.beta))

    def __repr__(self) -> str:
        return f"IdentifiedModel({type(self.template).__name__}, rank={self.base.rank})"


@dataclass(frozen=True)
class IdentifiedPlanar2R(Planar2R):
    """The closed-form 2R with its coefficients :math:`a_1 \\dots a_5` given directly
    (identified) instead of computed from masses and lengths; ``l`` sets the kinematics,
    ``fv`` the friction. Every formula and the compiled kernel read :attr:`coefficients`."""

    a: tuple[float, float, float, float, float] = (0.0,) * 5
    _names: tuple[str, ...] = field(default=("a1", "a2", "a3", "a4", "a5"), init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        a = check_finite("a", as_array("a", self.a))
        if a.shape != (5,):
            raise DimensionError(f"a: expected the 5 coefficients a1 … a5, got shape {a.shape}")
        object.__setattr__(self, "a", tuple(float(x) for x in a))

    @property
    def coefficients(self) -> dict[str, float]:
        """:math:`a_1 \\dots a_5` as given."""
        return dict(zip(self._names, self.a))


def identified_planar2r(template: Planar2R, beta: ArrayLike) -> IdentifiedPlanar2R:
    """The 2R of ``template``'s kinematics with identified ``beta = (a1 … a5[, fv1, fv2])``."""
    beta = check_finite("beta", as_array("beta", beta))
    if beta.shape not in ((5,), (7,)):
        raise DimensionError(f"beta: expected a1 … a5 (and fv1, fv2), got shape {beta.shape}")
    fv = tuple(beta[5:7]) if beta.shape == (7,) else (0.0, 0.0)
    return IdentifiedPlanar2R(l=template.l, m=template.m, dc=(0.0, 0.0), I=(0.0, 0.0),
                              g0=template.g0, fv=fv, regress_friction=beta.shape == (7,),
                              a=tuple(beta[:5]))
