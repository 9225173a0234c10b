"""Validate a scenario table and build robot, nominal model, reference and law from it.

Schema (every key optional unless marked):

.. code-block:: toml

    [robot]          # model (required): "2r" | "cartesian" | "3r" | "ur5" | "2r_urdf" | a .urdf path
    model = "2r"     # + the model's own parameters (2r: l, m, dc, I, g0, fv)
    [nominal]        # the law's model: overrides of the robot's parameters, or scale = 1.2
    m = [1.3, 0.7]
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
    [simulation]     # t_final (required), q0 (required), dq0, dt, method, rtol, atol, backend,
    t_final = 5.0    # disturbance (a constant torque vector), state_bound, torque_bound
    q0 = [0.0, 0.0]
    [output]         # plot, csv, json, gif: file paths (relative to the scenario file)
"""

from __future__ import annotations

import inspect
import json
import math
import os
import pathlib
import re
import tomllib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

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


SECTIONS = ("robot", "nominal", "law", "reference", "environment", "simulation", "output")
_SIM_KEYS = {
    "t_final": "number", "q0": "vector", "dq0": "vector", "dt": "number", "method": "string",
    "rtol": "number", "atol": "number", "backend": "string", "disturbance": "vector",
    "state_bound": "number", "torque_bound": "number",
}
_OUTPUT_KEYS = {"plot": "string", "csv": "string", "json": "string", "gif": "string"}


