"""The specification of a study: its variables, the law template and :class:`StudySpec`.

A :class:`StudySpec` is everything a chunk needs (picklable; shipped to Dask workers as
is): the variables (grid or random, gain or model parameter), the law template or
factory, and the simulation settings. It computes the values of samples and builds the
true robot and the law of a chunk's members. See :mod:`roboctrl.study.engine` for the
names and the sampling scheme.
"""

from __future__ import annotations

import inspect
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .._validate import as_gain
from ..errors import ModelError, ParameterError
from .distributions import Distribution

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["METRICS", "StudySpec", "Variable"]

#: the built-in metrics, in column order
METRICS = ("final_error", "rms_error", "settling_time", "peak_torque", "converged", "diverged",
           "t_diverged")


# -- variables ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Variable:
    """One swept or sampled quantity."""

    name: str                 # as given: "Kp1", "m2", "Kp"
    kind: str                 # "gain", "param" or "hardware"
    base: str                 # the law argument / robot field / hardware axis: "Kp", "m",
                              # "control_period", "torque_limit", "rate_limit"
    index: int | None         # 0-based element (diagonal entry of a gain), or None
    values: tuple | None      # grid values, or None for a random variable
    dist: Distribution | None
    nominal: object = None    # the nominal value of the element (base of ``relative``)

    @property
    def scalar(self) -> bool:
        """Whether every value is a number (a plain column of the table)."""
        if self.values is None:
            return True
        return all(np.ndim(v) == 0 for v in self.values)


_SUFFIX = re.compile(r"^(.*?[A-Za-z_])(\d+)$")


def _split(name: str, has, size):
    """``(base, index)``: the name itself when ``has(name)``, else ``base`` + 1-based index."""
    if has(name):
        return name, None
    m = _SUFFIX.match(name)
    if m and has(m.group(1)):
        base, i = m.group(1), int(m.group(2))
        k = size(base)
        if k is None:
            raise ParameterError(f"{name}: {base} is a scalar; it has no element {i}")
        if not 1 <= i <= k:
            raise ParameterError(f"{name}: {base} has elements 1…{k}, got index {i}")
        return base, i - 1
    return None, None


def _values(where: str, spec) -> tuple[tuple | None, Distribution | None]:
    if isinstance(spec, Distribution):
        return None, spec
    if isinstance(spec, str | bytes) or not hasattr(spec, "__len__"):
        raise ParameterError(f"{where}: expected a list of values (a grid) or a distribution "
                             f"(normal, uniform, lognormal, relative), got {spec!r}")
    vals = tuple(np.asarray(v, float) if np.ndim(v) else float(v) for v in spec)
    if not vals:
        raise ParameterError(f"{where}: empty grid; expected at least one value")
    for v in vals:
        if not np.all(np.isfinite(v)):
            raise ParameterError(f"{where}: expected finite values, got {v!r}")
    return vals, None


# -- the law: a template instance or a factory -----------------------------------------------------
def _law_arguments(law):
    """Constructor arguments of a built-in law, read back from the instance."""
    cls = type(law)
    sig = inspect.signature(cls)
    args = {}
    for p in sig.parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        if p.name in ("q_d", "reference") and getattr(law, "reference", None) is not None:
            args[p.name] = law.reference
        elif hasattr(law, p.name):
            args[p.name] = getattr(law, p.name)
        elif p.default is inspect.Parameter.empty:
            raise ModelError(f"law: cannot rebuild {cls.__name__} from the instance (it has no "
                             f"attribute {p.name!r}); pass a factory "
                             f"law(**gains) -> controller instead")
    return cls, args


def _same_law(a, b, n, rng) -> bool:
    q, dq = rng.normal(size=n), rng.normal(size=n)
    z = np.zeros(getattr(a, "state_size", 0))
    try:
        ua = np.asarray(a.torque(0.3, q, dq, z), float)
        ub = np.asarray(b.torque(0.3, q, dq, z), float)
    except Exception:  # noqa: BLE001 - a law that cannot be evaluated here is not compared
        return True
    return ua.shape == ub.shape and np.allclose(ua, ub, rtol=1e-12, atol=1e-12)


