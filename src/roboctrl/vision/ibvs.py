"""Image-based visual servoing: the law and its closed loops (formulary §17).

The law drives the stacked point features :math:`s` to their desired values :math:`s^*`
with the camera twist

.. math:: v_c = \\begin{bmatrix}V\\\\ \\Omega\\end{bmatrix} = -k\\,\\hat L^{+}(s - s^*),

which imposes :math:`\\dot e = -k L \\hat L^{+} e` on :math:`e = s - s^*`: with
:math:`\\hat L = L` and :math:`e` in the range of :math:`L` (always true near convergence),
:math:`e(t) = e(0)\\,e^{-kt}`. Two kinematic loops are simulated: a free-flying camera
(:func:`simulate_camera`, the commanded twist applied exactly) and a camera carried by an
arm (:func:`simulate_eye_in_hand`, :math:`\\dot q = J_c^{+}(q) v_c`).

Choices of :math:`\\hat L` (``interaction=``), and their behaviour on the classic hard
case, a rotation about the optical axis by an angle near :math:`\\pi` (Chaumette 1998,
verified in ``tests/test_vision.py``):

``"current"``  :math:`L(s, \\hat Z)`: the features move on straight image lines towards
    their goals, which for a large rotation passes near the image centre; the camera
    first *retreats* along the optical axis (for a centred square at depth :math:`Z^*`, by
    about :math:`4.8Z^*` at 160°, :math:`10.5Z^*` at 170°, without bound at 180°), then
    comes back; it converges.
``"desired"``  :math:`L(s^*, Z^*)`: constant; for a large rotation the translation along the
    optical axis has the wrong sign and the camera *advances* towards the target: the
    features spread out and leave the image (a :class:`FeatureVisibilityError`; for a
    centred 0.2 m square at 1 m in a 640 × 480 px image with :math:`\\lambda = 800` px, at
    :math:`t \\approx 0.24/k` s at 160°). At exactly 180° and with an unbounded image,
    :math:`\\dot Z = -kZ^*(1 + Z^*/Z)` and the camera hits the target plane at
    :math:`t = (1 - \\ln 2)/k`.
``"mean"``     :math:`\\tfrac12(L(s,\\hat Z) + L(s^*, Z^*))`: a near-pure rotation about the
    optical axis (the translation stays small); it converges for angles below
    :math:`\\pi` (at exactly :math:`\\pi` the error is orthogonal to the range of
    :math:`\\hat L` and the camera does not move). From an offset start at 150° its camera
    travels :math:`0.036 Z^*` against :math:`2.9 Z^*` for ``"current"``.

Depth :math:`\\hat Z` (``depth=``): ``"true"`` (the simulated depth of each point),
``"constant"`` (``Z_const``, by default the desired depths :math:`Z^*`) or ``"estimated"``
from the known geometry of the target: the apparent size
:math:`\\sigma(s) = \\sqrt{\\tfrac1k\\sum_i \\|s_i - \\bar s\\|^2}` of the feature cloud is
inversely proportional to the depth of a target parallel to the image plane, so
:math:`\\hat Z_i = Z_i^*\\,\\sigma(s^*)/\\sigma(s)` (exact for a fronto-parallel planar
target, a first-order estimate otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NoReturn, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._deprecated import warn_moved
from .._validate import as_array, as_positive, as_square, as_vector, check_finite, describe
from ..control.base import Controller
from ..errors import (
    DimensionError,
    FeatureVisibilityError,
    ModelError,
    ParameterError,
    SimulationError,
)
from .camera import PinholeCamera, interaction_matrix
from .geometry import pose as make_pose
from .geometry import quat_mul, quat_to_rot, rot_to_quat, skew

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    class _Arm(Protocol):
        """What an eye-in-hand camera needs of an arm (e.g. :class:`DHKinematics`)."""

        def pose(self, q: ArrayLike) -> NDArray[np.float64]: ...
        def geometric_jacobian(self, q: ArrayLike) -> NDArray[np.float64]: ...

__all__ = [
    "IBVS",
    "VisualServoResult",
    "FeatureVisibilityError",
    "simulate_camera",
    "simulate_eye_in_hand",
    "camera_jacobian",
]

_INTERACTIONS = ("current", "desired", "mean")
_DEPTHS = ("true", "constant", "estimated")


def _features(name: str, s) -> np.ndarray:
    a = check_finite(name, as_array(name, s))
    if a.ndim == 2 and a.shape[-1] == 2:
        a = a.reshape(-1)
    if a.ndim != 1 or a.size == 0 or a.size % 2:
        raise DimensionError(
            f"{name}: expected k image points as shape (2k,) = (u1, v1, u2, v2, …) or (k, 2), "
            f"got shape {np.shape(s)}"
        )
    return a


def _spread(s) -> np.ndarray:
    """Apparent size of the feature cloud, shape ``(...)``."""
    uv = s.reshape(s.shape[:-1] + (-1, 2))
    c = uv - uv.mean(axis=-2, keepdims=True)
    return np.sqrt((c**2).sum(axis=-1).mean(axis=-1))


class IBVS(Controller):
    """Image-based visual servoing law :math:`v_c = -k\\hat L^{+}(s - s^*)` (§17).

    A kinematic law: its output is the camera twist :meth:`twist` (no torque). The
    interaction matrix is the corrected one (:func:`~roboctrl.vision.interaction_matrix`,
    corrections §17); see the module notes for the choices of :math:`\\hat L` and
    :math:`\\hat Z`.

    Parameters
    ----------
    camera : PinholeCamera
        The law's own camera model (``self.model``): its focal length.
    s_d : (2k,) or (k, 2)
        Desired centred features :math:`s^*` (``self.reference``).
    k : float or array
        Positive gain [1/s]; an array is a batch of gains (the twist gains its axes).
    interaction : {"current", "desired", "mean"}
        Where :math:`\\hat L` is evaluated.
    depth : {"true", "constant", "estimated"}
        Depth used in :math:`L(s, \\hat Z)`.
    Z_d : float or (k,)
        Depths :math:`Z^*` of the points at the desired pose; needed for ``"desired"``,
        ``"mean"``, ``"constant"`` (default constant) and ``"estimated"``.
    Z_const : float or (k,), optional
        The constant depth for ``depth="constant"`` (default ``Z_d``).

    >>> law = IBVS(PinholeCamera(1.0), [0.1, 0.1, -0.1, 0.1, -0.1, -0.1, 0.1, -0.1],
    ...            k=1.0, interaction="desired", Z_d=1.0)
    >>> law.twist(1.1 * law.s_d).round(6) + 0.0  # too spread: move back (V_z < 0)
    array([ 0. ,  0. , -0.1,  0. ,  0. ,  0. ])
    """

    EQUATION = r"v_c = -k\,\hat L^{+}(s - s^{*})"

    def __init__(
        self, camera: PinholeCamera, s_d: ArrayLike, k: ArrayLike = 1.0, *,
        interaction: str = "current", depth: str = "true", Z_d: ArrayLike | None = None,
        Z_const: ArrayLike | None = None,
    ) -> None:
        if not isinstance(camera, PinholeCamera):
            raise ModelError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
        if interaction not in _INTERACTIONS:
            raise ParameterError(
                f"interaction: expected one of {_INTERACTIONS}, got {interaction!r}")
        if depth not in _DEPTHS:
            raise ParameterError(f"depth: expected one of {_DEPTHS}, got {depth!r}")
        self.model = camera
        self.s_d = _features("s_d", s_d)
        self.s_d.setflags(write=False)
        self.reference = self.s_d
        self.n_points = self.s_d.size // 2
        self.k = as_positive("k", k)
        self.interaction = interaction
        self.depth = depth
        need_zd = interaction != "current" or depth in ("estimated",) or (
            depth == "constant" and Z_const is None)
        if Z_d is None and need_zd:
            raise ParameterError(
                f"Z_d: expected the desired depths (a positive float or {self.n_points} values) "
                f"for interaction={interaction!r}, depth={depth!r}, got None")
        self.Z_d = None if Z_d is None else self._depths("Z_d", Z_d)
        self.Z_const = (self._depths("Z_const", Z_const) if Z_const is not None else self.Z_d)
        self.L_d = (None if self.Z_d is None
                    else interaction_matrix(self.s_d[0::2], self.s_d[1::2], self.Z_d, camera.focal))
        if depth == "estimated" and not _spread(self.s_d) > 0:
            raise ParameterError("s_d: depth='estimated' needs at least two distinct points")
        self._freeze()

    def _depths(self, name, Z) -> np.ndarray:
        Z = np.broadcast_to(as_positive(name, Z), (self.n_points,)) if np.ndim(Z) == 0 else \
            as_positive(name, Z, (self.n_points,))
        Z = np.array(Z, float)
        Z.setflags(write=False)
        return Z

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.k.shape

    def error(self, s: ArrayLike) -> NDArray[np.float64]:
        """:math:`e = s - s^*`, shape ``(..., 2k)``."""
        return np.asarray(s, float) - self.s_d

    def depth_estimate(self, s: ArrayLike, Z: ArrayLike | None = None) -> NDArray[np.float64]:
        """The depth :math:`\\hat Z` ``(..., k)`` the law uses at features ``s``."""
        s = as_vector("s", s, self.s_d.size)
        if self.depth == "true":
            if Z is None:
                raise ParameterError("Z: depth='true' needs the measured depths, got None")
            Z = as_positive("Z", Z)
            want = s.shape[:-1] + (self.n_points,)
            try:
                return np.broadcast_to(Z, np.broadcast_shapes(Z.shape, want))
            except ValueError:
                raise DimensionError(f"Z: expected the depths of the {self.n_points} points, "
                                     f"shape (..., {self.n_points}) or a scalar, got shape "
                                     f"{Z.shape}") from None
        if self.depth == "constant":
            return np.broadcast_to(self.Z_const, s.shape[:-1] + (self.n_points,))
        ratio = _spread(self.s_d) / _spread(s)
        return self.Z_d * ratio[..., None]

    def interaction_estimate(self, s: ArrayLike, Z: ArrayLike | None = None) -> NDArray[np.float64]:
        """:math:`\\hat L` ``(..., 2k, 6)`` at features ``s`` (and measured depths ``Z``)."""
        if self.interaction == "desired":
            return np.broadcast_to(self.L_d, np.shape(s)[:-1] + self.L_d.shape)
        Zh = self.depth_estimate(s, Z)
        s = np.asarray(s, float)
        L = interaction_matrix(s[..., 0::2], s[..., 1::2], Zh, self.model.focal)
        return L if self.interaction == "current" else 0.5 * (L + self.L_d)

    def twist(self, s: ArrayLike, Z: ArrayLike | None = None) -> NDArray[np.float64]:
        """The commanded camera twist :math:`[V; \\Omega]` ``(..., 6)`` (camera frame)."""
        s = as_vector("s", s, self.s_d.size)
        L = self.interaction_estimate(s, Z)
        e = s - self.s_d
        v = -np.einsum("...ij,...j->...i", np.linalg.pinv(L), e)
        return self.k[..., None] * v

    def torque(self, t: float, q: ArrayLike, dq: ArrayLike, z: ArrayLike) -> NoReturn:
        raise ModelError("IBVS is a kinematic law: use twist(s, Z) or simulate_camera / "
                         "simulate_eye_in_hand, not torque()")

    def __repr__(self) -> str:
        return (f"IBVS(k={self.k.tolist()}, interaction={self.interaction!r}, "
                f"depth={self.depth!r}, points={self.n_points})")


@dataclass(frozen=True, eq=False)
class VisualServoResult:
    """A visual-servoing run, time-major.

    Attributes
    ----------
    t : (T,)
        Sample times [s].
    s : (T, 2k)
        Centred features :math:`(u_1, v_1, \\dots)` as seen by the camera.
    s_d : (2k,)
        Desired features.
    depth : (T, k)
        True depths of the points in the camera frame.
    twist : (T, 6)
        Commanded camera twist :math:`[V; \\Omega]`, camera frame.
    pose : (T, 4, 4)
        Camera poses :math:`T_{wc}`.
    q, dq : (T, n) or None
        Joint positions and velocities (eye-in-hand runs).
    """

    t: NDArray[np.float64]
    s: NDArray[np.float64]
    s_d: NDArray[np.float64]
    depth: NDArray[np.float64]
    twist: NDArray[np.float64]
    pose: NDArray[np.float64]
    camera: PinholeCamera
    law: IBVS | None = None
    points: NDArray[np.float64] | None = None
    q: NDArray[np.float64] | None = None
    dq: NDArray[np.float64] | None = None

    @property
    def e(self) -> NDArray[np.float64]:
        """Feature error :math:`s - s^*`, ``(T, 2k)``."""
        return self.s - self.s_d

    def error_norm(self) -> NDArray[np.float64]:
        """:math:`\\|s - s^*\\|`, ``(T,)``."""
        return np.linalg.norm(self.e, axis=-1)

    def final_error(self) -> float:
        return float(self.error_norm()[-1])

    @property
    def position(self) -> NDArray[np.float64]:
        """Camera path (optical centre in the world frame), ``(T, 3)``."""
        return self.pose[:, :3, 3]

    def pixels(self) -> NDArray[np.float64]:
        """Feature pixel coordinates, ``(T, k, 2)``."""
        return self.camera.to_pixels(self.s.reshape(len(self.t), -1, 2))

    def summary(self) -> dict[str, float]:
        p = self.position
        return {"final_error": self.final_error(),
                "max_retreat": float(np.max(self.depth.mean(axis=1)) - self.depth[0].mean()),
                "path_length": float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())}

    # -- views ---------------------------------------------------------------------
    def plot_features(self, ax: Axes | None = None) -> Figure:
        """Deprecated: :func:`roboctrl.plot.plot_image_features`."""
        from ..plot.vision import plot_image_features  # the deprecation shim (tests/test_layers.py)

        warn_moved("VisualServoResult.plot_features()", "roboctrl.plot.plot_image_features(result)")
        return plot_image_features(self, ax=ax)

    def plot_errors(self, fig: Figure | None = None, *,
                    ax: Axes | Sequence[Axes] | None = None) -> Figure:
        """Deprecated: :func:`roboctrl.plot.plot_servo_signals` (the same ``fig=`` / ``ax=``:
        two axes, the feature errors and the twist)."""
        from ..plot.vision import plot_servo_signals  # the deprecation shim (tests/test_layers.py)

        warn_moved("VisualServoResult.plot_errors()", "roboctrl.plot.plot_servo_signals(result)")
        return plot_servo_signals(self, fig=fig, ax=ax)

    def plot_path(self, ax: Axes | None = None) -> Figure:
        """Deprecated: :func:`roboctrl.plot.plot_camera_path`."""
        from ..plot.vision import plot_camera_path  # the deprecation shim (tests/test_layers.py)

        warn_moved("VisualServoResult.plot_path()", "roboctrl.plot.plot_camera_path(result)")
        return plot_camera_path(self, ax=ax)


# -- closed loops ----------------------------------------------------------------------
def _check_law(law):
    if not callable(getattr(law, "twist", None)) or getattr(law, "s_d", None) is None:
        raise ModelError(f"law: expected an IBVS-like law with twist(s, Z) and s_d, got {law!r}")
    if np.ndim(getattr(law, "k", 1.0)) != 0:
        raise ParameterError(f"law: expected a single gain for a simulation, got k of shape "
                             f"{np.shape(law.k)}")


def _points(points, law) -> np.ndarray:
    P = as_vector("points", points, 3)
    if P.ndim != 2 or P.shape[0] != law.s_d.size // 2:
        raise DimensionError(f"points: expected shape ({law.s_d.size // 2}, 3) (one world point "
                             f"per feature of s_d), got shape {P.shape}")
    return P


class _Recorder:
    def __init__(self, camera, law, points):
        self.camera, self.law, self.points = camera, law, points
        self.rows = {k: [] for k in ("t", "s", "depth", "twist", "pose", "q", "dq")}

    def measure(self, t, T_wc):
        """Features and depths seen from pose ``T_wc``; raises if a point is behind."""
        R, p = T_wc[:3, :3], T_wc[:3, 3]
        Pc = (self.points - p) @ R
        Z = Pc[:, 2]
        bad = np.flatnonzero(~(Z > 0))
        if bad.size:
            i = int(bad[0])
            raise self.error(
                f"feature {i} has depth Z = {Z[i]:.4g} ≤ 0 at t = {t:.4g} s (the point is at "
                f"or behind the camera plane)", t, i, "depth")
        s = (self.camera.focal * Pc[:, :2] / Z[:, None]).reshape(-1)
        return s, Z

    def check_image(self, t, s):
        uv = s.reshape(-1, 2)
        inside = self.camera.in_image(uv)
        if not np.all(inside):
            i = int(np.flatnonzero(~inside)[0])
            px = self.camera.to_pixels(uv[i])
            w, h = self.camera.image_size
            raise self.error(
                f"feature {i} left the image at t = {t:.4g} s: pixel ({px[0]:.1f}, {px[1]:.1f}) "
                f"outside [0, {w:g}] × [0, {h:g}]", t, i, "image")

    def record(self, t, s, Z, v, T_wc, q=None, dq=None):
        for k, x in zip(self.rows, (t, s, Z, v, T_wc, q, dq)):
            self.rows[k].append(x)

    def result(self):
        r = self.rows
        arr = {k: (np.array(v) if v and v[0] is not None else None) for k, v in r.items()}
        if arr["t"] is None:
            arr = {k: None for k in r}
        return VisualServoResult(
            t=arr["t"], s=arr["s"], s_d=np.asarray(self.law.s_d), depth=arr["depth"],
            twist=arr["twist"], pose=arr["pose"], camera=self.camera, law=self.law,
            points=self.points, q=arr["q"], dq=arr["dq"])

    def error(self, message, t, i, reason):
        part = self.result() if self.rows["t"] else None
        return FeatureVisibilityError(message, time=t, feature=i, reason=reason, result=part)


def _rigid(name, T) -> np.ndarray:
    """A homogeneous rigid transform ``(4, 4)``: rotation block in SO(3), last row (0, 0, 0, 1)."""
    T = as_square(name, T, 4)
    if T.ndim != 2:
        raise DimensionError(f"{name}: expected shape (4, 4), got shape {T.shape}")
    R = T[:3, :3]
    if (not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0
            or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=0.0)):
        raise ParameterError(f"{name}: expected a rigid transform [R p; 0 0 0 1] with R a "
                             f"rotation (RᵀR = I, det R = 1), got {describe(T)}")
    return T


def _grid(T, dt):
    T = float(as_positive("T", T, ()))
    dt = float(as_positive("dt", dt, ()))
    n = max(1, int(round(T / dt)))
    return n, T / n


def _rk4(f, t, x, h):
    k1 = f(t, x)
    k2 = f(t + h / 2, x + h / 2 * k1)
    k3 = f(t + h / 2, x + h / 2 * k2)
    k4 = f(t + h, x + h * k3)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def simulate_camera(
    law: IBVS, points: ArrayLike, pose0: ArrayLike, T: float, dt: float = 0.01, *,
    camera: PinholeCamera | None = None,
) -> VisualServoResult:
    """Free-flying camera under an IBVS law: :math:`\\dot T_{wc} = T_{wc}[v_c]^\\wedge`.

    The camera pose is integrated with fixed-step RK4 on (position, unit quaternion),
    :math:`\\dot p = R V`, :math:`\\dot{\\mathsf q} = \\tfrac12 \\mathsf q\\otimes(0, \\Omega)`,
    the quaternion renormalised after each step. At every sample the features are checked:
    a point at depth :math:`Z \\le 0` or a feature outside the image raises
    :class:`FeatureVisibilityError` (with the time, the feature and the partial result).

    Parameters
    ----------
    law : IBVS
        The law (single gain).
    points : (k, 3)
        The target's points in the world frame (static), one per feature of ``law.s_d``.
    pose0 : (4, 4)
        Initial camera pose :math:`T_{wc}(0)`.
    T, dt : float
        Duration and step [s].
    camera : PinholeCamera, optional
        The true camera (default the law's own model).
    """
    _check_law(law)
    camera = law.model if camera is None else camera
    P = _points(points, law)
    T0 = _rigid("pose0", pose0)
    n, h = _grid(T, dt)
    rec = _Recorder(camera, law, P)

    def pose_of(x):
        return make_pose(quat_to_rot(x[3:]), x[:3])

    def f(t, x):
        Tw = pose_of(x)
        s, Z = rec.measure(t, Tw)
        v = law.twist(s, Z)
        dq = 0.5 * quat_mul(x[3:], np.concatenate([[0.0], v[3:]]))
        return np.concatenate([Tw[:3, :3] @ v[:3], dq])

    x = np.concatenate([T0[:3, 3], rot_to_quat(T0[:3, :3])])
    for i in range(n + 1):
        t = i * h
        Tw = pose_of(x)
        s, Z = rec.measure(t, Tw)
        rec.check_image(t, s)
        rec.record(t, s, Z, law.twist(s, Z), Tw)
        if i < n:
            x = _rk4(f, t, x, h)
            x[3:] /= np.linalg.norm(x[3:])
    return rec.result()


def camera_jacobian(arm: _Arm, q: ArrayLike, hand_eye: ArrayLike | None = None) -> NDArray[np.float64]:
    """Camera-frame geometric Jacobian :math:`J_c(q)` ``(..., 6, n)`` of an eye-in-hand camera.

    With the flange pose :math:`T_e(q)`, the base-frame Jacobian :math:`J = [J_v; J_\\omega]`
    of its origin and the camera mounted at :math:`T_{ec}` (``hand_eye``):

    .. math::

        J_c = \\begin{bmatrix}R_c^T & 0\\\\ 0 & R_c^T\\end{bmatrix}
              \\begin{bmatrix}I & -[R_e p_{ec}]_\\times\\\\ 0 & I\\end{bmatrix} J,
        \\qquad R_c = R_e R_{ec},

    so that :math:`[V; \\Omega] = J_c\\dot q` is the camera twist in the camera frame.
    ``arm`` provides ``pose(q)`` and ``geometric_jacobian(q)``.
    """
    _check_arm(arm)
    Tec = np.eye(4) if hand_eye is None else _rigid("hand_eye", hand_eye)
    return _camera_jacobian(arm, q, Tec)


def _check_arm(arm: object) -> None:
    """Refuse an arm without the pose and Jacobian an eye-in-hand camera needs."""
    for m in ("pose", "geometric_jacobian"):
        if not callable(getattr(arm, m, None)):
            raise ModelError(f"arm: the model {type(arm).__name__} does not provide {m}(q), "
                             f"which an eye-in-hand camera needs")


def _camera_jacobian(arm: _Arm, q: ArrayLike, Tec: NDArray[np.float64]) -> NDArray[np.float64]:
    """:func:`camera_jacobian` of an arm already checked, with the checked ``hand_eye``
    transform ``Tec`` (a simulation's steps)."""
    Te = arm.pose(q)
    J = arm.geometric_jacobian(q)
    Re = Te[..., :3, :3]
    r = np.einsum("...ij,j->...i", Re, Tec[:3, 3])
    Rc_T = np.swapaxes(Re @ Tec[:3, :3], -1, -2)
    Jv = J[..., :3, :] - skew(r) @ J[..., 3:, :]
    return np.concatenate([Rc_T @ Jv, Rc_T @ J[..., 3:, :]], axis=-2)


def simulate_eye_in_hand(
    law: IBVS, arm: _Arm, q0: ArrayLike, points: ArrayLike, T: float, dt: float = 0.01, *,
    hand_eye: ArrayLike | None = None, camera: PinholeCamera | None = None,
) -> VisualServoResult:
    """Camera on an arm under an IBVS law: :math:`\\dot q = J_c^{+}(q)\\,v_c` (kinematic).

    :math:`J_c` is :func:`camera_jacobian`; the camera pose is
    :math:`T_{wc} = T_e(q)\\,T_{ec}` (world = arm base). Integrated with fixed-step RK4 in
    :math:`q`; the same visibility checks as :func:`simulate_camera`.

    Parameters
    ----------
    law : IBVS
    arm : model with ``pose(q)`` and ``geometric_jacobian(q)``
        e.g. :class:`~roboctrl.vision.DHKinematics` of :func:`roboctrl.models.robots.ur5`.
    q0 : (n,)
        Initial joint positions.
    points : (k, 3)
        Target points in the base frame.
    T, dt : float
        Duration and step [s].
    hand_eye : (4, 4), optional
        Camera pose :math:`T_{ec}` in the flange frame (default identity).
    camera : PinholeCamera, optional
        The true camera (default the law's model).
    """
    _check_law(law)
    _check_arm(arm)  # once: the steps call _camera_jacobian
    camera = law.model if camera is None else camera
    P = _points(points, law)
    Tec = np.eye(4) if hand_eye is None else _rigid("hand_eye", hand_eye)
    q = as_vector("q0", q0, np.size(q0), batch=False).copy()
    nq = getattr(arm, "n", None)
    nq = camera_jacobian(arm, q, Tec).shape[-1] if nq is None else int(nq)
    if nq != q.size:
        raise DimensionError(f"q0: expected shape ({nq},) for this arm, got shape {q.shape}")
    n, h = _grid(T, dt)
    rec = _Recorder(camera, law, P)

    def cam_pose(q):
        return arm.pose(q) @ Tec

    def f(t, q):
        s, Z = rec.measure(t, cam_pose(q))
        v = law.twist(s, Z)
        return np.linalg.pinv(_camera_jacobian(arm, q, Tec)) @ v

    for i in range(n + 1):
        t = i * h
        Tw = cam_pose(q)
        s, Z = rec.measure(t, Tw)
        rec.check_image(t, s)
        v = law.twist(s, Z)
        dq = np.linalg.pinv(_camera_jacobian(arm, q, Tec)) @ v
        rec.record(t, s, Z, v, Tw, q.copy(), dq)
        if not np.all(np.isfinite(dq)):
            raise SimulationError(f"non-finite joint velocity at t = {t:.4g} s: {describe(dq)}",
                                  time=t, state=q.copy(), result=rec.result())
        if i < n:
            q = _rk4(f, t, q, h)
    return rec.result()
