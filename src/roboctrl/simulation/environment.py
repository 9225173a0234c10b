"""Contact environments and constrained simulation (formulary §14–16).

- :class:`CompliantSurface`: a plane (a line for a planar arm) in the task space with
  stiffness and damping, unilateral by default. It plugs into
  :func:`roboctrl.simulate` as ``environment=`` (``generalized_force`` adds
  :math:`J^T F_c` at the joints, ``signals`` records ``contact_force`` and
  ``penetration``), and laws that need a force sensor call :meth:`~CompliantSurface.contact_force`.
  Its compiled forms: :meth:`~CompliantSurface.kernel` composes the robot's model kernel
  with the contact (the compiled loop then runs unchanged), and
  :meth:`~CompliantSurface.force_kernel` is the force sensor of the interaction laws'
  kernels; both evaluate :func:`surface_force`, the one body of the normal force.
- :func:`simulate_constrained`: the robot on bilateral holonomic constraints
  :math:`h(q) = 0`, integrated with the corrected constrained dynamics and Baumgarte
  drift correction, reporting :math:`\\|h(q(t))\\|` and :math:`\\lambda(t)`.

Sign convention: :math:`F_c` is the force the environment exerts **on the robot**, so
:math:`M\\ddot q + n = \\tau + J^T(q)F_c`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from .._validate import as_array, as_positive, as_vector
from ..errors import DimensionError, ParameterError
from ..models.base import matvec
from ..models.constrained import check_constraint, constrained_dynamics

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..kernel import ModelKernel, Params
    from ..models.base import RobotModel
    from ..models.constrained import Constraint
    from .result import SimulationResult

__all__ = ["CompliantSurface", "SurfaceKernel", "surface_force", "simulate_constrained",
           "check_run_options"]


def surface_force(delta: Any, rate: Any, stiffness: float, damping: float,
                  unilateral: bool) -> Any:
    """The normal force :math:`f = K\\delta - B\\,\\hat n^T\\dot p` of a compliant surface,
    clipped to :math:`f = \\max(f, 0)` inside and :math:`0` outside (:math:`\\delta \\le 0`)
    when ``unilateral``.

    ``delta`` is the penetration :math:`\\delta = \\hat n^T(p_0 - p)` and ``rate`` the normal
    velocity :math:`\\hat n^T\\dot p = -\\dot\\delta`, scalars or arrays: the one body of
    :meth:`CompliantSurface.normal_force` and of the compiled kernels (§15–16). The clip
    :math:`\\max(f, 0) = (f + |f|)/2` is exact in floating point.

    >>> surface_force(0.01, -0.1, 1000.0, 20.0, True), surface_force(-0.01, 0.0, 1000.0, 0.0, True)
    (12.0, 0.0)
    """
    f = stiffness * delta - damping * rate
    if unilateral:
        f = (delta > 0.0) * (0.5 * (f + abs(f)))
    return f


class CompliantSurface:
    """A compliant plane :math:`\\hat n^T(p - p_0) = 0` the end effector can touch.

    The free side is where :math:`\\hat n` points. With the penetration
    :math:`\\delta = \\hat n^T(p_0 - p)` and its rate :math:`\\dot\\delta = -\\hat n^T\\dot p`,

    .. math::

        F_c = \\hat n\\, f,\\qquad f = K\\delta + B\\dot\\delta\\quad (\\delta > 0),

    and :math:`f = 0` out of contact; ``unilateral`` also clips :math:`f \\ge 0` (the surface
    pushes, never pulls). Frictionless (the normal force only, as in §16).

    Parameters
    ----------
    point : array (d,)
        A point :math:`p_0` of the surface, in the task coordinates of the robot's
        :meth:`forward_kinematics` (its first ``d`` coordinates).
    normal : array (d,)
        Outward normal (normalised here).
    stiffness : float
        :math:`K` [N/m], positive.
    damping : float
        :math:`B` [N s/m], non-negative.
    unilateral : bool
        Contact only when pressed (default). ``False`` makes a bilateral spring.

    Examples
    --------
    >>> from roboctrl.models import Planar2R
    >>> wall = CompliantSurface(point=[1.5, 0.0], normal=[-1.0, 0.0], stiffness=1000.0)
    >>> wall.contact_force(Planar2R(), [0.0, 0.0], [0.0, 0.0])    # tip at x = 2: 0.5 m in
    array([-500.,    0.])
    """

    def __init__(self, point: ArrayLike, normal: ArrayLike, stiffness: float,
                 damping: float = 0.0, *, unilateral: bool = True):
        p0 = as_vector("point", point, np.size(point), batch=False)
        nrm = as_vector("normal", normal, p0.shape[0], batch=False)
        length = np.linalg.norm(nrm)
        if length == 0:
            raise ParameterError(f"normal: expected a non-zero vector, got {nrm.tolist()}")
        self.point, self.normal = p0, nrm / length
        self.d = p0.shape[0]
        self.stiffness = float(as_positive("stiffness", stiffness, shape=()))
        self.damping = float(as_positive("damping", damping, shape=(), strict=False))
        self.unilateral = bool(unilateral)
        if self.d == 2:
            self.tangent = np.array([-self.normal[1], self.normal[0]])
        for a in (self.point, self.normal):
            a.setflags(write=False)
        self._frozen = True

    def __setattr__(self, key, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"CompliantSurface is immutable; build a new surface to "
                                 f"change {key!r}")
        object.__setattr__(self, key, value)

    # -- kinematics of the contact ---------------------------------------------------
    def _task(self, robot, q, dq):
        q, dq = as_vector("q", q, robot.n), as_vector("dq", dq, robot.n)
        p = robot.forward_kinematics(q)
        if p.shape[-1] < self.d:
            raise DimensionError(f"point: the robot's task space has {p.shape[-1]} coordinates, "
                                 f"the surface is given in {self.d}")
        J = robot.jacobian(q)[..., : self.d, :]
        return p[..., : self.d], matvec(J, dq), J

    def penetration(self, robot: RobotModel, q: ArrayLike,
                    dq: ArrayLike | None = None) -> np.ndarray:
        """:math:`\\delta = \\hat n^T(p_0 - p)` (positive inside the surface), shape ``(...)``."""
        dq = np.zeros(robot.n) if dq is None else dq
        p, _, _ = self._task(robot, q, dq)
        return (self.point - p) @ self.normal

    def _force(self, p, dp):
        """:math:`f = K\\delta + B\\dot\\delta` (clipped when unilateral) at task state (p, ṗ)."""
        delta = (self.point - p) @ self.normal
        return surface_force(delta, dp @ self.normal, self.stiffness, self.damping,
                             self.unilateral)

    def normal_force(self, robot: RobotModel, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """The scalar normal force :math:`f` the surface exerts, shape ``(...)``."""
        p, dp, _ = self._task(robot, q, dq)
        return self._force(p, dp)

    def contact_force(self, robot: RobotModel, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`F_c`, the force on the robot's end effector, shape ``(..., d)`` (a force sensor)."""
        return self.normal_force(robot, q, dq)[..., None] * self.normal

    def generalized_force(self, robot: RobotModel, q: ArrayLike, dq: ArrayLike) -> np.ndarray:
        """:math:`J^T(q)F_c`, the joint torque of the contact, shape ``(..., n)``."""
        p, dp, J = self._task(robot, q, dq)
        return matvec(np.swapaxes(J, -1, -2), self._force(p, dp)[..., None] * self.normal)

    def signals(self, robot: RobotModel, q: ArrayLike, dq: ArrayLike) -> dict:
        """``{"contact_force": (T, ..., d), "penetration": (T, ...)}`` for ``result.extras``."""
        return {"contact_force": self.contact_force(robot, q, dq),
                "penetration": self.penetration(robot, q, dq)}

    # -- compiled forms (see roboctrl.kernel) -------------------------------------------
    def force_kernel(self) -> SurfaceKernel:
        """The compiled force sensor (:class:`SurfaceKernel`), with the parameters ``point``,
        ``normal`` (d,), ``stiffness``, ``damping`` and ``unilateral`` (1.0 or 0.0)."""
        from ..kernel import NoKernel, Params, kernel_key, memo

        cls = type(self)
        owner = next(c for c in cls.__mro__ if "force_kernel" in vars(c))
        for name in _RESTATED:
            if getattr(cls, name) is not getattr(owner, name):
                raise NoKernel(f"the environment {cls.__name__} overrides {name}() of "
                               f"{owner.__name__}, whose kernel would not run it (give "
                               f"{cls.__name__} its own force_kernel() and kernel() to run "
                               f"compiled)")
        params = Params.of(point=(self.point, (self.d,)), normal=(self.normal, (self.d,)),
                           stiffness=(self.stiffness, ()), damping=(self.damping, ()),
                           unilateral=(float(self.unilateral), ()))
        key = kernel_key(_surface_factory, self.d)
        normal, joint_force = memo(key, lambda: _surface_factory(self.d))
        return SurfaceKernel(d=self.d, key=key, params=params, normal=normal,
                             joint_force=joint_force)

    def kernel(self, model: ModelKernel) -> ModelKernel:
        """The robot's model kernel ``model`` with the contact: its forward dynamics solves
        :math:`M\\ddot q = \\tau + J^T(q)F_c(q, \\dot q) - S\\dot q - g - F_v\\dot q`
        (:meth:`generalized_force` added to the torque), so the compiled loop runs the
        contact unchanged. The parameter vector is the model's followed by the
        surface's (:meth:`force_kernel`); needs the model's ``forward_kinematics`` and
        ``jacobian`` kernels."""
        import dataclasses

        from ..kernel import NoKernel, kernel_key, memo

        sk = self.force_kernel()
        if model.forward_kinematics is None or model.jacobian is None:
            raise NoKernel("the environment CompliantSurface needs the robot's kernels of "
                           "forward_kinematics and jacobian, which its kernel lacks")
        if model.task_dim < self.d:
            raise NoKernel(f"the environment CompliantSurface is given in {self.d} task "
                           f"coordinates, the robot's kernel has {model.task_dim}")
        NP = int(model.p.shape[0])
        key = kernel_key(_contact_plant_factory, model, NP, sk)
        fd = memo(key, lambda: _contact_plant_factory(model, NP, sk))
        p = np.concatenate([np.asarray(model.p, float), sk.params.rows(())[0]])
        return dataclasses.replace(model, p=p, key=key, forward_dynamics=fd,
                                   work=_contact_work(model), reuses_dynamics=False,
                                   lane=False)

    def __repr__(self):
        return (f"CompliantSurface(point={self.point.tolist()}, normal={self.normal.tolist()}, "
                f"stiffness={self.stiffness:g}, damping={self.damping:g})")


