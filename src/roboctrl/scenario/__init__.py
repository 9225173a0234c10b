"""Scenario files (TOML): robot, nominal-model perturbation, law, reference, run, outputs.

:func:`load_scenario` validates a file against the schema and builds the objects;
every error is a :class:`ScenarioError` whose message starts with the key path
(``law.Kp: expected …``). The command line's other files are read here too: a sweep
(:func:`load_sweep`, :func:`run_sweep_file`), a force loop (:func:`analyse_force_file`)
and the exercises (:func:`time_scaling_file`, :func:`contact_force_file`,
:func:`redundancy_file`).
"""

from .._lazy import lazy_exports
from .build import Scenario, ScenarioError, build_scenario, load_scenario, parse_toml

_LAZY = {
    "load_sweep": ".sweep",
    "run_sweep_file": ".sweep",
    "analyse_force_file": ".force",
    "time_scaling_file": ".exercises",
    "contact_force_file": ".exercises",
    "redundancy_file": ".exercises",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = ["Scenario", "ScenarioError", "build_scenario", "load_scenario", "parse_toml",
           *_LAZY]
