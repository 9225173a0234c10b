"""roboctrl: dynamics and control of robot manipulators.

The layers, from the bottom up: :mod:`roboctrl.models` (the robot),
:mod:`roboctrl.trajectory` (references), :mod:`roboctrl.control` (the laws),
:mod:`roboctrl.simulation` (the closed loop, :func:`roboctrl.simulate`),
:mod:`roboctrl.analysis` (stability conditions and exercise tools),
:mod:`roboctrl.plot` / :mod:`roboctrl.report` and the command line :mod:`roboctrl.cli`.

Like SciPy's, the subpackages load on first access, so ``import roboctrl`` is cheap and
``roboctrl.models.Planar2R()`` works without importing ``roboctrl.models`` first.
"""

from ._lazy import lazy_exports

__version__ = "0.1.0"

_SUBPACKAGES = (
    "models",
    "trajectory",
    "control",
    "simulation",
    "analysis",
    "vision",
    "identification",
    "plot",
    "report",
    "study",
    "scenario",
    "cli",
    "errors",
)
_LAZY = {"simulate": ".simulation", "SimulationResult": ".simulation",
         "Actuator": ".simulation", "Sensor": ".simulation", "JointLimits": ".simulation",
         "Friction": ".models", "with_friction": ".models"}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY, _SUBPACKAGES)

__all__ = ["simulate", "SimulationResult", "Actuator", "Sensor", "JointLimits", "Friction",
           "with_friction", "__version__",
           *_SUBPACKAGES]
