"""Gain sweeps and Monte-Carlo robustness studies, run locally or on a Dask cluster.

A study is a set of closed loops ``(robot_s, law_s)`` indexed by a sample number ``s``.
Sample ``s`` is the pair ``(grid point g, draw r)`` with ``s = g·draws + r``:

- *grid variables* take every value of a list (the cartesian product over all of them,
  the last name varying fastest);
- *random variables* are :mod:`~roboctrl.study.distributions`, drawn ``draws`` times per
  grid point from a generator seeded by ``SeedSequence(seed, spawn_key=(r,))``. The same
  draw ``r`` therefore gives the same perturbed robot at every grid point (common random
  numbers: gain sets are compared under the same model errors), and a sample's values do
  not depend on the chunking nor on where the chunk runs: local and Dask results are
  identical for the same seed.

Names. A gain is named as the law's constructor argument (``Kp``, ``Kd``, ``Ki``,
``Lambda`` …; a value is a scalar :math:`kI`, a vector (diagonal) or a matrix) or as one
diagonal entry with a 1-based suffix, ``Kp1`` = :math:`K_{P,11}` (the other entries keep
the law's value). A model parameter is named as the robot's field (Planar2R: ``l, m, dc,
I, g0, fv``) or one element of it, ``m2`` = :math:`m_2`.

What is perturbed. Perturbations change the **simulated (true) robot** only, through
``robot.with_parameters``; the law keeps its own nominal model: the study measures
robustness to model uncertainty.

Batching. Samples of a chunk that share one robot run as one batched
:func:`roboctrl.simulate` call (the law's gains carry a leading batch axis), on the
compiled path when the robot, law and reference have kernels. A member that diverges
(non-finite state, or :math:`|q|, |\\dot q|` above ``state_bound``) is isolated by
splitting the batch, and recorded with ``diverged = True`` and the divergence time.
"""

from __future__ import annotations

import inspect
import re
import threading
import time as _time
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_gain, as_positive, as_vector
from ..errors import GainError, ModelError, ParameterError, SimulationError
from .distributions import EXTREME_QUANTILES, Distribution

__all__ = ["sweep", "StudyResult", "METRICS", "run_chunk", "StudySpec", "prepare"]

#: the built-in metrics, in column order
METRICS = ("final_error", "rms_error", "settling_time", "peak_torque", "converged", "diverged",
           "t_diverged")

# numba's parallel loops must not be launched from two threads of one process at once
_SIM_LOCK = threading.RLock()


