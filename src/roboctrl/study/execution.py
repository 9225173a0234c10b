"""Running a study: the samples of a chunk (batched simulations and their metrics), and
the executors that run the chunks in this process, on local processes or on Dask."""

from __future__ import annotations

import numpy as np

from .._optional import require
from ..errors import SimulationError
from .spec import StudySpec

__all__ = ["run_chunk"]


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


def _simulate(spec, robot, law, hw=None):
    # no lock: the loops have no numba parallel=True region, and each call owns its work
    # arrays, so the chunks of a threaded Dask worker simulate concurrently; a diverging
    # member does not stop the others (on_failure="keep": result.diverged marks it)
    from .. import simulate

    return simulate(robot, law, spec.t_final, spec.q0, spec.dq0, dt=spec.dt,
                    state_bound=spec.state_bound, backend=spec.backend, on_failure="keep",
                    **(spec.hardware if hw is None else hw))


def _run_members(spec, robot, members, rows, out, hw=None):
    """Simulate the members (indices ``rows`` of the chunk) on ``robot`` with the hardware
    arguments ``hw`` of simulate (default: the study's); fill ``out``."""
    law = spec.build_law(members, spec.law_overrides(hw))
    if isinstance(law, list):
        for j, (lj, a) in enumerate(zip(law, members)):
            _run_batch(spec, robot, lj, [a], [rows[j]], out, hw)
        return
    _run_batch(spec, robot, law, members, rows, out, hw)


def _diverged(out, rows, times):
    for k in out:
        if k == "diverged":
            out[k][rows] = True
        elif k == "converged":
            out[k][rows] = False
        else:
            out[k][rows] = np.nan
    out["t_diverged"][rows] = times


def _split(spec, robot, members, rows, out, hw=None):
    half = len(rows) // 2
    _run_members(spec, robot, members[:half], rows[:half], out, hw)
    _run_members(spec, robot, members[half:], rows[half:], out, hw)


def _run_batch(spec, robot, law, members, rows, out, hw=None):
    rows = np.asarray(rows)
    try:
        res = _simulate(spec, robot, law, hw)
    except SimulationError as err:  # a failure at the first sample: nothing ran
        if len(rows) == 1:
            _diverged(out, rows, np.nan if err.time is None else float(err.time))
        else:
            _split(spec, robot, members, rows, out, hw)
        return
    failed = np.zeros(len(rows), bool) if res.diverged is None else \
        np.broadcast_to(res.diverged, (len(rows),)).copy()
    m = _metrics(spec, res)
    try:
        custom = [(name, np.asarray(fn(res), float).reshape(len(rows)))
                  for name, fn in spec.custom]
    except Exception:
        if not failed.any() or len(rows) == 1:
            raise
        _split(spec, robot, members, rows, out, hw)  # a custom metric that cannot take NaN rows
        return
    for k in spec.metrics:
        out[k][rows] = m[k]
    for name, values in custom:
        out[name][rows] = values
    if failed.any():
        _diverged(out, rows[failed], np.broadcast_to(res.t_diverged, (len(rows),))[failed])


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
    # one simulation per robot and hardware; with a noisy sensor one per sample (its own
    # noise stream, seeded by the sample number: independent of the chunking)
    plant = [v for v in spec.variables if v.kind in ("param", "hardware")]
    noisy = spec.noisy
    groups: dict = {}
    for j in range(L):
        key = tuple(spec.value(v, vals[v.name], j) if v.scalar else int(vals[v.name][j])
                    for v in plant) + ((int(s[j]),) if noisy else ())
        groups.setdefault(key, []).append(j)
    for rows in groups.values():
        j0 = rows[0]
        robot = spec.build_robot({v: spec.value(v, vals[v.name], j0) for v in params})
        hw = spec.build_hardware({v: spec.value(v, vals[v.name], j0) for v in plant
                                  if v.kind == "hardware"}, int(s[j0]) if noisy else None)
        members = [{v: spec.value(v, vals[v.name], j) for v in gains} for j in rows]
        _run_members(spec, robot, members, np.asarray(rows), res, hw)
    for k in spec.columns[3 + len(spec.variables):]:
        out[k] = res[k]
    return out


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
    distributed = require("distributed", "sweep on a Dask cluster")
    Client, as_completed = distributed.Client, distributed.as_completed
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
