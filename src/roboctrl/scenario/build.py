"""Validate a scenario table and build robot, nominal model, reference and law from it.

Schema (every key optional unless marked):

.. code-block:: toml

    [robot]          # model (required): "2r" | "cartesian" | "3r" | "ur5" | "2r_urdf" | a .urdf path
    model = "2r"     # + the model's own parameters (2r: l, m, dc, I, g0, fv)
    [robot.friction] # optional: Coulomb/Stribeck/viscous friction of the plant
    coulomb = [1.0, 0.5]  # viscous, coulomb, stribeck, stribeck_velocity, smoothing
    [nominal]        # the law's model: overrides of the robot's parameters, or scale = 1.2
    m = [1.3, 0.7]   # (it keeps the robot's friction unless [nominal.friction] is given,
                     # or friction = false: the law's model without friction)
    [law]            # type (required): a law of roboctrl.control; the rest are its arguments
    type = "PDGravityCompensation"
    Kp = 100.0
    Kd = 20.0
    q_d = [0.5, 0.5]
    [reference]      # type: constant | cubic | quintic | polynomial | sinusoid | waypoints |
    type = "sinusoid"  # expression (formulas of t; space = "task" for a path p_d(t)) |
                       # segment | circle | ellipse
    [environment]    # optional: type = "surface" (a compliant plane/line: point, normal,
    type = "surface" # stiffness, damping, unilateral) for impedance, contact and hybrid laws
    [control]        # optional, the digital controller: period [s] (a multiple of dt),
    period = 0.01    # delay (samples of computation delay)
    [actuator]       # optional: torque_limit, rate_limit (per joint or one for all)
    [sensor]         # optional: resolution | counts_per_rev, noise_std, seed, velocity
                     # ("exact" | "difference" | "filtered"), cutoff [Hz]
    [joint_limits]   # optional: lower, upper (±inf: no stop), stiffness, damping
    [simulation]     # t_final (required), q0 (required), dq0, dt, method, rtol, atol, backend,
    t_final = 5.0    # disturbance (a constant torque vector), state_bound, torque_bound,
                     # record_every, memory_budget (bytes of stored samples; default 2 GiB)
    q0 = [0.0, 0.0]
    [output]         # plot, csv, json, gif: file paths inside the scenario file's folder
                     # (or the --out folder); never absolute, never climbing out with ..
"""

from __future__ import annotations

import inspect
import json
import math
import os
import pathlib
import re
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._validate import elide
from ..errors import ScenarioError

if TYPE_CHECKING:
    from ..simulation.result import SimulationResult

__all__ = ["Scenario", "ScenarioError", "load_scenario", "build_scenario", "parse_toml"]


@dataclass(frozen=True)
class Scenario:
    robot: object
    nominal: object
    law: object
    reference: object
    simulation: dict
    output: dict
    spec: dict
    base_dir: pathlib.Path

    def run(self) -> SimulationResult:
        """Simulate the scenario; returns the SimulationResult."""
        from .. import simulate

        s = dict(self.simulation)
        t_final, q0 = s.pop("t_final"), s.pop("q0")
        dq0 = s.pop("dq0", None)
        return simulate(self.robot, self.law, t_final, q0, dq0, **s)


SECTIONS = ("robot", "nominal", "law", "reference", "environment", "control", "actuator",
            "sensor", "joint_limits", "simulation", "output")
_SIM_KEYS = {
    "t_final": "number", "q0": "vector", "dq0": "vector", "dt": "number", "method": "string",
    "rtol": "number", "atol": "number", "backend": "string", "disturbance": "vector",
    "state_bound": "number", "torque_bound": "number", "memory_budget": "number",
    "record_every": "int",
}
_OUTPUT_KEYS = {"plot": "string", "csv": "string", "json": "string", "gif": "string"}


#: bounds on a file read by the command line, checked before anything is built
MAX_FILE_BYTES = 2**20       # a scenario is a few hundred bytes; 1 MiB leaves room for data
MAX_DEPTH = 16               # tables and arrays nested in one another
_FLOAT_MAX = 1.7976931348623157e308