# -- variables ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Variable:
    """One swept or sampled quantity."""

    name: str                 # as given: "Kp1", "m2", "Kp"
    kind: str                 # "gain" or "param"
    base: str                 # the law argument / robot field: "Kp", "m"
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

    @property
    def n_chunks(self) -> int:
        return -(-self.n_samples // self.chunk_size)

    @property
    def columns(self) -> tuple:
        return (("sample", "grid", "draw") + tuple(v.name for v in self.variables)
                + self.metrics + tuple(name for name, _ in self.custom))

    # -- the values of samples --------------------------------------------------------------
    def sample_values(self, s: np.ndarray) -> dict:
        """``{variable name: values}`` of samples ``s`` (grid values or indices, draws)."""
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

    def value(self, var: Variable, column, j):
        """The value of ``var`` for member ``j`` of a chunk, from its table column."""
        if var.values is not None and not var.scalar:
            return var.values[int(column[j])]
        return float(column[j])

    # -- building the robot and the law ---------------------------------------------------
    def build_robot(self, assignment: dict):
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

    def gain_value(self, base: str, members: list[dict]):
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

    def build_law(self, members: list[dict]):
        """One law for the members (batched over gains), or a list of per-member laws."""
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


# -- metrics -----------------------------------------------------------------------------------------
def _metrics(spec: StudySpec, res) -> dict:
    """The built-in metrics of a (batched) result, shape ``(B,)`` each."""
    out = {}
    B = int(np.prod(res.batch_shape, dtype=int)) if res.batch_shape else 1
    en = np.asarray(res.error_norm()).reshape(len(res.t), B) if res.e is not None else None
    if en is not None:
        out["final_error"] = en[-1]
        out["rms_error"] = np.asarray(res.rms_error()).reshape(B)
        thr = np.maximum(spec.settle_rel * en[0], spec.settle_abs)
        above = en > thr[None, :]
        last = len(res.t) - 1 - np.argmax(above[::-1], axis=0)
        ts = np.where(above.any(axis=0), res.t[np.minimum(last + 1, len(res.t) - 1)], res.t[0])
        out["settling_time"] = np.where(above[-1], np.nan, ts)
        out["converged"] = en[-1] <= spec.converge_tol
    else:
        for k in ("final_error", "rms_error", "settling_time"):
            out[k] = np.full(B, np.nan)
        out["converged"] = np.zeros(B, bool)
    tau = np.asarray(res.tau).reshape(len(res.t), B, -1)
    out["peak_torque"] = np.abs(tau).max(axis=(0, 2))
    out["diverged"] = np.zeros(B, bool)
    out["t_diverged"] = np.full(B, np.nan)
    return out


def _simulate(spec, robot, law):
    from .. import simulate

    with _SIM_LOCK:
        return simulate(robot, law, spec.t_final, spec.q0, spec.dq0, dt=spec.dt,
                        state_bound=spec.state_bound, backend=spec.backend)


def _run_members(spec, robot, members, rows, out):
    """Simulate the members (indices ``rows`` of the chunk) on ``robot``; fill ``out``."""
    law = spec.build_law(members)
    if isinstance(law, list):
        for j, (lj, a) in enumerate(zip(law, members)):
            _run_batch(spec, robot, lj, [a], [rows[j]], out)
        return
    _run_batch(spec, robot, law, members, rows, out)


def _run_batch(spec, robot, law, members, rows, out):
    try:
        res = _simulate(spec, robot, law)
    except SimulationError as err:
        if len(rows) == 1:
            for k in out:
                if k == "diverged":
                    out[k][rows[0]] = True
                elif k == "converged":
                    out[k][rows[0]] = False
                else:
                    out[k][rows[0]] = np.nan
            out["t_diverged"][rows[0]] = np.nan if err.time is None else float(err.time)
            return
        half = len(rows) // 2
        _run_members(spec, robot, members[:half], rows[:half], out)
        _run_members(spec, robot, members[half:], rows[half:], out)
        return
    m = _metrics(spec, res)
    for k in spec.metrics:
        out[k][rows] = m[k]
    for name, fn in spec.custom:
        out[name][rows] = np.asarray(fn(res), float).reshape(len(rows))


def run_chunk(spec: StudySpec, index: int) -> dict:
    """Samples ``[index·chunk_size, (index+1)·chunk_size)`` of the study: a dict of columns.

    A pure function of ``(spec, index)`` (the random draws come from the seed and the draw
    number): a chunk recomputed after a worker died gives the same numbers.
    """
    a = index * spec.chunk_size
    b = min(spec.n_samples, a + spec.chunk_size)
    s = np.arange(a, b)
    vals, g, r = spec.sample_values(s)
    L = len(s)
    out = {"sample": s, "grid": g, "draw": r, **{k: vals[k] for k in vals}}
    res = {k: (np.zeros(L, bool) if k in ("diverged", "converged") else np.full(L, np.nan))
           for k in spec.metrics}
    res.update({name: np.full(L, np.nan) for name, _ in spec.custom})
    res.setdefault("t_diverged", np.full(L, np.nan))
    res.setdefault("diverged", np.zeros(L, bool))
    res.setdefault("converged", np.zeros(L, bool))
    params = [v for v in spec.variables if v.kind == "param"]
    gains = [v for v in spec.variables if v.kind == "gain"]
    groups: dict = {}
    for j in range(L):
        key = tuple(spec.value(v, vals[v.name], j) if v.scalar else int(vals[v.name][j])
                    for v in params)
        groups.setdefault(key, []).append(j)
    for rows in groups.values():
        j0 = rows[0]
        robot = spec.build_robot({v: spec.value(v, vals[v.name], j0) for v in params})
        members = [{v: spec.value(v, vals[v.name], j) for v in gains} for j in rows]
        _run_members(spec, robot, members, np.asarray(rows), res)
    for k in spec.columns[3 + len(spec.variables):]:
        out[k] = res[k]
    return out


# -- preparing and checking a study ------------------------------------------------------------
def _robot_fields(robot):
    import dataclasses

    if dataclasses.is_dataclass(robot):
        return [f.name for f in dataclasses.fields(robot) if f.init and f.name not in
                ("regress_friction",)]
    return [k for k in ("l", "m", "dc", "I", "g0", "fv", "scale") if hasattr(robot, k)]


def prepare(robot, law, *, gains=None, perturbations=None, samples=None, metrics=None,
            t_final, q0, dq0=None, dt=1e-3, seed=0, chunk_size=256, state_bound=1e4,
            backend="auto", settle_rel=0.02, settle_abs=0.0, converge_tol=1e-3) -> StudySpec:
    """Validate a study and return its :class:`StudySpec`; nothing is simulated.

    Takes the arguments of :func:`sweep` (without the execution ones). Every problem
    (empty grid, bad distribution, unknown name, a value the robot or the law rejects at
    the extremes of its distribution) raises here, before anything runs.
    """
    n = int(robot.n)
    gains = {} if gains is None else dict(gains)
    perturbations = {} if perturbations is None else dict(perturbations)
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
                     float(converge_tol), n)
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
        return f"{'perturbations' if v.kind == 'param' else 'gains'}.{v.name}"

    def fail(v, x, exc):
        what = "distribution " + repr(v.dist) if v.dist is not None else "grid"
        raise type(exc)(f"{where(v)}: the {what} gives {x!r}, which is rejected: {exc}") from None

    mid = {v: probes(v)[0] if v.values is not None else probes(v)[1] for v in spec.variables}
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


