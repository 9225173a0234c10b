"""Camera poses: homogeneous transforms, look-at, quaternions for integration on SO(3).

A camera pose is the homogeneous transform :math:`T_{wc} = [R, p; 0, 1]` of the camera
frame in the world frame (columns of :math:`R`: the camera axes in world coordinates,
:math:`p`: the optical centre). A world point :math:`P_w` is seen at
:math:`P_c = R^T (P_w - p)`. All functions take leading batch axes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_square, as_vector
from ..errors import ParameterError

__all__ = ["pose", "look_at", "rot_x", "rot_y", "rot_z", "points_in_camera", "skew"]


def skew(w: ArrayLike) -> NDArray[np.float64]:
    """:math:`[w]_\\times`, shape ``(..., 3, 3)``, with :math:`[w]_\\times x = w \\times x`."""
    w = np.asarray(w, float)
    z = np.zeros_like(w[..., 0])
    return np.stack([np.stack([z, -w[..., 2], w[..., 1]], -1),
                     np.stack([w[..., 2], z, -w[..., 0]], -1),
                     np.stack([-w[..., 1], w[..., 0], z], -1)], -2)


def pose(R: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """The homogeneous transform ``(..., 4, 4)`` of a rotation and a translation."""
    R = as_square("R", R, 3)
    p = as_vector("p", p, 3)
    shape = np.broadcast_shapes(R.shape[:-2], p.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = p
    T[..., 3, 3] = 1.0
    return T


def _rot(axis: int, angle) -> np.ndarray:
    a = np.asarray(angle, float)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def rot_x(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation about :math:`x` by ``angle`` [rad], shape ``(..., 3, 3)``."""
    return _rot(0, angle)


def rot_y(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation about :math:`y` by ``angle`` [rad], shape ``(..., 3, 3)``."""
    return _rot(1, angle)


def rot_z(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotation about :math:`z` by ``angle`` [rad], shape ``(..., 3, 3)``.

    >>> rot_z(np.pi / 2).round(12) @ [1.0, 0.0, 0.0]
    array([0., 1., 0.])
    """
    return _rot(2, angle)


def look_at(
    eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0), roll: float = 0.0
) -> NDArray[np.float64]:
    """Pose of a camera at ``eye`` whose optical axis points at ``target``.

    The image :math:`x` axis is horizontal (orthogonal to ``up``), :math:`y` points
    "down" (against ``up``); ``roll`` then rotates the camera about its optical axis.

    >>> T = look_at([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    >>> T[:3, 2]  # the optical axis, in the world frame
    array([ 0.,  0., -1.])
    """
    eye = as_vector("eye", eye, 3)
    target = as_vector("target", target, 3)
    up = as_vector("up", up, 3)
    f = target - eye
    nf = np.linalg.norm(f, axis=-1, keepdims=True)
    if np.any(nf == 0):
        raise ParameterError("target: expected a point different from eye, got the same point")
    z = f / nf
    x = np.cross(z, up)
    nx = np.linalg.norm(x, axis=-1, keepdims=True)
    if np.any(nx < 1e-12):
        raise ParameterError(f"up: expected a direction not parallel to the optical axis, got {up}")
    x = x / nx
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=-1) @ rot_z(roll)
    return pose(R, eye)


def points_in_camera(T_wc: ArrayLike, P_w: ArrayLike) -> NDArray[np.float64]:
    """Camera-frame coordinates :math:`R^T(P_w - p)` of world points.

    Parameters
    ----------
    T_wc : (..., 4, 4)
        Camera pose.
    P_w : (k, 3) or (..., k, 3)
        Points in the world frame.

    Returns
    -------
    (..., k, 3)
    """
    T = as_square("T_wc", T_wc, 4)
    P = as_vector("P_w", P_w, 3)
    R, p = T[..., :3, :3], T[..., :3, 3]
    return np.einsum("...ji,...kj->...ki", R, P - p[..., None, :])


# -- unit quaternions (w, x, y, z), used to integrate the camera attitude --------------
def quat_mul(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product of quaternions ``(..., 4)``."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_to_rot(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a (normalised here) quaternion ``(w, x, y, z)``."""
    q = np.asarray(q, float)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def rot_to_quat(R: ArrayLike) -> NDArray[np.float64]:
    """A unit quaternion ``(w, x, y, z)`` of a rotation matrix (one matrix, ``(3, 3)``)."""
    R = np.asarray(R, float)
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, float)
    return q / np.linalg.norm(q)
