"""Scenario files (TOML): robot, nominal-model perturbation, law, reference, run, outputs.

:func:`load_scenario` validates a file against the schema and builds the objects;
every error is a :class:`ScenarioError` whose message starts with the key path
(``law.Kp: expected …``).
"""

from .build import Scenario, ScenarioError, build_scenario, load_scenario, parse_toml

__all__ = ["Scenario", "ScenarioError", "build_scenario", "load_scenario", "parse_toml"]
