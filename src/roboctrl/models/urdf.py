"""Real robots from URDF files, through Pinocchio (extra ``roboctrl[urdf]``).

:class:`URDFRobot` implements the whole model protocol of :mod:`roboctrl.models.base`
with Pinocchio's rigid-body algorithms:

.. math::

    M(q)\\ddot q + S(q, \\dot q)\\dot q + g(q) + F_v \\dot q = \\tau ,

with :math:`M` from the composite-rigid-body algorithm (symmetrised), :math:`S` the
Christoffel factorisation of Pinocchio's ``computeCoriolisMatrix`` (so that
:math:`\\dot M - 2S` is skew and :math:`S(q, v)w = S(q, w)v`), :math:`g` and its exact
Jacobian :math:`\\partial g/\\partial q`, :math:`F_v` from the URDF
``<dynamics damping="…">`` tags, and the kinematics of one chosen frame (formulary,
sections 8–12).

The regressor is the two-velocity (Slotine–Li) form

.. math::

    Y(q, \\dot q, \\dot q_r, \\ddot q_r)\\,a = M(q)\\ddot q_r + S(q, \\dot q)\\dot q_r + g(q)
      + F_v \\dot q_r ,

with :math:`a` the stacked inertial parameters of Pinocchio (10 per body:
:math:`m, m c_x, m c_y, m c_z, I_{xx}, I_{xy}, I_{yy}, I_{xz}, I_{yz}, I_{zz}`, the inertia
about the body origin in the body frame), followed by the damping coefficients when they
are regressed. Pinocchio's joint-torque regressor :math:`Y_p(q, v, \\dot v)` has a single
velocity: :math:`Y_p a = M\\dot v + S(q, v)v + g`. Because the Christoffel form is the
symmetric bilinear map :math:`B(v, w) = S(q, v)w = S(q, w)v` whose diagonal is
:math:`c(q, v) = B(v, v)`, polarisation gives :math:`S(q, \\dot q)\\dot q_r =
\\tfrac14\\,[c(q, \\dot q + \\dot q_r) - c(q, \\dot q - \\dot q_r)]`, hence

.. math::

    Y = Y_p(q, 0, \\ddot q_r)
      + \\tfrac14\\left[Y_p(q, \\dot q + \\dot q_r, 0) - Y_p(q, \\dot q - \\dot q_r, 0)\\right]
      \\ (+\\ \\operatorname{diag}(\\dot q_r)).

Shipped robots (written by :func:`urdf_from_robot_data` from the tables of
:mod:`roboctrl.models.robots`): ``"2r"``, ``"3r"`` (planar, gravity along :math:`-y`) and
``"ur5"`` (gravity along :math:`-z`); see :func:`builtin_urdf`. Robots of the package
``example-robot-data`` are found by :meth:`URDFRobot.builtin` when it is installed.

Pinocchio is imported only here, so ``import roboctrl`` does not need it.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
import threading
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._optional import require
from .._validate import as_array, as_positive, as_vector, check_finite, describe
from ..errors import DimensionError, ModelError, ParameterError
from .base import ModelBase
from .inertial import check_rigid_body
from .robots import CATALOG
from .urdf_writer import BUILTIN_ROBOTS, builtin_urdf, urdf_from_robot_data

if TYPE_CHECKING:
    from ..kernel import ModelKernel

__all__ = ["URDFRobot", "builtin_urdf", "urdf_from_robot_data", "BUILTIN_ROBOTS"]

_PARAM_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")


#: non-empty once a crba of this process has returned a filled lower triangle
_CRBA_FILLS_LOWER: list[bool] = []
_F64 = np.dtype(np.float64)


def _pinocchio():
    """The Pinocchio module: a dictionary lookup once it is imported (``require`` per call
    would cost as much as a crba); a missing Pinocchio is a MissingDependencyError."""
    pin = sys.modules.get("pinocchio")
    return pin if pin is not None else require("pinocchio", "URDFRobot")


# -- building a Pinocchio model with clear errors ------------------------------------------
@contextlib.contextmanager
def _captured_stderr():
    """Capture what the C++ URDF parser writes on file descriptor 2 (library never prints)."""
    buf: list[str] = []
    try:
        fd = os.dup(2)
    except OSError:  # pragma: no cover - no stderr at all
        yield buf
        return
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield buf
        finally:
            os.dup2(fd, 2)
            os.close(fd)
            tmp.seek(0)
            buf.append(tmp.read().decode(errors="replace"))


def _model_from_text(text: str, where: str):
    pin = _pinocchio()
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(f"{where}: malformed URDF, not well-formed XML ({exc})") from exc
    if root.tag != "robot":
        raise ModelError(f"{where}: malformed URDF, the root element is <{root.tag}>, "
                         f"expected <robot>")
    _check_inertials(root, where)
    with _captured_stderr() as err:
        try:
            model = pin.buildModelFromXML(text)
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError
            failure = exc
        else:
            failure = None
    if failure is not None:
        detail = " ".join(line.strip() for line in "".join(err).splitlines() if line.strip())
        raise ModelError(
            f"{where}: malformed URDF, Pinocchio could not build a model: {failure}"
            + (f" (parser: {detail})" if detail else "")
        ) from failure
    return model


def _number(where: str, element: ET.Element, attr: str, default: float | None = None) -> float:
    """The number ``attr`` of a URDF element, named in the error when it is not one."""
    text = element.get(attr)
    if text is None:
        if default is not None:
            return default
        raise ModelError(f"{where}: <{element.tag}> has no attribute {attr!r}")
    try:
        return float(text)
    except ValueError:
        shown = text if len(text) <= 40 else text[:40] + "…"
        raise ModelError(f"{where}: <{element.tag} {attr}={shown!r}> is not a number") from None


def _check_inertials(root: ET.Element, where: str) -> None:
    """Every ``<link><inertial>`` of the URDF is a physical rigid body (mass finite and
    positive, inertia symmetric, positive semi-definite, triangle inequality on the
    principal moments; :func:`~roboctrl.models.inertial.check_rigid_body`). A link without
    ``<inertial>`` is massless (URDF convention) and is not checked."""
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if inertial is None:
            continue
        at = f"{where}: link {link.get('name')!r}"
        mass = inertial.find("mass")
        if mass is None:
            raise ModelError(f"{at}: <inertial> has no <mass value=...> (omit <inertial> for "
                             f"a massless link)")
        m = _number(at, mass, "value")
        tensor = inertial.find("inertia")
        xx, xy, xz, yy, yz, zz = (0.0 if tensor is None else _number(at, tensor, a, 0.0)
                                  for a in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
        I = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        check_rigid_body(at, m, I, error=ModelError)


def _joint_type(shortname: str) -> str | None:
    s = shortname.replace("JointModel", "")
    if s in ("RX", "RY", "RZ") or s.startswith("RevoluteUnaligned"):
        return "R"
    if s in ("PX", "PY", "PZ") or s.startswith("PrismaticUnaligned"):
        return "P"
    return None


# -- the model ---------------------------------------------------------------------------
class URDFRobot(ModelBase):
    """A serial robot described by a URDF file, with Pinocchio's dynamics.

    Build it with :meth:`from_file`, :meth:`builtin` or from a Pinocchio model. The robot
    is immutable; :meth:`with_parameters` makes perturbed copies.

    Parameters
    ----------
    model : pinocchio.Model
        A fixed-base model whose joints are all 1-DoF revolute or prismatic (it is copied).
    end_effector : str, optional
        Name of the frame whose position :meth:`forward_kinematics` returns. Default: the
        frame ``"ee"`` if there is one, otherwise the last frame of the model.
    gravity : array (3,), optional
        Gravity acceleration in the world frame [m/s²]; default: the model's (Pinocchio's
        default is :math:`(0, 0, -9.81)`).
    task_dims : sequence of int, optional
        Which world coordinates (0 = x, 1 = y, 2 = z) make the task vector :math:`p(q)`
        and the rows of :math:`J`, :math:`\\dot J`. Default rule: a *planar* robot (every
        revolute axis parallel to the world z axis and every prismatic axis normal to it,
        at the neutral configuration — which then holds at every configuration) gives
        ``(0, 1)``, so a planar URDF arm matches :class:`~roboctrl.models.Planar2R`;
        any other robot gives ``(0, 1, 2)``.
    regress_friction : bool, optional
        Whether the regressor carries the damping columns; default: when some damping
        is non-zero.
    source : str
        Where the model comes from (used in messages and ``repr``).

    Attributes
    ----------
    n, joint_types, joint_names : int, tuple of str, tuple of str
        Joints (``"R"``/``"P"``) in Pinocchio's order.
    fv, armature : tuple of float
        Viscous damping (URDF ``<dynamics damping>``) and rotor armature per joint.
    gravity_vector : numpy.ndarray, shape (3,)
        Gravity acceleration in the world frame [m/s²].
    parameters, parameter_names
        The vector :math:`a` of the regressor and the names of its entries
        (``"joint1.m"``, ``"joint1.mcx"``, …, ``"joint1.fv"``, …).

    Examples
    --------
    >>> robot = URDFRobot.builtin("2r")
    >>> robot.n, robot.end_effector, robot.task_dims
    (2, 'ee', (0, 1))
    >>> robot.forward_kinematics([0.0, 0.0]).round(12)
    array([2., 0.])
    >>> robot.gravity([0.0, 0.0]).round(12)
    array([19.62 ,  4.905])
    """

    EQUATION = r"M(q)\ddot q + S(q,\dot q)\dot q + g(q) + F_v\dot q = \tau"
    _frozen = False

    def __init__(self, model: Any, *, end_effector: str | None = None, gravity: ArrayLike | None = None,
                 task_dims: Sequence[int] | None = None, regress_friction: bool | None = None,
                 source: str = "<pinocchio model>"):
        pin = _pinocchio()
        if not isinstance(model, pin.Model):
            raise ModelError(f"model: expected a pinocchio.Model, got {type(model).__name__}")
        model = pin.Model(model)
        set_ = lambda k, v: object.__setattr__(self, k, v)
        set_("source", str(source))
        if model.njoints < 2 or model.nv == 0:
            raise ModelError(f"{source}: the robot has no movable joint")
        names, types = [], []
        for j in range(1, model.njoints):
            jm, name = model.joints[j], model.names[j]
            kind = _joint_type(jm.shortname())
            if jm.nq != 1 or jm.nv != 1 or kind is None:
                hint = (" (a URDF 'continuous' joint is stored as (cos θ, sin θ): declare it "
                        "'revolute' with <limit>, or lock it)" if jm.nq != jm.nv else "")
                raise ModelError(
                    f"{source}: joint {name!r} is a {jm.shortname()} with nq={jm.nq}, "
                    f"nv={jm.nv}; URDFRobot supports 1-DoF revolute and prismatic joints only"
                    + hint
                )
            names.append(name)
            types.append(kind)
        for j, name in enumerate(names, start=1):
            _check_physical(model.inertias[j].toDynamicParameters(),
                            f"{source}: body {name!r}", ModelError, massless=True)
        if model.nq != model.nv:  # pragma: no cover - excluded joint by joint above
            raise ModelError(f"{source}: nq={model.nq} differs from nv={model.nv}")
        if gravity is not None:
            g = as_vector("gravity", gravity, 3, batch=False)
            model.gravity = pin.Motion(np.concatenate([g, np.zeros(3)]))
        frames = [f.name for f in model.frames]
        if end_effector is None:
            end_effector = "ee" if "ee" in frames else frames[-1]
        if not isinstance(end_effector, str) or not model.existFrame(end_effector):
            raise ModelError(
                f"{source}: end_effector: no frame named {end_effector!r}; the frames are "
                f"{frames}"
            )
        fid = model.getFrameId(end_effector)
        set_("_model", model)
        set_("_local", threading.local())
        set_("n", int(model.nv))
        set_("_shape", (self.n,))
        set_("joint_types", tuple(types))
        set_("joint_names", tuple(names))
        set_("end_effector", end_effector)
        set_("_fid", int(fid))
        set_("fv", tuple(float(x) for x in np.asarray(model.damping)))
        set_("_fv", np.array(self.fv))
        self._fv.setflags(write=False)
        set_("_damped", bool(np.any(self._fv)))
        set_("_lower", np.tril_indices(self.n, -1))
        set_("armature", tuple(float(x) for x in np.asarray(model.armature)))
        set_("gravity_vector", np.array(model.gravity.linear, dtype=float))
        self.gravity_vector.setflags(write=False)
        set_("task_dims", self._task_dims(task_dims))
        set_("regress_friction", bool(any(self.fv)) if regress_friction is None
             else bool(regress_friction))
        set_("_init", dict(end_effector=end_effector, task_dims=self.task_dims,
                           regress_friction=self.regress_friction, source=self.source))
        set_("_frozen", True)

    def __setattr__(self, key, value):
        if self._frozen:
            raise AttributeError(f"URDFRobot is immutable; use with_parameters to change {key!r}")
        object.__setattr__(self, key, value)

    def __reduce__(self):
        return (_rebuild, (self._model, self._init))

    def __repr__(self):
        return (f"URDFRobot(name={self._model.name!r}, n={self.n}, "
                f"end_effector={self.end_effector!r}, source={self.source!r})")

    def _task_dims(self, task_dims) -> tuple[int, ...]:
        if task_dims is not None:
            dims = tuple(int(k) for k in np.atleast_1d(as_array("task_dims", task_dims, int)))
            if not dims or any(k not in (0, 1, 2) for k in dims) or len(set(dims)) != len(dims):
                raise ParameterError(
                    f"task_dims: expected distinct indices among 0, 1, 2 (x, y, z), "
                    f"got {task_dims!r}"
                )
            return dims
        pin = _pinocchio()
        data = self._data
        pin.computeJointJacobians(self._model, data, pin.neutral(self._model))
        planar = True
        for j, kind in enumerate(self.joint_types):
            idx = self._model.joints[j + 1].idx_v
            J = pin.getJointJacobian(self._model, data, j + 1, pin.ReferenceFrame.WORLD)
            col = np.reshape(J, (6, self.n))[:, idx]
            v, w = col[:3], col[3:]
            axis = w if kind == "R" else v
            axis = axis / max(np.linalg.norm(axis), 1e-300)
            if kind == "R":
                planar &= bool(np.allclose(axis[:2], 0.0, atol=1e-12))
            else:
                planar &= bool(abs(axis[2]) < 1e-12)
        return (0, 1) if planar else (0, 1, 2)

    # -- constructors ----------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | os.PathLike[str], end_effector: str | None = None,
                  gravity: ArrayLike | None = None, *, task_dims: Sequence[int] | None = None,
                  regress_friction: bool | None = None) -> URDFRobot:
        """Load a URDF file.

        Parameters
        ----------
        path : str or Path
            The URDF file.
        end_effector, gravity, task_dims, regress_friction
            See :class:`URDFRobot`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ModelError
            If the file is not a valid URDF, names no such frame, or has a joint other
            than a 1-DoF revolute/prismatic one.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such URDF file")
        text = path.read_text(encoding="utf-8", errors="replace")
        model = _model_from_text(text, str(path))
        return cls(model, end_effector=end_effector, gravity=gravity, task_dims=task_dims,
                   regress_friction=regress_friction, source=str(path))

    @classmethod
    def from_xml(cls, text: str, end_effector: str | None = None, gravity: ArrayLike | None = None,
                 **options: Any) -> URDFRobot:
        """Build from URDF text (see :meth:`from_file`)."""
        model = _model_from_text(str(text), "<urdf text>")
        return cls(model, end_effector=end_effector, gravity=gravity, source="<urdf text>",
                   **options)

    @classmethod
    def builtin(cls, name: str, **options: Any) -> URDFRobot:
        """A shipped robot (``"2r"``, ``"3r"``, ``"ur5"``) with its gravity, or a robot of
        ``example-robot-data`` (e.g. ``"panda"``) when that package is installed.

        Shipped robots use the gravity of their table in :mod:`roboctrl.models.robots`
        (:math:`-y` for the planar arms, :math:`-z` for the UR5) unless ``gravity=`` is
        given.
        """
        key = str(name).lower()
        if key in BUILTIN_ROBOTS:
            options.setdefault("gravity", CATALOG[BUILTIN_ROBOTS[key]]().gravity)
            return cls.from_file(builtin_urdf(key), **options)
        try:
            import example_robot_data
        except ImportError:
            raise ModelError(
                f"name: expected one of the shipped robots {sorted(BUILTIN_ROBOTS)}, got "
                f"{name!r} (install 'example-robot-data' for more robots)"
            ) from None
        try:
            wrapper = example_robot_data.load(key)
        except Exception as exc:
            raise ModelError(
                f"name: {name!r} is neither a shipped robot {sorted(BUILTIN_ROBOTS)} nor "
                f"loadable from example-robot-data ({exc})"
            ) from exc
        return cls(wrapper.model, source=f"example-robot-data:{key}", **options)

    # -- parameters --------------------------------------------------------------------
    @property
    def pinocchio_model(self) -> Any:
        """A copy of the underlying :class:`pinocchio.Model`."""
        return _pinocchio().Model(self._model)

    @property
    def inertial_parameters(self) -> np.ndarray:
        """Pinocchio's 10 inertial parameters per body, stacked, shape ``(10 n,)``."""
        m = self._model
        return np.concatenate([np.asarray(m.inertias[j].toDynamicParameters())
                               for j in range(1, m.njoints)])

    @property
    def parameters(self) -> np.ndarray:
        """:math:`a` with :math:`Y a = M\\ddot q_r + S\\dot q_r + g\\ (+F_v\\dot q_r)`."""
        parts = [self.inertial_parameters]
        if self.regress_friction:
            parts.append(np.asarray(self.fv))
        if self._has_armature:
            parts.append(np.asarray(self.armature))
        return np.concatenate(parts)

    @property
    def _has_armature(self) -> bool:
        return bool(any(self.armature))

    @property
    def parameter_names(self) -> tuple[str, ...]:
        names = tuple(f"{j}.{p}" for j in self.joint_names for p in _PARAM_NAMES)
        if self.regress_friction:
            names += tuple(f"{j}.fv" for j in self.joint_names)
        if self._has_armature:
            names += tuple(f"{j}.armature" for j in self.joint_names)
        return names

    @property
    def masses(self) -> np.ndarray:
        """Mass of each moving body [kg] (links joined by fixed joints are merged)."""
        return np.array([self._model.inertias[j].mass for j in range(1, self._model.njoints)])

    def with_parameters(self, **changes: Any) -> URDFRobot:
        """A perturbed copy.

        Keywords (applied in this order): ``parameters`` (an array of the
        ``10 n`` inertial parameters, or of ``len(self.parameters)`` entries with the
        damping and armature), ``masses`` (``(n,)``: each body's mass; centre of mass and radii of
        gyration kept), ``scale`` (a scalar or ``(n,)``: multiplies each body's mass and
        inertia), ``fv`` (``(n,)`` damping), ``gravity`` (``(3,)``), ``end_effector``,
        ``task_dims``, ``regress_friction``.

        >>> robot = URDFRobot.builtin("2r")
        >>> heavy = robot.with_parameters(scale=2.0)
        >>> bool(abs(heavy.gravity([0.3, 0.1]) - 2 * robot.gravity([0.3, 0.1])).max() < 1e-12)
        True
        """
        allowed = {"parameters", "masses", "scale", "fv", "gravity", "end_effector",
                   "task_dims", "regress_friction"}
        unknown = set(changes) - allowed
        if unknown:
            raise ParameterError(
                f"with_parameters: unknown parameter(s) {sorted(unknown)}; expected some of "
                f"{sorted(allowed)}"
            )
        pin = _pinocchio()
        n, model = self.n, pin.Model(self._model)
        theta = self.inertial_parameters.reshape(n, 10)
        fv = np.asarray(self.fv)
        if "parameters" in changes:
            a = as_array("parameters", changes["parameters"])
            check_finite("parameters", a)
            full = len(self.parameters)
            if a.shape not in ((10 * n,), (full,)):
                raise DimensionError(
                    f"parameters: expected shape ({10 * n},) (inertial parameters) or "
                    f"({full},) (all of self.parameters), got shape {a.shape}"
                )
            if a.shape == (full,) and full > 10 * n:
                rest = a[10 * n:]
                if self.regress_friction:
                    fv, rest = as_positive("parameters (damping part)", rest[:n],
                                           strict=False), rest[n:]
                if self._has_armature:
                    model.armature = np.array(
                        as_positive("parameters (armature part)", rest, strict=False))
            theta = a[: 10 * n].reshape(n, 10).copy()
        if "masses" in changes:
            new = as_positive("masses", changes["masses"], shape=(n,))
            old = theta[:, 0]
            if np.any(old <= 0):
                raise ParameterError(f"masses: cannot rescale a massless body (masses "
                                     f"{describe(old)})")
            theta = theta * (new / old)[:, None]
        if "scale" in changes:
            s = as_positive("scale", changes["scale"])
            if s.shape not in ((), (n,)):
                raise DimensionError(f"scale: expected a scalar or shape ({n},), got shape "
                                     f"{s.shape}")
            theta = theta * np.broadcast_to(s, (n,))[:, None]
        if "fv" in changes:
            fv = as_positive("fv", changes["fv"], shape=(n,), strict=False)
        for j in range(n):
            _check_physical(theta[j], f"parameters: body {self.joint_names[j]!r}")
            model.inertias[j + 1] = pin.Inertia.FromDynamicParameters(theta[j])
        model.damping = np.array(fv, dtype=float)
        opts = dict(self._init)
        for key in ("end_effector", "task_dims", "regress_friction"):
            if key in changes:
                opts[key] = changes[key]
        if "regress_friction" not in changes and "fv" in changes:
            opts["regress_friction"] = self.regress_friction or bool(np.any(fv))
        return URDFRobot(model, gravity=changes.get("gravity"), **opts)

    # -- the compiled form ---------------------------------------------------------------
    def kernel(self) -> ModelKernel:
        """The compiled form (:class:`~roboctrl.kernel.ModelKernel`) of this robot: code
        generated from its kinematic tree (composite-rigid-body :math:`M`, the Christoffel
        :math:`S`, :math:`g`, Newton–Euler :math:`S\\dot q + g`, the end-effector point,
        :math:`J`, :math:`\\dot J`; :mod:`roboctrl.models.urdf_kernel`), cached on disk,
        checked against Pinocchio at seeded random states before use, and jitted.

        Raises :class:`~roboctrl.kernel.NoKernel` with the reason when the generated code
        disagrees with Pinocchio or the tree is too large: the robot then runs on the
        numpy path (Pinocchio), and ``simulate`` reports why (``result.backend_reason``).
        """
        from .urdf_kernel import model_kernel

        return model_kernel(self)

    # -- evaluation plumbing ----------------------------------------------------------------
    @property
    def _data(self):
        data = getattr(self._local, "data", None)
        if data is None:
            data = self._model.createData()
            self._local.data = data
        return data

    @property
    def _pool(self):
        pool = getattr(self._local, "pool", None)
        if pool is None:
            pool = _pinocchio().ModelPool(self._model, 1)
            self._local.pool = pool
        return pool

    def _q(self, q, name: str = "q") -> np.ndarray:
        """``q`` checked as a float array of shape ``(..., n)``; a finite float64 vector of
        shape ``(n,)`` (a simulation's state) passes at once (NaN and infinities survive
        the sum of its entries; a sum that overflows takes the full check)."""
        if (type(q) is np.ndarray and q.dtype == np.float64 and q.shape == (self.n,)
                and math.isfinite(sum(q.tolist()))):
            return q
        return super()._q(q, name)

    def _one(self, a, b, c) -> bool:
        """Whether ``a, b, c`` are one state that :meth:`_q` passes at once (finite float64
        vectors of shape ``(n,)``), tested together."""
        return (type(a) is type(b) is type(c) is np.ndarray
                and a.dtype is b.dtype is c.dtype is _F64
                and a.shape == b.shape == c.shape == self._shape
                and math.isfinite(sum(a.tolist()) + sum(b.tolist()) + sum(c.tolist())))

    def _map(self, fn, out_shape: tuple[int, ...], *args, batched=None):
        """Apply ``fn`` (one sample, 1-D arrays) over the broadcast leading axes of ``args``.

        ``batched``, if given, evaluates a whole batch at once (arrays ``(n, B)``, one
        column per sample, looping in C++) and is used when there are several samples.
        (The hot methods call Pinocchio directly for one sample, without this wrapper.)
        """
        if all(a.ndim == 1 for a in args):
            return np.asarray(fn(*args), dtype=float).reshape(out_shape)
        batch = np.broadcast_shapes(*(a.shape[:-1] for a in args))
        flat = [np.broadcast_to(a, batch + a.shape[-1:]).reshape(-1, a.shape[-1]) for a in args]
        if batched is not None and flat[0].shape[0] > 1:
            cols = [np.asfortranarray(f.T) for f in flat]
            return np.asarray(batched(*cols)).T.reshape(batch + out_shape)
        out = np.empty((flat[0].shape[0],) + out_shape)
        for k in range(out.shape[0]):
            out[k] = np.reshape(fn(*(f[k] for f in flat)), out_shape)
        return out.reshape(batch + out_shape)

    # -- dynamics ----------------------------------------------------------------------
    def inertia(self, q: ArrayLike) -> np.ndarray:
        """:math:`M(q)` by the composite-rigid-body algorithm, full and symmetric."""
        pin, m, d, n = _pinocchio(), self._model, self._data, self.n

        lower = self._lower

        def one(qk):
            M = pin.crba(m, d, qk)
            if not _CRBA_FILLS_LOWER:  # older Pinocchio: the upper triangle only
                if np.any(M[lower]):
                    _CRBA_FILLS_LOWER.append(True)
                else:
                    M[lower] = M.T[lower]
            return M

        q = self._q(q)
        return one(q) if q.ndim == 1 else self._map(one, (n, n), q)

    def coriolis_matrix(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """Christoffel :math:`S(q, \\dot q)` (``pinocchio.computeCoriolisMatrix``)."""
        pin, m, d, n = _pinocchio(), self._model, self._data, self.n
        q, dq = self._q(q), self._q(dq, "dq")
        if q.ndim == dq.ndim == 1:
            return pin.computeCoriolisMatrix(m, d, q, dq)
        return self._map(lambda qk, vk: pin.computeCoriolisMatrix(m, d, qk, vk), (n, n),
                         q, dq)

    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`c(q, \\dot q) = S(q, \\dot q)\\dot q` (recursive Newton–Euler)."""
        pin, m, d, n = _pinocchio(), self._model, self._data, self.n

        def one(qk, vk):
            return pin.nonLinearEffects(m, d, qk, vk) - pin.computeGeneralizedGravity(m, d, qk)

        q, dq = self._q(q), self._q(dq, "dq")
        return one(q, dq) if q.ndim == dq.ndim == 1 else self._map(one, (n,), q, dq)

    def gravity(self, q: ArrayLike) -> np.ndarray:
        """:math:`g(q)`, Pinocchio's generalized gravity."""
        pin, m, d = _pinocchio(), self._model, self._data
        q = self._q(q)
        if q.ndim == 1:
            return pin.computeGeneralizedGravity(m, d, q)
        return self._map(lambda qk: pin.computeGeneralizedGravity(m, d, qk), (self.n,), q)

    def gravity_jacobian(self, q: ArrayLike) -> np.ndarray:
        """Exact :math:`\\partial g/\\partial q` (``computeGeneralizedGravityDerivatives``)."""
        pin, m, d, n = _pinocchio(), self._model, self._data, self.n
        return self._map(lambda qk: pin.computeGeneralizedGravityDerivatives(m, d, qk), (n, n),
                         self._q(q))

    def friction(self, dq: ArrayLike) -> np.ndarray:
        """:math:`F_v\\dot q` with :math:`F_v = \\operatorname{diag}` of the URDF damping."""
        return self._fv * self._q(dq, "dq")

    def inverse_dynamics(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> np.ndarray:
        """:math:`\\tau = M\\ddot q + c + g + F_v\\dot q` (recursive Newton–Euler).

        A batch is evaluated in one call of ``pinocchio.rneaInParallel`` (a C++ loop).
        """
        pin, m, d = _pinocchio(), self._model, self._data
        if not self._one(q, dq, ddq):
            q, dq, ddq = self._q(q), self._q(dq, "dq"), self._q(ddq, "ddq")
        if q.ndim == dq.ndim == ddq.ndim == 1:
            tau = pin.rnea(m, d, q, dq, ddq)
        else:
            par = lambda a, b, c: pin.rneaInParallel(1, self._pool, a, b, c)
            tau = self._map(lambda a, b, c: pin.rnea(m, d, a, b, c), (self.n,), q, dq, ddq,
                            batched=par)
        # without damping F_v q̇ = 0 changes no value: it is not added
        return tau + self.friction(dq) if self._damped else tau

    def forward_dynamics(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> np.ndarray:
        """:math:`\\ddot q = M^{-1}(\\tau - c - g - F_v\\dot q)` (articulated-body algorithm).

        A batch is evaluated in one call of ``pinocchio.abaInParallel`` (a C++ loop).
        """
        pin, m, d = _pinocchio(), self._model, self._data
        if not self._one(q, dq, tau):
            q, dq, tau = self._q(q), self._q(dq, "dq"), self._q(tau, "tau")
        if self._damped:  # (without damping F_v q̇ = 0 changes no value)
            tau = tau - self.friction(dq)
        if q.ndim == dq.ndim == tau.ndim == 1:
            return pin.aba(m, d, q, dq, tau)
        par = lambda a, b, c: pin.abaInParallel(1, self._pool, a, b, c)
        return self._map(lambda a, b, c: pin.aba(m, d, a, b, c), (self.n,), q, dq, tau,
                         batched=par)

    def _single_state(self) -> tuple[Callable, Callable]:
        """``(inverse_dynamics, forward_dynamics)`` of one state for a caller whose inputs are
        finite float64 vectors of shape ``(n,)`` (a simulation's stages on the numpy path,
        which checked them): Pinocchio's ``rnea`` and ``aba`` with the damping, and none of
        the checks, the batch handling and the lookups of the public methods, whose
        numbers they give (≈ 2 µs less a call on a UR5). They hold the Pinocchio data of
        the thread that called this method: call them from that thread only."""
        pin, m, d = _pinocchio(), self._model, self._data
        rnea, aba, fv = pin.rnea, pin.aba, self._fv
        if not self._damped:
            return (lambda q, dq, ddq: rnea(m, d, q, dq, ddq),
                    lambda q, dq, tau: aba(m, d, q, dq, tau))
        return (lambda q, dq, ddq: rnea(m, d, q, dq, ddq) + fv * dq,
                lambda q, dq, tau: aba(m, d, q, dq, tau - fv * dq))

    def potential_energy(self, q: ArrayLike) -> np.ndarray:
        """:math:`U_g(q) = -\\sum_i m_i\\, g^T p_{ci}(q)`."""
        pin, m, d = _pinocchio(), self._model, self._data
        return self._map(lambda qk: pin.computePotentialEnergy(m, d, qk), (), self._q(q))

    def regressor(self, q: ArrayLike, dq: ArrayLike, dq_r: ArrayLike, ddq_r: ArrayLike) -> np.ndarray:
        """Two-velocity regressor :math:`Y(q, \\dot q, \\dot q_r, \\ddot q_r)`, shape
        ``(..., n, 10 n [+ n] [+ n])``.

        .. math::

            Y = Y_p(q, 0, \\ddot q_r) + \\tfrac14\\left[Y_p(q, \\dot q + \\dot q_r, 0)
                - Y_p(q, \\dot q - \\dot q_r, 0)\\right]
                \\ (+\\operatorname{diag}\\dot q_r)\\ (+\\operatorname{diag}\\ddot q_r)

        The last two blocks are present when the damping is regressed and when the
        model has a rotor armature :math:`I_a` (``M`` includes :math:`\\operatorname{diag}I_a`).

        with :math:`Y_p` Pinocchio's joint-torque regressor (module docstring).
        """
        pin, m, d, n = _pinocchio(), self._model, self._data, self.n
        q, dq = self._q(q), self._q(dq, "dq")
        dqr, ddqr = self._q(dq_r, "dq_r"), self._q(ddq_r, "ddq_r")
        zero = np.zeros(n)
        fric, arm = self.regress_friction, self._has_armature
        p = 10 * n + n * fric + n * arm

        def one(qk, vk, vr, ar):
            Y = np.zeros((n, p))
            reg = lambda v, a: np.reshape(pin.computeJointTorqueRegressor(m, d, qk, v, a),
                                          (n, 10 * n))
            Y[:, : 10 * n] = reg(zero, ar) + 0.25 * (reg(vk + vr, zero) - reg(vk - vr, zero))
            k = 10 * n
            if fric:
                Y[:, k: k + n] = np.diag(vr)
                k += n
            if arm:
                Y[:, k: k + n] = np.diag(ar)
            return Y

        return self._map(one, (n, p), q, dq, dqr, ddqr)

    # -- kinematics --------------------------------------------------------------------
    def pose(self, q: ArrayLike) -> np.ndarray:
        """Homogeneous transform :math:`{}^0T_{e}(q)` of the end-effector frame, ``(..., 4, 4)``."""
        pin, m, d, fid = _pinocchio(), self._model, self._data, self._fid

        def one(qk):
            pin.framesForwardKinematics(m, d, qk)
            return d.oMf[fid].homogeneous

        return self._map(one, (4, 4), self._q(q))

    def joint_frames(self, q: ArrayLike) -> np.ndarray:
        """The frames of the chain from the base to the end effector, world coordinates,
        ``(..., n + 2, 4, 4)``: the world, each joint's frame :math:`{}^0T_j(q)` (Pinocchio's
        ``oMi``, origin on the joint axis), the end-effector frame (:meth:`pose`)."""
        pin, m, d, fid = _pinocchio(), self._model, self._data, self._fid
        k = m.njoints  # the universe and the n joints

        def one(qk):
            pin.framesForwardKinematics(m, d, qk)
            return np.stack([d.oMi[j].homogeneous for j in range(k)] + [d.oMf[fid].homogeneous])

        return self._map(one, (k + 1, 4, 4), self._q(q))

    def forward_kinematics(self, q: ArrayLike) -> np.ndarray:
        """Position of the end-effector frame, world coordinates ``task_dims``."""
        return self.pose(q)[..., list(self.task_dims), 3]

    def geometric_jacobian(self, q: ArrayLike) -> np.ndarray:
        """:math:`J_g = [J_v; J_\\omega]`, ``(..., 6, n)``: :math:`(v, \\omega) = J_g\\dot q` of
        the end-effector frame, both in world-aligned axes (``LOCAL_WORLD_ALIGNED``)."""
        pin, m, d, fid = _pinocchio(), self._model, self._data, self._fid
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        return self._map(lambda qk: pin.computeFrameJacobian(m, d, qk, fid, lwa), (6, self.n),
                         self._q(q))

    def geometric_jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`\\dot J_g(q, \\dot q)`, the time derivative of :meth:`geometric_jacobian`."""
        pin, m, d, fid = _pinocchio(), self._model, self._data, self._fid
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

        def one(qk, vk):
            pin.computeJointJacobiansTimeVariation(m, d, qk, vk)
            pin.updateFramePlacements(m, d)
            return pin.getFrameJacobianTimeVariation(m, d, fid, lwa)

        return self._map(one, (6, self.n), self._q(q), self._q(dq, "dq"))

    def jacobian(self, q: ArrayLike) -> np.ndarray:
        """:math:`J = \\partial p/\\partial q`: rows ``task_dims`` of :math:`J_v`."""
        return self.geometric_jacobian(q)[..., list(self.task_dims), :]

    def jacobian_dot(self, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`\\dot J(q, \\dot q)`: rows ``task_dims`` of :math:`\\dot J_v`."""
        return self.geometric_jacobian_dot(q, dq)[..., list(self.task_dims), :]


def _check_physical(theta: np.ndarray, where: str, error: type[Exception] = ParameterError,
                    massless: bool = False) -> None:
    """Check one body's 10 dynamic parameters :math:`(m, mc, I_o)` (inertia :math:`I_o`
    about the body origin): the rotational inertia about the centre of mass
    :math:`I_c = I_o - m(\\lVert c\\rVert^2\\mathbb 1 - cc^T)` must be that of a rigid
    body (:func:`~roboctrl.models.inertial.check_rigid_body`). With ``massless``, an
    all-zero body (a link without inertial data) passes."""
    theta = np.asarray(theta, dtype=float)
    if massless and np.all(theta == 0.0):
        return
    m = theta[0]
    if not (np.isfinite(m) and m > 0):
        check_rigid_body(where, m, np.zeros((3, 3)), error=error)  # raises, naming the mass
    c = theta[1:4] / m
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = theta[4:]
    I_o = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    shift = m * (np.dot(c, c) * np.eye(3) - np.outer(c, c))
    check_rigid_body(where, m, I_o - shift, error=error,
                     scale=float(np.abs(I_o).max(initial=0.0)))


def _rebuild(model, init):
    return URDFRobot(model, **init)
