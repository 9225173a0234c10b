"""The tour's section "From the formulary to the lab": the laws of the course run by a
digital controller on an imperfect 2R — sampled at :math:`T_c` with a zero-order hold,
torque limits that clip, an encoder (quantisation, noise) and the velocity estimated from
it (:mod:`roboctrl.simulation.hardware`), Coulomb friction
(:mod:`roboctrl.models.friction`), anti-windup (:class:`~roboctrl.control.PID`).

Three experiments, each against its ideal twin: PD + :math:`g(q_d)` at 1 kHz and at
100 Hz (the steady error and the limit cycle), PID under saturation with and without
anti-windup, Slotine–Li with encoder noise (the drift of :math:`\\hat a`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .tour_context import JOINT_ERROR, Context, _verdict

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..simulation.result import SimulationResult
    from .document import Section

__all__ = ["section_lab", "plot_lab_errors", "plot_windup", "plot_estimate_drift",
           "steady_error", "limit_cycle"]

#: samples drawn per line at most (a figure of 20 000-sample runs is slow to rasterise)
MAX_POINTS = 1200


def _every(res) -> slice:
    return slice(None, None, max(1, len(res.t) // MAX_POINTS))
#: the last stretch of a run over which the steady error and the limit cycle are measured [s]
TAIL = 1.0


def steady_error(res: SimulationResult, q_d: Any, tail: float = TAIL) -> np.ndarray:
    """The mean :math:`|q_d - q|` per joint over the last ``tail`` seconds."""
    k = res.t >= res.t[-1] - tail
    return np.abs(np.asarray(q_d) - res.q[k]).mean(axis=0)


def limit_cycle(res: SimulationResult, tail: float = TAIL) -> np.ndarray:
    """The peak-to-peak amplitude of :math:`q` per joint over the last ``tail`` seconds
    (0 when the joint rests)."""
    k = res.t >= res.t[-1] - tail
    return np.ptp(res.q[k], axis=0)


def plot_lab_errors(runs: dict[str, SimulationResult], q_d: Any, fig: Figure | None = None, *,
                    ax: Sequence[Axes] | None = None) -> Figure:
    """:math:`q_{d,i} - q_i(t)` of each joint (one panel each), one line per run."""
    from ..plot.timeseries import new_figure

    n = len(q_d)
    fig, axes = new_figure(n, 1, fig=fig, figsize=(6.4, 4.2), sharex=True, ax=ax)
    for name, res in runs.items():
        k = _every(res)
        for i in range(n):
            axes[i, 0].plot(res.t[k], q_d[i] - res.q[k, i], lw=1.0, label=name)
    for i in range(n):
        axes[i, 0].set_ylabel(f"$e_{i + 1}$ [rad]")
        axes[i, 0].set_yscale("symlog", linthresh=1e-3)
        axes[i, 0].grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper right", ncol=2)  # above the settled errors
    axes[-1, 0].set_xlabel("t [s]")
    return fig


def plot_windup(runs: dict[str, SimulationResult], q_d: Any, fig: Figure | None = None, *,
                ax: Sequence[Axes] | None = None, joint: int = 0) -> Figure:
    """Joint ``joint``'s :math:`q(t)` against :math:`q_d` and its integrator
    :math:`z(t) = \\int e` (the PID state), one line per run."""
    from ..plot.timeseries import new_figure

    fig, axes = new_figure(2, 1, fig=fig, figsize=(6.4, 4.2), sharex=True, ax=ax)
    for name, res in runs.items():
        k = _every(res)
        axes[0, 0].plot(res.t[k], res.q[k, joint], lw=1.0, label=name)
        axes[1, 0].plot(res.t[k], res.z[k, joint], lw=1.0, label=name)
    axes[0, 0].axhline(q_d[joint], color="k", ls="--", lw=0.8)
    axes[0, 0].set_ylabel(f"$q_{joint + 1}$ [rad]")
    axes[1, 0].set_ylabel(f"$z_{joint + 1} = \\int e_{joint + 1}$ [rad s]")
    axes[1, 0].set_xlabel("t [s]")
    for a in axes[:, 0]:
        a.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    return fig


def plot_estimate_drift(runs: dict[str, SimulationResult], a_true: Any,
                        fig: Figure | None = None, *, ax: Axes | None = None) -> Figure:
    """:math:`\\|\\hat a(t) - a\\|` of adaptive runs (the law's state is :math:`\\hat a`)."""
    from ..plot.timeseries import new_figure

    fig, axes = new_figure(1, 1, fig=fig, figsize=(6.4, 3.0), ax=ax)
    a = axes[0, 0]
    for name, res in runs.items():
        k = _every(res)
        a.plot(res.t[k], np.linalg.norm(res.z[k] - np.asarray(a_true), axis=-1), lw=1.0,
               label=name)
    a.set_yscale("log")
    a.set_xlabel("t [s]")
    a.set_ylabel(r"$\|\hat a - a\|$")
    a.grid(True, alpha=0.3)
    a.legend(fontsize=7)
    return fig


def section_lab(ctx: Context, sec: Section) -> None:
    from ..analysis import check_conditions
    from ..control import PID, PDGravityCompensation, SlotineLi
    from ..models import with_friction
    from ..simulation import Actuator, Sensor
    from ..trajectory import Sinusoid

    arm = ctx.arm
    q_d = np.array([np.pi / 4, np.pi / 6])
    q0 = np.zeros(2)
    lim = np.array([40.0, 15.0])
    counts = 4096
    step = 2 * np.pi / counts
    sec.text(
        "The laws so far ran as the formulary writes them: evaluated at every RK4 stage, "
        "on the exact q and q̇, with unbounded torques. Here a digital controller samples "
        "every T_c and holds its command (zero-order hold), the actuators clip at "
        f"τ_max = {lim.tolist()} N·m, the encoders count {counts} steps per revolution "
        f"(ρ = {step:.2e} rad) and the law differentiates them, "
        "$v_k = (\\hat q_k - \\hat q_{k-1})/T_c$.")

    # -- PD + g(q_d) at 1 kHz and at 100 Hz ---------------------------------------------------
    law = PDGravityCompensation(arm, 100.0, 20.0, q_d)
    sec.equation(law.EQUATION)
    lab = dict(actuator=Actuator(torque_limit=lim),
               sensor=Sensor(counts_per_rev=counts, velocity="difference"))
    plant = with_friction(arm, coulomb=[1.0, 0.5])
    # the formulary's sufficient condition speaks of the continuous loop only
    verdict = _verdict(check_conditions(law, arm))
    runs = {
        "ideal (continuous, exact q, q̇)": ctx.run("lab", "PD + g(q_d) ideal", law, 5.0, q0,
                                                 robot=arm, note=JOINT_ERROR, verdict=verdict),
        "1 kHz": ctx.run("lab", "PD + g(q_d) 1 kHz", law, 5.0, q0, robot=arm, note=JOINT_ERROR,
                         control_period=1e-3, **lab),
        "100 Hz": ctx.run("lab", "PD + g(q_d) 100 Hz", law, 5.0, q0, robot=arm,
                          note=JOINT_ERROR, control_period=1e-2, **lab),
        "100 Hz + Coulomb (1.0, 0.5) N·m": ctx.run(
            "lab", "PD + g(q_d) 100 Hz + friction", law, 5.0, q0, robot=plant,
            note=JOINT_ERROR, control_period=1e-2, **lab),
    }
    rows = [[name, *steady_error(r, q_d), *limit_cycle(r),
             *(np.zeros(2) if r.saturated_time is None else np.ravel(r.saturated_time))]
            for name, r in runs.items()]
    sec.table(["run", "steady |e₁| [rad]", "steady |e₂| [rad]", "cycle q₁ p-p [rad]",
               "cycle q₂ p-p [rad]", "saturated₁ [s]", "saturated₂ [s]"], rows,
              caption=f"PD + g(q_d), K_P = 100, K_D = 20: the last {TAIL:g} s of each run "
                      "(mean |e|, peak-to-peak of q) and the time spent saturated")
    kick = {rate: 20.0 * step / tc for rate, tc in (("1 kHz", 1e-3), ("100 Hz", 1e-2))}
    sec.text(
        "The ideal loop converges to q_d. The digital ones do not: one encoder count crossed "
        "between two samples is a velocity of ρ/T_c, so the derivative term kicks by "
        f"K_D ρ/T_c = {kick['1 kHz']:.3g} N·m at 1 kHz (beyond $\\tau_{{max,2}}$: the actuator "
        "saturates on quantisation alone, see the saturated time) and "
        f"{kick['100 Hz']:.3g} N·m at 100 Hz. At 1 kHz the arm is left chattering within a "
        "few counts of q_d (a steady error of that size, a sub-count cycle); at 100 Hz the "
        "hold and the backward difference delay the damping by about T_c and the loop "
        "settles into a limit cycle of many counts. Unmodelled Coulomb friction adds the "
        "dead band where K_P e does not overcome F_c.")
    sec.figure(plot_lab_errors(runs, q_d), caption="PD + g(q_d): the joint errors (symlog)")

    # -- PID under saturation, with and without anti-windup ----------------------------------
    sec.equation(PID.EQUATION)
    sec.text("PID under the same torque limits at 1 kHz (the law knows the limit it "
             "saturates at): the plain integrator keeps integrating while the actuator is "
             "saturated and must unwind by an overshoot; clamping stops it while saturated "
             "and pushing further, back-calculation bleeds the excess sat(v) − v back into "
             "it, ż = e + k_aw (sat(v) − v).")
    pid = {}
    for name, aw, k in (("PID, no anti-windup", None, None), ("clamping", "clamping", None),
                        ("back-calculation k_aw = 0.05", "back-calculation", 0.05)):
        law = PID(150.0, 200.0, 30.0, q_d, torque_limit=lim, anti_windup=aw, k_aw=k)
        pid[name] = ctx.run("lab", name if aw else "PID (saturated)", law, 4.0, q0, robot=arm,
                            note=JOINT_ERROR, control_period=1e-3,
                            actuator=Actuator(torque_limit=lim))
    sec.table(["law", "overshoot q₁ [rad]", "overshoot q₂ [rad]", "max |z₁| [rad s]",
               "max |z₂| [rad s]"],
              [[name, *np.maximum(r.q - q_d, 0.0).max(axis=0), *np.abs(r.z).max(axis=0)]
               for name, r in pid.items()],
              caption="PID (K_P = 150, K_I = 200, K_D = 30) from rest under saturation")
    sec.figure(plot_windup(pid, q_d), caption="PID under saturation: q₁ and its integrator")

    # -- Slotine–Li with encoder noise: the drift of â ----------------------------------------
    ref = Sinusoid(offset=[0.3, 0.2], amplitude=[0.5, 0.4], omega=[1.5, 2.0])
    wrong = arm.with_parameters(m=(1.3, 0.7))
    sec.equation(SlotineLi.EQUATION)
    adapt = {}
    for name, sigma in (("exact q, q̇", None), ("σ = 2e-4 rad", 2e-4), ("σ = 1e-3 rad", 1e-3)):
        kw = {} if sigma is None else dict(
            control_period=1e-3, sensor=Sensor(counts_per_rev=counts, noise_std=sigma, seed=1,
                                               velocity="filtered", cutoff=30.0))
        law = SlotineLi(wrong, 20.0, 10.0, 5.0, ref)
        adapt[name] = ctx.run("lab", f"Slotine–Li {name}", law, 10.0, ref.evaluate(0.0)[0],
                              robot=arm, note=JOINT_ERROR, **kw)
    a = arm.parameters
    drift = {name: np.linalg.norm(r.z - a, axis=-1) for name, r in adapt.items()}
    sec.table(["run", "‖â − a‖ at 2.5 s", "‖â − a‖ at 10 s", "final ‖e‖ [rad]"],
              [[name, float(d[np.searchsorted(adapt[name].t, 2.5)]), float(d[-1]),
                float(adapt[name].final_error())] for name, d in drift.items()],
              caption="Slotine–Li from a wrong model (m = 1.3, 0.7), 1 kHz, the velocity a "
                      "first-order filtered derivative (f_c = 30 Hz) of the noisy encoder")
    sec.text("With exact measurements the estimate converges towards a (the reference is "
             "rich enough). Noise on q enters the regressor and the sliding variable, and "
             "the gradient law dâ/dt = ΓYᵀs integrates it: â wanders off a at a rate that "
             "grows with σ (parameter drift; a σ-modification or a dead zone would bound it).")
    sec.figure(plot_estimate_drift(adapt, a), caption="Slotine–Li: ‖â(t) − a‖ with and "
                                                      "without encoder noise")
