"""The result of a closed-loop run: time-major arrays and views on them."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .._deprecated import warn_moved
from .._optional import require
from ..errors import DimensionError, ParameterError

if TYPE_CHECKING:
    import pandas
    from matplotlib.figure import Figure

    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["SimulationResult"]


@dataclass(frozen=True, eq=False)
class SimulationResult:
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
        singularity, with the time).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    z: NDArray[np.float64]
    tau: NDArray[np.float64]
    robot: RobotModel | None = None
    controller: Controller | None = None
    method: str = "rk4"
    backend: str = "numpy"
    #: why the run is not on the compiled path ("" when it is): the part and the reason
    backend_reason: str = ""
    dt: float | None = None
    wall_time: float = float("nan")
    q_d: NDArray[np.float64] | None = None
    dq_d: NDArray[np.float64] | None = None
    p: NDArray[np.float64] | None = None
    dp: NDArray[np.float64] | None = None
    p_d: NDArray[np.float64] | None = None
    dp_d: NDArray[np.float64] | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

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
        for name in ("q", "dq", "z", "tau", "q_d", "dq_d", "p", "dp", "p_d", "dp_d"):
            a = getattr(self, name)
            kw[name] = None if a is None else a[idx]
        extras = {
            k: (v[idx] if isinstance(v, np.ndarray) and v.ndim >= 2 + len(self.batch_shape) else v)
            for k, v in self.extras.items()
        }
        return SimulationResult(
            t=self.t, robot=self.robot, controller=self.controller, method=self.method,
            backend=self.backend, backend_reason=self.backend_reason, dt=self.dt,
            wall_time=self.wall_time, extras=extras,
            warnings=list(self.warnings), **kw,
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
    def plot(self, fig: Figure | None = None) -> Figure:
        """Deprecated: :func:`roboctrl.plot.plot_result` draws the joint positions against
        the reference, the errors and the torques."""
        from ..plot.timeseries import plot_result  # the deprecation shim (tests/test_layers.py)

        warn_moved("SimulationResult.plot()", "roboctrl.plot.plot_result(result)")
        return plot_result(self, fig=fig)

    def to_dataframe(self) -> pandas.DataFrame:
        """A long-format :class:`pandas.DataFrame` (single runs): one row per sample."""
        pd = require("pandas", "SimulationResult.to_dataframe")
        if self.batch_shape:
            raise DimensionError(
                f"to_dataframe: expected a single run, got a batch of shape {self.batch_shape}; "
                f"select a member first, e.g. result.member(0)"
            )
        cols = {"t": self.t}
        for name in ("q", "dq", "tau", "q_d", "e", "p", "p_d", "z"):
            a = getattr(self, name)
            if a is not None:
                for i in range(a.shape[-1]):
                    cols[f"{name}{i + 1}"] = a[:, i]
        return pd.DataFrame(cols)