def parse_toml(path: str | os.PathLike[str]) -> dict:
    """Read a TOML file; errors name the file or the key path.

    Bounded before anything is built: at most :data:`MAX_FILE_BYTES` bytes, tables and
    arrays nested at most :data:`MAX_DEPTH` deep, every integer within the float range.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        why = "a folder, not a TOML file" if path.is_dir() else \
            "not a regular file" if path.exists() else "no such file"
        raise ScenarioError(f"{_fmt_path(path)}: {why}")
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ScenarioError(f"{_fmt_path(path)}: {size} bytes; expected a file of at most "
                            f"{MAX_FILE_BYTES // 2**20} MiB")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(f"{_fmt_path(path)}: not a UTF-8 text file") from None
    try:
        spec = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{_fmt_path(path)}: invalid TOML ({elide(exc, 160)})") from None
    except RecursionError:  # the parser recurses once per level (≈ 330 levels)
        raise ScenarioError(f"{_key_at(text, _too_deep(text))}: nested deeper than "
                            f"{MAX_DEPTH} levels") from None
    except ValueError:  # int() refuses an integer of more than 4300 digits
        m = re.search(r"[0-9][0-9_]{4300,}", text)
        where = _key_at(text, m.start()) if m else _fmt_path(path)
        raise ScenarioError(f"{where}: an integer of more than 4300 digits; expected a number "
                            f"within the float range (|x| ≤ 1.8e308)") from None
    _check_tree(spec)
    return spec


def _fmt_path(path: pathlib.Path) -> str:
    return elide(str(path), 160)


def _check_tree(spec: dict):
    """Refuse, with the key path, nesting deeper than MAX_DEPTH and integers beyond floats."""
    stack = [("", spec, 0)]
    while stack:
        where, value, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise ScenarioError(f"{where}: nested deeper than {MAX_DEPTH} levels")
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for k, v in items:
            if isinstance(v, dict | list):
                stack.append((_join(where, k), v, depth + 1))
            elif isinstance(v, int) and not isinstance(v, bool) and abs(v) > _FLOAT_MAX:
                digits = len(str(abs(v)))  # (the parser allows at most 4300)
                raise ScenarioError(f"{_join(where, k)}: an integer of {digits} digits; "
                                    f"expected a number within the float range (|x| ≤ 1.8e308)")


def _join(where: str, key) -> str:
    """The key path of ``key`` (a table key or a list index) under ``where``."""
    if isinstance(key, int):
        return f"{where}[{key}]"
    return f"{where}.{_k(key)}" if where else _k(key)


_TOKENS = re.compile(r'#[^\n]*|"""[\s\S]*?"""|\'\'\'[\s\S]*?\'\'\'|"(?:[^"\\\n]|\\.)*"|'
                     r"'[^'\n]*'|[\[\]{}]")


def _too_deep(text: str) -> int:
    """The offset in TOML ``text`` where arrays and inline tables nest deeper than MAX_DEPTH."""
    depth = 0
    for m in _TOKENS.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > MAX_DEPTH:
                return m.start()
        elif c in "]}":
            depth -= 1
    return 0


_HEADER = re.compile(r"^[ \t]*(\[\[?)[ \t]*([A-Za-z_][\w. \t-]*?)[ \t]*\]\]?[ \t]*(?:#.*)?$", re.M)
_KEY = re.compile(r"^[ \t]*([A-Za-z0-9_-]+(?:[ \t]*\.[ \t]*[A-Za-z0-9_-]+)*)[ \t]*=", re.M)


def _key_at(text: str, offset: int) -> str:
    """The key path (``law.Kp``, ``link[1].mass``) of the value at ``offset`` in TOML
    ``text``, from the last table header and key before it (bare keys only)."""
    head = text[:offset]
    table, start, rows = "", 0, {}
    for m in _HEADER.finditer(head):
        name = re.sub(r"[ \t]", "", m.group(2))
        if m.group(1) == "[[":  # an array of tables: its index is the headers counted so far
            rows[name] = rows.get(name, -1) + 1
            name = f"{name}[{rows[name]}]"
        table, start = name, m.end()
    keys = list(_KEY.finditer(head, start))
    key = re.sub(r"[ \t]", "", keys[-1].group(1)) if keys else ""
    return elide(".".join(p for p in (table, key) if p) or "(top level)", 120)


def _k(key) -> str:
    """A key as it appears in a key path: bare when it is an identifier, else quoted (JSON
    escapes); a long key is cut, a quoted one inside its quotes, so the path still parses
    (``kkkk… (100000 characters)``; ``"\\u0007\\u0007…" (30 characters)``: up to 40
    characters of whole escapes)."""
    key = str(key)
    if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", key):
        return elide(key, 60)
    quoted = json.dumps(key)
    if len(quoted) <= 60:
        return quoted
    head, size = [], 0
    for c in key:  # whole escapes only, up to 40 characters of them
        e = json.dumps(c)[1:-1]
        if size + len(e) > 40:
            break
        head.append(e)
        size += len(e)
    return f'"{"".join(head)}…" ({len(key)} characters)'


def _fmt(x) -> str:
    """A received value for a message: its repr, cut to about 100 characters."""
    return elide(repr(x), 100)


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _check(path: str, value, kind: str):
    """Type-check a scalar/vector/matrix/string/bool value at key ``path``."""
    if kind == "number":
        if not _is_number(value):
            raise ScenarioError(f"{path}: expected a finite number, got {_fmt(value)}")
        return float(value)
    if kind == "int":
        if not isinstance(value, int) or isinstance(value, bool):
            raise ScenarioError(f"{path}: expected an integer, got {_fmt(value)}")
        return value
    if kind == "string":
        if not isinstance(value, str):
            raise ScenarioError(f"{path}: expected a string, got {_fmt(value)}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{path}: expected true or false, got {_fmt(value)}")
        return value
    if kind == "vector":
        if not isinstance(value, list) or not value or not all(_is_number(v) for v in value):
            raise ScenarioError(f"{path}: expected a non-empty list of numbers, got {_fmt(value)}")
        return [float(v) for v in value]
    if kind == "numeric":  # number, vector or matrix (gains, parameters)
        return _numeric(path, value)
    raise AssertionError(kind)


def _numeric(path, value):
    if _is_number(value):
        return float(value)
    if isinstance(value, list) and value:
        if all(_is_number(v) for v in value):
            return [float(v) for v in value]
        if all(isinstance(r, list) and r and all(_is_number(v) for v in r) for r in value):
            if len({len(r) for r in value}) != 1:
                raise ScenarioError(f"{path}: expected a matrix with rows of equal length, "
                                    f"got {_fmt(value)}")
            return [[float(v) for v in r] for r in value]
    raise ScenarioError(f"{path}: expected a number, a list of numbers or a matrix (list of "
                        f"lists), got {_fmt(value)}")


def _table(spec: dict, name: str, required: bool) -> dict:
    t = spec.get(name)
    if t is None:
        if required:
            raise ScenarioError(f"{name}: missing section [{name}]")
        return {}
    if not isinstance(t, dict):
        raise ScenarioError(f"{name}: expected a table [{name}], got {_fmt(t)}")
    return t


#: what a library raises on a value it cannot take: a refusal (ValueError), a value of the
#: wrong type, or one out of the float range on the way (OverflowError of ``1e300**2``)
BAD_VALUE = (ValueError, TypeError, ArithmeticError)


def _first_line(exc: BaseException) -> str:
    """An exception's message for a one-line error: its first line (or its type's name)."""
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__
    if isinstance(exc, ArithmeticError):
        return f"a value is out of the float range ({type(exc).__name__}: {line})"
    return line


def _reraise(path: str, exc: Exception):
    """Prefix a library error with the key path of the table it came from."""
    msg = _first_line(exc)
    head = msg.split(":", 1)[0]
    if head and " " not in head and not head.startswith(path.split(".")[0] + "."):
        msg = f"{path}.{msg}"
    else:
        msg = f"{path}: {msg}"
    raise ScenarioError(msg) from None


# -- robot ----------------------------------------------------------------------------------
_ROBOT_PARAMS = {
    "2r": {"l": "vector", "m": "vector", "dc": "vector", "I": "vector", "g0": "number",
           "fv": "vector"},
    "cartesian": {"m": "vector", "g0": "number", "gravity_axis": "int", "fv": "vector"},
}


def _robot(table: dict, base_dir: pathlib.Path):
    """The [robot] table's model, its dynamics checked finite at q = 0."""
    return _finite_model("robot", _make_robot(table, base_dir))


