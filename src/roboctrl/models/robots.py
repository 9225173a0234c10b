"""Published kinematic and inertial data of the robots the library ships.

One source for every backend: the symbolic derivation (:mod:`roboctrl.models.symbolic`)
and the URDF files written for Pinocchio (:mod:`roboctrl.models.urdf`) both read these
tables, so "the UR5" means the same robot everywhere.

Conventions
-----------
Standard Denavit–Hartenberg: frame :math:`i` follows frame :math:`i-1` by
:math:`\\mathrm{Rot}_z(\\theta_i)\\,\\mathrm{Trans}_z(d_i)\\,\\mathrm{Trans}_x(a_i)\\,\\mathrm{Rot}_x(\\alpha_i)`.
A row is ``(joint_type, a, alpha, d, theta)``: for a revolute joint ``theta`` is the
offset added to :math:`q_i`; for a prismatic one ``d`` is the offset added to :math:`q_i`.
Link :math:`i` is rigidly attached to DH frame :math:`i`; its centre of mass ``com`` and
its inertia tensor ``inertia`` (about the centre of mass) are expressed in that frame.
``gravity`` is the gravity acceleration vector in the base frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["DHRow", "Link", "RobotData", "planar_2r", "planar_3r", "ur5", "CATALOG"]


@dataclass(frozen=True)
class DHRow:
    joint_type: str  # "R" or "P"
    a: float
    alpha: float
    d: float
    theta: float = 0.0


@dataclass(frozen=True)
class Link:
    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, float, float], ...]  # 3×3 about the centre of mass
    damping: float = 0.0  # viscous friction of the joint that moves this link


@dataclass(frozen=True)
class RobotData:
    name: str
    dh: tuple[DHRow, ...]
    links: tuple[Link, ...]
    gravity: tuple[float, float, float]

    @property
    def n(self) -> int:
        return len(self.dh)


def _rod(mass: float, length: float, along: str = "x", radius: float = 0.0):
    """Inertia of a solid cylinder of given length along an axis (thin rod when radius = 0)."""
    axial = 0.5 * mass * radius**2
    transverse = mass * (3 * radius**2 + length**2) / 12.0
    d = {"x": (axial, transverse, transverse), "y": (transverse, axial, transverse),
         "z": (transverse, transverse, axial)}[along]
    return tuple(tuple(float(d[i]) if i == j else 0.0 for j in range(3)) for i in range(3))


def planar_2r(
    l: Sequence[float] = (1.0, 1.0), m: Sequence[float] = (1.0, 1.0),
    dc: Sequence[float] = (0.5, 0.5), I: Sequence[float] = (1 / 12, 1 / 12), g0: float = 9.81,
) -> RobotData:
    """The planar 2R of the formulary; the same robot as :class:`~roboctrl.models.Planar2R`.

    DH frame :math:`i` sits at the distal end of link :math:`i`, so the centre of mass is
    at :math:`(d_{ci} - l_i, 0, 0)`; the motion is in the x–y plane, gravity along −y.
    """
    dh = tuple(DHRow("R", float(li), 0.0, 0.0) for li in l)
    links = tuple(
        Link(float(mi), (float(di - li), 0.0, 0.0),
             ((float(Ii), 0.0, 0.0), (0.0, float(Ii), 0.0), (0.0, 0.0, float(Ii))))
        for li, mi, di, Ii in zip(l, m, dc, I)
    )
    return RobotData("planar_2r", dh, links, (0.0, -float(g0), 0.0))


def planar_3r(
    l: Sequence[float] = (1.0, 1.0, 1.0), m: Sequence[float] = (1.0, 1.0, 1.0), g0: float = 9.81
) -> RobotData:
    """A planar 3R of uniform rods (centre of mass at mid-link, :math:`I = m l^2/12`)."""
    dh = tuple(DHRow("R", float(li), 0.0, 0.0) for li in l)
    links = tuple(Link(float(mi), (-li / 2.0, 0.0, 0.0), _rod(mi, li, "x")) for li, mi in zip(l, m))
    return RobotData("planar_3r", dh, links, (0.0, -float(g0), 0.0))


def ur5() -> RobotData:
    """Universal Robots UR5: the published DH parameters, masses and centres of mass.

    DH (standard): :math:`d_1 = 0.089159`, :math:`a_2 = -0.425`, :math:`a_3 = -0.39225`,
    :math:`d_4 = 0.10915`, :math:`d_5 = 0.09465`, :math:`d_6 = 0.0823` m,
    :math:`\\alpha = (\\pi/2, 0, 0, \\pi/2, -\\pi/2, 0)`; masses
    (3.7, 8.393, 2.33, 1.219, 1.219, 0.1879) kg; centres of mass in the DH frames as
    published by the manufacturer. The manufacturer gives no inertia tensors; each link is
    modelled as a solid cylinder of its length along its main axis (radius 0.06 m for the
    shoulder and arm, 0.045 m for the wrist) — documented, not published, values.
    """
    p2 = np.pi / 2
    dh = (
        DHRow("R", 0.0, p2, 0.089159),
        DHRow("R", -0.425, 0.0, 0.0),
        DHRow("R", -0.39225, 0.0, 0.0),
        DHRow("R", 0.0, p2, 0.10915),
        DHRow("R", 0.0, -p2, 0.09465),
        DHRow("R", 0.0, 0.0, 0.0823),
    )
    masses = (3.7, 8.393, 2.33, 1.219, 1.219, 0.1879)
    coms = (
        (0.0, -0.02561, 0.00193),
        (0.2125, 0.0, 0.11336),
        (0.15, 0.0, 0.0265),
        (0.0, -0.0018, 0.01634),
        (0.0, 0.0018, 0.01634),
        (0.0, 0.0, -0.001159),
    )
    inertias = (
        _rod(3.7, 0.15, "y", 0.06),
        _rod(8.393, 0.425, "x", 0.06),
        _rod(2.33, 0.39225, "x", 0.06),
        _rod(1.219, 0.12, "y", 0.045),
        _rod(1.219, 0.12, "y", 0.045),
        _rod(0.1879, 0.0823, "z", 0.045),
    )
    links = tuple(Link(m, c, inn) for m, c, inn in zip(masses, coms, inertias))
    return RobotData("ur5", dh, links, (0.0, 0.0, -9.81))


CATALOG = {"2r": planar_2r, "planar_2r": planar_2r, "3r": planar_3r, "planar_3r": planar_3r,
           "ur5": ur5}
