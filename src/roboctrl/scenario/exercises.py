"""The exercise files of the command line: read, check (key paths) and solve.

- ``roboctrl time-scaling FILE`` → :func:`time_scaling_file` →
  :func:`roboctrl.analysis.time_scaling`;
- ``roboctrl contact-force FILE`` → :func:`contact_force_file` →
  :func:`roboctrl.analysis.max_contact_force`;
- ``roboctrl redundancy FILE`` → :func:`redundancy_file` →
  :func:`roboctrl.analysis.solve_redundancy`.

The analyses are pure functions of :mod:`roboctrl.analysis`; this module only reads the
TOML and turns a bad value into a :class:`~roboctrl.scenario.ScenarioError` with its key
path.
"""

from __future__ import annotations

import os
import pathlib

from ..analysis.exercises import ContactForce, TimeScaling, max_contact_force, time_scaling
from ..analysis.redundancy import TaskPriorityResult, solve_redundancy
from ..models.planar import PlanarArm
from .build import ScenarioError, _reference, _robot, _table, parse_toml

__all__ = ["time_scaling_file", "contact_force_file", "redundancy_file"]


def _exercise_file(path, keys):
    """The file's table and its robot; the sections must be among ``keys``."""
    path = pathlib.Path(path)
    spec = parse_toml(path)
    for k in spec:
        if k not in keys:
            raise ScenarioError(f"{k}: unknown section or key; expected some of {sorted(keys)}")
    return spec, _robot(_table(spec, "robot", True), path.parent)


def time_scaling_file(path: str | os.PathLike[str]) -> TimeScaling:
    """``roboctrl time-scaling FILE``: [robot], [reference] (joint) and [limits] tau_max."""
    spec, robot = _exercise_file(path, {"robot", "reference", "limits"})
    ref = _reference(_table(spec, "reference", True))
    limits = _table(spec, "limits", True)
    if set(limits) - {"tau_max", "samples"}:
        raise ScenarioError(f"limits.{sorted(set(limits) - {'tau_max', 'samples'})[0]}: unknown key")
    if "tau_max" not in limits:
        raise ScenarioError("limits.tau_max: missing")
    try:
        return time_scaling(robot, ref, limits["tau_max"], samples=int(limits.get("samples", 4001)))
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"limits.{exc}") from None


def contact_force_file(path: str | os.PathLike[str]) -> ContactForce:
    """``roboctrl contact-force FILE``: [robot] and [contact] q, tau_max, optional direction."""
    spec, robot = _exercise_file(path, {"robot", "contact"})
    c = _table(spec, "contact", True)
    allowed = {"q", "tau_max", "direction"}
    if set(c) - allowed:
        raise ScenarioError(f"contact.{sorted(set(c) - allowed)[0]}: unknown key; expected some "
                            f"of {sorted(allowed)}")
    for req in ("q", "tau_max"):
        if req not in c:
            raise ScenarioError(f"contact.{req}: missing")
    try:
        return max_contact_force(robot, c["q"], c["tau_max"], c.get("direction"))
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"contact.{exc}") from None


def redundancy_file(path: str | os.PathLike[str]) -> TaskPriorityResult:
    """Solve the redundancy exercise of a TOML file (for a ``roboctrl redundancy FILE`` command).

    ::

        [robot]            # a planar arm: link lengths (masses are irrelevant here)
        l = [1.0, 0.8, 0.6]

        [redundancy]
        level = "velocity" # or "acceleration" (then dq is required)
        q = [0.3, 0.6, 0.9]
        damping = 0.0
        primary = { task = "position", target = [0.1, 0.0] }
        secondary = { task = "point", link = 2, target = [0.0, 0.2] }
    """
    spec = parse_toml(pathlib.Path(path))
    for k in spec:
        if k not in ("robot", "redundancy"):
            raise ScenarioError(f"{k}: unknown section; expected 'robot' and 'redundancy'")
    robot, red = spec.get("robot"), spec.get("redundancy")
    if not isinstance(robot, dict) or "l" not in robot:
        raise ScenarioError("robot.l: missing; expected the link lengths of a planar arm")
    if not isinstance(red, dict):
        raise ScenarioError("redundancy: missing section")
    allowed = {"level", "q", "dq", "damping", "primary", "secondary"}
    if set(red) - allowed:
        raise ScenarioError(f"redundancy.{sorted(set(red) - allowed)[0]}: unknown key; expected "
                            f"some of {sorted(allowed)}")
    for req in ("q", "primary", "secondary"):
        if req not in red:
            raise ScenarioError(f"redundancy.{req}: missing")
    try:
        arm = PlanarArm(**{k: v for k, v in robot.items() if k != "model"})
        return solve_redundancy(arm, red["q"], dict(red["primary"]), dict(red["secondary"]),
                                level=red.get("level", "velocity"), dq=red.get("dq"),
                                damping=red.get("damping", 0.0))
    except (ValueError, TypeError) as exc:
        raise ScenarioError(f"redundancy: {exc}") from None