def _finite_model(where: str, model):
    """``model`` if its inertia, gravity and forward dynamics are finite at rest at
    q = 0: parameters out of the float range (l = 1e300) are refused now, not as an
    OverflowError or a divergence at the first step of a run."""
    q = np.zeros(model.n)
    try:
        with np.errstate(all="ignore"):
            values = (model.inertia(q), model.gravity(q), model.forward_dynamics(q, q, q))
    except BAD_VALUE as exc:
        raise ScenarioError(f"{where}: its dynamics at q = 0 fail: {_first_line(exc)}") from None
    if not all(np.all(np.isfinite(v)) for v in values):
        raise ScenarioError(f"{where}: its dynamics are not finite at q = 0 (M, g or q̈ = "
                            f"M⁻¹(−g)); expected parameters of physical size")
    return model


# -- the lab: friction, the digital controller, actuators, sensors, joint stops ---------------
_FRICTION_KEYS = ("viscous", "coulomb", "stribeck", "stribeck_velocity", "smoothing")
#: simulate's argument of each hardware section, and the section's keys
_HARDWARE = {
    "actuator": {"torque_limit": "per_joint", "rate_limit": "per_joint"},
    "sensor": {"resolution": "per_joint", "counts_per_rev": "per_joint",
               "noise_std": "per_joint", "seed": "int", "velocity": "string",
               "cutoff": "number"},
    "joint_limits": {"lower": "bound", "upper": "bound", "stiffness": "per_joint",
                     "damping": "per_joint"},
}
_CONTROL_KEYS = {"period": "number", "delay": "int"}


def _per_joint(path: str, value, n: int, *, bound: bool = False):
    """A number or a list of ``n`` numbers at ``path`` (``bound``: ±inf allowed)."""
    ok = (lambda x: isinstance(x, int | float) and not isinstance(x, bool)
          and not math.isnan(x)) if bound else _is_number
    what = "numbers (±inf for no stop)" if bound else "numbers"
    if ok(value):
        return float(value)
    if not isinstance(value, list) or not value or not all(ok(v) for v in value):
        raise ScenarioError(f"{path}: expected a number or a list of {n} {what}, got "
                            f"{_fmt(value)}")
    if len(value) != n:
        raise ScenarioError(f"{path}: expected {n} values (one per joint), got {len(value)}")
    return [float(v) for v in value]


def _keys(section: str, table: dict, keys: dict, n: int) -> dict:
    """The values of ``table`` (section ``section``), every key known and of its kind."""
    out = {}
    for k, v in table.items():
        if k not in keys:
            raise ScenarioError(f"{section}.{_k(k)}: unknown key; expected some of "
                                f"{sorted(keys)}")
        kind, path = keys[k], f"{section}.{k}"
        out[k] = (_per_joint(path, v, n, bound=kind == "bound") if kind in ("per_joint", "bound")
                  else _check(path, v, kind))
    return out


def _friction(section: str, table, n: int):
    """A :class:`~roboctrl.models.friction.Friction` from the table at ``section``."""
    from ..models.friction import Friction

    if not isinstance(table, dict):
        raise ScenarioError(f"{section}: expected a table [{section}] of "
                            f"{', '.join(_FRICTION_KEYS)}, got {_fmt(table)}")
    kw = _keys(section, table, dict.fromkeys(_FRICTION_KEYS, "per_joint"), n)
    try:
        return Friction(**kw)
    except BAD_VALUE as exc:  # (its messages name friction.<key>)
        msg = _first_line(exc)
        raise ScenarioError(f"{section}{msg[len('friction'):]}" if msg.startswith("friction.")
                            else f"{section}: {msg}") from None


