"""Figures for environment interaction: contact signals, constraints, force loops, hybrid runs.

Every function takes ``fig=None`` (or ``ax=None``) and returns the
:class:`matplotlib.figure.Figure`; nothing is shown.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..errors import ParameterError
from .timeseries import new_figure

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..analysis.force import ForceLoop
    from ..control.interaction import HybridForceMotion
    from ..simulation.result import SimulationResult

__all__ = ["plot_contact", "plot_constraint", "plot_force_step", "plot_hybrid"]


def _flat(a):
    a = np.asarray(a)
    return a.reshape(a.shape[0], -1)


def plot_contact(result: SimulationResult, fig: Figure | None = None, *,
                 ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """Contact force components and penetration against time (``result.extras``)."""
    ex = result.extras
    if "contact_force" not in ex:
        raise ParameterError("plot_contact: expected a run with contact signals (simulate(..., "
                             "environment=...)), got one without 'contact_force'")
    fig, axes = new_figure(2, 1, fig=fig, figsize=(6.4, 4.4), sharex=True, ax=ax)
    t = result.t
    F = _flat(ex["contact_force"])
    for j in range(F.shape[1]):
        axes[0, 0].plot(t, F[:, j], lw=1.2, label=f"$F_{{c,{j + 1}}}$")
    axes[0, 0].set_ylabel("contact force [N]")
    axes[0, 0].legend(loc="best", fontsize="small")
    axes[1, 0].plot(t, 1e3 * _flat(ex["penetration"]), lw=1.2)
    axes[1, 0].axhline(0.0, color="0.5", lw=0.8)
    axes[1, 0].set_ylabel("penetration [mm]")
    axes[1, 0].set_xlabel("t [s]")
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
    return fig


def plot_constraint(result: SimulationResult, fig: Figure | None = None, *,
                    ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """:math:`\\|h(q(t))\\|` (log scale) and the multipliers :math:`\\lambda(t)`."""
    ex = result.extras
    fig, axes = new_figure(2, 1, fig=fig, figsize=(6.4, 4.4), sharex=True, ax=ax)
    t = result.t
    viol = np.maximum(_flat(ex["constraint_violation"]), 1e-18)
    axes[0, 0].semilogy(t, viol, lw=1.2)
    axes[0, 0].set_ylabel(r"$\|h(q)\|$")
    lam = _flat(ex["lambda"])
    for j in range(lam.shape[1]):
        axes[1, 0].plot(t, lam[:, j], lw=1.2, label=rf"$\lambda_{j + 1}$")
    axes[1, 0].set_ylabel(r"$\lambda$")
    axes[1, 0].set_xlabel("t [s]")
    axes[1, 0].legend(loc="best", fontsize="small")
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
    return fig


def plot_force_step(
    loop: ForceLoop, t: ArrayLike, F_d: float = 1.0, ax: Axes | None = None, **values: float
) -> Figure:
    """Step responses :math:`F_c(t)` and :math:`F_e(t)` of a
    :class:`~roboctrl.analysis.force.ForceLoop`, with the final-value-theorem level
    when the loop is asymptotically stable."""
    if ax is None:
        fig, axes = new_figure(1, 1, figsize=(6.4, 3.0))
        ax = axes[0, 0]
    else:
        fig = ax.figure
    tt, fc = loop.step_response(t, F_d=F_d, which="W", **values)
    _, fe = loop.step_response(t, F_d=F_d, which="We", **values)
    ax.plot(tt, fc, lw=1.2, label="$F_c$")
    ax.plot(tt, fe, lw=1.2, label="$F_e = F_d - F_c$")
    ax.axhline(F_d, color="0.3", ls="--", lw=0.8, label="$F_d$")
    st = loop.stability(**values)
    if st["stable"]:
        ax.axhline(loop.steady_state_error(F_d, **values), color="C3", ls=":", lw=1.0,
                   label=r"$F_{e,\infty}$ (FVT)")
    ax.set_title(st["verdict"], fontsize="small")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3)
    return fig


def plot_hybrid(result: SimulationResult, law: HybridForceMotion, fig: Figure | None = None,
                *, ax: Axes | Sequence[Axes] | None = None) -> Figure:
    """A hybrid run: the end-effector path against the surface, and the normal force vs
    :math:`f_d`."""
    env = law.environment
    fig, axes = new_figure(1, 2, fig=fig, figsize=(9.0, 3.4), ax=ax)
    p = law.model.forward_kinematics(result.q)
    a0, a1 = axes[0, 0], axes[0, 1]
    a0.plot(p[:, 0], p[:, 1], lw=1.4, label="end effector")
    span = np.ptp(p, axis=0).max() + 0.2
    ends = env.point + np.outer([-span, span], env.tangent)
    a0.plot(ends[:, 0], ends[:, 1], color="0.3", lw=2.0, label="surface")
    a0.set_aspect("equal", adjustable="datalim")
    a0.set_xlabel("x [m]")
    a0.set_ylabel("y [m]")
    a0.legend(loc="best", fontsize="small")
    f = result.extras["contact_force"] @ env.normal
    a1.plot(result.t, f, lw=1.2, label="normal force $f$")
    a1.axhline(law.f_d, color="0.3", ls="--", lw=0.8, label="$f_d$")
    a1.set_xlabel("t [s]")
    a1.set_ylabel("force [N]")
    a1.legend(loc="best", fontsize="small")
    for a in (a0, a1):
        a.grid(True, alpha=0.3)
    return fig