# -- the result ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StudyResult:
    """Metrics per sample of a study.

    Attributes
    ----------
    frame : pandas.DataFrame
        One row per sample: ``sample``, ``grid`` (grid point), ``draw`` (random draw), a
        column per variable (its value; for non-scalar grid values, the position in the
        list of ``values``) and a column per metric.
    variables : tuple of Variable
    metrics : tuple of str
    draws : int
        Random draws per grid point.
    executor : str
        ``"local"``, ``"local-processes"`` or ``"dask"``.
    wall_time : float
        Seconds for the whole study.
    """

    frame: object
    variables: tuple
    metrics: tuple
    draws: int
    executor: str
    wall_time: float
    settings: dict = field(default_factory=dict)

    @property
    def grid_names(self) -> tuple:
        return tuple(v.name for v in self.variables if v.values is not None)

    @property
    def random_names(self) -> tuple:
        return tuple(v.name for v in self.variables if v.values is None)

    def __len__(self):
        return len(self.frame)

    @property
    def samples_per_second(self) -> float:
        return len(self.frame) / self.wall_time if self.wall_time > 0 else float("inf")

    def diverged_fraction(self) -> float:
        return float(np.mean(self.frame["diverged"])) if len(self.frame) else 0.0

    def to_xarray(self):
        """An :class:`xarray.Dataset` of the metrics over the grid variables (and ``draw``)."""
        dims = list(self.grid_names) + ["draw"]
        df = self.frame.set_index(dims)
        cols = [c for c in self.frame.columns if c not in dims and c not in
                ("sample", "grid")]
        return df[cols].to_xarray()

    def summary(self) -> dict:
        """Counts, the diverged fraction and quantiles of the numeric metrics."""
        df = self.frame
        out = {"samples": int(len(df)), "diverged_fraction": self.diverged_fraction(),
               "wall_time": float(self.wall_time), "samples_per_second": self.samples_per_second,
               "executor": self.executor}
        if "converged" in df:
            out["converged_fraction"] = float(np.mean(df["converged"]))
        for m in self.metrics:
            if m in ("diverged", "converged", "t_diverged"):
                continue
            x = df[m].to_numpy(float)
            x = x[np.isfinite(x)]
            if len(x):
                out[m] = {"median": float(np.median(x)), "p05": float(np.quantile(x, 0.05)),
                          "p95": float(np.quantile(x, 0.95)), "max": float(x.max())}
        return out

    def heatmap(self, metric, x=None, y=None, **kw):
        """See :func:`roboctrl.study.plots.heatmap`."""
        from .plots import heatmap

        return heatmap(self, metric, x=x, y=y, **kw)

    def distribution(self, metric, **kw):
        """See :func:`roboctrl.study.plots.distribution`."""
        from .plots import distribution

        return distribution(self, metric, **kw)


