"""roboctrl: dynamics and control of robot manipulators.

The layers, from the bottom up: :mod:`roboctrl.models` (the robot),
:mod:`roboctrl.trajectory` (references), :mod:`roboctrl.control` (the laws),
:mod:`roboctrl.simulate` (the closed loop), :mod:`roboctrl.analysis` (stability
conditions and exercise tools), :mod:`roboctrl.plot` / :mod:`roboctrl.report` and the
command line :mod:`roboctrl.cli`.
"""

__version__ = "0.1.0"

from .simulation import SimulationResult, simulate  # noqa: E402

__all__ = ["simulate", "SimulationResult", "__version__"]
