"""``roboctrl tour``: every capability of the library on the 2R, as a living report.

Each formulary section is a function that runs its laws, checks their sufficient
conditions, adds text, equations, tables and figures to the report, and returns summary
rows ``(law, conditions verdict, final error, peak torque, wall time)``. A section that
fails is reported (in the summary and in the report) and makes the exit status 1; the
others still run.
"""

from __future__ import annotations

import html
import os
import pathlib
import re
import sys
import time
import traceback
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ParameterError
from .document import Rendered, Report, Section, Table, set_text, split_unit
from .tour_animation import section_animation
from .tour_context import (
    CONDITION_HEADER,
    JOINT_ERROR,
    TIP_ERROR,
    Context,
    Row,
    _conditions,
    _home,
    _inertia_scaled,
    _verdict,
)
from .tour_identification import section_identification
from .tour_lab import section_lab

if TYPE_CHECKING:
    from ..models.base import RobotModel

__all__ = ["run_tour", "SECTIONS", "Row"]


# ---------------------------------------------------------------------------------------------
def section_model(ctx: Context, sec: Section) -> None:
    from ..analysis import gravity_gradient_bound

    robot = ctx.robot
    sec.text(f"Robot: {type(robot).__name__} with {robot.n} joints. The laws of every section "
             "use the model protocol: M(q), the Christoffel factorisation S(q, q̇), g(q), ∂g/∂q, "
             "J(q), J̇(q, q̇) and the regressor Y(q, q̇, q̇_r, q̈_r) with Y a = M q̈_r + S q̇_r + g.")
    rng = np.random.default_rng(0)
    q, dq = rng.uniform(-np.pi, np.pi, (50, robot.n)), rng.normal(size=(50, robot.n))
    h = 1e-6
    Mdot = (robot.inertia(q + h * dq) - robot.inertia(q - h * dq)) / (2 * h)
    N = Mdot - 2 * robot.coriolis_matrix(q, dq)
    skew = float(np.abs(N + np.swapaxes(N, -1, -2)).max())
    dqr, ddqr = rng.normal(size=q.shape), rng.normal(size=q.shape)
    lhs = robot.regressor(q, dq, dqr, ddqr) @ robot.parameters
    rhs = robot.inverse_dynamics(q, dq, ddqr) - robot.coriolis(q, dq) + np.einsum(
        "...ij,...j", robot.coriolis_matrix(q, dq), dqr) - robot.friction(dq) + robot.friction(dqr)
    t0 = time.perf_counter()
    bound = gravity_gradient_bound(robot)
    rows = [["max |Ṁ − 2S + (Ṁ − 2S)ᵀ| (50 random states)", f"{skew:.2e}"],
            ["max |Y a − (M q̈_r + S q̇_r + g + F_v q̇_r)|", f"{np.abs(lhs - rhs).max():.2e}"],
            ["α = max_q ‖∂g/∂q‖₂ (numerical)", f"{float(bound):.6f}"]]
    closed = getattr(bound, "closed_form", None)
    if closed is not None:
        rows.append(["α closed form", f"{closed:.6f}"])
    sec.table(["identity / bound", "value"], rows)
    if hasattr(robot, "coefficients"):
        sec.table(["coefficient", "value"], [[k, f"{v:.6g}"] for k, v in robot.coefficients.items()],
                  caption="dynamic coefficients a1…a5 of the formulary's 2R")
    ctx.rows.append(Row("models", "model identities", "skew ✓" if skew < 1e-6 else "skew ✗",
                        float("nan"), float("nan"), time.perf_counter() - t0))
    if ctx.robot_name == "2r":  # the symbolic derivation of the same arm (SymPy)
        import sympy as sp

        from ..models.symbolic import planar

        t0 = time.perf_counter()
        sym = planar(2)
        sec.text("The symbolic derivation of the same arm from its DH table (SymPy) finds the "
                 "minimal dynamic coefficients and writes M(q) in them:")
        sec.table(["coefficient", "expression"],
                  [[sp.Symbol(str(k)), v] for k, v in sym.coefficients.items()],
                  units=["", "SI"])
        sec.equation(sym.M, lhs="M(q)")
        sec.equation(sym.S, lhs="S(q, \\dot q)")
        ctx.rows.append(Row("models", "symbolic 2R derivation", "—", float("nan"),
                            float("nan"), time.perf_counter() - t0))


