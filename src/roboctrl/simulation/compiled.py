"""The compiled fast path: the parts' kernels fused with RK4 into one numba loop.

:func:`plan` asks the robot for its kernel (``robot.kernel()``) and the law for its own
(``controller.kernel(n)``, which holds the kernels of its reference and nominal model;
:mod:`roboctrl.kernel`). When both have one, the plan runs the whole closed loop in machine
code (:func:`roboctrl.simulation.loop.batch_loop`, batched over the leading axes and run by
GIL-free threads); otherwise ``plan.ok`` is False and ``plan.reason`` says which part has
none and why, and :func:`roboctrl.simulate` runs the numpy path, which stays the reference
(design principle 8). A part written by a user runs compiled as soon as it offers a kernel
(``docs/extending.md``).

Only the loop lives here and in :mod:`~roboctrl.simulation.loop`: no model, law or
reference is restated. The one exception is the SIMD lane loop of the planar 2R under a
joint-space law (:mod:`roboctrl.simulation.lanes`), which inlines a scalar 2R form of
those laws so that LLVM vectorises across batch members (measured 6× per member-step).

A batch (leading axes of the state and of the law's parameters) is split into a few
contiguous chunks per core, run by threads (``$ROBOCTRL_NUM_THREADS`` overrides their
count).

>>> from roboctrl.models import Planar2R
>>> from roboctrl.control import PD
>>> plan(Planar2R(), PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2])).ok
True
>>> plan(Planar2R(), PD(Kp=50.0, Kd=10.0, q_d=[0.3, 0.2]), method="adaptive").reason
"method='adaptive' runs on the numpy path (the compiled loop is fixed-step RK4)"
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..kernel import NoKernel
from . import lanes, loop

if TYPE_CHECKING:
    from ..control.base import Controller
    from ..models.base import RobotModel

__all__ = ["Plan", "plan"]


@dataclass(frozen=True)
class Plan:
    """The decision of :func:`plan`: ``ok``, the ``reason`` when not, and the ``runner``.

    ``run(x0, t_final, dt, state_bound=, torque_bound=, record_every=, reduce=)`` returns
    the raw dict of :func:`roboctrl.simulation.loop.drive` (the stored samples, each
    member's status and failure), which :func:`roboctrl.simulate` turns into a result or a
    :class:`~roboctrl.errors.SimulationError`, as for the numpy path.
    """

    ok: bool
    reason: str = ""
    runner: Callable | None = None

    def run(self, x0: np.ndarray, t_final: float, dt: float, **opts: Any) -> dict[str, Any]:
        return self.runner(x0, t_final, dt, **opts)


# the numpy methods a kernel restates, per kind of part: a subclass that overrides one
# of them without its own kernel would run the parent's kernel, not its own code
_RESTATED = {"robot model": ("inertia", "coriolis_matrix", "coriolis", "gravity", "friction",
                             "forward_dynamics", "inverse_dynamics", "regressor",
                             "forward_kinematics", "jacobian", "jacobian_dot"),
             "law": ("torque", "state_derivative", "initial_state"),
             "environment": ("generalized_force",)}


# the kernels of the immutable parts of this process (a frozen law or a frozen dataclass
# model: its kernel is built once; value-equal models share theirs); a mutable part (a
# user's class) builds its kernel at every run, so a changed attribute is seen
_KERNELS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _immutable(part) -> bool:
    params = getattr(type(part), "__dataclass_params__", None)
    return bool(vars(part).get("_frozen", False) if hasattr(part, "__dict__") else False) \
        or bool(params is not None and params.frozen)


def _kernel_of(part, what: str, *args):
    made = {}
    if _immutable(part):
        try:
            made = _KERNELS.setdefault(part, {})
        except TypeError:  # not hashable or not weakly referable
            pass
    if args not in made:
        made[args] = _build_kernel(part, what, *args)
    return made[args]


def _build_kernel(part, what: str, *args):
    make = getattr(part, "kernel", None)
    if not callable(make):
        raise NoKernel(f"the {what} {type(part).__name__} has no compiled kernel (a part "
                       f"opts in with a kernel() method, see docs/extending.md)")
    cls = type(part)
    owner = next(c for c in cls.__mro__ if "kernel" in vars(c))
    for name in _RESTATED[what]:
        if getattr(cls, name, None) is not getattr(owner, name, None):
            raise NoKernel(f"the {what} {cls.__name__} overrides {name}() of "
                           f"{owner.__name__}, whose kernel would not run it (give "
                           f"{cls.__name__} its own kernel() to run compiled)")
    return make(*args)


def plan(robot: RobotModel, controller: Controller, *,
         disturbance: ArrayLike | Callable | None = None, environment: Any = None,
         method: str = "rk4", hardware: Any = None, reuse_dynamics: bool = True) -> Plan:
    """Decide whether this closed loop can run compiled, and prepare the runner.

    Returns ``Plan(False, reason)`` naming the unsupported part (the method, the robot, the
    law, its nominal model or reference, a callable disturbance or an environment).

    An ``environment`` runs compiled when it offers ``environment.kernel(model_kernel)``:
    the robot's :class:`~roboctrl.kernel.ModelKernel` composed with the contact (its
    forward dynamics adds :math:`J^T F_c` to the torque, as
    :meth:`~roboctrl.simulation.environment.CompliantSurface.kernel` does), which the loop
    integrates as the plant.

    ``reuse_dynamics=False`` makes the member loop evaluate the plant's M, S q̇ + g itself
    even when the law's nominal model is the robot (as a peer without that shortcut would;
    the benchmarks compare so); the result is the same to rounding.
    """
    if method != "rk4":
        return Plan(False, f"method={method!r} runs on the numpy path (the compiled loop is "
                           f"fixed-step RK4)")
    if disturbance is not None and callable(disturbance):
        return Plan(False, "a callable disturbance has no compiled kernel (a constant vector "
                           "has)")
    n = robot.n
    dist = np.zeros(n) if disturbance is None else np.asarray(disturbance, float)
    if dist.shape[-1:] != (n,):
        return Plan(False, "the disturbance is not a vector of shape (..., n)")
    try:
        mk = _kernel_of(robot, "robot model")
        if environment is not None:  # the robot's kernel with the contact force
            mk = _build_kernel(environment, "environment", mk)
        lk = _kernel_of(controller, "law", n)
    except NoKernel as exc:
        return Plan(False, str(exc))
    if lk.state_size != int(getattr(controller, "state_size", 0)):
        return Plan(False, f"the law {type(controller).__name__} has state_size "
                           f"{controller.state_size}, its kernel {lk.state_size}")
    if hardware is not None:
        return _hardware_plan(mk, lk, dist, hardware)
    # the law's nominal model is the robot itself (same structure and parameters): the
    # forward dynamics may reuse the M, S q̇ + g the law computed at the same state
    share = bool(reuse_dynamics and lk.leaves_dynamics and mk.reuses_dynamics and lk.nominal is not None
                 and lk.nominal.key == mk.key and np.array_equal(lk.nominal.p, mk.p))
    if not share and lk.alone is not None:  # nothing reused: the law's cheaper form
        lk = lk.alone

    def runner(x0, t_final, dt, *, state_bound=1e6, torque_bound=None, **record):
        tb = float("inf") if torque_bound is None else float(torque_bound)
        if lanes.accepts(mk, lk, state_bound):
            return lanes.run(mk, lk, dist, x0, t_final, dt, float(state_bound), tb, **record)
        return loop.run(mk, lk, share, dist, x0, t_final, dt, float(state_bound), tb, **record)

    return Plan(True, "", runner)


def _hardware_plan(mk, lk, dist, hw):
    """The plan of a run with hardware parts (:mod:`roboctrl.simulation.hardware`): the
    plant with its joint stops (:func:`~roboctrl.simulation.hardware.limits_kernel`), and
    the sampled member loop when the law is sampled; never the 2R lane loop, which has no
    hardware parts (``reason`` says so where it would have run)."""
    from .hardware import limits_kernel, sampler_kernel

    reason = ("the compiled member loop: the 2R lane loop has no hardware parts "
              "(control_period, actuator, sensor, joint_limits)"
              if mk.lane and lk.lane is not None else "")
    if hw.joint_limits is not None:
        mk = limits_kernel(hw.joint_limits, mk)
    if lk.alone is not None:  # the plant reuses nothing here: the law's cheaper form
        lk = lk.alone

    def runner(x0, t_final, dt, *, state_bound=1e6, torque_bound=None, **record):
        tb = float("inf") if torque_bound is None else float(torque_bound)
        if not hw.sampled:
            return loop.run(mk, lk, False, dist, x0, t_final, dt, float(state_bound), tb,
                            **record)
        h = loop.grid(x0, t_final, dt)[3]
        sampler = sampler_kernel(hw, hw.m * h)
        return loop.run_sampled(mk, lk, sampler, hw, dist, x0, t_final, dt,
                                float(state_bound), tb, **record)

    return Plan(True, reason, runner)