# the numpy methods the kernels restate: a subclass that overrides one of them without its
# own kernels would run the parent's kernels, not its own code
_RESTATED = ("_task", "_force", "penetration", "normal_force", "contact_force",
             "generalized_force")


@dataclass(frozen=True)
class SurfaceKernel:
    """The compiled force sensor of a :class:`CompliantSurface` in ``d`` task coordinates.

    ``normal(x, J, dq, E) -> f`` is the normal force :func:`surface_force` at the task
    position ``x`` (its first ``d`` entries), the task Jacobian ``J`` (2-D, its first ``d``
    rows) and the joint velocity ``dq``; ``joint_force(J, f, E, out)`` adds
    :math:`J^T F_c = J^T\\hat n f` to ``out`` (n,). ``E`` is the surface's parameter row
    (``params``: point, normal, stiffness, damping, unilateral). The caller computes ``x``
    and ``J`` with the kinematics of its own model (a law its nominal model's, the plant
    the robot's), as :meth:`CompliantSurface.contact_force` does with the model it is given.
    """

    d: int
    key: str
    params: Params
    normal: Any
    joint_force: Any


def _surface_factory(d):
    """The two functions of :class:`SurfaceKernel` for a surface in ``d`` coordinates:
    :math:`\\delta = \\hat n^T(p_0 - x)`, :math:`\\hat n^T\\dot p = \\hat n^T J\\dot q`,
    then :func:`surface_force`; :math:`J^T F_c` with :math:`F_c = \\hat n f`."""
    from ..kernel import jit, memo

    force = memo("roboctrl.simulation.environment.surface_force", lambda: jit(surface_force))
    K, B, U = 2 * d, 2 * d + 1, 2 * d + 2

    def normal(x, J, dq, E):
        delta, rate = 0.0, 0.0
        for i in range(d):
            v = 0.0
            for j in range(dq.shape[0]):
                v += J[i, j] * dq[j]
            delta += (E[i] - x[i]) * E[d + i]
            rate += v * E[d + i]
        return force(delta, rate, E[K], E[B], E[U] != 0.0)

    def joint_force(J, f, E, out):
        for j in range(out.shape[0]):
            acc = 0.0
            for i in range(d):
                acc += J[i, j] * (f * E[d + i])
            out[j] += acc

    return jit(normal, cache=False), jit(joint_force, cache=False)


