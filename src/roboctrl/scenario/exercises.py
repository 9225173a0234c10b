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
from .build import (
    BAD_VALUE,
    MAX_TASK_DIM,
    ScenarioError,
    _check,
    _first_line,
    _fmt,
    _k,
    _probe,
    _reference,
    _reraise,
    _robot,
    _table,
    parse_toml,
)

__all__ = ["time_scaling_file", "contact_force_file", "redundancy_file"]


def _exercise_file(path, keys):
    """The file's table and its robot; the sections must be among ``keys``."""
    path = pathlib.Path(path)
    spec = parse_toml(path)
    for k in spec:
        if k not in keys:
            raise ScenarioError(f"{_k(k)}: unknown section or key; expected some of {sorted(keys)}")
    return spec, _robot(_table(spec, "robot", True), path.parent)


MAX_SAMPLES = 10**6  # instants of a time-scaling check
MAX_JOINTS = 64      # links of the planar arm of a redundancy exercise


def _known(section: str, table: dict, allowed: set):
    if set(table) - allowed:
        raise ScenarioError(f"{section}.{_k(sorted(set(table) - allowed)[0])}: unknown key; "
                            f"expected some of {sorted(allowed)}")


def _section_error(section: str, exc: Exception, *others: str):
    """An analysis's refusal as a key path: ``tau_max: …`` → ``limits.tau_max: …``, a
    message about another section (``reference: …``) kept, a float overflow of the
    evaluation as ``section: a value is out of the float range (…)``."""
    msg = _first_line(exc)
    head = msg.split(":", 1)[0]
    if head in others:
        raise ScenarioError(msg) from None
    if head.isidentifier() and not isinstance(exc, ArithmeticError):
        raise ScenarioError(f"{section}.{msg}") from None
    raise ScenarioError(f"{section}: {msg}") from None


def _joint_vector(where: str, value, n: int) -> list[float]:
    v = _check(where, value, "vector")
    if len(v) != n:
        raise ScenarioError(f"{where}: expected {n} values (one per joint), got {len(v)}")
    return v


def time_scaling_file(path: str | os.PathLike[str]) -> TimeScaling:
    """``roboctrl time-scaling FILE``: [robot], [reference] (joint) and [limits] tau_max."""
    spec, robot = _exercise_file(path, {"robot", "reference", "limits"})
    ref = _reference(_table(spec, "reference", True), robot.n)
    end = getattr(ref, "T", None) or (ref.times[-1] if hasattr(ref, "times") else 1.0)
    _probe(ref, float(getattr(ref, "t0", 0.0)) + float(end))  # finite over the motion
    limits = _table(spec, "limits", True)
    _known("limits", limits, {"tau_max", "samples"})
    if "tau_max" not in limits:
        raise ScenarioError("limits.tau_max: missing")
    tau_max = _joint_vector("limits.tau_max", limits["tau_max"], robot.n)
    samples = limits.get("samples", 4001)
    if isinstance(samples, bool) or not isinstance(samples, int) or \
            not 2 <= samples <= MAX_SAMPLES:
        raise ScenarioError(f"limits.samples: expected an integer from 2 to {MAX_SAMPLES}, got "
                            f"{_fmt(samples)}")
    try:
        return time_scaling(robot, ref, tau_max, samples=samples)
    except BAD_VALUE as exc:
        _section_error("limits", exc, "reference")


def contact_force_file(path: str | os.PathLike[str]) -> ContactForce:
    """``roboctrl contact-force FILE``: [robot] and [contact] q, tau_max, optional direction."""
    spec, robot = _exercise_file(path, {"robot", "contact"})
    c = _table(spec, "contact", True)
    _known("contact", c, {"q", "tau_max", "direction"})
    for req in ("q", "tau_max"):
        if req not in c:
            raise ScenarioError(f"contact.{req}: missing")
    q, tau_max = (_joint_vector(f"contact.{k}", c[k], robot.n) for k in ("q", "tau_max"))
    direction = c.get("direction")
    if direction is not None:
        direction = _check("contact.direction", direction, "vector")
        if len(direction) > MAX_TASK_DIM:
            raise ScenarioError(f"contact.direction: expected at most {MAX_TASK_DIM} "
                                f"components, got {len(direction)}")
    try:
        return max_contact_force(robot, q, tau_max, direction)
    except BAD_VALUE as exc:
        _section_error("contact", exc)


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
            raise ScenarioError(f"{_k(k)}: unknown section; expected 'robot' and 'redundancy'")
    robot, red = _table(spec, "robot", True), _table(spec, "redundancy", True)
    if "l" not in robot:
        raise ScenarioError("robot.l: missing; expected the link lengths of a planar arm")
    lengths = _check("robot.l", robot["l"], "vector")
    if len(lengths) > MAX_JOINTS:
        raise ScenarioError(f"robot.l: expected at most {MAX_JOINTS} links, got {len(lengths)}")
    _known("redundancy", red, {"level", "q", "dq", "damping", "primary", "secondary"})
    for req in ("q", "primary", "secondary"):
        if req not in red:
            raise ScenarioError(f"redundancy.{req}: missing")
    n = len(lengths)
    q = _joint_vector("redundancy.q", red["q"], n)
    dq = _joint_vector("redundancy.dq", red["dq"], n) if "dq" in red else None
    level = _check("redundancy.level", red.get("level", "velocity"), "string")
    damping = _check("redundancy.damping", red.get("damping", 0.0), "number")
    tasks = [_task(f"redundancy.{k}", red[k]) for k in ("primary", "secondary")]
    try:
        arm = PlanarArm(**{k: v for k, v in robot.items() if k != "model"})
    except BAD_VALUE as exc:
        _reraise("robot", exc)
    try:
        return solve_redundancy(arm, q, *tasks, level=level, dq=dq, damping=damping)
    except BAD_VALUE as exc:
        _reraise("redundancy", exc)


def _task(where: str, spec) -> dict:
    """A task table ``{task = "position" | ..., target = [...], link = i}``."""
    if not isinstance(spec, dict):
        raise ScenarioError(f"{where}: expected a table {{task = ..., target = [...]}}, got "
                            f"{_fmt(spec)}")
    _known(where, spec, {"task", "target", "link"})
    out = dict(spec)
    if "task" in spec:
        out["task"] = _check(f"{where}.task", spec["task"], "string")
    if "target" in spec:
        out["target"] = _check(f"{where}.target", spec["target"], "vector")
        if len(out["target"]) > MAX_TASK_DIM:
            raise ScenarioError(f"{where}.target: expected at most {MAX_TASK_DIM} components, "
                                f"got {len(out['target'])}")
    if "link" in spec:
        out["link"] = _check(f"{where}.link", spec["link"], "int")
    return out