# -- the specification -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StudySpec:
    """Everything a chunk needs (picklable; shipped to Dask workers as is)."""

    robot: object
    law_cls: object            # the law class (template mode) or None (factory mode)
    law_args: dict             # template constructor arguments
    factory: object            # the factory (factory mode) or None
    variables: tuple
    grid_shape: tuple
    draws: int
    n_samples: int
    chunk_size: int
    seed: int
    t_final: float
    q0: np.ndarray
    dq0: np.ndarray | None
    dt: float
    state_bound: float
    backend: str
    metrics: tuple             # built-in metric names
    custom: tuple              # (name, callable) pairs
    settle_rel: float
    settle_abs: float
    converge_tol: float
    n: int = field(default=0)
    #: simulate's hardware arguments (control_period, control_delay, actuator, sensor,
    #: joint_limits) of every run, before the hardware variables apply
    hardware: dict = field(default_factory=dict)

    @property
    def noisy(self) -> bool:
        """Whether the runs measure with a noisy sensor (each sample then runs alone, its
        noise seeded by its sample number)."""
        sensor = self.hardware.get("sensor")
        return sensor is not None and bool(np.any(np.asarray(sensor.noise_std) > 0))

    def build_hardware(self, assignment: dict, sample: int | None = None) -> dict:
        """simulate's hardware arguments with the hardware variables of ``assignment``
        (``control_period``; ``torque_limit``, ``rate_limit`` of the actuator) and, for
        ``sample``, the sensor seeded by :math:`(seed_{sensor}, sample)`."""
        import dataclasses

        from ..simulation.hardware import Actuator

        hw = dict(self.hardware)
        act = {}
        for var, val in assignment.items():
            if var.base == "control_period":
                hw["control_period"] = float(val)
            else:
                act[var.base] = val
        if act:
            old = hw.get("actuator")
            hw["actuator"] = Actuator(**{
                "torque_limit": None if old is None else old.torque_limit,
                "rate_limit": None if old is None else old.rate_limit, **act})
        if sample is not None and hw.get("sensor") is not None:
            ss = np.random.SeedSequence([int(hw["sensor"].seed), int(sample)])
            hw["sensor"] = dataclasses.replace(
                hw["sensor"], seed=int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1)))
        return hw

    def law_overrides(self, hw: dict | None) -> dict:
        """The law arguments the hardware sets: a law that knows its torque limit
        (``torque_limit``, e.g. PID with anti-windup) follows the actuator's."""
        if hw is None or self.factory is not None or self.law_args.get("torque_limit") is None:
            return {}
        act = hw.get("actuator")
        if act is None or act is self.hardware.get("actuator") or act.torque_limit is None:
            return {}
        return {"torque_limit": act.torque_limit}

    @property
    def n_chunks(self) -> int:
        return -(-self.n_samples // self.chunk_size)

    @property
    def columns(self) -> tuple:
        return (("sample", "grid", "draw") + tuple(v.name for v in self.variables)
                + self.metrics + tuple(name for name, _ in self.custom))

    # -- the values of samples --------------------------------------------------------------
    def sample_values(self, s: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray,
                                                    np.ndarray]:
        """``({variable name: values}, g, r)`` of samples ``s``: the values (grid values or
        indices, draws), and each sample's grid point ``g`` and draw ``r``."""
        s = np.asarray(s, dtype=np.int64)
        g, r = s // self.draws, s % self.draws
        idx = np.unravel_index(g, self.grid_shape) if self.grid_shape else ()
        out = {}
        grid = [v for v in self.variables if v.values is not None]
        rand = [v for v in self.variables if v.values is None]
        for v, i in zip(grid, idx):
            out[v.name] = np.asarray(i) if not v.scalar else np.array([v.values[k] for k in i])
        if rand:
            u = np.empty((len(s), len(rand)))
            for j, rj in enumerate(r):
                ss = np.random.SeedSequence(self.seed, spawn_key=(int(rj),))
                u[j] = np.random.default_rng(ss).random(len(rand))
            for k, v in enumerate(rand):
                out[v.name] = np.asarray(v.dist.ppf(u[:, k], v.nominal), float).reshape(len(s))
        return out, g, r

    def value(self, var: Variable, column: np.ndarray, j: int) -> Any:
        """The value of ``var`` for member ``j`` of a chunk, from its table column."""
        if var.values is not None and not var.scalar:
            return var.values[int(column[j])]
        return float(column[j])

    # -- building the robot and the law ---------------------------------------------------
    def build_robot(self, assignment: dict) -> RobotModel:
        """The true robot with the parameter variables of ``assignment`` applied."""
        if not assignment:
            return self.robot
        changes = {}
        for var, val in assignment.items():
            cur = changes.get(var.base, getattr(self.robot, var.base))
            if var.index is None:
                changes[var.base] = tuple(np.atleast_1d(val).tolist()) if np.ndim(val) else val
            else:
                lst = list(np.atleast_1d(np.asarray(cur, float)).tolist())
                lst[var.index] = float(val)
                changes[var.base] = tuple(lst)
        return self.robot.with_parameters(**changes)

    def gain_value(self, base: str, members: list[dict]) -> list[Any]:
        """The batched value ``(B, …)`` of law argument ``base`` over the members."""
        vals = []
        for assignment in members:
            full = [(v, x) for v, x in assignment.items() if v.base == base and v.index is None]
            if full:
                val = full[0][1]
            else:
                val = self.law_args[base]
            entries = [(v, x) for v, x in assignment.items() if v.base == base and
                       v.index is not None]
            if entries:
                val = np.array(as_gain(base, val, self.n, definite="none"), float)
                for v, x in entries:
                    val[v.index, v.index] = x
            vals.append(val)
        return vals

    def build_law(self, members: list[dict], overrides: dict | None = None
                  ) -> Controller | list[Controller]:
        """One law for the members (batched over gains), or a list of per-member laws;
        ``overrides`` replace arguments of the template (:meth:`law_overrides`)."""
        if overrides:
            import dataclasses

            return dataclasses.replace(self, law_args={**self.law_args, **overrides}
                                       ).build_law(members)
        bases = sorted({v.base for a in members for v in a})
        if self.factory is not None:
            kw = {v.name: np.stack([np.asarray(a[v], float) for a in members])
                  for v in members[0]} if bases else {}
            law = self.factory(**kw)
            if tuple(getattr(law, "batch_shape", ())) == (len(members),):
                return law
            return [self.factory(**{v.name: a[v] for v in a}) for a in members]
        kw = dict(self.law_args)
        batchable = all(_is_matrix(self.law_args.get(b), self.n) for b in bases)
        if batchable and bases:
            for b in bases:
                kw[b] = np.stack([as_gain(b, v, _dim(self.law_args[b]), definite="none")
                                  for v in self.gain_value(b, members)])
            return self.law_cls(**kw)
        if not bases:
            law = self.law_cls(**kw)
            return law if len(members) == 1 else [law] * len(members)
        laws = []
        for a in members:
            kw = dict(self.law_args)
            for b in bases:
                kw[b] = self.gain_value(b, [a])[0]
            laws.append(self.law_cls(**kw))
        return laws


def _dim(a):
    return int(np.shape(a)[-1])


def _is_matrix(a, n):
    return isinstance(a, np.ndarray) and a.ndim == 2 and a.shape[0] == a.shape[1]
