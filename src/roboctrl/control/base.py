"""The controller protocol: a control law is a system with declared internal state.

A law declares

- ``state_size``: the dimension of its memory :math:`z` (integral of the error, adaptive
  estimates :math:`\\hat a`, …), 0 for static laws;
- ``initial_state()``: :math:`z(0)`, shape ``(state_size,)`` (or with batch axes);
- ``torque(t, q, dq, z)``: the command :math:`u`, shape ``(..., n)``;
- ``state_derivative(t, q, dq, z)``: :math:`\\dot z`, shape ``(..., state_size)``.

The simulator integrates :math:`z` with the robot state, so a law never mutates itself
(design principle 3). A user-written class with just these four members simulates,
batched or not. Built-in laws are immutable; their gains are validated at construction and
may carry leading batch axes (``Kp`` of shape ``(B, n, n)`` is a batch of B gain sets).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_gain
from ..errors import ModelError
from ..models.base import matvec

__all__ = ["Controller", "JointLaw", "matvec"]


class Controller:
    """Base class of the built-in laws (a user's law need not inherit from it).

    Subclasses set their attributes in ``__init__`` and call :meth:`_freeze`; later
    assignment raises ``AttributeError``.
    """

    state_size: int = 0
    #: the reference the law tracks (a :class:`~roboctrl.trajectory.Reference`), if any
    reference = None
    #: the law's own nominal model (not the simulated robot), if it uses one
    model = None
    _frozen = False

    def _freeze(self):
        object.__setattr__(self, "_frozen", True)

    def __setattr__(self, key, value):
        if self._frozen:
            raise AttributeError(
                f"{type(self).__name__} is immutable; build a new law to change {key!r}"
            )
        object.__setattr__(self, key, value)

    # -- protocol ----------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        return np.zeros(self.batch_shape + (self.state_size,))

    def torque(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike,
               z: ArrayLike) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def state_derivative(self, t: ArrayLike, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> np.ndarray:
        return np.zeros(np.broadcast_shapes(np.shape(q)[:-1], self.batch_shape) + (0,))

    # -- conveniences ------------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        """Leading axes of the gains (a batch of gain sets), ``()`` for a single law."""
        return ()

    @property
    def equation(self) -> str:
        """The law's equation in LaTeX (for reports)."""
        return getattr(type(self), "EQUATION", "")

    def __repr__(self):
        return f"{type(self).__name__}(n={getattr(self, 'n', '?')})"


class JointLaw(Controller):
    """Shared plumbing of joint-space laws with gains ``Kp``, ``Kd`` (and friends).

    Parameters are validated with :func:`roboctrl._validate.as_gain`: a scalar means
    :math:`kI`, a vector a diagonal, and leading axes a batch of gain sets.
    """

    def _gains(self, n: int, **gains):
        shapes = []
        products = dict(getattr(self, "_products", {}))
        for name, value in gains.items():
            definite = "semi" if name in ("Ki",) else "positive"
            g = as_gain(name, value, n, definite=definite)
            object.__setattr__(self, name, g)
            shapes.append(g.shape[:-2])
            products[name] = _diagonal(g)
        object.__setattr__(self, "_batch", np.broadcast_shapes(*shapes) if shapes else ())
        object.__setattr__(self, "_products", products)

    def _times(self, name: str, x: np.ndarray) -> np.ndarray:
        """:math:`K x` for the gain ``name`` (:func:`matvec`); a single diagonal gain set
        multiplies ``x`` by its diagonal, the same numbers for a finite ``x`` (the
        off-diagonal products are zeros) without a matrix product."""
        d = self._products[name]
        return matvec(getattr(self, name), x) if d is None else d * x

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self._batch

    @staticmethod
    def _need(model, *members, law: str):
        missing = [m for m in members if not callable(getattr(model, m, None))]
        if missing:
            raise ModelError(
                f"{law}: the model {type(model).__name__} does not provide {missing}, "
                f"which this law needs"
            )
        return model


def _diagonal(K: np.ndarray) -> np.ndarray | None:
    """The diagonal of a single gain set ``K`` (n, n) that is diagonal, else None."""
    if K.ndim != 2:
        return None
    d = np.diagonal(K).copy()
    if np.any(K != np.diag(d)):
        return None
    d.setflags(write=False)
    return d