def _hardware(spec: dict, n: int) -> dict:
    """simulate's hardware arguments from [control], [actuator], [sensor], [joint_limits]."""
    from ..simulation.hardware import Actuator, JointLimits, Sensor

    out = {}
    control = _keys("control", _table(spec, "control", False), _CONTROL_KEYS, n)
    if "period" in control:
        if control["period"] <= 0:
            raise ScenarioError(f"control.period: expected a positive number [s], got "
                                f"{control['period']}")
        out["control_period"] = control["period"]
    if "delay" in control:
        if control["delay"] < 0:
            raise ScenarioError(f"control.delay: expected a non-negative integer (samples), "
                                f"got {control['delay']}")
        out["control_delay"] = control["delay"]
    for section, cls in (("actuator", Actuator), ("sensor", Sensor),
                         ("joint_limits", JointLimits)):
        table = _table(spec, section, False)
        if not table:
            continue
        kw = _keys(section, table, _HARDWARE[section], n)
        try:
            out[section] = cls(**kw)
        except BAD_VALUE as exc:  # (the parts' messages name "<section>.<key>" already)
            if _first_line(exc).startswith((section + ".", section + ":")):
                raise ScenarioError(_first_line(exc)) from None
            _reraise(section, exc)
    return out


def _make_robot(table: dict, base_dir: pathlib.Path):
    from ..models import CartesianRobot, Planar2R

    if "friction" in table:  # [robot.friction]: the plant's friction, on any model
        from ..models.friction import with_friction

        table = dict(table)
        friction = table.pop("friction")
        if not isinstance(friction, dict):
            raise ScenarioError(f"robot.friction: expected a table [robot.friction] of "
                                f"{', '.join(_FRICTION_KEYS)}, got {_fmt(friction)}")
        robot = _make_robot(table, base_dir)
        return with_friction(robot, _friction("robot.friction", friction, robot.n))

    if "model" not in table:
        raise ScenarioError("robot.model: missing; expected \"2r\", \"cartesian\", \"3r\", "
                            "\"ur5\" or a path to a .urdf file")
    kind = _check("robot.model", table["model"], "string")
    params = {k: v for k, v in table.items() if k != "model"}
    if kind in _ROBOT_PARAMS:
        allowed = _ROBOT_PARAMS[kind]
        for k in params:
            if k not in allowed:
                raise ScenarioError(f"robot.{_k(k)}: unknown key for model {_fmt(kind)}; expected one "
                                    f"of {sorted(allowed)}")
        kw = {k: _check(f"robot.{k}", v, allowed[k]) for k, v in params.items()}
        cls = Planar2R if kind == "2r" else CartesianRobot
        try:
            return cls(**kw)
        except BAD_VALUE as exc:
            _reraise("robot", exc)
    if params:
        raise ScenarioError(f"robot.{_k(next(iter(params)))}: model {_fmt(kind)} takes no parameters "
                            f"in the scenario file")
    try:
        from ..models.urdf import URDFRobot
    except ImportError as exc:
        raise ScenarioError(f"robot.model: {_fmt(kind)} needs the URDF backend ({exc})") from None
    try:
        if kind in ("3r", "ur5", "2r_urdf"):  # 2r_urdf: the shipped URDF of the 2R (Pinocchio)
            return URDFRobot.builtin("2r" if kind == "2r_urdf" else kind)
        path = (base_dir / kind) if not pathlib.Path(kind).is_absolute() else pathlib.Path(kind)
        if path.suffix != ".urdf":
            raise ScenarioError(f"robot.model: expected \"2r\", \"cartesian\", \"3r\", \"ur5\", "
                                f"\"2r_urdf\" or a path to a .urdf file, got {_fmt(kind)}")
        return URDFRobot.from_file(path)
    except ScenarioError:
        raise
    except (ValueError, OSError) as exc:  # the message names the file, not a key under model
        raise ScenarioError(f"robot.model: {_first_line(exc)}") from None


def _nominal(robot, table: dict):
    """The law's model: the robot, with the overrides of [nominal]; its friction is the
    robot's unless ``[nominal.friction]`` gives its own (``friction = false``: none)."""
    if "friction" in table:
        from ..models.friction import FrictionModel, with_friction

        table = dict(table)
        friction = table.pop("friction")
        model = _nominal(robot, table)
        if isinstance(model, FrictionModel):
            model = model.base
        if friction is False:
            return model
        if isinstance(friction, bool):
            raise ScenarioError("nominal.friction: expected a table [nominal.friction] or "
                                "false (the law's model without friction), got true")
        return with_friction(model, _friction("nominal.friction", friction, robot.n))
    if not table:
        return robot
    table = dict(table)
    try:
        if "scale" in table:
            s = _check("nominal.scale", table.pop("scale"), "number")
            if s <= 0:
                raise ScenarioError(f"nominal.scale: expected a positive number, got {s}")
            if table:
                raise ScenarioError(f"nominal.{_k(next(iter(table)))}: give either scale or "
                                    f"parameter overrides, not both")
            if hasattr(robot, "m") and hasattr(robot, "I"):
                return robot.with_parameters(m=tuple(np.multiply(robot.m, s)),
                                             I=tuple(np.multiply(robot.I, s)))
            if hasattr(robot, "m"):
                return robot.with_parameters(m=tuple(np.multiply(robot.m, s)))
            return robot.with_parameters(scale=s)
        kw = {k: _numeric(f"nominal.{_k(k)}", v) for k, v in table.items()}
        try:
            return robot.with_parameters(**kw)
        except BAD_VALUE as exc:
            for k, v in kw.items():  # the key at fault, when one alone is refused
                try:
                    robot.with_parameters(**{k: v})
                except BAD_VALUE as one:
                    msg = _first_line(one)
                    head, _, rest = msg.partition(":")
                    if rest and head.strip() in (k, "with_parameters"):
                        msg = rest.strip()
                    raise ScenarioError(f"nominal.{_k(k)}: {msg}") from None
            raise exc
    except ScenarioError:
        raise
    except BAD_VALUE as exc:
        _reraise("nominal", exc)