def _contact_offsets(model):
    """Where the contact lies in the scratch of :meth:`CompliantSurface.kernel`: after the
    model's own ``work`` floats, the task position (m), the Jacobian (m·n) and the torque
    :math:`\\tau + J^TF_c` (n)."""
    n, m = model.n, model.task_dim
    X = model.work
    return X, X + m, X + m + m * n


def _contact_work(model):
    return _contact_offsets(model)[-1] + model.n


def _contact_plant_factory(model, NP, sk):
    """``forward_dynamics(q, dq, tau, p, ddq, w, share)`` of the model with the contact:
    the model's own with :math:`\\tau + J^T F_c` (``p`` = the model's ``NP`` parameters,
    then the surface's)."""
    from ..kernel import jit, matrix_view

    view = matrix_view()
    n, m, NE = model.n, model.task_dim, sk.params.size
    fk, jac, fd = model.forward_kinematics, model.jacobian, model.forward_dynamics
    normal, joint_force = sk.normal, sk.joint_force
    WX, WJ, WT = _contact_offsets(model)

    def forward_dynamics(q, dq, tau, p, ddq, w, share):
        pm, E = p[:NP], p[NP:NP + NE]
        x, J, tc = w[WX:WX + m], view(w, WJ, m, n), w[WT:WT + n]
        fk(q, pm, x)
        jac(q, pm, J)
        for i in range(n):
            tc[i] = tau[i]
        joint_force(J, normal(x, J, dq, E), E, tc)
        fd(q, dq, tc, pm, ddq, w, False)

    return jit(forward_dynamics, cache=False)