def section_regulation(ctx: Context, sec: Section) -> None:
    from ..analysis import check_regulation, gravity_gradient_bound, pd_equilibrium
    from ..control import PD, PID, PDGravityCancellation, PDGravityCompensation
    from ..plot import plot_result

    robot = ctx.robot
    alpha = float(gravity_gradient_bound(robot))
    q_d, q0 = _home(ctx)
    k, Kd = _inertia_scaled(robot, q_d, 8.0, kp_min=1.5 * alpha)
    sec.text(f"Set-point q_d = {np.round(q_d, 3).tolist()}, gravity bound α = {alpha:.4g}; "
             f"K_P = diag({np.round(k, 3).tolist()}) (so λ_min(K_P) > α), "
             f"K_D = diag({np.round(Kd, 3).tolist()}) (critically damped on M_ii(q_d)).")
    laws = {
        "PD": PD(k, Kd, q_d),
        "PD + g(q)": PDGravityCancellation(robot, k, Kd, q_d),
        "PD + g(q_d)": PDGravityCompensation(robot, k, Kd, q_d),
        "PID (disturbed)": PID(k, 0.5 * k, Kd, q_d),
    }
    dist = 0.05 * np.abs(robot.gravity(q_d)).max() * np.ones(ctx.n)
    for name, law in laws.items():
        rep = check_regulation(law, robot, alpha=alpha)
        kw = {"disturbance": dist} if name.startswith("PID") else {}
        res = ctx.run("§8", name, law, 4.0, q0, verdict=_verdict(rep), note=JOINT_ERROR, **kw)
        sub = sec
        sub.text(f"{name}:")
        sub.equation(law.EQUATION)
        sub.table(CONDITION_HEADER, [c._cells() for c in rep.conditions], caption=rep._header())
        if name == "PD":
            eq = pd_equilibrium(robot, law.Kp, q_d, alpha=alpha)
            gap = float(np.abs(res.q[-1] - eq.q).max())
            sec.text(f"PD settles where K_P(q_d − q) = g(q): predicted q_eq = "
                     f"{np.round(eq.q, 5).tolist()}, simulated {np.round(res.q[-1], 5).tolist()} "
                     f"(difference {gap:.1e}).")
        sec.figure(plot_result(res), caption=f"{name}: joints, errors, torques")


def section_learning(ctx: Context, sec: Section) -> None:
    from ..analysis import gravity_gradient_bound, run_iterative_learning
    from ..control import IterativeLearning
    from ..plot import plot_ilc

    robot = ctx.robot
    alpha = float(gravity_gradient_bound(robot))
    q_d, q0 = _home(ctx)
    gamma = 2.0
    # λ_min(K_P) = 1.5 α where gravity needs it; an arm without gravity (α = 0) still gets a
    # stiffness (3 rad/s on each joint's inertia)
    Kp, _ = _inertia_scaled(robot, q_d, 3.0, kp_min=1.5 * alpha)
    m = np.diag(robot.inertia(q_d))
    law = IterativeLearning(Kp, 2.0 * np.sqrt(gamma * Kp * m), gamma, q_d)
    t0 = time.perf_counter()
    out = run_iterative_learning(robot, law, q0, trials=12, settle_time=3.0, tol=1e-8,
                                 alpha=alpha, dt=2e-3)
    wall = time.perf_counter() - t0
    sec.equation(IterativeLearning.EQUATION)
    sec.text(f"γ = {gamma}, K_P = diag({np.round(Kp, 4).tolist()}): ρ = α/(γλ_min(K_P) − α) "
             f"= {out.rho:.4f}; "
             f"iteration bound for tol = {out.tol:g}: {out.iteration_bound:.1f}; trials run: "
             f"{out.trials}; measured contractions ≤ ρ: "
             f"{bool(np.all(out.ratios <= out.rho + 1e-9))}.")
    sec.table(["trial", "‖e_i‖ [rad]", "bound ‖e_1‖ρ^(i−1) [rad]"],
              [[i + 1, f"{e:.3e}", f"{b:.3e}"] for i, (e, b) in
               enumerate(zip(np.ravel(out.errors), np.ravel(out.bound_curve())))])
    sec.figure(plot_ilc(out), caption="‖e_i‖ against the iteration with the a-priori bound")
    ctx.rows.append(Row("§9", "IterativeLearning", _verdict(out.report),
                        float(np.max(out.errors[-1])), float("nan"), wall, JOINT_ERROR))


def _tracking_reference(ctx):
    from ..trajectory import Sinusoid

    q_d, _ = _home(ctx)
    n = ctx.n
    return Sinusoid(offset=q_d, amplitude=0.3 * np.ones(n), omega=np.linspace(1.0, 2.0, n))


