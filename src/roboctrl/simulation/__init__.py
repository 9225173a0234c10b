"""The closed loop: simulator, integrators and results (the function is :func:`roboctrl.simulate`)."""

from .compare import ComparisonTable, compare_laws
from .core import closed_loop_dynamics, simulate
from .result import SimulationResult

__all__ = ["simulate", "closed_loop_dynamics", "SimulationResult", "compare_laws",
           "ComparisonTable"]
