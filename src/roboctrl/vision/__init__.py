"""Image-based visual servoing (formulary §17, corrections §17).

- :mod:`.camera`: :class:`PinholeCamera`, :func:`project`, :func:`interaction_matrix`.
- :mod:`.geometry`: camera poses (:func:`look_at`, :func:`points_in_camera`, …).
- :mod:`.ibvs`: the law :class:`IBVS` and the simulations :func:`simulate_camera`
  (free-flying camera) and :func:`simulate_eye_in_hand` (camera on an arm).
- :mod:`.kinematics`: :class:`DHKinematics`, a kinematics-only serial chain.

The tour's case with its figures is :func:`roboctrl.report.vision.tour_section`.
"""

from .._deprecated import lazy_exports_with_moved

_LAZY = {
    "PinholeCamera": ".camera",
    "project": ".camera",
    "interaction_matrix": ".camera",
    "look_at": ".geometry",
    "pose": ".geometry",
    "rot_z": ".geometry",
    "points_in_camera": ".geometry",
    "IBVS": ".ibvs",
    "VisualServoResult": ".ibvs",
    "FeatureVisibilityError": "..errors",
    "simulate_camera": ".ibvs",
    "simulate_eye_in_hand": ".ibvs",
    "camera_jacobian": ".ibvs",
    "DHKinematics": ".kinematics",
}
# moved to roboctrl.report.vision (it draws figures); the module's shim warns
_MOVED = {"tour_section": ".tour"}
__getattr__, __dir__ = lazy_exports_with_moved(__name__, _LAZY, _MOVED)

__all__ = [*_LAZY]
