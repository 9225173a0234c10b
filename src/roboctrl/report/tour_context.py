"""What every section of the tour shares: the context (robot, report, summary rows), the
summary row, and the helpers several sections use. A section is a function
``section(ctx: Context, sec: Section) -> None``; sections live in :mod:`roboctrl.report.tour`
and in their own modules beside it (``tour_*.py``), all listed in ``tour.SECTIONS``."""

from __future__ import annotations

import pathlib
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .document import Report

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel
    from ..simulation.result import SimulationResult

__all__ = ["Row", "Context", "CONDITION_HEADER", "JOINT_ERROR", "TIP_ERROR"]

#: the summary's error columns: a row's ``note`` names its quantity and unit (rows with the
#: same note share a column, so every section takes these rather than its own spelling)
JOINT_ERROR = "joint error [rad]"
TIP_ERROR = "end-effector error [m]"


@dataclass
class Row:
    section: str
    law: str
    verdict: str
    final_error: float
    peak_torque: float
    wall_time: float
    note: str = ""


class Context:
    """What every section shares: the robot, the report and the summary rows."""

    def __init__(self, robot: RobotModel, robot_name: str, report: Report | None,
                 gif_dir: pathlib.Path):
        from ..models import Planar2R

        self.robot = robot
        self.robot_name = robot_name
        self.arm = Planar2R()  # the planar sections always use the formulary's 2R
        self.report = report
        self.rows: list[Row] = []
        self.gif_dir = gif_dir

    @property
    def n(self) -> int:
        return self.robot.n

    def run(self, section: str, name: str, law: Controller, t_final: float, q0: ArrayLike, *,
            robot: RobotModel | None = None, verdict: str = "—", note: str = "",
            **kw: Any) -> SimulationResult:
        from .. import simulate

        robot = robot if robot is not None else self.robot
        t0 = time.perf_counter()
        res = simulate(robot, law, t_final, q0, **kw)
        wall = time.perf_counter() - t0
        err = float(np.max(res.final_error())) if res.e is not None else float("nan")
        self.rows.append(Row(section, name, verdict, err, float(np.max(res.peak_torque())), wall,
                             note))
        return res


def _verdict(report) -> str:
    return "satisfied" if report.satisfied else "not guaranteed"


CONDITION_HEADER = ["condition", "statement", "value", "threshold", "holds"]


def _conditions(sec, law, robot, name: str = "") -> str:
    """Add the table of the law's sufficient conditions to ``sec``; return the verdict."""
    from ..analysis import check_conditions

    rep = check_conditions(law, robot)
    sec.table(CONDITION_HEADER, [c._cells() for c in rep.conditions],
              caption=(f"{name} — " if name else "") + rep._header())
    return _verdict(rep)


def _home(ctx):
    """A reachable regulation target and a start for any robot."""
    n = ctx.n
    if ctx.robot_name == "2r":
        return np.array([np.pi / 4, np.pi / 6]), np.zeros(2)
    rng = np.random.default_rng(3)
    q_d = rng.uniform(-0.6, 0.6, n)
    return q_d, q_d + rng.uniform(-0.3, 0.3, n)


def _inertia_scaled(robot, q, omega, kp_min=0.0):
    """Diagonal gains giving each joint the natural frequency ``omega`` (critically damped)
    on its own inertia :math:`M_{ii}(q)`: :math:`K_{P,i} = \\max(\\omega^2 M_{ii}, k_{min})`,
    :math:`K_{D,i} = 2\\sqrt{K_{P,i}M_{ii}}`. Uniform gains would make a light wrist stiff."""
    m = np.diag(robot.inertia(q))
    kp = np.maximum(omega**2 * m, kp_min)
    return kp, 2.0 * np.sqrt(kp * m)
