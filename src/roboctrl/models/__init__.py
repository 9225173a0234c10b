"""Robot models: one protocol (:class:`RobotModel`) for every backend.

- :class:`Planar2R`: the closed-form planar 2R arm of the formulary.
- :class:`CartesianRobot`: decoupled prismatic axes (a linear plant, for checks and force loops).
- :mod:`roboctrl.models.symbolic`: any serial arm from a DH table, derived with SymPy
  (its ``planar(n)`` is not re-exported here: ``roboctrl.models.planar`` is the module of
  :class:`PlanarArm`).
- :class:`URDFRobot`: a real robot from a URDF file, through Pinocchio (extra ``urdf``).
- :func:`with_friction` / :class:`Friction`: any model with Coulomb, Stribeck and viscous
  friction added (:class:`FrictionModel`, compiled kernel included).
"""

from .._lazy import lazy_exports
from .base import ModelBase, RobotModel, batch_shape, matvec
from .planar2r import Planar2R

_LAZY = {
    "CartesianRobot": ".linear",
    "PlanarArm": ".planar",
    "URDFRobot": ".urdf",
    "builtin_urdf": ".urdf",
    "urdf_from_robot_data": ".urdf",
    "SymbolicModel": ".symbolic",
    "derive": ".symbolic",
    "derive_robot": ".symbolic",
    "GeneratedModel": ".symbolic",
    "Friction": ".friction",
    "FrictionModel": ".friction",
    "with_friction": ".friction",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY)

__all__ = ["RobotModel", "ModelBase", "Planar2R", "matvec", "batch_shape", *_LAZY]