# -- execution ---------------------------------------------------------------------------------
def _progress_bar(progress, total):
    if not progress:
        return None
    from tqdm.auto import tqdm

    kw = progress if isinstance(progress, dict) else {}
    return tqdm(total=total, unit="sample", desc=kw.pop("desc", "sweep"), **kw)


def _run_local(spec, progress):
    bar = _progress_bar(progress, spec.n_samples)
    parts = []
    try:
        for k in range(spec.n_chunks):
            part = run_chunk(spec, k)
            parts.append(part)
            if bar is not None:
                bar.update(len(part["sample"]))
    finally:
        if bar is not None:
            bar.close()
    return parts


def _chunk_from_bytes(blob: bytes, index: int) -> dict:
    import pickle

    return run_chunk(pickle.loads(blob), index)


def _run_processes(spec, workers, progress):
    """Chunks on a pool of ``workers`` local processes (spawned; the spec goes by cloudpickle)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    import cloudpickle

    blob = cloudpickle.dumps(spec)
    bar = _progress_bar(progress, spec.n_samples)
    parts = {}
    try:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            futs = {ex.submit(_chunk_from_bytes, blob, k): k for k in range(spec.n_chunks)}
            for fut in as_completed(futs):
                part = fut.result()
                parts[futs[fut]] = part
                if bar is not None:
                    bar.update(len(part["sample"]))
    finally:
        if bar is not None:
            bar.close()
    return [parts[k] for k in range(spec.n_chunks)]


def _run_dask(spec, client, progress):
    try:
        from distributed import Client, as_completed
    except ImportError as exc:  # pragma: no cover - distributed is a study dependency
        raise ImportError("sweep on a cluster needs dask.distributed: pip install "
                          "'roboctrl[study]'") from exc
    own = isinstance(client, str)
    if own:
        client = Client(client)
    try:
        import uuid

        tag = uuid.uuid4().hex[:12]
        futures = [client.submit(run_chunk, spec, k, key=f"roboctrl-sweep-{tag}-{k}",
                                 pure=False) for k in range(spec.n_chunks)]
        bar = _progress_bar(progress, spec.n_samples)
        parts = {}
        try:
            for fut, part in as_completed(futures, with_results=True):
                parts[int(fut.key.rsplit("-", 1)[1])] = part
                if bar is not None:
                    bar.update(len(part["sample"]))
                fut.release()
        finally:
            if bar is not None:
                bar.close()
        return [parts[k] for k in range(spec.n_chunks)]
    finally:
        if own:
            client.close()


def _frame(spec, parts):
    import pandas as pd

    cols = {c: np.concatenate([p[c] for p in parts]) if parts else np.empty(0)
            for c in spec.columns}
    df = pd.DataFrame(cols)
    for c in ("sample", "grid", "draw"):
        df[c] = df[c].astype(np.int64)
    for v in spec.variables:
        if not v.scalar:
            df[v.name] = df[v.name].astype(np.int64)
    for c in ("diverged", "converged"):
        if c in df:
            df[c] = df[c].astype(bool)
    return df


def sweep(robot, law, gains=None, perturbations=None, *, samples=None, metrics=None,
          t_final, q0, dq0=None, dt=1e-3, seed=0, chunk_size=256, client=None,
          workers=None, progress=False, state_bound=1e4, backend="auto", settle_rel=0.02, settle_abs=0.0,
          converge_tol=1e-3) -> StudyResult:
    """Run a law over a grid and/or random samples of gains and model parameters.

    Parameters
    ----------
    robot : RobotModel
        The simulated ("true") robot; perturbations apply to it only.
    law : Controller or callable
        A law instance (the *template*: swept gains replace its arguments, the rest are
        kept, including its own nominal model), or a factory ``law(**values)`` called with
        the variables' values stacked along a leading batch axis (it may return a batched
        law, or is called member by member with plain values when it does not).
    gains, perturbations : dict
        ``name → list of values`` (a grid) or ``name → distribution``
        (:func:`~roboctrl.study.normal`, :func:`~roboctrl.study.uniform`,
        :func:`~roboctrl.study.lognormal`, :func:`~roboctrl.study.relative`). Names: see
        the module docstring (``Kp``, ``Kp1``, ``m2``, ``g0`` …).
    samples : int
        Random draws per grid point (required with distributions).
    metrics : list of str or dict
        Some of :data:`METRICS` and/or ``{name: function(result) -> (B,)}`` for custom
        metrics of a batched :class:`~roboctrl.SimulationResult`. ``diverged`` and
        ``t_diverged`` are always recorded. Default: all built-in metrics.
    t_final, q0, dq0, dt, state_bound, backend
        As in :func:`roboctrl.simulate` (``state_bound`` defaults to 1e4 here so that
        divergence is detected early).
    seed : int
        Seeds the random draws (``SeedSequence(seed, spawn_key=(draw,))``).
    chunk_size : int
        Samples per chunk (one task on Dask; a batched simulate per robot in it).
    client : dask.distributed.Client or str, optional
        Run the chunks on this Dask client, or on a scheduler at this address; default:
        locally (see ``workers``).
    workers : int, optional
        Local execution: ``None`` runs the chunks in this process (a batched chunk's
        compiled loop already uses every core: best for gain grids); an integer runs them
        on that many spawned processes (best for Monte-Carlo studies, where each perturbed
        robot is its own simulation). Results are identical either way.
    progress : bool or dict
        A tqdm progress bar (a dict is passed to tqdm).
    settle_rel, settle_abs : float
        The settling time is the first time after which :math:`\\|e\\|` stays at or below
        :math:`\\max(\\text{settle\\_rel}\\,\\|e(0)\\|, \\text{settle\\_abs})`; NaN when it
        has not settled by ``t_final``.
    converge_tol : float
        ``converged`` is :math:`\\|e(t_f)\\| \\le` ``converge_tol`` (and not diverged).

    Returns
    -------
    StudyResult
        ``result.frame`` (pandas), ``result.to_xarray()``, plots.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> from roboctrl.control import PDGravityCompensation
    >>> robot = Planar2R()
    >>> law = PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=[0.5, 0.5])
    >>> res = sweep(robot, law, gains={"Kp": [50.0, 200.0]}, t_final=2.0, q0=[0.0, 0.0],
    ...             dt=5e-3, metrics=["final_error"])
    >>> res.frame[["Kp", "diverged"]].to_dict("list")
    {'Kp': [50.0, 200.0], 'diverged': [False, False]}
    """
    spec = prepare(robot, law, gains=gains, perturbations=perturbations, samples=samples,
                   metrics=metrics, t_final=t_final, q0=q0, dq0=dq0, dt=dt, seed=seed,
                   chunk_size=chunk_size, state_bound=state_bound, backend=backend,
                   settle_rel=settle_rel, settle_abs=settle_abs, converge_tol=converge_tol)
    t0 = _time.perf_counter()
    if client is not None and workers is not None:
        raise ParameterError("workers: give either a Dask client or local workers, not both")
    if workers is not None and (isinstance(workers, bool) or not isinstance(
            workers, int | np.integer) or workers < 1):
        raise ParameterError(f"workers: expected a positive integer or None, got {workers!r}")
    if client is None and (workers is None or workers == 1 or spec.n_chunks == 1):
        parts, executor = _run_local(spec, progress), "local"
    elif client is None:
        parts, executor = _run_processes(spec, int(workers), progress), "local-processes"
    else:
        parts, executor = _run_dask(spec, client, progress), "dask"
    df = _frame(spec, parts)
    wall = _time.perf_counter() - t0
    settings = dict(t_final=spec.t_final, dt=spec.dt, seed=spec.seed, chunk_size=spec.chunk_size,
                    q0=spec.q0.tolist(), samples=spec.draws,
                    law=(spec.law_cls.__name__ if spec.law_cls is not None else
                         getattr(spec.factory, "__name__", "factory")),
                    robot=type(robot).__name__)
    return StudyResult(df, spec.variables, spec.metrics + tuple(n for n, _ in spec.custom),
                       spec.draws, executor, wall, settings)

