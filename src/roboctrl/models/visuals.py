"""The visual geometry of a URDF robot: its ``<visual>`` boxes, cylinders, spheres and meshes
(trimesh, an optional extra) and where its links are.

A visual of link :math:`l` is drawn at :math:`{}^0T_l(q)\\,T_{origin}` (URDF: the
``<origin xyz rpy>`` of the element, :math:`R = R_z(y)R_y(p)R_x(r)`), :math:`{}^0T_l` the
Pinocchio body frame of the link.
"""

from __future__ import annotations

import functools
import pathlib
import xml.etree.ElementTree as ET
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .._optional import require

__all__ = ["urdf_visuals", "link_poses"]


def _rpy(rpy) -> np.ndarray:
    """:math:`R = R_z(y)R_y(p)R_x(r)` (URDF's roll–pitch–yaw)."""
    r, p, y = rpy
    cr, sr, cp, sp_, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp_ * sr - sy * cr, cy * sp_ * cr + sy * sr],
                     [sy * cp, sy * sp_ * sr + cy * cr, sy * sp_ * cr - cy * sr],
                     [-sp_, cp * sr, cp * cr]])


def _resolve(filename: str, base: pathlib.Path) -> pathlib.Path | None:
    """A mesh path of a URDF: relative to the file, ``file://``, or ``package://pkg/…``
    looked up in the URDF's folder and its parents."""
    if filename.startswith("file://"):
        p = pathlib.Path(filename[7:])
        return p if p.is_file() else None
    if filename.startswith("package://"):
        rest = pathlib.Path(filename[10:])
        for root in (base, *base.parents):
            for cand in (root / rest, root / pathlib.Path(*rest.parts[1:])):
                if cand.is_file():
                    return cand
        return None
    p = pathlib.Path(filename)
    p = p if p.is_absolute() else base / p
    return p if p.is_file() else None


@functools.lru_cache(maxsize=8)
def _visuals_of(path: str, stamp: float) -> tuple:
    import trimesh

    root = ET.parse(path).getroot()
    base = pathlib.Path(path).parent
    out = []
    for link in root.iter("link"):
        for vis in link.findall("visual"):
            T = np.eye(4)
            org = vis.find("origin")
            if org is not None:
                T[:3, 3] = [float(v) for v in org.get("xyz", "0 0 0").split()]
                T[:3, :3] = _rpy([float(v) for v in org.get("rpy", "0 0 0").split()])
            geo = vis.find("geometry")
            shape = None if geo is None else next(iter(geo), None)
            if shape is None:
                continue
            if shape.tag == "box":
                mesh = trimesh.creation.box(extents=[float(v) for v in shape.get("size").split()])
            elif shape.tag == "cylinder":
                mesh = trimesh.creation.cylinder(radius=float(shape.get("radius")),
                                                 height=float(shape.get("length")), sections=24)
            elif shape.tag == "sphere":
                mesh = trimesh.creation.icosphere(subdivisions=2, radius=float(shape.get("radius")))
            elif shape.tag == "mesh":
                f = _resolve(shape.get("filename", ""), base)
                if f is None:
                    continue
                mesh = trimesh.load(str(f), force="mesh")
                if shape.get("scale"):
                    mesh.apply_scale([float(v) for v in shape.get("scale").split()])
            else:
                continue
            out.append((link.get("name"), T, np.asarray(mesh.vertices, dtype=float),
                        np.asarray(mesh.faces, dtype=int)))
    return tuple(out)


def urdf_visuals(robot: Any) -> list:
    """``[(link name, T_origin (4, 4), vertices (V, 3), faces (F, 3)), …]`` of the
    ``<visual>`` elements of the URDF file a :class:`~roboctrl.models.urdf.URDFRobot` was
    read from; ``[]`` when it was not read from a file, has none, or trimesh is absent."""
    source = pathlib.Path(str(getattr(robot, "source", "")))
    if not source.is_file():
        return []
    try:
        import trimesh  # noqa: F401 - optional
    except ImportError:
        return []
    return list(_visuals_of(str(source), source.stat().st_mtime))


def link_poses(robot: Any, q: ArrayLike, names: Any) -> dict:
    """:math:`{}^0T_{link}(q)` of the URDF links ``names`` (Pinocchio body frames)."""
    pin = require("pinocchio", "link_poses")

    m = robot.pinocchio_model
    d = m.createData()
    pin.framesForwardKinematics(m, d, np.asarray(q, dtype=float))
    return {nm: d.oMf[m.getFrameId(nm)].homogeneous for nm in names if m.existFrame(nm)}