# -- reference --------------------------------------------------------------------------------
def _reference_types():
    from .. import trajectory as tr

    types = {
        "constant": (tr.Constant, {"q_d": "vector"}),
        "cubic": (tr.Cubic, {"q0": "vector", "qf": "vector", "T": "number", "t0": "number"}),
        "quintic": (tr.Quintic, {"q0": "vector", "qf": "vector", "T": "number", "t0": "number"}),
        "polynomial": (tr.Polynomial, {"q0": "vector", "qf": "vector", "T": "number",
                                       "t0": "number", "degree": "int"}),
        "sinusoid": (tr.Sinusoid, {"offset": "vector", "amplitude": "numeric",
                                   "omega": "numeric", "phase": "numeric"}),
        "waypoints": (tr.Waypoints, {"times": "vector", "points": "numeric"}),
        "expression": (tr.ExpressionReference, {"expressions": "strings", "space": "string"}),
    }
    for name in ("Segment", "Circle", "Ellipse"):
        cls = getattr(tr, name, None)
        if cls is not None:
            sig = inspect.signature(cls)
            # an integer default (Segment's degree) asks for an integer, not a float
            types[name.lower()] = (cls, {
                p: "int" if type(par.default) is int else "numeric"
                for p, par in sig.parameters.items() if p not in ("self",)})
    return types


_JOINT_REFERENCES = ("constant", "cubic", "quintic", "polynomial", "sinusoid", "waypoints")
MAX_TASK_DIM = 6  # formulas of a task-space path: at most a position and an orientation


def _reference_lengths(kind: str, table: dict, n: int | None):
    """Every per-coordinate list of a reference has ``n`` entries (a joint-space target:
    one per joint), or at most MAX_TASK_DIM (a task-space one, ``n = None``): checked on
    the file's lists, before the reference is built."""
    if kind == "expression":
        v = table.get("expressions")
        counts = {"expressions": len(v) if isinstance(v, list) else 1}
        what = "formulas"
        if table.get("space", "joint") == "task":
            n = None
    elif kind in _JOINT_REFERENCES:
        counts = {}
        for k, v in table.items():
            if k not in ("type", "times") and isinstance(v, list):
                rows = v if k == "points" and v and all(isinstance(r, list) for r in v) else [v]
                counts[k] = max(len(r) for r in rows) if n is None else next(
                    (len(r) for r in rows if len(r) != n), n)
        what = "values"
    else:
        return
    for k, count in counts.items():
        if n is not None and count != n:
            raise ScenarioError(f"reference.{_k(k)}: expected {n} {what} (one per joint), got "
                                f"{count}")
        if n is None and count > MAX_TASK_DIM:
            raise ScenarioError(f"reference.{_k(k)}: expected at most {MAX_TASK_DIM} {what} "
                                f"(task coordinates), got {count}")


def _reference(table: dict, n: int | None = None):
    """The [reference] table's object; its lists are checked to have ``n`` entries (the
    robot's joints, for a joint-space target) or at most MAX_TASK_DIM (``n = None``)
    before anything is built."""
    if not table:
        return None
    types = _reference_types()
    kind = _check("reference.type", table.get("type", ""), "string")
    if kind not in types:
        raise ScenarioError(f"reference.type: expected one of {sorted(types)}, got {_fmt(kind)}")
    cls, keys = types[kind]
    _reference_lengths(kind, table, n)
    kw = {}
    for k, v in table.items():
        if k == "type":
            continue
        if k not in keys:
            raise ScenarioError(f"reference.{_k(k)}: unknown key for a {kind} reference; expected "
                                f"one of {sorted(keys)}")
        if keys[k] == "strings":
            if isinstance(v, str):
                v = [v]
            if not isinstance(v, list) or not v or not all(isinstance(s, str) for s in v):
                raise ScenarioError(f"reference.{_k(k)}: expected a list of formulas (strings), "
                                    f"got {_fmt(v)}")
            from ..trajectory import parse_expression

            for i, text in enumerate(v):
                try:
                    parse_expression(text)
                except BAD_VALUE as exc:  # OverflowError: pi**1000
                    raise ScenarioError(f"reference.{k}[{i}]: {_first_line(exc)}") from None
            kw[k] = v
        elif keys[k] == "string":
            kw[k] = _check(f"reference.{k}", v, "string")
        elif isinstance(v, str):
            raise ScenarioError(f"reference.{_k(k)}: expected numbers, got {_fmt(v)}")
        elif isinstance(v, bool) or not (isinstance(v, list | int | float)):
            raise ScenarioError(f"reference.{_k(k)}: expected numbers, got {_fmt(v)}")
        else:
            kw[k] = _check(f"reference.{k}", v, keys[k]) if keys[k] != "numeric" else _numeric(
                f"reference.{k}", v)
    try:
        return cls(**kw)
    except TypeError as exc:
        raise ScenarioError(f"reference: {_first_line(exc)}") from None
    except BAD_VALUE as exc:
        _reraise("reference", exc)