def parse_toml(path: str | os.PathLike[str]) -> dict:
    """Read a TOML file; errors name the file."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ScenarioError(f"{path}: no such file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: invalid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file") from None


def _k(key) -> str:
    """A key as it appears in a key path: bare when it is an identifier, else quoted."""
    key = str(key)
    return key if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_-]*", key) else json.dumps(key)


def _fmt(x) -> str:
    s = repr(x)
    return s if len(s) < 120 else s[:117] + "..."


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


def _reraise(path: str, exc: Exception):
    """Prefix a library error with the key path of the table it came from."""
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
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
    from ..models import CartesianRobot, Planar2R

    if "model" not in table:
        raise ScenarioError("robot.model: missing; expected \"2r\", \"cartesian\", \"3r\", "
                            "\"ur5\" or a path to a .urdf file")
    kind = _check("robot.model", table["model"], "string")
    params = {k: v for k, v in table.items() if k != "model"}
    if kind in _ROBOT_PARAMS:
        allowed = _ROBOT_PARAMS[kind]
        for k in params:
            if k not in allowed:
                raise ScenarioError(f"robot.{_k(k)}: unknown key for model {kind!r}; expected one "
                                    f"of {sorted(allowed)}")
        kw = {k: _check(f"robot.{k}", v, allowed[k]) for k, v in params.items()}
        cls = Planar2R if kind == "2r" else CartesianRobot
        try:
            return cls(**kw)
        except (ValueError, TypeError) as exc:
            _reraise("robot", exc)
    if params:
        raise ScenarioError(f"robot.{_k(next(iter(params)))}: model {kind!r} takes no parameters "
                            f"in the scenario file")
    try:
        from ..models.urdf import URDFRobot
    except ImportError as exc:
        raise ScenarioError(f"robot.model: {kind!r} needs the URDF backend ({exc})") from None
    try:
        if kind in ("3r", "ur5", "2r_urdf"):  # 2r_urdf: the shipped URDF of the 2R (Pinocchio)
            return URDFRobot.builtin("2r" if kind == "2r_urdf" else kind)
        path = (base_dir / kind) if not pathlib.Path(kind).is_absolute() else pathlib.Path(kind)
        if path.suffix != ".urdf":
            raise ScenarioError(f"robot.model: expected \"2r\", \"cartesian\", \"3r\", \"ur5\", "
                                f"\"2r_urdf\" or a path to a .urdf file, got {kind!r}")
        return URDFRobot.from_file(path)
    except ScenarioError:
        raise
    except (ValueError, OSError) as exc:  # the message names the file, not a key under model
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ScenarioError(f"robot.model: {msg}") from None


def _nominal(robot, table: dict):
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
        except (ValueError, TypeError) as exc:
            for k, v in kw.items():  # the key at fault, when one alone is refused
                try:
                    robot.with_parameters(**{k: v})
                except (ValueError, TypeError) as one:
                    msg = str(one).splitlines()[0] if str(one) else type(one).__name__
                    head, _, rest = msg.partition(":")
                    if rest and head.strip() in (k, "with_parameters"):
                        msg = rest.strip()
                    raise ScenarioError(f"nominal.{_k(k)}: {msg}") from None
            raise exc
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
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


def _reference(table: dict):
    if not table:
        return None
    types = _reference_types()
    kind = _check("reference.type", table.get("type", ""), "string")
    if kind not in types:
        raise ScenarioError(f"reference.type: expected one of {sorted(types)}, got {kind!r}")
    cls, keys = types[kind]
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
                except ValueError as exc:
                    raise ScenarioError(f"reference.{k}[{i}]: {exc}") from None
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
        raise ScenarioError(f"reference: {exc}") from None
    except ValueError as exc:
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
        raise ScenarioError(f"environment.type: expected \"surface\", got {table['type']!r}")
    kw = {k: _check(f"environment.{k}", v, _ENV_KEYS[k]) for k, v in table.items() if k != "type"}
    for req in ("point", "normal", "stiffness"):
        if req not in kw:
            raise ScenarioError(f"environment.{req}: missing")
    try:
        return CompliantSurface(**kw)
    except (ValueError, TypeError) as exc:
        _reraise("environment", exc)


def _law(table: dict, nominal, reference, environment=None, robot=None):
    if "type" not in table:
        raise ScenarioError("law.type: missing; expected the name of a law, e.g. "
                            "\"PDGravityCompensation\"")
    registry = law_registry()
    kind = _check("law.type", table["type"], "string")
    if kind not in registry:
        raise ScenarioError(f"law.type: unknown law {kind!r}; expected one of {sorted(registry)}")
    cls = registry[kind]
    sig = inspect.signature(cls)
    params = sig.parameters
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
        if isinstance(v, bool):
            kw[k] = v
        elif isinstance(v, str):
            kw[k] = v
        else:
            kw[k] = _numeric(f"law.{k}", v)
    if "model" in params:
        kw["model"] = nominal
    if "environment" in params:
        if environment is None and params["environment"].default is inspect.Parameter.empty:
            raise ScenarioError(f"environment: {kind} needs a contact environment; add an "
                                f"[environment] section")
        if environment is not None:
            kw["environment"] = environment
    target = next((p for p in ("reference", "q_d", "p_d", "s_d") if p in params), None)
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
        return cls(**kw)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as exc:
        _reraise("law", exc)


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
    for k in ("t_final", "dt", "rtol", "atol", "state_bound", "torque_bound"):
        if k in out and out[k] <= 0:
            raise ScenarioError(f"simulation.{_k(k)}: expected a positive number, got {out[k]}")
    if "dt" in out and out["dt"] > out["t_final"]:
        raise ScenarioError(f"simulation.dt: expected at most t_final = {out['t_final']:g}, "
                            f"got {out['dt']:g}")
    if out.get("t_final", 0) > 3600:
        raise ScenarioError(f"simulation.t_final: expected at most 3600 s, got {out['t_final']}")
    if "dt" in out and out["t_final"] / out["dt"] > 5e6:
        raise ScenarioError("simulation.dt: more than 5e6 steps; increase dt or shorten t_final")
    if out.get("method", "rk4") not in ("rk4", "adaptive"):
        raise ScenarioError(f"simulation.method: expected \"rk4\" or \"adaptive\", got "
                            f"{out['method']!r}")
    if out.get("backend", "auto") not in ("auto", "numpy", "compiled"):
        raise ScenarioError(f"simulation.backend: expected \"auto\", \"numpy\" or \"compiled\", "
                            f"got {out['backend']!r}")
    if out.get("method", "rk4") == "rk4":
        for k in ("rtol", "atol"):  # they would be silently ignored
            if k in out:
                raise ScenarioError(f"simulation.{k}: a tolerance of method = \"adaptive\"; "
                                    f"the fixed-step \"rk4\" has none (set dt)")
    elif out.get("backend") == "compiled":
        raise ScenarioError("simulation.backend: \"compiled\" runs fixed-step RK4; method = "
                            "\"adaptive\" needs \"numpy\" or \"auto\"")
    return out


def build_scenario(spec: dict, base_dir: str | os.PathLike[str] = ".") -> Scenario:
    """Validate ``spec`` (a parsed TOML table) and build the scenario's objects."""
    base_dir = pathlib.Path(base_dir)
    if not isinstance(spec, dict):
        raise ScenarioError(f"scenario: expected a table, got {_fmt(spec)}")
    for k in spec:
        if k not in SECTIONS:
            raise ScenarioError(f"{_k(k)}: unknown section; expected some of {list(SECTIONS)}")
    robot = _robot(_table(spec, "robot", True), base_dir)
    nominal = _nominal(robot, _table(spec, "nominal", False))
    reference = _reference(_table(spec, "reference", False))
    environment = _environment(_table(spec, "environment", False))
    law = _law(_table(spec, "law", True), nominal, reference, environment, robot)
    sim = _simulation(_table(spec, "simulation", True), robot.n)
    if reference is not None and hasattr(reference, "expressions"):
        # formulas of t: their values and derivatives must be finite over the run (checked on
        # a grid now, so that 1/t fails before anything runs; the reference also checks
        # every time it is evaluated)
        try:
            reference.derivatives(np.linspace(0.0, sim["t_final"], 1001), 3)
        except ValueError as exc:
            raise ScenarioError(f"reference.{str(exc).splitlines()[0]}") from None
    output = {}
    for k, v in _table(spec, "output", False).items():
        if k not in _OUTPUT_KEYS:
            raise ScenarioError(f"output.{_k(k)}: unknown key; expected some of {sorted(_OUTPUT_KEYS)}")
        output[k] = base_dir / _check(f"output.{k}", v, "string")
    if environment is not None:
        sim["environment"] = environment
    return Scenario(robot, nominal, law, reference, sim, output, spec, base_dir)


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Parse and build a scenario file; every problem is a one-line :class:`ScenarioError`."""
    path = pathlib.Path(path)
    return build_scenario(parse_toml(path), base_dir=path.parent)