def check_run_options(t_final: float, dt: float, method: str) -> tuple[float, float]:
    """Validated ``(t_final, dt)`` and ``method`` of a constrained/reduced simulation."""
    t_final = float(as_positive("t_final", t_final, shape=()))
    dt = float(as_positive("dt", dt, shape=()))
    if method not in ("rk4", "adaptive"):
        raise ParameterError(f"method: expected 'rk4' or 'adaptive', got {method!r}")
    return t_final, dt


def simulate_constrained(model: RobotModel, constraint: Constraint, controller: Controller,
                         t_final: float, q0: ArrayLike, dq0: ArrayLike | None = None, *,
                         dt: float = 1e-3, baumgarte: tuple[float, float] = (10.0, 10.0),
                         method: str = "rk4",
                         rtol: float = 1e-9, atol: float = 1e-11) -> SimulationResult:
    """Simulate the robot on the constraints :math:`h(q) = 0` with drift correction (§14).

    The accelerations and multipliers come from
    :func:`roboctrl.models.constrained.constrained_dynamics` with Baumgarte stabilisation:
    the constraint is enforced as

    .. math:: \\ddot h + 2\\alpha\\dot h + \\beta^2 h = 0,

    so a violation :math:`h` (from integration error or an inconsistent initial state) decays
    like a critically damped second-order system when :math:`\\alpha = \\beta` (default
    :math:`\\alpha = \\beta = 10\\,s^{-1}`; ``(0, 0)`` disables it and the run drifts). The
    correction changes :math:`\\lambda` by :math:`-(AM^{-1}A^T)^{-1}(2\\alpha\\dot h + \\beta^2h)`,
    which vanishes on the constraint manifold.

    Returns
    -------
    SimulationResult
        With extras ``"lambda"`` (T, ..., m) and ``"constraint_violation"``
        :math:`\\|h(q(t))\\|` (T, ...).
    """
    from . import core

    check_constraint(model, constraint)
    t_final, dt = check_run_options(t_final, dt, method)
    n = model.n
    ab = as_array("baumgarte", baumgarte)
    if ab.shape != (2,) or not np.all(np.isfinite(ab)) or np.any(ab < 0):
        raise ParameterError(f"baumgarte: expected non-negative finite (alpha, beta), got "
                             f"{baumgarte!r}")
    alpha, beta = float(ab[0]), float(ab[1])
    size = core._check_controller(controller, n)
    q0 = as_vector("q0", q0, n)
    dq0 = np.zeros_like(q0) if dq0 is None else as_vector("dq0", dq0, n)
    z0 = np.asarray(controller.initial_state(), dtype=float)
    batch = np.broadcast_shapes(q0.shape[:-1], dq0.shape[:-1], z0.shape[:-1])
    x0 = np.concatenate([np.broadcast_to(q0, batch + (n,)), np.broadcast_to(dq0, batch + (n,)),
                         np.broadcast_to(z0, batch + (size,))], axis=-1)

    def f(t, x):
        q, dq, z = x[..., :n], x[..., n : 2 * n], x[..., 2 * n :]
        u = np.asarray(controller.torque(t, q, dq, z), dtype=float)
        u = np.broadcast_to(u, np.broadcast_shapes(u.shape, q.shape))
        ddq, _ = constrained_dynamics(model, constraint, q, dq, u, stabilization=(alpha, beta))
        parts = [np.broadcast_to(dq, ddq.shape), ddq]
        if size:
            dz = np.asarray(controller.state_derivative(t, q, dq, z), dtype=float)
            parts.append(np.broadcast_to(dz, ddq.shape[:-1] + dz.shape[-1:]))
        return np.concatenate(parts, -1), u

    opts = dict(state_bound=1e6, torque_bound=None)
    if method == "rk4":
        out = core._rk4(f, x0, t_final, dt, n, **opts)
    else:
        out = core._adaptive(f, x0, t_final, dt, n, rtol=rtol, atol=atol, **opts)
    res = core._finish(model, controller, out, method, "numpy", None)
    q, dq = res.q, res.dq
    _, lam = constrained_dynamics(model, constraint, q, dq, res.tau, stabilization=(alpha, beta))
    res.extras.update({"lambda": lam,
                       "constraint_violation": np.linalg.norm(constraint(q), axis=-1),
                       "baumgarte": (alpha, beta)})
    return res
