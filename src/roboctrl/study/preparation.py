"""Preparing a study: validate the arguments of :func:`~roboctrl.study.sweep` and build
its :class:`~roboctrl.study.spec.StudySpec`; every problem raises here, before anything
runs."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_gain, as_positive, as_vector
from ..errors import GainError, ModelError, ParameterError
from .distributions import EXTREME_QUANTILES
from .spec import (
    METRICS,
    StudySpec,
    Variable,
    _dim,
    _is_matrix,
    _law_arguments,
    _same_law,
    _split,
    _values,
)

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["prepare"]


#: the hardware a study may sweep: simulate's control period, the actuator's limits
HARDWARE_AXES = ("control_period", "torque_limit", "rate_limit")


def _robot_fields(robot):
    import dataclasses

    from ..models.friction import FrictionModel

    if isinstance(robot, FrictionModel):  # its parameters are the wrapped model's
        return _robot_fields(robot.base)

    if dataclasses.is_dataclass(robot):
        return [f.name for f in dataclasses.fields(robot) if f.init and f.name not in
                ("regress_friction",)]
    return [k for k in ("l", "m", "dc", "I", "g0", "fv", "scale") if hasattr(robot, k)]


def prepare(robot: RobotModel, law: Controller | Callable[..., Any], *,
            gains: Mapping[str, Any] | None = None, perturbations: Mapping[str, Any] | None = None,
            samples: int | None = None, metrics: list[str] | dict[str, Any] | None = None,
            t_final: float, q0: ArrayLike, dq0: ArrayLike | None = None, dt: float = 1e-3,
            seed: int = 0, chunk_size: int = 256, state_bound: float = 1e4,
            backend: str = "auto", settle_rel: float = 0.02, settle_abs: float = 0.0,
            converge_tol: float = 1e-3, hardware: Mapping[str, Any] | None = None,
            control_period: float | None = None, control_delay: int = 0,
            actuator: Any = None, sensor: Any = None, joint_limits: Any = None) -> StudySpec:
    """Validate a study and return its :class:`StudySpec`; nothing is simulated.

    Takes the arguments of :func:`sweep` (without the execution ones). Every problem
    (empty grid, bad distribution, unknown name, a value the robot or the law rejects at
    the extremes of its distribution) raises here, before anything runs.
    """
    n = int(robot.n)
    gains = {} if gains is None else dict(gains)
    perturbations = {} if perturbations is None else dict(perturbations)
    axes = {} if hardware is None else dict(hardware)
    settings = {k: v for k, v in (("control_period", control_period),
                                  ("control_delay", control_delay), ("actuator", actuator),
                                  ("sensor", sensor), ("joint_limits", joint_limits))
                if v is not None and not (k == "control_delay" and v == 0)}
    # the law
    if isinstance(law, type) or (callable(law) and not hasattr(law, "torque")):
        factory, law_cls, law_args = law, None, {}
    elif hasattr(law, "torque"):
        factory = None
        law_cls, law_args = _law_arguments(law)
        rebuilt = law_cls(**law_args)
        if not _same_law(law, rebuilt, n, np.random.default_rng(0)):
            raise ModelError(f"law: rebuilding {law_cls.__name__} from its attributes gives a "
                             f"different law; pass a factory law(**gains) -> controller instead")
        if tuple(getattr(law, "batch_shape", ())) != ():
            raise GainError("law: expected a single law (no batch of gains) as the template; "
                            "put the gain values in gains=")
    else:
        raise ModelError(f"law: expected a control law (the template) or a factory "
                         f"law(**gains) -> controller, got {type(law).__name__}")
    # the variables
    variables = []
    fields = _robot_fields(robot)

    def psize(b):
        v = getattr(robot, b, None)
        return None if np.ndim(v) == 0 else int(np.size(v))

    for name, spec in perturbations.items():
        where = f"perturbations.{name}"
        base, idx = _split(str(name), lambda b: b in fields, psize)
        if base is None:
            opts = [f for f in fields] + [f"{f}{i + 1}" for f in fields if psize(f)
                                          for i in range(psize(f))]
            raise ParameterError(f"{where}: unknown parameter {name!r} of "
                                 f"{type(robot).__name__}; expected one of {opts}")
        vals, dist = _values(where, spec)
        cur = getattr(robot, base)
        nominal = float(np.asarray(cur, float).ravel()[idx]) if idx is not None else (
            float(cur) if np.ndim(cur) == 0 else None)
        if dist is not None and nominal is None:
            raise ParameterError(f"{where}: a distribution needs a scalar parameter; name an "
                                 f"element, e.g. {base}1")
        variables.append(Variable(str(name), "param", base, idx, vals, dist, nominal))
    for name, spec in gains.items():
        where = f"gains.{name}"
        if factory is not None:
            base, idx = str(name), None
            nominal = None
        else:
            def gsize(b):
                v = law_args.get(b)
                return _dim(v) if _is_matrix(v, n) else None

            base, idx = _split(str(name), lambda b: b in law_args and b != "model", gsize)
            if base is None:
                raise ParameterError(f"{where}: unknown argument {name!r} of "
                                     f"{law_cls.__name__}; expected one of "
                                     f"{sorted(k for k in law_args if k != 'model')} (or a "
                                     f"diagonal entry such as Kp1)")
            cur = law_args[base]
            nominal = (float(np.asarray(cur)[idx, idx]) if idx is not None else
                       (float(cur) if np.ndim(cur) == 0 else None))
        vals, dist = _values(where, spec)
        if dist is not None and nominal is None and factory is None:
            raise ParameterError(f"{where}: a distribution gives a scalar; name a diagonal "
                                 f"entry such as {base}1 (or sweep a list of values)")
        variables.append(Variable(str(name), "gain", base, idx, vals, dist, nominal))
    for name, spec in axes.items():
        where = f"hardware.{name}"
        if name not in HARDWARE_AXES:
            raise ParameterError(f"{where}: unknown hardware axis {name!r}; expected one of "
                                 f"{list(HARDWARE_AXES)}")
        vals, dist = _values(where, spec)
        nominal = None
        if name == "control_period":
            nominal = control_period if control_period is not None else dt
        elif actuator is not None and getattr(actuator, name) is not None and \
                np.ndim(getattr(actuator, name)) == 0:
            nominal = float(getattr(actuator, name))
        if dist is not None and nominal is None:
            raise ParameterError(f"{where}: a distribution needs a nominal value; give the "
                                 f"actuator's {name} (or sweep a list of values)")
        variables.append(Variable(str(name), "hardware", name, None, vals, dist, nominal))
    names = [v.name for v in variables]
    dup = {x for x in names if names.count(x) > 1}
    if dup:
        raise ParameterError(f"gains/perturbations: {sorted(dup)} given twice")
    grid = [v for v in variables if v.values is not None]
    rand = [v for v in variables if v.values is None]
    grid_shape = tuple(len(v.values) for v in grid)
    if rand:
        if samples is None:
            raise ParameterError(f"samples: expected the number of random draws (per grid "
                                 f"point) for {[v.name for v in rand]}, got None")
    if samples is None:
        samples = 1
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise ParameterError(f"samples: expected a positive integer, got {samples!r}")
    if not rand and samples != 1:
        raise ParameterError(f"samples: {samples} draws but nothing is random (give "
                             f"distributions, or leave samples out)")
    n_samples = int(np.prod(grid_shape, dtype=np.int64)) * int(samples)
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int | np.integer) or \
            chunk_size < 1:
        raise ParameterError(f"chunk_size: expected a positive integer, got {chunk_size!r}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ParameterError(f"seed: expected a non-negative integer, got {seed!r}")
    # metrics
    names_m, custom = _parse_metrics(metrics, variables)
    t_final = float(as_positive("t_final", t_final, shape=()))
    dt = float(as_positive("dt", dt, shape=()))
    state_bound = float(as_positive("state_bound", state_bound, shape=()))
    q0 = np.asarray(as_vector("q0", q0, n, batch=False), float)
    dq0 = None if dq0 is None else np.asarray(as_vector("dq0", dq0, n, batch=False), float)
    for nm, x in (("settle_rel", settle_rel), ("settle_abs", settle_abs),
                  ("converge_tol", converge_tol)):
        as_positive(nm, x, shape=(), strict=False)
    if backend not in ("auto", "numpy", "compiled"):
        raise ParameterError(f"backend: expected 'auto', 'numpy' or 'compiled', got {backend!r}")
    spec = StudySpec(robot, law_cls, law_args, factory, tuple(variables), grid_shape,
                     int(samples), n_samples, int(chunk_size), int(seed), t_final, q0, dq0, dt,
                     state_bound, backend, names_m, custom, float(settle_rel), float(settle_abs),
                     float(converge_tol), n, settings)
    _dry_check(spec)
    return spec


def _parse_metrics(metrics, variables):
    if metrics is None:
        return METRICS, ()
    if isinstance(metrics, dict):
        items = list(metrics.items())
    elif isinstance(metrics, str):
        items = [(metrics, None)]
    else:
        items = [(m, None) if isinstance(m, str) else m for m in metrics]
    names, custom = [], []
    taken = {"sample", "grid", "draw", *(v.name for v in variables)}
    for item in items:
        if not (isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str)):
            raise ParameterError(f"metrics: expected metric names or (name, function) pairs, "
                                 f"got {item!r}")
        name, fn = item
        if name in taken:
            raise ParameterError(f"metrics: {name!r} clashes with a column of the table")
        taken.add(name)
        if fn is None:
            if name not in METRICS:
                raise ParameterError(f"metrics: unknown metric {name!r}; expected some of "
                                     f"{list(METRICS)} or (name, function(result) -> (B,)) "
                                     f"pairs")
            names.append(name)
        elif callable(fn):
            custom.append((name, fn))
        else:
            raise ParameterError(f"metrics: {name}: expected a function, got {fn!r}")
    for must in ("diverged", "t_diverged"):
        if must not in names:
            names.append(must)
    return tuple(m for m in METRICS if m in names), tuple(custom)


def _dry_check(spec: StudySpec):
    """Build the robot and the law at every grid value and the extremes of every distribution."""
    params = [v for v in spec.variables if v.kind == "param"]
    gains = [v for v in spec.variables if v.kind == "gain"]

    def probes(v):
        if v.values is not None:
            return list(v.values)
        return [float(v.dist.ppf(u, v.nominal)) for u in EXTREME_QUANTILES]

    def where(v):
        return f"{ {'param': 'perturbations', 'hardware': 'hardware'}.get(v.kind, 'gains')}.{v.name}"

    def fail(v, x, exc):
        what = "distribution " + repr(v.dist) if v.dist is not None else "grid"
        raise type(exc)(f"{where(v)}: the {what} gives {x!r}, which is rejected: {exc}") from None

    mid = {v: probes(v)[0] if v.values is not None else probes(v)[1] for v in spec.variables}
    from ..simulation import hardware as _hw

    hardware = getattr(_hw, "resolve", None) or _hw.hardware  # (the check of simulate's)

    hw_vars = [v for v in spec.variables if v.kind == "hardware"]
    for v in hw_vars or [None]:
        for x in probes(v) if v is not None else [None]:
            try:
                hw = spec.build_hardware({} if v is None else {
                    **{h: mid[h] for h in hw_vars}, v: x})
                hardware(spec.n, spec.dt, **hw)
                if spec.law_overrides(hw):  # a law that follows the swept torque limit
                    spec.build_law([{}], spec.law_overrides(hw))
            except (ValueError, TypeError) as exc:
                if v is None:
                    raise
                fail(v, x, exc)
    for v in params:
        for x in probes(v):
            try:
                spec.build_robot({**{p: mid[p] for p in params}, v: x})
            except (ValueError, TypeError) as exc:
                fail(v, x, exc)
    gmid = {v: mid[v] for v in gains}
    for v in gains:
        for x in probes(v):
            try:
                a = {**gmid, v: x}
                law = spec.build_law([a])
                law = law[0] if isinstance(law, list) else law
                if spec.factory is None:
                    for b in {g.base for g in gains}:
                        val = spec.gain_value(b, [a])[0]
                        if _is_matrix(spec.law_args.get(b), spec.n):
                            as_gain(b, val, _dim(spec.law_args[b]),
                                    definite="semi" if b == "Ki" else "positive")
            except (ValueError, TypeError) as exc:
                fail(v, x, exc)
    if not gains:
        law = spec.build_law([{}])
        law = law[0] if isinstance(law, list) else law
    needs_ref = {"final_error", "rms_error", "settling_time", "converged"} & set(spec.metrics)
    if needs_ref and getattr(law, "reference", None) is None:
        raise ParameterError(f"metrics: {sorted(needs_ref)} need a law that tracks a reference; "
                             f"{type(law).__name__} has none (ask for peak_torque only, or "
                             f"give custom metrics)")