def _wrong(robot):
    """The nominal model of the 'wrong model' runs: masses and inertias off by 30 %."""
    if hasattr(robot, "m") and hasattr(robot, "I"):
        return robot.with_parameters(m=tuple(np.multiply(robot.m, [1.3, 0.7])),
                                     I=tuple(np.multiply(robot.I, [1.3, 0.7])))
    return robot.with_parameters(scale=1.3)


def _tracking_setup(ctx):
    """Reference, 30 %-wrong nominal model, start and inertia-scaled gains of §10 and §12."""
    ref = _tracking_reference(ctx)
    q0 = ref.evaluate(0.0)[0] + 0.1
    kp, kd = _inertia_scaled(ctx.robot, q0, 10.0)
    return ref, _wrong(ctx.robot), q0, kp, kd


def section_tracking(ctx: Context, sec: Section) -> None:
    from ..control import PID, FeedbackLinearization, PadenPanja
    from ..plot.tracking import plot_torques, plot_tracking_error
    from ..simulation import compare_laws

    robot = ctx.robot
    ref, wrong, q0, kp, kd = _tracking_setup(ctx)
    kp2, kd2 = _inertia_scaled(robot, q0, 20.0)
    laws = {
        "FL exact": FeedbackLinearization(robot, 100.0, 20.0, ref),
        "FL wrong model": FeedbackLinearization(wrong, 100.0, 20.0, ref),
        "Paden–Panja exact": PadenPanja(robot, kp, kd, ref),
        "PID tracking": PID(kp2, 5.0 * kp2, kd2, ref),
    }
    t0 = time.perf_counter()
    table = compare_laws(robot, laws, 4.0, q0)
    wall = time.perf_counter() - t0
    sec.equation(FeedbackLinearization.EQUATION)
    sec.equation(PadenPanja.EQUATION)
    sec.text("Computed torque with the exact model imposes ë + K_D ė + K_P e = 0; with masses "
             "and inertias off by 30 % a residual error remains. Paden–Panja uses the Christoffel "
             "S and converges without cancelling the nonlinearities.")
    sec.table(["law", "RMS ‖e‖", "final ‖e‖", "max ‖e‖", "peak |u|"],
              [[r[c] for c in table.COLUMNS] for r in table.rows],
              units=["", "rad", "rad", "rad", "N·m"])
    sec.figure(plot_tracking_error(table.results), caption="tracking-error norms")
    sec.figure(plot_torques(table.results), caption="torques")
    for r in table.rows:
        verdict = _conditions(sec, laws[r["law"]], robot, r["law"])
        ctx.rows.append(Row("§10", r["law"], verdict, float(r["final_error"]),
                            float(r["peak_torque"]), wall / len(laws), JOINT_ERROR))


def section_adaptive(ctx: Context, sec: Section) -> None:
    from ..control import FeedbackLinearization, SlotineLi
    from ..plot import plot_result
    from ..plot.tracking import plot_parameter_estimates

    robot = ctx.robot
    ref, wrong, q0, kp, kd = _tracking_setup(ctx)
    gamma = 5.0 if ctx.robot_name == "2r" else 0.5  # 10 inertial parameters per body: slower
    law = SlotineLi(wrong, kp, kd, gamma, ref)
    fl_law = FeedbackLinearization(wrong, 100.0, 20.0, ref)
    sec.equation(SlotineLi.EQUATION)
    res = ctx.run("§12", "Slotine–Li (wrong model)", law, 8.0, q0, note=JOINT_ERROR,
                  verdict=_conditions(sec, law, robot, "Slotine–Li"))
    fl = ctx.run("§12", "FL (same wrong model)", fl_law, 8.0, q0, note=JOINT_ERROR,
                 verdict=_conditions(sec, fl_law, robot, "FL on the wrong model"))
    sec.text(f"From a 30 % wrong initial estimate: final error {float(res.final_error()):.2e} "
             f"with adaptation, {float(fl.final_error()):.2e} with computed torque on the same "
             "wrong model.")
    names = getattr(robot, "parameter_names", None)
    sec.figure(plot_parameter_estimates(res, robot.parameters, names=names),
               caption="â(t) against the true coefficients")
    sec.figure(plot_result(res), caption="Slotine–Li: joints, errors, torques")


