"""The tour's 3-D section: the robot of the joint-space sections drawn in 3-D along a
regulation run and, for a spatial robot (``roboctrl tour --robot ur5`` or a URDF file), the
run as an interactive animation embedded in the report (meshcat's viewer, offline)."""

from __future__ import annotations

import time

import numpy as np

from ..errors import MissingDependencyError
from .document import Section
from .tour_context import JOINT_ERROR, Context, Row

__all__ = ["section_animation"]


def section_animation(ctx: Context, sec: Section) -> None:
    """PD + g(q_d) from :math:`q_0 = 0` to a bent configuration, drawn in 3-D (links,
    joints, frames, the end-effector path) and, for a spatial arm, animated."""
    from ..analysis import gravity_gradient_bound
    from ..control import PDGravityCompensation
    from ..models.frames import joint_frames
    from ..plot.robot3d import plot_run_3d
    from ..simulation.viewer import animation_html

    robot = ctx.robot
    n = robot.n
    q_d = 0.6 * np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    q0 = np.zeros(n)
    alpha = float(gravity_gradient_bound(robot))
    m = np.diag(robot.inertia(q_d))
    k = np.maximum(25.0 * m, 1.5 * alpha)  # λ_min(K_P) > α (formulary §8)
    law = PDGravityCompensation(robot, np.diag(k), np.diag(2.0 * np.sqrt(k * m)), q_d)
    res = ctx.run("3-D", "PD + g(q_d) (3-D view)", law, 2.0, q0, note=JOINT_ERROR)
    t0 = time.perf_counter()
    tip = joint_frames(robot, res.q[-1])[-1, :3, 3]
    sec.text(f"PD + g(q_d) on the {type(robot).__name__} from q = 0 to q_d = "
             f"{np.round(q_d, 3).tolist()}: the arm at the end of the run with every frame "
             f"(x red, y green, z blue) and the end-effector path; final end effector "
             f"{np.round(tip, 4).tolist()} m.")
    sec.figure(plot_run_3d(res), caption="the arm in 3-D at the end of the run, the "
                                         "end-effector path (equal axes, metres)")
    planar = callable(getattr(robot, "link_points", None))
    if planar:
        sec.text("`roboctrl tour --robot ur5` embeds this run as an interactive 3-D animation; "
                 "`result.animate(\"run.html\")` writes one for any run.")
    else:
        try:
            page = animation_html(res, frames=200)
        except MissingDependencyError as exc:  # the viz extra is not installed
            sec.text(f"(no interactive animation: {exc})")
        else:
            sec.page(page, caption="interactive animation (meshcat, offline): Open Controls → "
                                   "Animations for play, pause and the time slider; drag to "
                                   "orbit")
    ctx.rows.append(Row("3-D", "3-D view and animation", "—", float("nan"), float("nan"),
                        time.perf_counter() - t0))
