"""Failure bookkeeping shared by the numpy and the compiled loops.

Every loop reports, per member of a batch, a status (:data:`OK`, :data:`BAD_SAMPLE`: the
state or the torque of a sample is non-finite or beyond a bound, :data:`NONFINITE_STEP`: an
RK4 step — a stage state, a law output, the dynamics — turned non-finite,
:data:`STEP_FAILED`: the adaptive integrator gave up), the step at which it failed, and the
state and torque of that sample (of the last finite sample for a non-finite step). A member
that fails stops; the others run to the end. :func:`settle` turns that record into the
one-line :class:`~roboctrl.errors.SimulationError` (time, state, torque) and marks the
samples of the failed members from their failure on as NaN, so the partial result holds
every member: the good ones complete, the failed ones up to their last good sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from .._validate import describe
from ..errors import SimulationError
from .loop import BAD_SAMPLE, NONFINITE_STEP, OK

__all__ = ["OK", "BAD_SAMPLE", "NONFINITE_STEP", "STEP_FAILED", "FEW_STEPS", "MESSAGE_LIMIT",
           "bad_sample", "settle", "stiffness_hint"]

# status codes of a member: the compiled loops write the first three (OK, BAD_SAMPLE: the
# check of sample k failed; NONFINITE_STEP: the RK4 step to sample k turned non-finite)
STEP_FAILED = 3  # the adaptive integrator could not take a step (its message is kept)

#: a failure at or before this step is "in the first steps": the message suggests a dt
FEW_STEPS = 10
#: the longest message of a SimulationError (long parts are left out)
MESSAGE_LIMIT = 300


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


def _why(code: int, x: np.ndarray, u: np.ndarray, n: int, sb: float, tb: float | None,
         t_prev: float, solver: str) -> str:
    if code == NONFINITE_STEP:
        return f"the RK4 step from t = {t_prev:.6g} s became non-finite"
    if code == STEP_FAILED:
        return f"the integrator failed ({solver})"
    return bad_sample(x, u, n, sb, tb) or "a bad sample"


def _fit(head: str, parts: list[str], tail: str = "") -> str:
    """``head`` + as many of ``parts`` (in order) + ``tail`` as fit in MESSAGE_LIMIT."""
    msg = head
    for p in parts:
        if len(msg) + len(p) + len(tail) > MESSAGE_LIMIT:
            break
        msg += p
    return msg + tail if len(msg) + len(tail) <= MESSAGE_LIMIT else msg[:MESSAGE_LIMIT]


def _blank(out: dict[str, Any], failed: np.ndarray, fail: np.ndarray) -> None:
    """NaN in the stored samples of each failed member from its failure on."""
    ks = out["steps"]
    first = np.searchsorted(ks, fail[failed])  # the first stored sample at or after it
    members = np.flatnonzero(failed)
    for f in np.unique(first):
        idx = members[first == f]
        for key in ("x", "u", "e"):
            if key in out:
                out[key][f:, idx] = np.nan


def settle(out: dict[str, Any], n: int, state_bound: float, torque_bound: float | None, *,
           hint: Callable[[int], str] | None = None) -> SimulationError | None:
    """The failure of a run's raw dict ``out``, or ``None``; marks the failed members.

    ``out`` holds the stored samples (``t``, ``steps``, ``x`` (T, B, nx), ``u`` (T, B, n);
    no ``x`` when the run was reduced on the fly), ``dt``, the ``batch`` shape and, per
    member, ``status``, ``fail`` (a step), ``fail_x``, ``fail_u``. Adds ``diverged`` and
    ``t_diverged`` (batch-shaped), blanks the samples of failed members from their failure
    on, and trims the samples past the last good one of any member. The error carries the
    time of the first failure, and the state and torque of the failed member (a single run)
    or of each member at its failure (a batch, NaN for members that ran to the end);
    ``hint(member)`` may add a sentence (e.g. a smaller dt) to a failure in the first steps.
    """
    status, fail, batch, h = out["status"], out["fail"], out["batch"], out["dt"]
    failed = status != OK
    t_fail = np.where(failed, fail * h, np.nan)
    out["diverged"] = failed.reshape(batch)
    out["t_diverged"] = t_fail.reshape(batch)
    if not failed.any():
        return None
    if "x" in out:
        _blank(out, failed, fail)
        good = np.searchsorted(out["steps"], fail)  # stored samples before each failure
        keep = len(out["t"]) if not failed.all() else int(good.max())
        for key in ("t", "steps", "x", "u", "e"):
            if key in out:
                out[key] = out[key][:keep]
    members = np.flatnonzero(failed)
    order = members[np.argsort(fail[members], kind="stable")]
    first = int(order[0])
    B = status.shape[0]

    def why(b):
        return _why(int(status[b]), out["fail_x"][b], out["fail_u"][b], n, state_bound,
                    torque_bound, (fail[b] - 1) * h, out.get("solver_message", ""))

    extra = hint(first) if hint is not None and fail[first] <= FEW_STEPS else ""
    tail = f"; {extra}" if extra else ""
    if batch == ():
        x, u = out["fail_x"][0], out["fail_u"][0]
        msg = _fit(f"simulation diverged at t = {t_fail[0]:.6g} s: {why(0)}",
                   [f"; q = {describe(x[:n])}", f", dq = {describe(x[n:2 * n])}",
                    f", last torque = {describe(u)}"], tail)
        return SimulationError(msg, time=float(t_fail[0]), state=x.copy(), torque=u.copy())
    ran = B - len(members)
    rest = f"; the other {ran} ran to t = {out['t'][-1]:.6g} s" if ran else ""
    msg, shown = f"simulation diverged in {len(members)} of {B} members: ", 0
    for b in order:
        name = str(tuple(int(i) for i in np.unravel_index(b, batch))) if len(batch) > 1 \
            else str(b)
        item = (f"{', ' if shown else ''}[{name}] at t = {t_fail[b]:.4g} s"
                + ("" if shown else f" ({why(b)})"))
        if len(msg) + len(item) + len(rest) + 20 > MESSAGE_LIMIT:
            break
        msg, shown = msg + item, shown + 1
    more = len(members) - shown
    msg += (f" … and {more} more" if more else "") + rest
    msg += tail if len(msg) + len(tail) <= MESSAGE_LIMIT else ""
    state = out["fail_x"].reshape(batch + out["fail_x"].shape[-1:])
    torque = out["fail_u"].reshape(batch + (out["fail_u"].shape[-1],))
    return SimulationError(msg, time=float(t_fail[first]), state=state.copy(),
                           torque=torque.copy())


def stiffness_hint(jacobian: Callable[[], np.ndarray], dt: float) -> str:
    """The sentence of a failure in the first steps: RK4 is stable on the real axis for
    :math:`h|\\lambda| \\lesssim 2.785` (on the imaginary axis 2.828), so with
    :math:`|\\lambda|_{max}` of the closed loop's Jacobian :math:`\\partial f/\\partial x`
    at the initial state the message suggests :math:`dt \\approx 2/|\\lambda|_{max}`
    (Hairer & Wanner, *Solving ODEs II*, §IV.2). ``""`` when dt is already inside."""
    try:
        J = np.asarray(jacobian(), float)
        lam = float(np.max(np.abs(np.linalg.eigvals(J)))) if np.all(np.isfinite(J)) else math.nan
    except Exception:  # the hint is a courtesy: a law that cannot be linearised gives none
        return ""
    if not math.isfinite(lam) or lam * dt < 2.5:
        return ""
    return (f"the fastest closed-loop eigenvalue at x0 has |λ| ≈ {lam:.3g} 1/s and RK4 needs "
            f"dt·|λ| ≲ 2.8: try dt = {2.0 / lam:.2g} s")