def section_cartesian(ctx: Context, sec: Section) -> None:
    from ..control import CartesianFeedbackLinearization, TaskFrameControl
    from ..plot.animation import arm_gif
    from ..plot.cartesian import plot_path, plot_task_frame_errors
    from ..trajectory import Circle, Ellipse

    arm = ctx.arm
    circle = Circle([1.0, 0.5], 0.3, omega=2.0)
    law = CartesianFeedbackLinearization(arm, 100.0, 20.0, circle)
    sec.equation(CartesianFeedbackLinearization.EQUATION)
    res = ctx.run("§13", "Cartesian FL (circle)", law, 3.2, [0.3, 1.2], robot=arm, dt=2e-3,
                  note=TIP_ERROR,
                  verdict=_conditions(sec, law, arm, "Cartesian FL"))
    sec.figure(plot_path(res), caption="end-effector path against the circle")
    gif = arm_gif(res, frames=30)
    (ctx.gif_dir / "arm.gif").write_bytes(gif)
    sec.gif(gif, caption="the 2R drawing the circle (Cartesian feedback linearisation)")
    ell = Ellipse([0.9, 0.6], 0.4, 0.2, omega=1.5)
    tf = TaskFrameControl(arm, [100.0, 400.0], [20.0, 40.0], ell)
    sec.equation(TaskFrameControl.EQUATION)
    res2 = ctx.run("§13", "task frame (ellipse)", tf, 4.2, [0.2, 1.3], robot=arm, dt=2e-3,
                   note=TIP_ERROR,
                   verdict=_conditions(sec, tf, arm, "task-frame control"))
    sec.figure(plot_task_frame_errors(res2), caption="tangential and normal errors")


def _ik(p, elbow=-1.0):
    """Inverse kinematics of the unit 2R (l1 = l2 = 1)."""
    x, y = p
    q2 = elbow * np.arccos((x * x + y * y - 2.0) / 2.0)
    return np.array([np.arctan2(y, x) - np.arctan2(np.sin(q2), 1.0 + np.cos(q2)), q2])


def section_constrained(ctx: Context, sec: Section) -> None:
    from ..analysis import Constraint, ReducedDynamics, simulate_reduced
    from ..analysis.constrained import SymbolicReducedDynamics
    from ..control import PD
    from ..models.symbolic import planar
    from ..plot.interaction import plot_constraint
    from ..simulation.environment import simulate_constrained

    arm = ctx.arm
    x_line = 1.2
    line = Constraint(lambda q: arm.forward_kinematics(q)[..., :1] - x_line, 2,
                      jacobian=lambda q: arm.jacobian(q)[..., :1, :],
                      jacobian_dot=lambda q, dq: arm.jacobian_dot(q, dq)[..., :1, :], name="x = 1.2")
    q1 = 0.9
    q0 = np.array([q1, -np.arccos(x_line - np.cos(q1)) - q1])
    law = PD(Kp=[20.0, 10.0], Kd=[4.0, 2.0], q_d=[0.2, -0.5])
    red = ReducedDynamics(arm, line, D=[[1.0, 0.0]])
    t0 = time.perf_counter()
    # both on the numpy path (their constraint is Python code): 4 ms RK4 steps, at which
    # the two models still agree to 1e-8 rad
    a = simulate_reduced(red, law, 1.5, q0, v0=[0.5], dt=4e-3)
    b = simulate_constrained(arm, line, law, 1.5, q0, a.dq[0], dt=4e-3)
    wall = time.perf_counter() - t0
    dq_gap = float(np.abs(a.q - b.q).max())
    dl_gap = float(np.abs(a.extras["lambda"] - b.extras["lambda"]).max())
    sec.text("The 2R's tip is held on the line x = 1.2 (h(q) = p_x(q) − 1.2) while a joint PD "
             "drives it. The reduced model in the pseudo-velocity v = q̇₁ (D = [1 0]) and the "
             "constrained full model (corrected §14 formulas, Baumgarte drift correction) give "
             f"the same motion (max |Δq| = {dq_gap:.1e}) and the same multiplier "
             f"(max |Δλ| = {dl_gap:.1e}).")
    sec.equation(r"M\ddot q = [I - A^T(A_M^\#)^T](u - n) - M A_M^\#\dot A\dot q,\quad "
                 r"\lambda = (A_M^\#)^T(n - u) - (AM^{-1}A^T)^{-1}\dot A\dot q")
    sec.equation(r"(F^TMF)\dot v = F^T(u - n - M\dot F v),\quad \dot F = -(E\dot A + F\dot D)F")
    sec.figure(plot_constraint(b), caption="constraint violation ‖h(q)‖ and λ(t), full model")
    ctx.rows.append(Row("§14", "reduced vs constrained (line)", "—", dq_gap, float("nan"), wall,
                        "max |Δq| reduced vs full [rad]"))
    import sympy as sp

    sym = planar(2)
    l1, l2, x0 = sp.symbols("l1 l2 x_0")
    h = lambda q: [l1 * sp.cos(q[0]) + l2 * sp.cos(q[0] + q[1]) - x0]
    try:
        # the report shows the first three steps (model, constraint, A(q)), which are the same
        # unsimplified: SymPy's simplify of the later steps (3 s) would be thrown away
        steps = SymbolicReducedDynamics.from_model(sym, h, D=[[1, 0]], simplify=False)
        sec.text("The same reduction done symbolically, step by step (a worked solution):")
        for line_md in steps.to_markdown().split("\n\n")[:6]:
            sec.text(line_md.strip())
    except (TypeError, ValueError) as exc:  # pragma: no cover - reported, not hidden
        sec.text(f"(symbolic reduction unavailable: {exc})")


