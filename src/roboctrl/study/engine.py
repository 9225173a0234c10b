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

Modules. This one holds :func:`sweep` and re-exports the public names of the others:
:mod:`~roboctrl.study.spec` (the variables and :class:`StudySpec`),
:mod:`~roboctrl.study.preparation` (validation: :func:`prepare`),
:mod:`~roboctrl.study.execution` (:func:`run_chunk` and the local, process-pool and Dask
executors) and :mod:`~roboctrl.study.result` (:class:`StudyResult`).
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from .execution import _run_dask, _run_local, _run_processes, run_chunk
from .preparation import prepare
from .result import StudyResult, _frame
from .spec import METRICS, StudySpec, Variable

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["sweep", "StudyResult", "METRICS", "run_chunk", "StudySpec", "prepare", "Variable"]


def sweep(robot: RobotModel, law: Controller | Callable[..., Any],
          gains: Mapping[str, Any] | None = None, perturbations: Mapping[str, Any] | None = None, *,
          samples: int | None = None, metrics: list[str] | dict[str, Any] | None = None,
          t_final: float, q0: ArrayLike, dq0: ArrayLike | None = None, dt: float = 1e-3,
          seed: int = 0, chunk_size: int = 256, client: Any = None,
          workers: int | None = None, progress: bool | dict[str, Any] = False,
          state_bound: float = 1e4, backend: str = "auto", settle_rel: float = 0.02,
          settle_abs: float = 0.0, converge_tol: float = 1e-3,
          hardware: Mapping[str, Any] | None = None, control_period: float | None = None,
          control_delay: int = 0, actuator: Any = None, sensor: Any = None,
          joint_limits: Any = None) -> StudyResult:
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
    hardware : dict
        Hardware sweep axes: ``control_period`` (the sample rate, each value a multiple of
        ``dt``), ``torque_limit`` and ``rate_limit`` (the actuator's, replacing those of
        ``actuator``; a law with its own ``torque_limit``, e.g. a PID with anti-windup,
        follows the actuator's), each ``name → list`` or a distribution.
    control_period, control_delay, actuator, sensor, joint_limits
        The hardware of every run, as in :func:`roboctrl.simulate`. With a noisy sensor
        each sample runs alone, its noise seeded by ``(sensor.seed, sample)``:
        independent between samples and the same whatever the chunking.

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
                   settle_rel=settle_rel, settle_abs=settle_abs, converge_tol=converge_tol,
                   hardware=hardware, control_period=control_period,
                   control_delay=control_delay, actuator=actuator, sensor=sensor,
                   joint_limits=joint_limits)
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