# -- law ------------------------------------------------------------------------------------
def law_registry() -> dict:
    """Law classes usable in a scenario, by class name."""
    from .. import control

    out = {}
    for name in control.__all__:
        try:
            obj = getattr(control, name)
        except (ImportError, AttributeError):
            continue  # a family that is not available in this installation
        if inspect.isclass(obj) and issubclass(obj, control.Controller) and obj not in (
            control.Controller, control.JointLaw
        ):
            out[name] = obj
    return out


_ENV_KEYS = {"type": "string", "point": "vector", "normal": "vector", "stiffness": "number",
             "damping": "number", "unilateral": "bool"}


def _environment(table: dict):
    """A contact environment: ``type = "surface"`` (a compliant plane or line)."""
    if not table:
        return None
    from ..simulation.environment import CompliantSurface

    for k in table:
        if k not in _ENV_KEYS:
            raise ScenarioError(f"environment.{_k(k)}: unknown key; expected some of "
                                f"{sorted(_ENV_KEYS)}")
    if table.get("type", "surface") != "surface":
        raise ScenarioError(f"environment.type: expected \"surface\", got {_fmt(table['type'])}")
    kw = {k: _check(f"environment.{k}", v, _ENV_KEYS[k]) for k, v in table.items() if k != "type"}
    for req in ("point", "normal", "stiffness"):
        if req not in kw:
            raise ScenarioError(f"environment.{req}: missing")
    try:
        return CompliantSurface(**kw)
    except BAD_VALUE as exc:
        _reraise("environment", exc)


#: a law's arguments given per joint (the model-free laws take their size from them)
_JOINT_ARGUMENTS = ("q_d", "u_prev")


def _law_value(path: str, v, param: inspect.Parameter, robot):
    """A law argument from the file: text or true/false only where the law's signature
    takes them (``Md = "robot"``, ``rotating_terms``); else numbers, and a per-joint
    argument of the robot's length (checked before any gain is built)."""
    hint = str(param.annotation)
    if isinstance(v, bool) or isinstance(v, str):
        kind = "str" if isinstance(v, str) else "bool"
        if re.search(rf"\b{kind}\b", hint):
            return v
        what = "a string" if kind == "str" else "true/false"
        raise ScenarioError(f"{path}: expected a number, a list of numbers or a matrix, got "
                            f"{what} {_fmt(v)}")
    value = _numeric(path, v)
    if robot is not None and param.name in _JOINT_ARGUMENTS and not (
            robot.n == 1 and not isinstance(value, list)):
        if not isinstance(value, list) or isinstance(value[0], list):
            shape = "a number" if not isinstance(value, list) else \
                f"a matrix of {len(value)} rows"
            raise ScenarioError(f"{path}: expected {robot.n} values (one per joint), got {shape}")
        if len(value) != robot.n:
            raise ScenarioError(f"{path}: expected {robot.n} values (one per joint), got "
                                f"{len(value)}")
    return value


def _law_class(table: dict) -> type:
    """The class named by ``law.type``."""
    if "type" not in table:
        raise ScenarioError("law.type: missing; expected the name of a law, e.g. "
                            "\"PDGravityCompensation\"")
    registry = law_registry()
    kind = _check("law.type", table["type"], "string")
    if kind not in registry:
        raise ScenarioError(f"law.type: unknown law {_fmt(kind)}; expected one of "
                            f"{sorted(registry)}")
    return registry[kind]


def _target(cls: type) -> str | None:
    """The argument of a law that the [reference] section provides."""
    params = inspect.signature(cls).parameters
    return next((p for p in ("reference", "q_d", "p_d", "s_d") if p in params), None)


def _law(table: dict, nominal, reference, environment=None, robot=None):
    cls = _law_class(table)
    kind = cls.__name__
    params = inspect.signature(cls).parameters
    kw = {}
    for k, v in table.items():
        if k == "type":
            continue
        if k not in params or k in ("model", "reference", "environment"):
            accepted = sorted(p for p in params if p not in ("model", "reference", "environment",
                                                             "self"))
            where = {"model": " (the law's model is [robot] with [nominal])",
                     "reference": " (give a [reference] section)",
                     "environment": " (give an [environment] section)"}.get(k, "")
            raise ScenarioError(f"law.{_k(k)}: unknown key for {kind}{where}; expected some of "
                                f"{accepted}")
        kw[k] = _law_value(f"law.{_k(k)}", v, params[k], robot)
    if "model" in params:
        kw["model"] = nominal
    if "environment" in params:
        if environment is None and params["environment"].default is inspect.Parameter.empty:
            raise ScenarioError(f"environment: {kind} needs a contact environment; add an "
                                f"[environment] section")
        if environment is not None:
            kw["environment"] = environment
    target = _target(cls)
    joint_target = target in ("reference", "q_d")
    if target == "reference" and reference is None:
        raise ScenarioError(f"reference: {kind} tracks a reference; add a [reference] section")
    if reference is not None and (target is None or target in kw):
        why = (f"{kind} tracks no reference" if target is None else
               f"law.{target} is given as well")
        raise ScenarioError(f"reference: {why}; remove the [reference] section"
                            + (f" or law.{target}" if target is not None else ""))
    if reference is not None and target is not None and target not in kw:
        if joint_target and getattr(reference, "space", "joint") == "joint" and \
                robot is not None and reference.n != robot.n:
            raise ScenarioError(f"reference: expected {robot.n} coordinates (one per joint), "
                                f"got {reference.n}")
        kw[target] = reference
    missing = [p.name for p in params.values() if p.default is inspect.Parameter.empty
               and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in kw]
    if missing:
        raise ScenarioError(f"law.{missing[0]}: missing; {kind} needs {missing}")
    try:
        law = cls(**kw)
    except ScenarioError:
        raise
    except BAD_VALUE as exc:
        _reraise("law", exc)
    batch = tuple(getattr(law, "batch_shape", ()))
    if batch:  # (a list where the law takes a number: gamma = [2, 2, …] is a batch of laws)
        key = next((k for k, v in kw.items() if isinstance(v, list) and k not in (
            "q_d", "u_prev") and np.ndim(v) == 1 and len(v) == batch[-1]), None)
        raise ScenarioError(f"law{'.' + key if key else ''}: a scenario runs one closed loop, "
                            f"got a batch of {math.prod(batch)} laws; give a number (many "
                            f"gains: roboctrl sweep)")
    return law