def section_force(ctx: Context, sec: Section) -> None:
    from ..analysis import ForceLoop, mass_spring_plant
    from ..analysis.force import p_control, pi_control
    from ..control import ImpedanceControl
    from ..plot.interaction import plot_contact, plot_force_step
    from ..simulation.environment import CompliantSurface

    t0 = time.perf_counter()
    P = mass_spring_plant(1, 100, 10)
    rows = []
    for name, C in (("P, K_P = 4", p_control(4)), ("PI, K_P = 4, K_I = 20", pi_control(4, 20)),
                    ("PI, K_P = 4, K_I = 80", pi_control(4, 80))):
        loop = ForceLoop(P, C)
        st = loop.stability()
        try:
            e = f"{loop.steady_state_error(10.0):.4g}"
        except ValueError as exc:
            e = "refused: " + str(exc).split(";")[0]
        rows.append([name, "yes" if st["stable"] else "no", e])
    rng = ForceLoop(P, pi_control(4, "K_I")).stable_range("K_I")
    sec.text("A mass pressing on a compliant environment, P(s) = k_e/(m s² + d s + k_e) with "
             "m = 1, d = 10, k_e = 100, under force control; F_d = 10. The final value theorem "
             f"is applied only to asymptotically stable loops; PI is stable for {set_text(rng, 'K_I')}.")
    sec.table(["controller", "asymptotically stable", "F_e,∞ (FVT) [N]"], rows, units=["", "", "N"])
    sec.figure(plot_force_step(ForceLoop(P, pi_control(4, 20)), np.linspace(0, 3, 600), F_d=10.0),
               caption="PI force loop: F_c and F_e step responses")
    _force_frequency(sec, ForceLoop(P, pi_control(4, "K_I")))
    ctx.rows.append(Row("§15", "force loops (P, PI)", "Routh", float("nan"), float("nan"),
                        time.perf_counter() - t0))
    arm = ctx.arm.with_parameters(g0=0.0)
    wall = CompliantSurface(point=[1.3, 0.0], normal=[-1.0, 0.0], stiffness=3000.0, damping=20.0)
    p_d = np.array([1.4, 0.3])  # behind the wall: the arm presses on it
    Kd = np.diag([200.0, 400.0])
    law = ImpedanceControl(arm, Md=np.diag([2.0, 2.0]), Dd=60.0, Kd=Kd, p_d=p_d, environment=wall)
    sec.equation(ImpedanceControl.EQUATION)
    res = ctx.run("§15", "impedance (wall)", law, 3.0, _ik([1.2, 0.4]), robot=arm,
                  environment=wall, dt=2e-3, verdict=_conditions(sec, law, arm, "impedance"),
                  note=TIP_ERROR)
    Fc = res.extras["contact_force"][-1]
    defl = arm.forward_kinematics(res.q[-1]) - p_d
    sec.text(f"Impedance control against a wall at x = 1.3 with the rest point behind it: at "
             f"rest p − p_d = {np.round(defl, 5).tolist()} and K_d⁻¹F_c = "
             f"{np.round(np.linalg.solve(Kd, Fc), 5).tolist()}.")
    sec.figure(plot_contact(res), caption="contact force and penetration")


