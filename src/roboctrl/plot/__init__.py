"""Figures. Every function takes ``ax=None`` (or ``fig=None``) and returns the figure;
nothing here calls ``plt.show()``. Matplotlib loads with the first function used."""

from .._lazy import lazy_exports

_LAZY = {
    "plot_result": ".timeseries",
    "new_figure": ".timeseries",
    "arm_gif": ".animation",
    "plot_path": ".cartesian",
    "plot_task_frame_errors": ".cartesian",
    "plot_manipulability": ".cartesian",
    "plot_cartesian": ".cartesian",
    "plot_contact": ".interaction",
    "plot_constraint": ".interaction",
    "plot_force_step": ".interaction",
    "plot_hybrid": ".interaction",
    "plot_ilc": ".learning",
    "plot_lyapunov": ".lyapunov",
    "plot_tracking_error": ".tracking",
    "plot_parameter_estimates": ".tracking",
    "plot_torques": ".tracking",
    "plot_image_features": ".vision",
    "plot_servo_signals": ".vision",
    "plot_camera_path": ".vision",
    "plot_robot_3d": ".robot3d",
    "plot_run_3d": ".robot3d",
    "plot_bode": ".frequency",
    "plot_nyquist": ".frequency",
    "plot_root_locus": ".frequency",
    "plot_force_frequency": ".frequency",
    "animation_html": "..simulation.viewer",
    "write_animation": "..simulation.viewer",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = [*_LAZY]
