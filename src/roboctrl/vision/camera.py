"""Pinhole camera, perspective projection and the point-feature interaction matrix (§17).

Conventions
-----------
The camera frame has its origin at the optical centre, :math:`z` along the optical axis
(forward), :math:`x` to the right and :math:`y` down in the image. A point
:math:`P = (X, Y, Z)` in the camera frame projects to the **centred** image coordinates

.. math:: u = \\lambda \\frac{X}{Z}, \\qquad v = \\lambda \\frac{Y}{Z}

(formulary §17), with :math:`\\lambda` the focal length in the unit of :math:`u, v`
(pixels, or metres for metric image coordinates). Pixel coordinates add the principal
point: :math:`(u_p, v_p) = (u + c_u, v + c_v)`. The interaction matrix and every law of
:mod:`roboctrl.vision` work in centred coordinates; only the image-boundary check and the
plots use pixels. A feature vector stacks the points: :math:`s = (u_1, v_1, \\dots, u_k,
v_k)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_array, as_positive, as_vector, check_finite, describe
from ..errors import DimensionError, ParameterError

__all__ = ["PinholeCamera", "interaction_matrix", "project"]


def project(P: ArrayLike, focal: float) -> NDArray[np.float64]:
    """Centred image coordinates of points given in the camera frame.

    .. math:: (u, v) = \\frac{\\lambda}{Z}(X, Y)

    Parameters
    ----------
    P : (..., 3) array
        Points in the camera frame; every depth :math:`Z` must be positive.
    focal : float
        Focal length :math:`\\lambda`.

    Returns
    -------
    (..., 2) array of :math:`(u, v)`.

    >>> project([0.1, -0.2, 2.0], 800.0)
    array([ 40., -80.])
    """
    P = as_vector("P", P, 3)
    lam = float(as_positive("focal", focal, ()))
    Z = P[..., 2]
    if np.any(Z <= 0):
        raise ParameterError(
            f"P: expected points in front of the camera (depth Z > 0), got depths {describe(Z)}"
        )
    return lam * P[..., :2] / Z[..., None]


def interaction_matrix(u: ArrayLike, v: ArrayLike, Z: ArrayLike, focal: float) -> NDArray[np.float64]:
    """Interaction matrix of point features (formulary §17 as corrected, corrections §17).

    For a static point seen by a camera moving with twist :math:`(V, \\Omega)` (linear
    and angular velocity of the camera, expressed in the camera frame):

    .. math::

        \\begin{bmatrix}\\dot u\\\\ \\dot v\\end{bmatrix} =
        \\begin{bmatrix}
        -\\frac{\\lambda}{Z} & 0 & \\frac{u}{Z} & \\frac{uv}{\\lambda} &
        -\\left(\\lambda + \\frac{u^2}{\\lambda}\\right) & v \\\\
        0 & -\\frac{\\lambda}{Z} & \\frac{v}{Z} & \\lambda + \\frac{v^2}{\\lambda} &
        -\\frac{uv}{\\lambda} & -u
        \\end{bmatrix}
        \\begin{bmatrix}V\\\\ \\Omega\\end{bmatrix}

    The formulary prints :math:`\\lambda + u^2/\\lambda` and :math:`u` in the second row;
    the corrections give :math:`\\lambda + v^2/\\lambda` and :math:`-u` (verified in the
    tests against a finite difference of the projection).

    Parameters
    ----------
    u, v : float or (..., k) array
        Centred image coordinates of the :math:`k` points (scalars: one point).
    Z : float or (..., k) array
        Their depths in the camera frame (positive); broadcast against ``u``.
    focal : float
        Focal length :math:`\\lambda`, in the unit of ``u, v``.

    Returns
    -------
    (..., 2k, 6) array
        The stacked matrix: rows :math:`2i, 2i+1` belong to point :math:`i`.

    >>> interaction_matrix(0.0, 0.0, 2.0, 1.0)
    array([[-0.5,  0. ,  0. ,  0. , -1. ,  0. ],
           [ 0. , -0.5,  0. ,  1. , -0. , -0. ]])
    """
    u = check_finite("u", as_array("u", u))
    v = check_finite("v", as_array("v", v))
    Z = check_finite("Z", as_array("Z", Z))
    lam = float(as_positive("focal", focal, ()))
    try:
        u, v, Z = np.broadcast_arrays(u, v, Z)
    except ValueError as exc:
        raise DimensionError(
            f"u, v, Z: expected broadcastable shapes, got {np.shape(u)}, {np.shape(v)}, "
            f"{np.shape(Z)}"
        ) from exc
    if np.any(Z <= 0):
        raise ParameterError(f"Z: expected positive depths, got {describe(Z)}")
    if u.ndim == 0:
        u, v, Z = u[None], v[None], Z[None]
    iz = 1.0 / Z
    zero = np.zeros_like(u)
    row1 = np.stack([-lam * iz, zero, u * iz, u * v / lam, -(lam + u * u / lam), v], axis=-1)
    row2 = np.stack([zero, -lam * iz, v * iz, lam + v * v / lam, -u * v / lam, -u], axis=-1)
    L = np.stack([row1, row2], axis=-2)  # (..., k, 2, 6)
    return L.reshape(L.shape[:-3] + (2 * L.shape[-3], 6))


@dataclass(frozen=True)
class PinholeCamera:
    """An ideal pinhole camera.

    Parameters
    ----------
    focal : float
        Focal length :math:`\\lambda` [px] (or [m] with metric image coordinates).
    image_size : (2,) of float
        Width and height of the image, in the unit of ``focal`` (default 640 × 480 px).
    principal_point : (2,) of float or None
        Pixel coordinates :math:`(c_u, c_v)` of the optical axis; default the image centre.

    >>> cam = PinholeCamera(800.0)
    >>> cam.to_pixels(cam.project([[0.1, -0.2, 2.0]]))
    array([[360., 160.]])
    """

    focal: float = 800.0
    image_size: tuple[float, float] = (640.0, 480.0)
    principal_point: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        f = float(as_positive("focal", self.focal, ()))
        size = as_positive("image_size", self.image_size, (2,))
        pp = size / 2 if self.principal_point is None else as_vector(
            "principal_point", self.principal_point, 2, batch=False)
        object.__setattr__(self, "focal", f)
        object.__setattr__(self, "image_size", tuple(float(x) for x in size))
        object.__setattr__(self, "principal_point", tuple(float(x) for x in pp))

    def project(self, P: ArrayLike) -> NDArray[np.float64]:
        """Centred coordinates ``(..., k, 2)`` of points ``(..., k, 3)`` in the camera frame."""
        return project(P, self.focal)

    def to_pixels(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates of centred coordinates ``(..., 2)``."""
        return np.asarray(uv, float) + np.asarray(self.principal_point)

    def from_pixels(self, pix: ArrayLike) -> NDArray[np.float64]:
        """Centred coordinates of pixel coordinates ``(..., 2)``."""
        return np.asarray(pix, float) - np.asarray(self.principal_point)

    def in_image(self, uv: ArrayLike) -> NDArray[np.bool_]:
        """Whether centred coordinates ``(..., 2)`` fall inside the image (bool, ``(...)``)."""
        p = self.to_pixels(uv)
        w, h = self.image_size
        return (p[..., 0] >= 0) & (p[..., 0] <= w) & (p[..., 1] >= 0) & (p[..., 1] <= h)

    def interaction_matrix(self, s: ArrayLike, Z: ArrayLike) -> NDArray[np.float64]:
        """:func:`interaction_matrix` of a stacked feature vector ``s`` ``(..., 2k)``."""
        s = np.asarray(s, float)
        return interaction_matrix(s[..., 0::2], s[..., 1::2], Z, self.focal)