def _force_frequency(sec: Section, loop) -> None:
    """Margins, Bode, Nyquist and the root locus over K_I of the PI loop (K_I = 20)."""
    from ..plot.frequency import plot_force_frequency

    m = loop.margins(K_I=20)
    (k_cross,) = loop.locus_crossings("K_I")
    sec.text(f"Loop gain L = PC at K_P = 4, K_I = 20: gain margin {m['gain_margin']:.4g} (the "
             f"phase never reaches −180°), phase margin {m['phase_margin']:.4g}° at "
             f"ω_gc = {m['gain_crossover']:.4g} rad/s. The root locus over K_I crosses the "
             f"imaginary axis at K_I = {k_cross:.6g}, the Routh limit.")
    sec.figure(plot_force_frequency(loop, gain="K_I", K_I=20),
               caption="PI force loop: Bode and Nyquist plots of L = PC, root locus over K_I "
                       "with the Routh range and the design K_I = 20 marked (python-control)")


def section_hybrid(ctx: Context, sec: Section) -> None:
    from ..analysis import HybridTaskSpec
    from ..control import HybridForceMotion
    from ..plot.interaction import plot_hybrid
    from ..simulation.environment import CompliantSurface
    from ..trajectory import Polynomial

    spec = HybridTaskSpec(velocity=["x", "y", "rz"])
    sec.text("Natural and artificial constraints of a peg sliding on a table (K = 3 "
             "velocity-controlled directions, 6 − K = 3 force-controlled ones):")
    sec.text(spec.table())
    arm = ctx.arm
    wall = CompliantSurface(point=[1.2, 0.0], normal=[-1.0, 0.0], stiffness=5000.0, damping=20.0)
    s_d = Polynomial(q0=[-0.3], qf=[0.3], T=1.5)
    law = HybridForceMotion(arm, wall, f_d=25.0, s_d=s_d, Kp_t=100.0, Kd_t=20.0, Kf=200.0,
                            Ki=1000.0, Kd_n=30.0)
    t0 = time.perf_counter()
    from .. import simulate

    res = simulate(arm, law, 2.5, _ik([1.2, 0.3]), environment=wall, dt=2e-3)
    wall_t = time.perf_counter() - t0
    f = -res.extras["contact_force"][:, 0]
    y_d = -s_d.evaluate(res.t)[0][:, 0]
    e_t = float(abs(y_d[-1] - arm.forward_kinematics(res.q[-1])[1]))
    e_f = float(abs(25.0 - f[-1]))
    sec.equation(HybridForceMotion.EQUATION)
    verdict = _conditions(sec, law, arm, "hybrid force/motion")
    sec.text(f"The 2R slides 0.6 m along the wall x = 1.2 pressing with f_d = 25 N: final normal "
             f"force error {e_f:.2e} N, tangential error {e_t:.2e} m.")
    sec.figure(plot_hybrid(res, law), caption="path along the wall and normal force")
    ctx.rows.append(Row("§16", "hybrid force/motion (wall)", verdict, e_t, float(np.abs(res.tau).max()),
                        wall_t, TIP_ERROR))


def section_vision(ctx: Context, sec: Section) -> None:
    from ..vision import IBVS
    from .vision import tour_section

    t0 = time.perf_counter()
    res, figs = tour_section()
    wall = time.perf_counter() - t0
    sec.equation(IBVS.EQUATION)
    sec.text("Eye-in-hand image-based visual servoing on the UR5 (DH kinematics): four point "
             "features, the interaction matrix of corrections §17 at the current features with "
             f"the true depth. Feature error {float(res.error_norm()[0]):.4g} → "
             f"{float(res.final_error()):.3g} px.")
    for key, cap in (("image", "feature trajectories in the image plane"),
                     ("signals", "feature errors and camera twist"),
                     ("path", "camera path in 3-D")):
        sec.figure(figs[key], caption=cap)
    ctx.rows.append(Row("§17", "IBVS eye-in-hand (UR5)", "—", float(res.final_error()),
                        float("nan"), wall, "feature error [px]"))


SECTIONS = [
    ("Models: the planar 2R and the protocol", section_model),
    ("§8 Regulation", section_regulation),
    ("§9 Iterative learning of gravity compensation", section_learning),
    ("§10 Trajectory tracking", section_tracking),
    ("§12 Adaptive control (Slotine–Li)", section_adaptive),
    ("§13 Cartesian and task-frame control", section_cartesian),
    ("§14 Constrained and reduced dynamics", section_constrained),
    ("§15 Force control and impedance", section_force),
    ("§16 Hybrid force/motion control", section_hybrid),
    ("§17 Visual servoing", section_vision),
    ("3-D view and interactive animation", section_animation),
    ("Dynamic identification", section_identification),
    ("From the formulary to the lab", section_lab),
]


