"""Failure bookkeeping shared by the numpy and the compiled loops.

A sample is bad when the state or the torque is non-finite, or a bound is exceeded
(:func:`bad_sample`); :func:`diverged` raises :class:`~roboctrl.errors.SimulationError` at
that sample with the time, the state, the last torque and the samples before it.
"""

from __future__ import annotations

from typing import Any, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from .._validate import describe
from ..errors import SimulationError

__all__ = ["bad_sample", "diverged"]


def bad_sample(x: np.ndarray, u: np.ndarray, n: int, state_bound: float,
               torque_bound: float | None) -> str | None:
    """Why a sample is unacceptable, or ``None``."""
    if not np.all(np.isfinite(x)):
        return "the state became non-finite"
    if not np.all(np.isfinite(u)):
        return "the torque became non-finite"
    if np.any(np.abs(x[..., : 2 * n]) > state_bound):
        return f"|q| or |dq| exceeded state_bound = {state_bound:g}"
    if torque_bound is not None and np.any(np.abs(u) > torque_bound):
        return f"|u| exceeded torque_bound = {torque_bound:g}"
    return None


def diverged(why: str, t: np.ndarray, X: np.ndarray, U: np.ndarray, k: int, x: ArrayLike,
             u: ArrayLike, n: int, dt: Any) -> NoReturn:
    """Raise SimulationError at sample k, attaching the good samples 0 … k-1."""
    state = np.asarray(x)
    msg = (
        f"simulation diverged at t = {t[k]:.6g} s: {why}; q = {describe(state[..., :n])}, "
        f"dq = {describe(state[..., n : 2 * n])}, last torque = {describe(u)}"
    )
    partial = {"t": t[:k], "x": X[:k], "u": U[:k], "dt": dt} if k > 0 else None
    raise SimulationError(msg, time=float(t[k]), state=state.copy(), torque=np.array(u),
                          result=partial)