def _memory(sim: dict, n: int, law) -> None:
    """The run's stored samples against simulate's memory budget (the same check, before
    anything is built; ``simulation.memory_budget`` overrides it as it does the API's)."""
    from ..simulation.core import check_memory_budget, simulate

    dt = sim.get("dt", inspect.signature(simulate).parameters["dt"].default)
    members = math.prod(getattr(law, "batch_shape", ()) or (1,))
    try:
        check_memory_budget(sim["t_final"], dt, values=3 * n + int(getattr(law, "state_size", 0)),
                            members=members, record_every=sim.get("record_every", 1),
                            budget=sim.get("memory_budget"))
    except ValueError as exc:  # (the message names the keys of [simulation])
        raise ScenarioError(f"simulation: {_first_line(exc)}") from None


def _simulation(table: dict, n: int) -> dict:
    for req in ("t_final", "q0"):
        if req not in table:
            raise ScenarioError(f"simulation.{req}: missing")
    out = {}
    for k, v in table.items():
        if k not in _SIM_KEYS:
            raise ScenarioError(f"simulation.{_k(k)}: unknown key; expected one of {sorted(_SIM_KEYS)}")
        out[k] = _check(f"simulation.{k}", v, _SIM_KEYS[k])
        if _SIM_KEYS[k] == "vector" and len(out[k]) != n:
            raise ScenarioError(f"simulation.{_k(k)}: expected {n} values (one per joint), got "
                                f"{len(out[k])}")
    for k in ("t_final", "dt", "rtol", "atol", "state_bound", "torque_bound", "memory_budget",
              "record_every"):
        if k in out and out[k] <= 0:
            raise ScenarioError(f"simulation.{_k(k)}: expected a positive number, got {out[k]}")
    if "dt" in out and out["dt"] > out["t_final"]:
        raise ScenarioError(f"simulation.dt: expected at most t_final = {out['t_final']:g}, "
                            f"got {out['dt']:g}")
    if out.get("method", "rk4") not in ("rk4", "adaptive"):
        raise ScenarioError(f"simulation.method: expected \"rk4\" or \"adaptive\", got "
                            f"{_fmt(out['method'])}")
    if out.get("backend", "auto") not in ("auto", "numpy", "compiled"):
        raise ScenarioError(f"simulation.backend: expected \"auto\", \"numpy\" or \"compiled\", "
                            f"got {_fmt(out['backend'])}")
    if out.get("method", "rk4") == "rk4":
        for k in ("rtol", "atol"):  # they would be silently ignored
            if k in out:
                raise ScenarioError(f"simulation.{k}: a tolerance of method = \"adaptive\"; "
                                    f"the fixed-step \"rk4\" has none (set dt)")
    elif out.get("backend") == "compiled":
        raise ScenarioError("simulation.backend: \"compiled\" runs fixed-step RK4; method = "
                            "\"adaptive\" needs \"numpy\" or \"auto\"")
    return out


def _probe(reference, t_final: float):
    """The reference's values and derivatives over the run must be finite: checked on a
    grid of [0, t_final] now (formulas: 1001 points, so that 1/t fails before anything
    runs; every reference: 101 points, so that a quintic with T = 1e300 fails too)."""
    formulas = hasattr(reference, "expressions")
    t = np.linspace(0.0, t_final, 1001 if formulas else 101)
    where = "reference.expressions" if formulas else "reference"
    try:
        with np.errstate(all="ignore"):
            values = reference.derivatives(t, 3 if formulas else 2)
    except ValueError as exc:  # (the formulas' own message names the formula)
        raise ScenarioError(f"reference.{_first_line(exc)}" if formulas else
                            f"reference: {_first_line(exc)}") from None
    except BAD_VALUE as exc:  # a float overflow inside the evaluation
        raise ScenarioError(f"{where}: not finite on [0, {t_final:g}] s ({_first_line(exc)})"
                            ) from None
    for k, v in enumerate(values):
        bad = ~np.isfinite(np.asarray(v, dtype=float))
        if bad.any():
            at = float(np.broadcast_to(t[:, None] if np.ndim(v) > 1 else t, bad.shape)[bad][0])
            raise ScenarioError(f"{where}: its derivative of order {k} is not finite at "
                                f"t = {at:g} s; expected finite values over the run")