def _load_robot(name: str):
    from ..models import Planar2R

    if name == "2r":
        return Planar2R()
    from ..models.urdf import URDFRobot

    if name in ("ur5", "3r"):
        return URDFRobot.builtin(name)
    return URDFRobot.from_file(name)


def summary_table(rows: Sequence[Row], caption: str = "") -> Table:
    """The tour's summary as a :class:`Table`: section, law, conditions verdict, one column per
    final-error quantity that the rows' ``note`` names as ``"quantity [unit]"`` (so each column
    means one thing, in one unit), the peak torque, a note column for notes that name no unit,
    and the wall time. A value that does not apply is "—"."""
    def quantity(note: str) -> tuple[str, str | None]:
        # "joint error ‖e‖ [rad]" and "joint error [rad]" are one quantity (a norm named or not)
        name, unit = split_unit(note)
        return re.sub(r"\s*‖[^‖]*‖", "", name).strip() or name, unit

    quantities: list[tuple[str, str]] = []
    for r in rows:
        name, unit = quantity(r.note)
        if unit is not None and (name, unit) not in quantities:
            quantities.append((name, unit))
    free = [r for r in rows if r.note and split_unit(r.note)[1] is None]
    unstated = any(split_unit(r.note)[1] is None and np.isfinite(r.final_error) for r in rows)
    header = ["section", "law", "conditions", *(q for q, _ in quantities)]
    units = ["", "", "", *(u for _, u in quantities)]
    if unstated:
        header.append("final error")
        units.append("not stated")
    header.append("peak torque")
    units.append("N·m")
    if free:
        header.append("note")
        units.append("")
    header.append("wall time")
    units.append("s")
    cells = []
    for r in rows:
        q_r = quantity(r.note)
        row = [r.section, r.law, r.verdict]
        row += [r.final_error if q_r == q else None for q in quantities]
        if unstated:
            row.append(r.final_error if q_r[1] is None else None)
        row.append(r.peak_torque)
        if free:
            row.append(r.note if q_r[1] is None and r.note else None)
        row.append(r.wall_time)
        cells.append(row)
    return Table(header, cells, caption, units)


def _summary_table(rows) -> str:
    return summary_table(rows).to_text()


