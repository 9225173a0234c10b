"""The closed loop: simulator, integrators and results (the function is :func:`roboctrl.simulate`)."""

from .compare import ComparisonTable, compare_laws
from .core import check_memory_budget, closed_loop_dynamics, simulate
from .hardware import Actuator, JointLimits, Sensor
from .result import SimulationResult, SimulationSummary

__all__ = ["simulate", "closed_loop_dynamics", "SimulationResult", "SimulationSummary",
           "check_memory_budget", "compare_laws", "ComparisonTable", "Actuator", "Sensor",
           "JointLimits"]
