"""The tour's visual-servoing case: a camera on a UR5 (kinematics) servoing on a square
target from a displaced, rotated view, with its figures (formulary §17)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..vision.ibvs import VisualServoResult

__all__ = ["tour_section"]


def tour_section(
    T: float = 6.0, dt: float = 0.02, k: float = 1.0
) -> tuple[VisualServoResult, dict[str, Figure]]:
    """Eye-in-hand IBVS on the UR5 (DH kinematics), :math:`\\hat L` at the current features.

    The desired view is the square target 0.5 m in front of the camera at a reference
    configuration; the arm starts from a configuration that shifts and rotates that view.

    Returns
    -------
    result : VisualServoResult
    figures : dict of str → matplotlib Figure
        ``"image"`` (feature trajectories), ``"signals"`` (errors and twist),
        ``"path"`` (camera path in 3-D).

    >>> res, figs = tour_section(T=1.0, dt=0.05)
    >>> sorted(figs), bool(res.final_error() < 0.5 * res.error_norm()[0])
    (['image', 'path', 'signals'], True)
    """
    from ..models.robots import ur5
    from ..plot.vision import plot_camera_path, plot_image_features, plot_servo_signals
    from ..vision.camera import PinholeCamera
    from ..vision.geometry import points_in_camera
    from ..vision.ibvs import IBVS, simulate_eye_in_hand
    from ..vision.kinematics import DHKinematics
    from ..vision.tour import square_target

    arm = DHKinematics(ur5())
    cam = PinholeCamera(800.0)
    q_goal = np.array([0.0, -1.9, 1.7, -1.4, -1.57, 0.0])
    T_goal = arm.pose(q_goal)
    Z_d = 0.5
    target = square_target(T_goal[:3, 3] + Z_d * T_goal[:3, 2], 0.15, T_goal[:3, :3])
    s_d = cam.project(points_in_camera(T_goal, target)).reshape(-1)
    law = IBVS(cam, s_d, k, interaction="current", depth="true", Z_d=Z_d)
    q0 = q_goal + np.array([0.05, -0.04, 0.05, 0.05, -0.05, 0.5])
    res = simulate_eye_in_hand(law, arm, q0, target, T, dt)
    figs = {"image": plot_image_features(res), "signals": plot_servo_signals(res),
            "path": plot_camera_path(res)}
    return res, figs