def _default_jobs() -> int:
    """Worker processes of the tour: one per core the process may use, at most 4."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(cores, 4))


_WORKER_ROBOT: dict[str, RobotModel] = {}


def _run_section(index: int, robot: str, outdir: pathlib.Path,
                 verbose: bool) -> tuple[Section, list[Row], str | None]:
    """Run section ``index`` of :data:`SECTIONS` on a fresh context (in this process or a
    worker): its report section, its summary rows, and the failure message (or ``None``).
    A failure is turned into text here, so it crosses a process boundary whatever its type."""
    title, fn = SECTIONS[index]
    model = _WORKER_ROBOT.get(robot)
    if model is None:
        model = _WORKER_ROBOT.setdefault(robot, _load_robot(robot))
    ctx = Context(model, robot, None, outdir)
    sec = Section(title)
    try:
        fn(ctx, sec)
        # rendered here, on the worker's core: the parent only joins the pages
        return sec.rendered(), ctx.rows, None
    except Exception as exc:  # a failing section is reported, the others still run
        message = f"{type(exc).__name__}: {exc}"
        ctx.rows.append(Row(title.split()[0], title, "FAILED", float("nan"), float("nan"),
                            0.0, str(exc)))
        if verbose:
            traceback.print_exc(file=sys.stderr)
        failed = f"This section FAILED: {message}"
        try:
            done = sec.rendered()
        except Exception:  # the failure was in the rendering: what needs none is kept
            done = Section(title, [b for b in sec.blocks if b[0] in ("figure", "gif", "page")])
        # the message as it is (it may hold "<", "$" or Markdown): it cannot fail to render
        done.blocks.append(("rendered", Rendered(f"<p>{html.escape(failed)}</p>", failed)))
        return done, ctx.rows, message


def _sections(indices: list[int], robot: str, outdir: pathlib.Path, jobs: int,
              bar: Any, start_method: str = "spawn") -> list:
    """``_run_section`` of the sections ``indices``, in order.

    With ``jobs > 1`` the sections run in that many worker processes (``start_method``, see
    :func:`run_tour`), so the loops they compile on a cold cache are compiled side by side,
    one per core."""
    verbose = not bar.disable
    if jobs <= 1:
        out = []
        for i in indices:
            bar.set_description(SECTIONS[i][0][:28].ljust(28))
            out.append(_run_section(i, robot, outdir, verbose))
            bar.update()
        return out
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    done: dict[int, tuple] = {}
    mp = multiprocessing.get_context(start_method)
    if start_method == "forkserver":
        mp.set_forkserver_preload([f"{__package__}.tour_preload"])
    pool = ProcessPoolExecutor(jobs, mp_context=mp)
    try:
        futures = {pool.submit(_run_section, i, robot, outdir, verbose): i for i in indices}
        for future in as_completed(futures):
            i = futures[future]
            done[i] = future.result()
            bar.set_description(SECTIONS[i][0][:28].ljust(28))
            bar.update()
    finally:
        # the workers' exit (≈ 0.4 s: each interpreter tears down numba and matplotlib)
        # overlaps the writing of the report; the process waits for them at its end
        pool.shutdown(wait=False, cancel_futures=True)
    return [done[i] for i in indices]


def _select(only: Sequence[str] | None) -> list[int]:
    """Indices of the sections whose title starts with one of ``only`` (all by default)."""
    if only is None:
        return list(range(len(SECTIONS)))
    if isinstance(only, str):
        only = [only]
    picked = [i for i, (title, _) in enumerate(SECTIONS)
              if any(title.startswith(str(prefix)) for prefix in only)]
    if not picked:
        names = ", ".join(title.split()[0] for title, _ in SECTIONS)
        raise ParameterError(f"only = {list(only)!r:.80} matches no section; the sections "
                             f"start with: {names}")
    return picked


def run_tour(out: str | os.PathLike[str] = "report", robot: str = "2r", progress: bool = True,
             jobs: int | None = None, only: Sequence[str] | None = None, *,
             start_method: str = "spawn") -> int:
    """Run every section, print the summary table, write ``report.html`` and ``report.md``.

    ``only`` keeps the sections whose title starts with one of its strings (e.g.
    ``["§8", "§10"]``).

    ``jobs`` worker processes run the sections side by side (default: one per core, at
    most 4; ``jobs=1`` runs them in this process, one after the other). The report is the
    same either way: sections keep their order and each section's rows their order.

    ``start_method`` starts the workers: ``"spawn"`` (default), each a fresh interpreter
    that sees the caller's environment as it is now; or ``"forkserver"`` (Linux), forked from
    a fork server that has imported what every section needs once
    (:mod:`roboctrl.report.tour_preload`), which saves each worker that import (the
    ``roboctrl tour`` command's choice on Linux). The fork server is the calling process's
    own: it keeps running after the tour, keeps the environment of its first start, and
    its preload list replaces any other — a notebook or a program that runs other work
    keeps the default.

    Returns the exit status: 0 when every section ran, 1 when one failed.
    """
    from tqdm import tqdm

    if jobs is None:
        jobs = _default_jobs()
    elif isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError(f"jobs must be a positive integer, got {jobs!r:.40}")
    import multiprocessing

    starts = [m for m in ("spawn", "forkserver") if m in multiprocessing.get_all_start_methods()]
    if start_method not in starts:
        raise ParameterError(f"start_method: expected one of {starts} on this platform, got "
                             f"{start_method!r:.40}")
    outdir = pathlib.Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    indices = _select(only)
    _load_robot(robot)  # a bad robot name fails here, before any worker starts
    report = Report(f"roboctrl tour — {robot}")
    t_start = time.perf_counter()
    with tqdm(total=len(indices), disable=not progress, file=sys.stderr, ncols=80) as bar:
        results = _sections(indices, robot, outdir, min(jobs, len(indices)), bar,
                            start_method)
    total = time.perf_counter() - t_start
    rows = [row for _, sec_rows, _ in results for row in sec_rows]
    report.sections.extend(sec for sec, _, _ in results)
    failures = [(sec.title, why) for sec, _, why in results if why is not None]
    summary = report.section("Summary")
    summary.blocks.append(("table", summary_table(
        rows, caption=f"total wall time {total:.1f} s ({jobs} worker{'s' if jobs > 1 else ''}); "
                      "errors at the final time; —: does not apply")))
    report.sections.insert(0, report.sections.pop())  # the summary first
    paths = report.write(outdir)
    print(_summary_table(rows))
    print(f"\ntotal {total:.1f} s; report: {paths['html']} and {paths['markdown']}")
    for title, why in failures:
        print(f"FAILED section {title!r}: {why}", file=sys.stderr)
    return 1 if failures else 0
