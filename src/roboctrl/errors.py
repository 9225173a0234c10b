"""Exceptions raised by roboctrl.

Every error raised on bad input is a :class:`ValueError` subclass whose message names
the argument, what was expected and what was received, so that a user can fix the call
without reading the source. Every exception of the package is defined here, and each
derives from :class:`RoboctrlError`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from .simulation.result import SimulationResult

__all__ = [
    "RoboctrlError",
    "DimensionError",
    "GainError",
    "ParameterError",
    "ModelError",
    "SimulationError",
    "InfeasibleError",
    "FeatureVisibilityError",
    "ScenarioError",
    "MissingDependencyError",
    "NoKernel",
    "CacheError",
    "CacheWarning",
]


class RoboctrlError(Exception):
    """Base class of every roboctrl exception."""


class DimensionError(RoboctrlError, ValueError):
    """An array argument has the wrong shape or contains non-finite values."""


class GainError(RoboctrlError, ValueError):
    """A gain matrix violates a structural requirement (symmetry, definiteness, sign)."""


class ParameterError(RoboctrlError, ValueError):
    """A physical or numerical parameter is out of its admissible range or unknown."""


class ModelError(RoboctrlError, ValueError):
    """A robot model cannot provide what a law or an analysis needs, or is malformed."""


class InfeasibleError(RoboctrlError, ValueError):
    """A requested computation has no solution (e.g. a torque bound violated by gravity)."""


class SimulationError(RoboctrlError, RuntimeError):
    """A closed-loop simulation diverged or produced non-finite values.

    Attributes
    ----------
    time : float
        Simulated time at which the failure was detected.
    state : numpy.ndarray
        The state ``[q, dq, z]`` at that time (batch members stacked).
    torque : numpy.ndarray or None
        The last torque applied before the failure.
    result : SimulationResult or None
        The part of the run that completed, up to the last good sample.
    """

    def __init__(
        self,
        message: str,
        *,
        time: float | None = None,
        state: NDArray[np.float64] | None = None,
        torque: NDArray[np.float64] | None = None,
        result: SimulationResult | None = None,
    ) -> None:
        super().__init__(message)
        self.time = time
        self.state = state
        self.torque = torque
        self.result = result


class FeatureVisibilityError(SimulationError):
    """A feature left the image or went behind the camera (depth :math:`Z \\le 0`).

    Raised by the visual-servoing simulations of :mod:`roboctrl.vision`. Besides
    :class:`SimulationError`'s attributes (``time``, ``state``, ``result`` — the samples
    up to the last good one), it carries ``feature`` (the index of the offending point)
    and ``reason`` (``"image"`` or ``"depth"``).
    """

    def __init__(
        self, message: str, *, feature: int | None = None, reason: str | None = None, **kw: Any
    ) -> None:
        super().__init__(message, **kw)
        self.feature = feature
        self.reason = reason


class ScenarioError(RoboctrlError, ValueError):
    """A scenario file is malformed; the message starts with the key path."""


class MissingDependencyError(RoboctrlError, ImportError):
    """An optional dependency of a feature is not installed.

    The message names the feature, the missing package and the extra that installs it
    (``URDFRobot needs Pinocchio: pip install 'roboctrl[urdf]'``). ``name`` is the module
    that failed to import (as for :class:`ImportError`), ``extra`` the extra of roboctrl
    and ``feature`` what needed it.
    """

    def __init__(
        self, message: str, *, name: str | None = None, extra: str | None = None,
        feature: str | None = None,
    ) -> None:
        super().__init__(message, name=name)
        self.extra = extra
        self.feature = feature


class NoKernel(RoboctrlError):
    """A part has no compiled kernel (in this configuration); the message says why.

    Raised by a part's ``kernel()`` (see :mod:`roboctrl.kernel`) and caught when the
    compiled loop is planned: the run then takes the NumPy path and keeps the message as
    ``SimulationResult.backend_reason``.
    """


class CacheError(RoboctrlError, RuntimeError):
    """The on-disk cache directory is not private (owned by another user, or writable by
    group or others): nothing is loaded from it. The message names the directory, its owner
    and mode, and the fix."""


class CacheWarning(RoboctrlError, UserWarning):
    """The on-disk cache cannot be used as is (read-only, not creatable, or an entry is
    damaged): roboctrl goes on, compiling in memory or writing the entry anew."""
