"""The result of a closed-loop run: time-major arrays and views on them, or (a batch
reduced on the fly) the per-member summary of the run."""

from __future__ import annotations

import math
import os
import pathlib
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._deprecated import warn_moved
from ..errors import ParameterError
from ..kernel import jit, memo

if TYPE_CHECKING:
    import pandas
    import xarray
    from matplotlib.figure import Figure

    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["SimulationResult", "SimulationSummary", "Reduction", "Deferred"]


class Deferred:
    """A value of a :class:`SimulationResult` field computed on first access:
    ``Deferred(fn)`` in place of the array, ``fn()`` called once when the field is read
    (e.g. the reference sampled at every stored time, which a run whose reference samples
    are never read does not pay for)."""

    __slots__ = ("fn",)

    def __init__(self, fn: Any) -> None:
        self.fn = fn


class _Lazy:
    """A dataclass field that takes an array, None or a :class:`Deferred` (evaluated and
    kept at the first read): reading it always gives the array (or None)."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = "_" + name

    def __get__(self, obj: Any, objtype: type | None = None) -> Any:
        if obj is None:  # the class attribute: the field's default
            return None
        v = obj.__dict__.get(self.slot)
        if isinstance(v, Deferred):
            v = obj.__dict__[self.slot] = v.fn()
        return v

    def __set__(self, obj: Any, value: Any) -> None:
        obj.__dict__[self.slot] = value


@dataclass(frozen=True, eq=False, kw_only=True)
class _Run:
    """What a result and a summary tell of their run (keyword-only fields)."""

    robot: RobotModel | None = None
    controller: Controller | None = None
    method: str = "rk4"
    backend: str = "numpy"
    #: why the run is not on the compiled path ("" when it is): the part and the reason
    #: (on it, with hardware parts on the 2R: why not in the 2R lane loop)
    backend_reason: str = ""
    dt: float | None = None
    wall_time: float = float("nan")
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True, eq=False)
class SimulationResult(_Run):
    """A closed-loop trajectory, time-major: arrays of shape ``(T, *batch, k)``.

    Attributes
    ----------
    t : (T,)
        Sample times [s].
    q, dq : (T, *batch, n)
        Joint positions [rad or m] and velocities.
    z : (T, *batch, state_size)
        The controller's internal state (integral of the error, adaptive estimates, …).
    tau : (T, *batch, n)
        The commanded torque at each sample.
    q_d, dq_d, e, de : (T, *batch, n) or None
        The joint reference and the errors :math:`e = q_d - q`, :math:`\\dot e` (laws
        with a joint-space reference; ``e`` and ``de`` are formed on first use, so a
        large batch whose errors are never read does not pay for them).
    p, dp, p_d, dp_d : (T, *batch, m) or None
        End-effector position and velocity and the Cartesian reference (laws with a
        task-space reference, where ``e = p_d - p``).
    extras : dict
        Further recorded signals (e.g. ``contact_force``) and notes.
    warnings : list of str
        Events the run reported instead of failing (e.g. a damped inverse near a
        singularity, with the time), and the failure of a run kept with
        ``on_failure="keep"``.
    record_every : int
        Every how many integration steps a sample was stored (``dt`` is the step).
    diverged, t_diverged : (*batch,)
        Which members failed (state or torque non-finite or beyond a bound) and when
        (NaN for members that ran to the end); a failed member's samples from its failure
        on are NaN.
    q_measured, dq_measured : (T, *batch, n) or None
        What the law saw with a ``sensor`` (the last sample's measurement, held): the
        measured :math:`\\hat q` and the velocity estimate; ``q``, ``dq`` stay the true
        state. ``tau`` is then the applied torque, ``tau_commanded`` the (delayed) command
        of a sampled controller before the actuator (None for a continuous law).
    saturated_time : (*batch, n) or None
        Per member and joint, the time [s] the applied torque differed from the command
        (an ``actuator``'s limits active; zeros without one).
    limit_torque : (T, *batch, n) or None
        The torque of the ``joint_limits`` stops at each sample (None without them).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    z: NDArray[np.float64]
    tau: NDArray[np.float64]
    # the reference and task-space signals may be given as Deferred (sampled on first read)
    q_d: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    dq_d: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    p: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    dp: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    p_d: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    dp_d: NDArray[np.float64] | None = _Lazy()  # type: ignore[assignment]
    extras: dict[str, Any] = field(default_factory=dict)
    record_every: int = 1
    diverged: NDArray[np.bool_] | None = None
    t_diverged: NDArray[np.float64] | None = None
    q_measured: NDArray[np.float64] | None = None
    dq_measured: NDArray[np.float64] | None = None
    tau_commanded: NDArray[np.float64] | None = None
    saturated_time: NDArray[np.float64] | None = None
    limit_torque: NDArray[np.float64] | None = None

    def __getstate__(self) -> dict[str, Any]:
        """The fields for pickling, :class:`Deferred` ones evaluated (their functions are
        closures)."""
        for name in _LAZY:
            getattr(self, name)
        return dict(self.__dict__)

    @cached_property
    def e(self) -> NDArray[np.float64] | None:
        """:math:`e = q_d - q` (joint reference) or :math:`p_d - p` (task reference)."""
        if self.q_d is not None:
            return self.q_d - self.q
        return None if self.p_d is None else self.p_d - self.p

    @cached_property
    def de(self) -> NDArray[np.float64] | None:
        """:math:`\\dot e = \\dot q_d - \\dot q` (joint) or :math:`\\dot p_d - \\dot p` (task)."""
        if self.dq_d is not None:
            return self.dq_d - self.dq
        return None if self.dp_d is None else self.dp_d - self.dp

    # -- summaries -----------------------------------------------------------------
    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.q.shape[1:-1]

    def _err(self) -> NDArray[np.float64]:
        if self.e is None:
            raise ParameterError(
                "result: expected a run of a law with a reference (law.reference), got one "
                f"without ({type(self.controller).__name__}), so it has no tracking error"
            )
        return self.e

    def error_norm(self) -> NDArray[np.float64]:
        """:math:`\\|e(t)\\|_2`, shape ``(T, *batch)``."""
        return np.linalg.norm(self._err(), axis=-1)

    def final_error(self) -> NDArray[np.float64]:
        """:math:`\\|e(t_f)\\|_2`, shape ``batch``."""
        return self.error_norm()[-1]

    def rms_error(self) -> NDArray[np.float64]:
        """Root-mean-square of :math:`\\|e(t)\\|_2` over the run (trapezoidal), shape ``batch``."""
        en = self.error_norm()
        if self.t.shape[0] < 2:
            return en[-1]
        span = self.t[-1] - self.t[0]
        return np.sqrt(np.trapezoid(en**2, self.t, axis=0) / span)

    def peak_torque(self) -> NDArray[np.float64]:
        """:math:`\\max_t |\\tau_i(t)|` per joint, shape ``(*batch, n)``."""
        return np.abs(self.tau).max(axis=0)

    def member(self, index: int | slice | tuple[int | slice, ...]) -> SimulationResult:
        """One member (or a sub-batch) of a batched run, e.g. ``result.member(3)``."""
        idx = (slice(None),) + (index if isinstance(index, tuple) else (index,))
        kw = {}
        for name in ("q", "dq", "z", "tau", "q_d", "dq_d", "p", "dp", "p_d", "dp_d",
                     "q_measured", "dq_measured", "tau_commanded", "limit_torque"):
            a = getattr(self, name)
            kw[name] = None if a is None else a[idx]
        extras = {
            k: (v[idx] if isinstance(v, np.ndarray) and v.ndim >= 2 + len(self.batch_shape) else v)
            for k, v in self.extras.items()
        }
        flags = {k: None if getattr(self, k) is None else getattr(self, k)[index]
                 for k in ("diverged", "t_diverged", "saturated_time")}
        return SimulationResult(
            t=self.t, robot=self.robot, controller=self.controller, method=self.method,
            backend=self.backend, backend_reason=self.backend_reason, dt=self.dt,
            wall_time=self.wall_time, extras=extras, warnings=list(self.warnings),
            record_every=self.record_every, **flags, **kw,
        )

    def summary(self) -> dict[str, float]:
        """Final and RMS error norms, peak torque and wall time (single runs), as plain floats."""
        out = {"wall_time": float(self.wall_time)}
        if self.e is not None:
            out["final_error"] = float(np.max(self.final_error()))
            out["rms_error"] = float(np.max(self.rms_error()))
        out["peak_torque"] = float(np.max(self.peak_torque()))
        return out

    # -- views ---------------------------------------------------------------------
    def plot(self, fig: Figure | None = None, ax: Any = None) -> Figure:
        """Deprecated: :func:`roboctrl.plot.plot_result` draws the joint positions against
        the reference, the errors and the torques."""
        from ..plot.timeseries import plot_result  # the deprecation shim (tests/test_layers.py)

        warn_moved("SimulationResult.plot()", "roboctrl.plot.plot_result(result)")
        return plot_result(self, fig=fig, ax=ax)

    def animate(self, path: str | os.PathLike[str], **kw: Any) -> pathlib.Path:
        """Write the run as an interactive animation, one self-contained HTML file (the arm
        in 3-D, play/pause and a time slider, the end-effector trace, the contact force):
        :func:`roboctrl.simulation.viewer.write_animation`, whose keywords ``kw`` are."""
        from .viewer import write_animation

        return write_animation(self, path, **kw)

    def to_dataframe(self) -> pandas.DataFrame:
        """A long-format :class:`pandas.DataFrame`: one row per sample (and member of a
        batch, its index in the column ``member``); see :mod:`roboctrl.simulation.tables`."""
        from .tables import result_dataframe

        return result_dataframe(self)

    def to_xarray(self) -> xarray.Dataset:
        """An :class:`xarray.Dataset` on ``time``, the batch (``member``) and the component
        (``joint``, ``task``, ``state``), with units; see :mod:`roboctrl.simulation.tables`."""
        from .tables import result_xarray

        return result_xarray(self)

    def __repr__(self) -> str:
        from .tables import result_repr

        return result_repr(self)

    def _repr_html_(self) -> str:
        from .tables import result_html

        return result_html(self)


_LAZY = ("q_d", "dq_d", "p", "dp", "p_d", "dp_d")


@dataclass(frozen=True, eq=False)
class SimulationSummary(_Run):
    """A run reduced on the fly (``simulate(..., summary_only=True)``): per member, the
    final sample and the extremes of the run, no trajectory.

    The reductions run over every integration step. With :math:`\\|e(t)\\|_2` the error
    norm of :meth:`SimulationResult.error_norm`: ``e_final`` :math:`= \\|e(t_f)\\|`,
    ``e_max`` :math:`= \\max_t \\|e(t)\\|`, ``e_rms`` :math:`= (\\frac1{t_f}\\int_0^{t_f}
    \\|e\\|^2 dt)^{1/2}` (trapezoidal), ``tau_peak`` :math:`= \\max_t |\\tau_i(t)|`. A failed
    member (``diverged``) has NaN in all of them.

    Attributes
    ----------
    t_final : float
    q, dq, z, tau : (*batch, ·)
        The final sample.
    e_final, e_max, e_rms : (*batch,) or None
        None for a law without a reference.
    tau_peak : (*batch, n)
    diverged, t_diverged : (*batch,)
    saturated_time : (*batch, n) or None
        The time [s] each joint's applied torque differed from the command.
    """

    t_final: float
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    z: NDArray[np.float64]
    tau: NDArray[np.float64]
    tau_peak: NDArray[np.float64]
    diverged: NDArray[np.bool_]
    t_diverged: NDArray[np.float64]
    e_final: NDArray[np.float64] | None = None
    e_max: NDArray[np.float64] | None = None
    e_rms: NDArray[np.float64] | None = None
    saturated_time: NDArray[np.float64] | None = None

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.q.shape[:-1]

    def _need(self, a: NDArray[np.float64] | None) -> NDArray[np.float64]:
        if a is None:
            raise ParameterError(
                "summary: expected a run of a law with a reference (law.reference), got one "
                f"without ({type(self.controller).__name__}), so it has no tracking error"
            )
        return a

    def final_error(self) -> NDArray[np.float64]:
        """:math:`\\|e(t_f)\\|_2`, shape ``batch``."""
        return self._need(self.e_final)

    def max_error(self) -> NDArray[np.float64]:
        """:math:`\\max_t \\|e(t)\\|_2`, shape ``batch``."""
        return self._need(self.e_max)

    def rms_error(self) -> NDArray[np.float64]:
        """Root-mean-square of :math:`\\|e(t)\\|_2` over the run, shape ``batch``."""
        return self._need(self.e_rms)

    def peak_torque(self) -> NDArray[np.float64]:
        """:math:`\\max_t |\\tau_i(t)|` per joint, shape ``(*batch, n)``."""
        return self.tau_peak

    def summary(self) -> dict[str, float]:
        """The worst member's final and RMS error, peak torque, and the wall time."""
        out = {"wall_time": float(self.wall_time)}
        if self.e_final is not None:
            out["final_error"] = float(np.max(self.e_final))
            out["rms_error"] = float(np.max(self.e_rms))
        out["peak_torque"] = float(np.max(self.tau_peak))
        return out

    def __repr__(self) -> str:
        from .tables import result_repr

        return result_repr(self)

    def _repr_html_(self) -> str:
        from .tables import result_html

        return result_html(self)


def _fold(X, U, r, t, peak, e2max, e2int, t_prev, e_prev, e_final, last):
    """Fold a chunk of finite samples into the reductions of :class:`Reduction`: per member
    ``j`` of ``X`` (T, m, nx), ``U`` (T, m, n) at the times ``t`` against the reference
    samples ``r`` (T, k) of its first k coordinates, :math:`\\max_t |u_i|`, with
    :math:`\\epsilon(t) = \\|r(t) - q(t)\\|^2` its maximum, its trapezoidal integral (joined
    to the member's previous sample ``t_prev``, ``e_prev`` when there is one) and, at the
    ``last`` chunk, its final value: the numpy reductions of ``Reduction.__call__``, in one
    pass over the samples in memory order (time, then member). The samples are finite (a
    chunk with a failed member, whose blanked samples are NaN, is folded by numpy, whose
    maximum keeps a NaN where this one's comparison would skip it)."""
    T, m, n, k = X.shape[0], X.shape[1], U.shape[2], r.shape[1]
    for i in range(T):
        dt = t[i] - t[i - 1] if i > 0 else 0.0
        for j in range(m):
            for c in range(n):
                a = abs(U[i, j, c])
                if a > peak[j, c]:
                    peak[j, c] = a
            e = 0.0
            for c in range(k):
                d = r[i, c] - X[i, j, c]
                e += d * d
            if e > e2max[j]:
                e2max[j] = e
            if i > 0:
                e2int[j] += 0.5 * (e + e_prev[j]) * dt
            elif not math.isnan(t_prev[j]):  # the trapezoid joining the previous chunk
                e2int[j] += 0.5 * (e_prev[j] + e) * (t[0] - t_prev[j])
            e_prev[j] = e
    for j in range(m):
        t_prev[j] = t[T - 1]
        if last:
            e_final[j] = e_prev[j]


class Reduction:
    """The per-member reductions of :class:`SimulationSummary`, folded in chunk by chunk.

    ``reduction(members, steps, X, U, fail)`` takes time-major samples ``X`` (T, m, nx),
    ``U`` (T, m, n) of the members ``members`` (a slice) at the integration steps ``steps``
    (consecutive chunks of a member arrive in time order) and ``fail``, each member's failed
    step or -1: samples from the failure on count as NaN. ``error(t, X, members)`` gives
    the tracking error (T, m, k), or is None. Chunks of disjoint members may be folded in
    from several threads at once. A chunk without a failed member, under a joint-space
    reference shared by every member (``error.reference(t)``, its samples computed once
    for the chunks' common steps), is folded in by one compiled pass (:func:`_fold`);
    the others by numpy. A loop that reduces the whole run itself (the 2R lane loop) hands
    over its reductions at once instead (:meth:`take`).
    """

    def __init__(self, B: int, nx: int, n: int, steps: int, dt: float,
                 error: Any = None) -> None:
        self.steps, self.dt, self.error = steps, dt, error
        self.x, self.u = np.full((B, nx), np.nan), np.full((B, n), np.nan)
        self.peak = np.zeros((B, n))
        self.e2 = {k: np.zeros(B) for k in ("max", "int", "final")}
        self.prev = np.full((2, B), np.nan)  # the time and |e|² of a member's last sample
        self._samples: tuple[Any, Any] = (None, None)  # (steps key, reference samples)

    def __call__(self, members: slice, steps: NDArray[np.int64], X: NDArray[np.float64],
                 U: NDArray[np.float64], fail: NDArray[np.int64]) -> None:
        failed = bool(np.any(fail >= 0))
        if failed:
            after = steps[:, None] >= np.where(fail >= 0, fail, self.steps + 1)[None, :]
            X[after], U[after] = np.nan, np.nan
        last = steps[-1] == self.steps
        if last:
            self.x[members], self.u[members] = X[-1], U[-1]
        r = None if failed or self.error is None else self._reference(steps)
        if r is not None and self.error is not None:
            # one compiled pass over the chunk (the numpy reductions below, in one loop)
            t = steps * self.dt
            m = members
            memo("roboctrl.simulation.result.fold", lambda: jit(_fold, nogil=True))(
                X, U, r, t, self.peak[m], self.e2["max"][m], self.e2["int"][m],
                self.prev[0, m], self.prev[1, m], self.e2["final"][m], bool(last))
            return
        peak = self.peak[members]
        np.maximum(peak, np.abs(U).max(axis=0), out=peak)
        if self.error is None:
            return
        t = steps * self.dt
        e = self.error(t, X, members)
        en2 = np.einsum("tmk,tmk->tm", e, e)
        mx = self.e2["max"][members]
        np.maximum(mx, en2.max(axis=0), out=mx)
        area = 0.5 * ((en2[1:] + en2[:-1]) * np.diff(t)[:, None]).sum(axis=0)
        t0, e0 = self.prev[:, members]
        join = 0.5 * (e0 + en2[0]) * (t[0] - t0)
        self.e2["int"][members] += area + np.where(np.isnan(t0), 0.0, join)
        self.prev[0, members], self.prev[1, members] = t[-1], en2[-1]
        if last:
            self.e2["final"][members] = en2[-1]

    def _reference(self, steps: NDArray[np.int64]) -> NDArray[np.float64] | None:
        """The samples (T, k) of a joint-space reference shared by every member at
        ``steps`` (the error's ``reference``; chunks of members share their steps, so they
        are computed once), or None: no such reference, or a batched one."""
        sample = getattr(self.error, "reference", None)
        if sample is None:
            return None
        key = (len(steps), int(steps[0]), int(steps[-1]))
        kept, r = self._samples  # one read: another thread may replace the pair
        if kept != key:
            r = np.asarray(sample(steps * self.dt), dtype=float)
            r = np.ascontiguousarray(r) if r.ndim == 2 else None
            self._samples = (key, r)
        return r

    def take(self, x: NDArray[np.float64], u: NDArray[np.float64],
             folded: NDArray[np.float64], fail: NDArray[np.int64]) -> None:
        """The reductions of a loop that folded the whole run in itself: every member's
        final sample ``x`` (B, nx), ``u`` (B, n) and ``folded`` (B, n + 3): the peak
        :math:`|u_i|`, then the maximum, trapezoidal integral and final value of
        :math:`\\|e\\|^2`, over every step. A failed member (``fail`` ≥ 0) gets NaN in all
        of them, as its samples from the failure on count as NaN."""
        n = self.u.shape[1]
        self.x[:], self.u[:], self.peak[:] = x, u, folded[:, :n]
        for i, k in enumerate(("max", "int", "final")):
            self.e2[k][:] = folded[:, n + i]
        bad = fail >= 0
        for a in (self.x, self.u, self.peak, *self.e2.values()):
            a[bad] = np.nan

    def summary(self, batch: tuple[int, ...], n: int, **kw: Any) -> SimulationSummary:
        """The :class:`SimulationSummary` of the folded run (``kw``: its other fields)."""
        x = self.x.reshape(batch + self.x.shape[-1:])
        span = self.steps * self.dt
        errors = {}
        if self.error is not None:
            rms = np.sqrt(self.e2["int"] / span) if self.steps else np.sqrt(self.e2["final"])
            errors = {k: np.sqrt(self.e2[w]).reshape(batch) for k, w in
                      (("e_final", "final"), ("e_max", "max"))}
            errors["e_rms"] = rms.reshape(batch)
        return SimulationSummary(
            t_final=span, q=x[..., :n], dq=x[..., n:2 * n], z=x[..., 2 * n:],
            tau=self.u.reshape(batch + (n,)), tau_peak=self.peak.reshape(batch + (n,)),
            **errors, **kw)
