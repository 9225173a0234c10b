"""Worked example: where PD with constant gravity compensation converges on the 2R.

The law (formulary §8) :math:`u = K_P(q_d - q) - K_D\\dot q + g(q_d)` makes :math:`q_d`
globally asymptotically stable when

.. math:: \\lambda_{min}(K_P) > \\alpha = \\max_q \\Big\\|\\frac{\\partial g}{\\partial q}\\Big\\|_2 ,

a *sufficient* condition (corrections §8). :func:`kp_convergence_region` sweeps
:math:`K_P = \\mathrm{diag}(k_1, k_2)` over a grid, simulates every loop from the same
initial state and records whether it converged; the map shows convergence wherever
:math:`\\min(k_1, k_2) > \\alpha` and also in part of the region below, where the
condition does not hold (other equilibria exist there, and some initial states reach them).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..models.base import RobotModel

__all__ = ["kp_convergence_region", "KpRegion"]


@dataclass(frozen=True, eq=False)
class KpRegion:
    """The result of :func:`kp_convergence_region`.

    Attributes
    ----------
    study : StudyResult
        The sweep; its frame has the extra columns ``lambda_min`` (of :math:`K_P`) and
        ``above_bound`` (:math:`\\lambda_{min} > \\alpha`).
    alpha : float
        The gravity-gradient bound of the robot.
    """

    study: object
    alpha: float

    @property
    def frame(self) -> pd.DataFrame:
        return self.study.frame

    def counts(self) -> dict:
        """Samples above/below the bound and how many of each converged."""
        df = self.frame
        up, conv = df["above_bound"].to_numpy(bool), df["converged"].to_numpy(bool)
        return {"above": int(up.sum()), "above_converged": int((up & conv).sum()),
                "below": int((~up).sum()), "below_converged": int((~up & conv).sum())}

    def plot(self, ax: Axes | None = None, metric: str = "converged") -> Figure:
        """Heat map of ``metric`` over :math:`(k_1, k_2)` with the line :math:`\\lambda_{min} = \\alpha`."""
        a = self.alpha
        return self.study.heatmap(metric, "Kp1", "Kp2", ax=ax,
                                  boundary=lambda X, Y: np.minimum(X, Y) - a,
                                  boundary_label=f"λ_min(K_P) = α = {a:.2f}")


def _alpha(robot) -> float:
    """α = max_q ‖∂g/∂q‖₂: the robot's closed form when it
    has one (the 2R), else :func:`roboctrl.analysis.gravity_gradient_bound`."""
    bound = getattr(robot, "gravity_gradient_bound", None)
    if callable(bound):
        return float(bound())
    from ..analysis import gravity_gradient_bound

    return float(gravity_gradient_bound(robot).alpha)


def kp_convergence_region(robot: RobotModel | None = None, k1: ArrayLike | None = None,
                          k2: ArrayLike | None = None, *, Kd: ArrayLike = 8.0,
                          q_d: ArrayLike = (np.pi / 4, 0.0), q0: ArrayLike = (-np.pi / 2, 0.0),
                          t_final: float = 10.0, dt: float = 2e-3, tol: float = 1e-3,
                          nominal: RobotModel | None = None, client: Any = None,
                          chunk_size: int = 256, progress: bool | dict[str, Any] = False,
                          extra_metrics: dict[str, Callable[..., Any]] | None = None) -> KpRegion:
    """Sweep :math:`K_P = \\mathrm{diag}(k_1, k_2)` of PD + constant gravity compensation.

    Parameters
    ----------
    robot : Planar2R, optional
        The simulated robot (default :class:`~roboctrl.models.Planar2R`).
    k1, k2 : sequence of float
        Grid values of the diagonal of :math:`K_P` (default 12 values in [2, 80]).
    Kd : float or array
        The damping gain.
    q_d, q0 : array (n,)
        Set-point and initial configuration (from rest). The defaults (arm hanging down,
        set-point at 45°) make low gains stick at other equilibria: below
        :math:`\\lambda_{min}(K_P + \\partial g/\\partial q(q_d)) = 0` the set-point itself is
        unstable. Close above :math:`\\lambda_{min} = \\alpha` convergence can be slow
        (rate about :math:`(\\lambda_{min}(K_P) - \\|\\partial g/\\partial q(q_d)\\|)/K_D`);
        ``t_final`` must leave time for it.
    tol : float
        ``converged`` means :math:`\\|q_d - q(t_f)\\| \\le` ``tol``.
    nominal : model, optional
        The law's model for :math:`g(q_d)` (default: the robot itself).
    client : optional
        A Dask client or scheduler address (see :func:`~roboctrl.study.sweep`).
    extra_metrics : dict, optional
        Custom metrics ``{name: function(result) -> (B,)}`` recorded as well.

    Returns
    -------
    KpRegion
    """
    from ..control import PDGravityCompensation
    from ..models import Planar2R
    from .engine import sweep

    robot = Planar2R() if robot is None else robot
    k1 = list(np.linspace(2.0, 80.0, 12)) if k1 is None else list(k1)
    k2 = list(np.linspace(2.0, 80.0, 12)) if k2 is None else list(k2)
    alpha = _alpha(robot)
    law = PDGravityCompensation(robot if nominal is None else nominal, Kp=1.0, Kd=Kd, q_d=q_d)
    from .engine import METRICS

    metrics = None if not extra_metrics else {**{m: None for m in METRICS}, **extra_metrics}
    study = sweep(robot, law, gains={"Kp1": k1, "Kp2": k2}, t_final=t_final, q0=q0, dt=dt,
                  converge_tol=tol, metrics=metrics, client=client, chunk_size=chunk_size, progress=progress)
    df = study.frame
    lam = np.linalg.eigvalsh(np.stack([np.diag([a, b]) for a, b in zip(df["Kp1"], df["Kp2"])]))
    df["lambda_min"] = lam[:, 0]
    df["above_bound"] = lam[:, 0] > alpha
    return KpRegion(study, alpha)
