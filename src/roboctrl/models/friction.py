"""Joint friction beyond the viscous term: Coulomb, Stribeck, viscous (a plant imperfection).

Each joint :math:`i` feels, on top of its model's own :math:`F_v\\dot q`, the torque

.. math::

    \\tau_{f,i}(\\dot q_i) = F_{v,i}\\dot q_i
      + \\left(F_{c,i} + F_{s,i}\\, e^{-(\\dot q_i / v_{s,i})^2}\\right)
        \\tanh(\\dot q_i / \\varepsilon_i),

the static (breakaway) level being :math:`F_{c,i} + F_{s,i}` at rest and the Coulomb level
:math:`F_{c,i}` at speeds well above the Stribeck velocity :math:`v_{s,i}` (the
"static + Coulomb + viscous + Stribeck" map of Olsson, Åström, Canudas de Wit, Gäfvert,
Lischinsky, "Friction models and friction compensation", Eur. J. Control 4 (1998), eq. (5);
Siciliano, Sciavicco, Villani, Oriolo, *Robotics*, §8.1 and §7.1's friction terms).

The sign function of the Coulomb term is smoothed as :math:`\\tanh(\\dot q/\\varepsilon)`
(``smoothing`` = :math:`\\varepsilon` [rad/s or m/s], exposed): the map is smooth, so RK4
keeps its order, and a joint held by a torque :math:`|\\tau| < F_c + F_s` does not stick
exactly but creeps at the velocity solving :math:`\\tau = \\tau_f(v)`, which for
:math:`v \\ll v_s` and :math:`F_v v \\ll \\tau` is :math:`v \\approx \\varepsilon\\,
\\operatorname{atanh}(\\tau / (F_c + F_s))` — the smoothing tolerance.

:func:`with_friction` returns a :class:`FrictionModel`: the
model with :math:`\\tau_f` added to its friction, so that its bias, inverse and forward
dynamics and its compiled kernel include it. Use it as the simulated robot, as a law's
nominal model, or both (a nominal model without it ignores the friction the plant has).

The linear parametrisation is left as it is: :math:`\\tau_f` (nonlinear in
:math:`v_s, \\varepsilon`) is not in :meth:`FrictionModel.regressor`, whose columns and
``parameters`` are the wrapped model's; an adaptive law on such a model sees the added
friction as an unmodelled disturbance.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_positive
from ..errors import DimensionError, ParameterError
from .base import ModelBase

if TYPE_CHECKING:
    from ..kernel import ModelKernel

__all__ = ["Friction", "FrictionModel", "with_friction", "friction_torque"]

_FIELDS = ("viscous", "coulomb", "stribeck", "stribeck_velocity", "smoothing")


def friction_torque(v: Any, fv: Any, fc: Any, fs: Any, vs: Any, eps: Any) -> Any:
    """:math:`F_v v + (F_c + F_s e^{-(v/v_s)^2})\\tanh(v/\\varepsilon)`, elementwise.

    The one body of the numpy path (arrays) and of the compiled kernel (scalars)."""
    r = v / vs
    return fv * v + (fc + fs * np.exp(-r * r)) * np.tanh(v / eps)


@dataclass(frozen=True)
class Friction:
    """Coulomb, Stribeck and viscous friction coefficients, per joint (see the module).

    Parameters
    ----------
    viscous : float or sequence
        :math:`F_v \\ge 0` [N m s/rad], added to the model's own viscous friction.
    coulomb : float or sequence
        :math:`F_c \\ge 0` [N m], the sliding (Coulomb) level.
    stribeck : float or sequence
        :math:`F_s \\ge 0` [N m], the excess of the static level over :math:`F_c`
        (0: no Stribeck effect; static level :math:`F_c + F_s`).
    stribeck_velocity : float or sequence
        :math:`v_s > 0` [rad/s], the speed over which the excess decays.
    smoothing : float or sequence
        :math:`\\varepsilon > 0` [rad/s]: :math:`\\operatorname{sign}(\\dot q)` is replaced
        by :math:`\\tanh(\\dot q/\\varepsilon)`.

    A scalar applies to every joint; a sequence gives one value per joint (its length is
    checked against the model by :func:`with_friction`).

    >>> f = Friction(coulomb=2.0, stribeck=1.0)
    >>> round(float(f.torque([0.5], n=1)[0]), 6)  # F_c + F_s e^{-25}, tanh(500) = 1
    2.0
    >>> f.static_level(1)
    array([3.])
    """

    viscous: Any = 0.0
    coulomb: Any = 0.0
    stribeck: Any = 0.0
    stribeck_velocity: Any = 0.1
    smoothing: Any = 1e-3

    def __post_init__(self) -> None:
        for name in _FIELDS:
            a = as_positive(f"friction.{name}", getattr(self, name),
                            strict=name in ("stribeck_velocity", "smoothing"))
            if a.ndim > 1 or a.size == 0:
                raise DimensionError(f"friction.{name}: expected a scalar or a sequence of "
                                     f"one value per joint, got shape {a.shape}")
            object.__setattr__(self, name, float(a) if a.ndim == 0 else tuple(map(float, a)))

    def coefficients(self, n: int) -> NDArray[np.float64]:
        """The coefficients as a (5, n) array: rows ``viscous, coulomb, stribeck,
        stribeck_velocity, smoothing``."""
        rows = []
        for name in _FIELDS:
            a = np.asarray(getattr(self, name), float)
            if a.ndim == 1 and a.shape != (n,):
                raise DimensionError(f"friction.{name}: expected a scalar or {n} values (one "
                                     f"per joint), got {a.size}")
            rows.append(np.broadcast_to(a, (n,)))
        return np.array(rows)

    def static_level(self, n: int) -> NDArray[np.float64]:
        """The breakaway torque :math:`F_c + F_s` of each joint, shape (n,)."""
        c = self.coefficients(n)
        return c[1] + c[2]

    def torque(self, dq: ArrayLike, *, n: int | None = None) -> NDArray[np.float64]:
        """:math:`\\tau_f(\\dot q)`, shape ``(..., n)`` (``n`` defaults to ``dq``'s last axis)."""
        dq = np.asarray(dq, float)
        c = self.coefficients(dq.shape[-1] if n is None else n)
        return friction_torque(dq, *c)


@dataclass(frozen=True)
class FrictionModel(ModelBase):
    """``base`` with the friction ``law`` added (see the module): every method of the model
    protocol is the base model's except

    .. math::

        f(\\dot q) = f_{base}(\\dot q) + \\tau_f(\\dot q),\\quad
        \\tau = M\\ddot q + c + g + f(\\dot q),\\quad
        \\ddot q = M^{-1}(\\tau - c - g - f(\\dot q)).

    Other attributes of the base model (``coefficients``, ``l``, …) are reached through
    this one. Build it with :func:`with_friction`.
    """

    base: Any
    law: Friction

    def __post_init__(self) -> None:
        if not isinstance(self.base, ModelBase):
            raise ParameterError(f"model: expected a roboctrl model (ModelBase), got "
                                 f"{type(self.base).__name__}")
        if not isinstance(self.law, Friction):
            raise ParameterError(f"friction: expected a Friction, got {type(self.law).__name__}")
        c = self.law.coefficients(self.base.n)
        c.setflags(write=False)
        object.__setattr__(self, "_c", c)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("__") or name in ("base", "law", "_c"):
            raise AttributeError(name)
        return getattr(self.base, name)

    # -- the base model's ------------------------------------------------------------
    @property
    def n(self) -> int:  # type: ignore[override]
        return self.base.n

    @property
    def joint_types(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.base.joint_types

    @property
    def parameters(self) -> NDArray[np.float64]:
        """The base model's :math:`a` (the added friction is not in the regressor)."""
        return self.base.parameters

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.base.parameter_names

    def inertia(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.inertia(q)

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.base.coriolis_matrix(q, dq)

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.base.coriolis(q, dq)

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.gravity(q)

    def gravity_jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.gravity_jacobian(q)

    def potential_energy(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.potential_energy(q)

    def kinetic_energy(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.base.kinetic_energy(q, dq)

    def forward_kinematics(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.forward_kinematics(q)

    def jacobian(self, q: ArrayLike) -> NDArray[np.float64]:
        return self.base.jacobian(q)

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.base.jacobian_dot(q, dq)

    def regressor(
        self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike
    ) -> NDArray[np.float64]:
        """The base model's regressor: :math:`\\tau_f` is not linearly parametrised here."""
        return self.base.regressor(q, dq, dq_r, ddq_r)

    # -- with the added friction ---------------------------------------------------------
    def added_friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`\\tau_f(\\dot q)` alone (without the base model's friction)."""
        return friction_torque(self._q(dq, "dq"), *self._c)

    def friction(self, dq: ArrayLike) -> NDArray[np.float64]:
        """:math:`f_{base}(\\dot q) + \\tau_f(\\dot q)`."""
        return self.base.friction(dq) + self.added_friction(dq)

    def bias(self, q: ArrayLike, dq: ArrayLike) -> NDArray[np.float64]:
        return self.base.bias(q, dq) + self.added_friction(dq)

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> NDArray[np.float64]:
        return self.base.inverse_dynamics(q, dq, ddq) + self.added_friction(dq)

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        """The base model's forward dynamics at :math:`\\tau - \\tau_f(\\dot q)`."""
        tau = self._q(tau, "tau")
        return self.base.forward_dynamics(q, dq, tau - self.added_friction(dq))

    def with_parameters(self, **changes: Any) -> FrictionModel:
        """The base model's :meth:`with_parameters`, with the same friction."""
        return FrictionModel(self.base.with_parameters(**changes), self.law)

    def with_friction(self, friction: Friction | None = None, **coefficients: Any) -> FrictionModel:
        """The base model with another friction (replacing this one)."""
        return with_friction(self.base, friction, **coefficients)

    # -- compiled form -----------------------------------------------------------------
    def kernel(self) -> ModelKernel:
        """The base model's kernel with :math:`\\tau_f` in its ``friction`` and
        ``forward_dynamics`` (the other functions are the base's: they read the leading
        entries of ``p``, which is the base's vector followed by the (5, n) coefficients,
        row by row). Raises :class:`~roboctrl.kernel.NoKernel` when the base has none."""
        from ..kernel import NoKernel, kernel_key, memo

        make = getattr(self.base, "kernel", None)
        if not callable(make):
            raise NoKernel(f"the model {type(self.base).__name__} under the friction has no "
                           f"compiled kernel")
        bk = make()
        NP = int(bk.p.shape[0])
        key = kernel_key(_friction_factory, bk, NP)
        friction, fd = memo(key, lambda: _friction_factory(bk, NP))
        p = np.concatenate([np.asarray(bk.p, float), self._c.ravel()])
        return dataclasses.replace(bk, p=p, key=key, friction=friction, forward_dynamics=fd,
                                   work=bk.work + bk.n, reuses_dynamics=False, lane=False)

    def __repr__(self):
        return f"with_friction({self.base!r}, {self.law!r})"


def with_friction(model: ModelBase, friction: Friction | None = None,
                  **coefficients: Any) -> FrictionModel:
    """``model`` with Coulomb/Stribeck/viscous friction added (a :class:`FrictionModel`).

    ``friction`` is a :class:`Friction`, or give its coefficients by keyword
    (``with_friction(robot, coulomb=2.0, smoothing=1e-3)``). A :class:`FrictionModel` given
    as ``model`` has its friction replaced.

    >>> from roboctrl.models import Planar2R
    >>> robot = with_friction(Planar2R(), coulomb=(1.0, 0.5))
    >>> robot.friction([1.0, -1.0]).round(6)
    array([ 1. , -0.5])
    """
    if friction is not None and coefficients:
        raise ParameterError("with_friction: give a Friction or its coefficients, not both")
    if friction is None:
        friction = Friction(**coefficients)
    if isinstance(model, FrictionModel):
        model = model.base
    return FrictionModel(model, friction)


@functools.cache
def _friction_torque_kernel():
    from ..kernel import jit

    return jit(friction_torque)


def _friction_factory(bk, NP):
    """``friction(dq, p, f)`` and ``forward_dynamics(q, dq, tau, p, ddq, w, share)`` of the
    base kernel ``bk`` (``NP`` parameters) with :math:`\\tau_f` (coefficients at
    ``p[NP:NP+5n]``, row-major (5, n)); the forward dynamics writes :math:`\\tau - \\tau_f`
    into ``w[bk.work:bk.work+n]`` and calls the base's."""
    from ..kernel import jit

    n, W = bk.n, bk.work
    tf = _friction_torque_kernel()
    base_friction, base_fd = bk.friction, bk.forward_dynamics
    FV, FC, FS, VS, EPS = (NP + k * n for k in range(5))

    def friction(dq, p, f):
        base_friction(dq, p, f)
        for i in range(n):
            f[i] += tf(dq[i], p[FV + i], p[FC + i], p[FS + i], p[VS + i], p[EPS + i])

    def forward_dynamics(q, dq, tau, p, ddq, w, share):
        tc = w[W:W + n]
        for i in range(n):
            tc[i] = tau[i] - tf(dq[i], p[FV + i], p[FC + i], p[FS + i], p[VS + i], p[EPS + i])
        base_fd(q, dq, tc, p, ddq, w, False)

    return jit(friction, cache=False), jit(forward_dynamics, cache=False)
