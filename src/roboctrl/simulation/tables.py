"""A run as tables: the short summary a notebook or a prompt shows, and the trajectory as a
:class:`pandas.DataFrame` or an :class:`xarray.Dataset` (a batch's index a column or a
dimension).

The summary of a run (:func:`summary_rows`) names the robot, the law, the backend, the
duration, the batch shape and, with their units, the final and RMS tracking-error norms
:math:`\\|e(t_f)\\|_2`, :math:`(\\frac1{t_f}\\int_0^{t_f}\\|e\\|_2^2\\,dt)^{1/2}` (the worst member
of a batch) and the peak torque :math:`\\max_{t,i}|\\tau_i(t)|` (formulary §10, the figures of
a comparison of laws).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .._display import NOT_APPLICABLE, html_table, number
from .._optional import require

if TYPE_CHECKING:
    import pandas
    import xarray

    from .result import SimulationResult, SimulationSummary

__all__ = ["summary_rows", "result_repr", "result_html", "result_dataframe", "result_xarray",
           "joint_units", "summary_units"]

#: the time series exported, per joint unless named in _COMPONENT (optional ones by getattr)
SERIES = ("q", "dq", "tau", "q_d", "dq_d", "e", "de", "p", "dp", "p_d", "dp_d", "z",
          "q_measured", "dq_measured", "tau_commanded", "limit_torque")
#: the per-member values exported (one value, or one per joint)
MEMBER_FIELDS = ("diverged", "t_diverged", "saturated_time")
_TASK = {"p", "dp", "p_d", "dp_d"}
#: the columns of a single run's table (the historical CSV layout comes first)
_FRAME = ("q", "dq", "tau", "q_d", "e", "p", "p_d", "z", "q_measured", "dq_measured",
          "tau_commanded", "limit_torque")


def _mixed(kinds: set, revolute: str, prismatic: str) -> str:
    if kinds == {"R"}:
        return revolute
    if kinds == {"P"}:
        return prismatic
    return f"{revolute} or {prismatic}" if kinds else ""


def joint_units(robot: Any) -> dict[str, str]:
    """Units of the joint quantities of ``robot`` (from its ``joint_types``): position,
    velocity and torque (``rad``, ``rad/s``, ``N·m`` for revolute joints; ``m``, ``m/s``,
    ``N`` for prismatic ones; both named for a mixed arm)."""
    kinds = set(getattr(robot, "joint_types", ()) or ())
    return {"position": _mixed(kinds, "rad", "m"), "velocity": _mixed(kinds, "rad/s", "m/s"),
            "torque": _mixed(kinds, "N·m", "N")}


def _units(result: Any) -> dict[str, str]:
    """The unit of each exported series."""
    u = joint_units(result.robot)
    out = {k: u["position"] for k in ("q", "q_d", "q_measured")}
    out.update({k: u["velocity"] for k in ("dq", "dq_d", "dq_measured")})
    out.update({k: u["torque"] for k in ("torque", "tau", "tau_commanded", "limit_torque")})
    out.update({"p": "m", "p_d": "m", "dp": "m/s", "dp_d": "m/s", "t": "s", "z": "",
                "t_diverged": "s", "saturated_time": "s", "diverged": ""})
    ref = getattr(result.controller, "reference", None)
    joint_ref = getattr(result, "q_d", None) is not None or (
        getattr(result, "p_d", None) is None and getattr(ref, "space", "joint") == "joint")
    out["e"] = out["q"] if joint_ref else "m"
    out["de"] = out["dq"] if joint_ref else "m/s"
    out["error"] = out["e"] if (joint_ref or getattr(result, "p_d", None) is not None or
                                getattr(result, "e_final", None) is not None) else ""
    return out


def _name(obj: Any) -> str:
    if obj is None:
        return NOT_APPLICABLE
    return str(getattr(obj, "name", None) or type(obj).__name__)


def _errors(result: Any) -> tuple[Any, Any]:
    """(final, RMS) error norm of the worst member, or (None, None) without a reference."""
    if not hasattr(result, "e"):  # a SimulationSummary: the reductions of the run
        if result.e_final is None:
            return None, None
        return np.nanmax(result.e_final), np.nanmax(result.e_rms)
    if result.e is None:
        return None, None
    with np.errstate(all="ignore"):
        return np.nanmax(result.final_error()), np.nanmax(result.rms_error())


def _duration(result: Any) -> float:
    t_final = getattr(result, "t_final", None)
    return float(t_final) if t_final is not None else float(result.t[-1] - result.t[0])


def summary_rows(result: SimulationResult | SimulationSummary) -> list[tuple[str, str]]:
    """(quantity, value with its unit) rows of a run: robot, law, backend, duration, batch
    shape, final and RMS error norms (the worst member; "—" without a reference), peak
    torque, the seconds an actuator clipped (when it did), failed members and warnings.
    No arrays."""
    u = _units(result)
    final, rms = _errors(result)
    batch = tuple(result.batch_shape)
    worst = " (worst member)" if batch else ""
    with np.errstate(all="ignore"):
        peak = np.nanmax(result.peak_torque()) if np.size(result.peak_torque()) else None
    rows = [("robot", _name(result.robot)), ("law", _name(result.controller)),
            ("backend", f"{result.backend} ({result.method}"
                        + (f", dt = {number(result.dt, 3, 's')})" if result.dt else ")")),
            ("duration", number(_duration(result), 4, "s")),
            ("batch", "single run" if not batch else f"{batch} ({int(np.prod(batch))} members)"),
            (f"final ‖e‖{worst}", number(final, 4, u["error"])),
            (f"RMS ‖e‖{worst}", number(rms, 4, u["error"])),
            (f"peak |τ|{worst}", number(peak, 4, u["torque"]))]
    sat = getattr(result, "saturated_time", None)
    if sat is not None and np.size(sat) and np.any(np.asarray(sat) > 0):  # an actuator clipped
        per_joint = np.max(np.asarray(sat).reshape(-1, np.shape(sat)[-1]), axis=0)
        rows.append((f"saturated time per joint{worst}",
                     ", ".join(number(x, 3, "s") for x in per_joint)))
    diverged = getattr(result, "diverged", None)
    if diverged is not None and np.any(diverged):
        rows.append(("failed members", f"{int(np.sum(diverged))} of {max(1, np.size(diverged))}"))
    if result.warnings:
        rows.append(("warnings", str(len(result.warnings))))
    return rows


def result_repr(result: SimulationResult | SimulationSummary) -> str:
    """One line: the class, then the summary rows (``law=…, final ‖e‖=… rad, …``)."""
    cells = ", ".join(f"{k.replace(' (worst member)', '')}={v}" for k, v in summary_rows(result))
    return f"{type(result).__name__}({cells})"


def result_html(result: SimulationResult | SimulationSummary) -> str:
    """The summary rows as an HTML table (a notebook's display of a run)."""
    notes = [f"warning: {w}" for w in result.warnings[:3]]
    return html_table(["quantity", "value"], summary_rows(result), title=type(result).__name__,
                      notes=notes)


def _series(result: Any) -> dict[str, np.ndarray]:
    """The time series present, each (T, *batch, k)."""
    out = {}
    for name in SERIES:
        a = getattr(result, name, None)
        if isinstance(a, np.ndarray) and a.ndim >= 2 and a.shape[-1] > 0:
            out[name] = a
    return out


def _batch_names(batch: tuple[int, ...]) -> list[str]:
    return ["member"] if len(batch) == 1 else [f"member_{i}" for i in range(len(batch))]


def result_dataframe(result: SimulationResult) -> pandas.DataFrame:
    """A long-format :class:`pandas.DataFrame`, one row per sample and member: a batch's
    index in the column ``member`` (``member_0``, ``member_1``, … for a batch of several
    axes), then ``t`` and one column per component (``q1``, ``q2``, ``tau1``, …); each
    column's unit in ``frame.attrs["units"]``."""
    pd = require("pandas", "SimulationResult.to_dataframe")
    batch = tuple(result.batch_shape)
    T = result.t.shape[0]
    B = int(np.prod(batch)) if batch else 1
    cols: dict[str, np.ndarray] = {}
    if batch:
        for name, idx in zip(_batch_names(batch), np.indices(batch).reshape(len(batch), -1)):
            cols[name] = np.repeat(idx, T)
    cols["t"] = np.tile(result.t, B)
    series = _series(result)
    for name in _FRAME:
        a = series.get(name)
        if a is None:
            continue
        flat = np.moveaxis(a, 0, -2).reshape(B * T, a.shape[-1])  # (*batch, T, k) → (B·T, k)
        for i in range(a.shape[-1]):
            cols[f"{name}{i + 1}"] = flat[:, i]
    frame = pd.DataFrame(cols)
    units = _units(result)  # per column in ``attrs`` (the CSV keeps its plain header)
    frame.attrs["units"] = {c: units.get(c.rstrip("0123456789"), "") for c in cols
                            if not c.startswith("member")}
    return frame


def result_xarray(result: SimulationResult) -> xarray.Dataset:
    """An :class:`xarray.Dataset`: each series on the dimensions ``time``, the batch's
    (``member`` or ``member_0``, ``member_1``, …) and its component (``joint``, ``task``,
    ``state``); the per-member flags (``diverged``, ``t_diverged``, …) on the batch's; each
    variable's unit in ``attrs["units"]``, the run's robot, law and backend in the
    dataset's ``attrs``."""
    xr = require("xarray", "SimulationResult.to_xarray")
    batch = tuple(result.batch_shape)
    bdims = _batch_names(batch) if batch else []
    units = _units(result)
    joint_ref = result.q_d is not None
    data = {}
    for name, a in _series(result).items():
        comp = ("task" if name in _TASK or (name in ("e", "de") and not joint_ref) else
                "state" if name == "z" else "joint")
        data[name] = (("time", *bdims, comp), a, {"units": units.get(name, "")})
    for name in MEMBER_FIELDS:
        a = getattr(result, name, None)
        if a is None:
            continue
        a = np.asarray(a)
        dims = tuple(bdims) + (("joint",) if a.ndim > len(bdims) else ())
        data[name] = (dims, a, {"units": units.get(name, "")})
    coords: dict[str, Any] = {"time": ("time", result.t, {"units": "s"})}
    coords.update({d: np.arange(k) for d, k in zip(bdims, batch)})
    n = result.q.shape[-1]
    coords["joint"] = np.arange(1, n + 1)
    attrs = {"robot": _name(result.robot), "law": _name(result.controller),
             "backend": result.backend, "method": result.method}
    return xr.Dataset(data, coords=coords, attrs=attrs)


def summary_units(result: Any) -> dict[str, str]:
    """The unit of each entry of ``result.summary()`` (wall time, errors, peak torque) and of
    the per-joint saturated time."""
    u = _units(result)
    return {"wall_time": "s", "final_error": u["error"], "rms_error": u["error"],
            "peak_torque": u["torque"], "saturated_time": "s"}
