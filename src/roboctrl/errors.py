"""Exceptions raised by roboctrl.

Every error raised on bad input is a :class:`ValueError` subclass whose message names
the argument, what was expected and what was received, so that a user can fix the call
without reading the source.
"""

from __future__ import annotations

__all__ = [
    "RoboctrlError",
    "DimensionError",
    "GainError",
    "ParameterError",
    "ModelError",
    "SimulationError",
    "InfeasibleError",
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

    def __init__(self, message, *, time=None, state=None, torque=None, result=None):
        super().__init__(message)
        self.time = time
        self.state = state
        self.torque = torque
        self.result = result