def _inside(where: str, name: str, root: str | os.PathLike[str]) -> pathlib.Path:
    """``root / name``, refused unless ``name`` is a relative path that stays inside
    ``root`` (no absolute path, no ``..``, no symbolic link leading out).

    >>> _inside("output.json", "../x.json", "runs")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    roboctrl.errors.ScenarioError: output.json: expected a relative path inside 'runs' ...
    """
    root = pathlib.Path(root)
    rel = pathlib.PurePath(name)
    if not name or "\0" in name or rel.is_absolute() or rel.anchor or ".." in rel.parts:
        raise ScenarioError(f"{where}: expected a relative path inside {_fmt(str(root))} (no "
                            f"absolute path, no '..'), got {_fmt(name)}")
    path = root / rel
    if not path.resolve().is_relative_to(root.resolve()):
        raise ScenarioError(f"{where}: {_fmt(name)} leads outside {_fmt(str(root))} through a "
                            f"symbolic link")
    return path


def refuse_overwrite(files: Iterable[tuple[str, str | os.PathLike[str]]], force: bool,
                     hint: str = "") -> None:
    """Refuse, before any work, to overwrite an existing file unless ``force``; ``files``
    are pairs (key path or option, path), e.g. ``("output.json", "out/run.json")``. A path
    that is a folder, or below a file, is refused even with ``force`` (it cannot be written)."""
    files = list(files)
    for where, path in files:
        path = pathlib.Path(path)
        if path.is_dir() and not path.is_symlink():
            raise ScenarioError(f"{where}: {_fmt(str(path))} is a folder; expected a file path")
        blocked = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
        if blocked is not None:
            raise ScenarioError(f"{where}: {_fmt(str(blocked))} is a file, not a folder to "
                                f"write {_fmt(path.name)} into")
    if force:
        return
    for where, path in files:
        path = pathlib.Path(path)
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            raise ScenarioError(f"{where}: {_fmt(str(path))} exists; pass --force to overwrite "
                                f"it{hint}")


def build_scenario(spec: dict, base_dir: str | os.PathLike[str] = ".", *,
                   output_dir: str | os.PathLike[str] | None = None) -> Scenario:
    """Validate ``spec`` (a parsed TOML table) and build the scenario's objects.

    Relative paths of the file (a URDF model) are read from ``base_dir``; the ``[output]``
    paths are written inside ``output_dir`` (default: ``base_dir``) and may not leave it.
    """
    base_dir = pathlib.Path(base_dir)
    if not isinstance(spec, dict):
        raise ScenarioError(f"scenario: expected a table, got {_fmt(spec)}")
    for k in spec:
        if k not in SECTIONS:
            raise ScenarioError(f"{_k(k)}: unknown section; expected some of {list(SECTIONS)}")
    robot = _robot(_table(spec, "robot", True), base_dir)
    nominal = _nominal(robot, _table(spec, "nominal", False))
    if nominal is not robot:
        _finite_model("nominal", nominal)
    law_table = _table(spec, "law", True)
    # a joint-space target has one coordinate per joint; a task-space one a few
    joint = _target(_law_class(law_table)) in ("reference", "q_d")
    reference = _reference(_table(spec, "reference", False), robot.n if joint else None)
    environment = _environment(_table(spec, "environment", False))
    law = _law(law_table, nominal, reference, environment, robot)
    sim = _simulation(_table(spec, "simulation", True), robot.n)
    hw = _hardware(spec, robot.n)
    if hw:  # checked against the run (T_c a multiple of dt, …) before anything runs
        from ..simulation import hardware as _hw
        from ..simulation.core import simulate

        hardware = getattr(_hw, "resolve", None) or _hw.hardware  # (simulate's own check)

        dt = sim.get("dt", inspect.signature(simulate).parameters["dt"].default)
        try:
            hardware(robot.n, dt, **hw)
        except BAD_VALUE as exc:
            msg = _first_line(exc)
            for arg, key in (("control_period", "control.period"),
                             ("control_delay", "control.delay")):
                if msg.startswith(arg + ":"):
                    msg = key + msg[len(arg):]
            raise ScenarioError(msg if msg.split(":")[0].split(".")[0] in SECTIONS
                                else f"simulation: {msg}") from None
        if sim.get("method", "rk4") != "rk4" and set(hw) - {"joint_limits"}:
            raise ScenarioError("simulation.method: the sampled controller ([control], "
                                "[actuator], [sensor]) integrates with \"rk4\"")
        sim.update(hw)
    _memory(sim, robot.n, law)
    if reference is not None:
        _probe(reference, sim["t_final"])
    output = {}
    root = base_dir if output_dir is None else pathlib.Path(output_dir)
    for k, v in _table(spec, "output", False).items():
        if k not in _OUTPUT_KEYS:
            raise ScenarioError(f"output.{_k(k)}: unknown key; expected some of {sorted(_OUTPUT_KEYS)}")
        output[k] = _inside(f"output.{k}", _check(f"output.{k}", v, "string"), root)
    if environment is not None:
        sim["environment"] = environment
    return Scenario(robot, nominal, law, reference, sim, output, spec, base_dir)


def load_scenario(path: str | os.PathLike[str], *,
                  output_dir: str | os.PathLike[str] | None = None) -> Scenario:
    """Parse and build a scenario file; every problem is a one-line :class:`ScenarioError`.

    ``[output]`` paths are relative to ``output_dir`` (default: the file's folder).
    """
    path = pathlib.Path(path)
    return build_scenario(parse_toml(path), base_dir=path.parent, output_dir=output_dir)
