"""Kernels of the closed-form models, the task-space references and the Cartesian laws.

The model kernels of :class:`CartesianRobot` and :class:`PlanarArm` equal the models' numpy
methods at random states; the kernels of :class:`Segment`, :class:`Ellipse` and
:func:`Circle` equal ``evaluate()`` and ``jerk()``; the two Cartesian laws and the joint
laws run ``backend="compiled"`` in agreement with ``backend="numpy"`` to 1e-10 (the
Cartesian laws also through the damped region near a singularity, with the same
warnings). Runs are short; laws of one structure share one compiled loop.
"""

import dataclasses

import numpy as np
import pytest

import roboctrl
from roboctrl.control import (
    PD,
    CartesianFeedbackLinearization,
    FeedbackLinearization,
    PDGravityCancellation,
    TaskFrameControl,
)
from roboctrl.control.cartesian import JointDamping
from roboctrl.models import CartesianRobot, Planar2R, PlanarArm
from roboctrl.simulation import compiled
from roboctrl.trajectory import Circle, Ellipse, Segment, Sinusoid
from roboctrl.trajectory.cartesian import CartesianReference

TOL = 1e-10

# ------------------------------------------------------------------------ model kernels --
MODELS = {
    "cartesian-gravity": CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=1,
                                        fv=(0.5, 0.0, 0.2)),
    "cartesian-no-gravity": CartesianRobot(m=(1.5, 0.7)),
    "planar3": PlanarArm(l=(1.0, 0.8, 0.5), m=(2.0, 1.5, 1.0), fv=(0.3, 0.2, 0.1)),
    "planar4": PlanarArm(l=(0.6, 0.5, 0.4, 0.3), m=(1.2, 1.0, 0.8, 0.5), g0=9.81,
                         I=(0.05, 0.04, 0.02, 0.01)),
}


# the model kernels and the arguments (before p and the output) they share with the methods
KERNEL_ARGS = {"inertia": "q", "coriolis_matrix": "q dq", "gravity": "q", "friction": "dq",
               "forward_kinematics": "q", "jacobian": "q", "jacobian_dot": "q dq",
               "regressor": "q dq dqr ddqr", "forward_dynamics": "q dq tau"}


@pytest.mark.parametrize("name", list(MODELS))
def test_model_kernels_equal_the_numpy_methods(name, rng):
    robot = MODELS[name]
    k, n = robot.kernel(), robot.n
    assert k.n == n and k.task_dim == robot.task_dim
    assert (k.regressor is None) == isinstance(robot, PlanarArm)
    for _ in range(6):
        state = dict(zip(("q", "dq", "tau", "dqr", "ddqr"), rng.uniform(-2.0, 2.0, (5, n))))
        for what, names in KERNEL_ARGS.items():
            fn = getattr(k, what)
            if fn is None:
                continue
            args = [state[a] for a in names.split()]
            want = getattr(robot, what)(*args)
            out = np.full(np.shape(want), np.nan)
            extra = (np.full(max(k.work, 1), np.nan), False) if what == "forward_dynamics" else ()
            fn(*args, k.p, out, *extra)
            np.testing.assert_allclose(out, want, rtol=1e-12, atol=1e-12, err_msg=what)
        if k.reuses_dynamics:  # M and S q̇ + g left in w by a law on the same model
            q, dq, tau = state["q"], state["dq"], state["tau"]
            w = np.full(max(k.work, n * n + n), np.nan)
            w[: n * n] = robot.inertia(q).ravel()
            w[n * n: n * n + n] = robot.coriolis_matrix(q, dq) @ dq + robot.gravity(q)
            ddq = np.full(n, np.nan)
            k.forward_dynamics(q, dq, tau, k.p, ddq, w, True)
            np.testing.assert_allclose(ddq, robot.forward_dynamics(q, dq, tau), rtol=1e-12,
                                       atol=1e-12, err_msg="forward_dynamics, shared")
    if k.regressor is not None:
        assert robot.regressor(*[state[a] for a in KERNEL_ARGS["regressor"].split()]
                               ).shape[-1] == k.regressor_columns


def test_model_kernels_are_one_per_joint_count():
    a, b = PlanarArm(l=(1.0, 1.0, 1.0)), PlanarArm(l=(0.5, 0.4, 0.3), m=2.0)
    assert a.kernel().key == b.kernel().key != PlanarArm(l=(1.0, 1.0)).kernel().key
    c = CartesianRobot(m=(1.0, 2.0), g0=9.81, gravity_axis=0)
    assert c.kernel().key == CartesianRobot(m=(3.0, 1.0)).kernel().key
    assert c.kernel().p[-1] == 0.0 and CartesianRobot(m=(3.0, 1.0)).kernel().p[-1] == -1.0


# -------------------------------------------------------------------- reference kernels --
REFERENCES = {
    "segment-quintic": Segment([1.0, 0.8], [0.6, 1.2], T=0.5, t0=0.1),
    "segment-cubic-3d": Segment([1.0, 0.8, 0.1], [0.6, 1.2, 0.0], T=0.4, t0=0.2, degree=3),
    "segment-septic": Segment([0.2, 0.1], [0.9, -0.3], T=0.7, degree=7),
    "segment-nonic": Segment([0.2, 0.1], [0.9, -0.3], T=0.6, t0=0.05, degree=9),
    "ellipse-ramped": Ellipse([1.0, 0.5], 0.3, 0.2, 1.0, phase=0.3, tilt=0.4, omega_final=3.0,
                              ramp_time=0.5),
    "ellipse-reversing": Ellipse([0.1, -0.2], 0.4, 0.1, 2.0, tilt=-1.1, omega_final=-1.0,
                                 ramp_time=0.8),
    "circle": Circle([1.0, 0.5], 0.3, 2.0, phase=0.7),
}
TIMES = np.concatenate([np.linspace(-0.3, 1.3, 81), [0.0, 0.05, 0.1, 0.5, 0.6, 0.8]])


@pytest.mark.parametrize("name", list(REFERENCES))
def test_reference_kernels_equal_evaluate_and_jerk(name):
    ref = REFERENCES[name]
    k = ref.kernel()
    n = k.n
    assert n == ref.n and k.order == 3
    P = k.params.rows(())[0]
    out = np.full(4 * n, np.nan)
    got = np.empty((len(TIMES), 4, n))
    for i, t in enumerate(TIMES):
        k.fn(float(t), P, out)
        got[i] = out.reshape(4, n)
    want = np.stack([*ref.evaluate(TIMES), ref.jerk(TIMES)], 1)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def test_segment_kernel_carries_its_frame_angle():
    seg = REFERENCES["segment-quintic"]
    k = seg.kernel()
    angle = k.params.rows(())[0][k.params.offset("frame_angle")]
    assert angle == float(seg.path_frame(0.0).theta)
    assert "frame_angle" not in REFERENCES["segment-cubic-3d"].kernel().params.names


def test_speed_may_vanish():
    assert REFERENCES["ellipse-ramped"].speed_may_vanish() == ""
    assert "phase speed may vanish" in REFERENCES["ellipse-reversing"].speed_may_vanish()


# -------------------------------------------------------------------------------- laws --
def _both(robot, law, q0, dq0=None, t_final=0.5, **kw):
    assert compiled.plan(robot, law).ok, compiled.plan(robot, law).reason
    a = roboctrl.simulate(robot, law, t_final, q0, dq0, backend="compiled", **kw)
    b = roboctrl.simulate(robot, law, t_final, q0, dq0, backend="numpy", **kw)
    assert a.backend == "compiled" and b.backend == "numpy"
    np.testing.assert_array_equal(a.t, b.t)
    for name in ("q", "dq", "z", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=TOL,
                                   err_msg=name)
    assert a.warnings == b.warnings
    return a, b


R2 = Planar2R(fv=(0.3, 0.2))
R2_NOMINAL = R2.with_parameters(m=(1.3, 0.7), fv=(0.1, 0.4))  # a wrong nominal model
ARM = MODELS["planar3"]
ARM_NOMINAL = ARM.with_parameters(m=(2.2, 1.3, 1.1))
CART = MODELS["cartesian-gravity"]
CART_NOMINAL = CART.with_parameters(m=(2.3, 0.8, 0.6))
ELLIPSE = REFERENCES["ellipse-ramped"]
SEGMENT = REFERENCES["segment-quintic"]
Q0_R2, Q0_ARM, Q0_CART = [0.3, 0.9], [0.3, 0.6, -0.4], [0.9, 0.7, -0.1]
DQ0_ARM, DQ0_CART = [0.0, 0.0, 0.5], [0.0, 0.0, 1.0]


def _cartesian_cases():
    kp = np.array([60.0, 100.0, 150.0])[:, None, None] * np.eye(2)  # a batch of gains
    damping = JointDamping(2.0)
    arm_circle = Circle([1.2, 0.6], 0.3, 2.0)
    cart_circle = Circle([0.9, 0.5], 0.3, 2.0)
    return {
        "r2-cfl-batch": (R2, CartesianFeedbackLinearization(R2_NOMINAL, kp, 20.0, ELLIPSE),
                         Q0_R2, None),
        "r2-cfl-manipulability": (R2, CartesianFeedbackLinearization(
            R2_NOMINAL, 100.0, 20.0, Circle([1.0, 0.5], 0.3, 2.0), measure="manipulability"),
            Q0_R2, None),
        "r2-tfc-ellipse": (R2, TaskFrameControl(R2_NOMINAL, [100.0, 400.0], [20.0, 40.0],
                                                ELLIPSE), Q0_R2, None),
        "r2-tfc-circle-no-rotating-terms": (R2, TaskFrameControl(
            R2_NOMINAL, [100.0, 400.0], [20.0, 40.0], Circle([1.0, 0.5], 0.3, 2.0),
            rotating_terms=False), Q0_R2, None),
        "r2-tfc-segment": (R2, TaskFrameControl(R2_NOMINAL, [100.0, 400.0], [20.0, 40.0],
                                                SEGMENT), Q0_R2, None),
        "arm-cfl-null-space": (ARM, CartesianFeedbackLinearization(
            ARM_NOMINAL, 100.0, 20.0, arm_circle, null_space=damping), Q0_ARM, DQ0_ARM),
        "arm-tfc-null-space": (ARM, TaskFrameControl(
            ARM_NOMINAL, [100.0, 400.0], [20.0, 40.0], arm_circle, null_space=damping),
            Q0_ARM, DQ0_ARM),
        "cart-cfl-null-space": (CART, CartesianFeedbackLinearization(
            CART_NOMINAL, 100.0, 20.0, cart_circle, null_space=JointDamping([3.0, 1.0, 2.0])),
            Q0_CART, DQ0_CART),
        "cart-tfc-segment": (CART, TaskFrameControl(CART_NOMINAL, 100.0, 20.0, SEGMENT),
                             Q0_CART, DQ0_CART),
    }


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("name", list(_cartesian_cases()))
def test_cartesian_laws_agree_with_numpy(name):
    robot, law, q0, dq0 = _cartesian_cases()[name]
    a, _ = _both(robot, law, q0, dq0, disturbance=np.linspace(0.5, -0.3, robot.n))
    assert np.ptp(a.q[:, ..., 0]) > 1e-2 and not a.warnings


def _damped_cases():
    # the circles leave the reach of the arms: the damped inverse acts
    far = Circle([1.0, 0.5], 0.95, 2.0)
    opts = dict(damping_threshold=0.2, damping=0.1)
    return {
        "r2-cfl": (R2, CartesianFeedbackLinearization(R2, 100.0, 20.0, far, **opts), Q0_R2),
        "r2-tfc": (R2, TaskFrameControl(R2, [100.0, 100.0], [20.0, 20.0], far, **opts), Q0_R2),
        "arm-tfc-null-space": (ARM, TaskFrameControl(
            ARM, 100.0, 20.0, Circle([1.2, 0.6], 1.0, 2.0), null_space=JointDamping(2.0),
            **opts), Q0_ARM),
    }


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("name", list(_damped_cases()))
def test_cartesian_laws_agree_through_the_damped_region(name):
    robot, law, q0 = _damped_cases()[name]
    a, b = _both(robot, law, q0)
    mu = law.singularity_measure(a.q)
    assert mu.min() < law.damping_threshold < mu[0]
    assert len(a.warnings) == 1 and "damped least-squares inverse was active" in a.warnings[0]
    assert a.warnings == b.warnings


def _joint_cases():
    cases = {}
    for label, robot, nominal, q0 in (("arm", ARM, ARM_NOMINAL, np.array(Q0_ARM)),
                                      ("cart", CART, CART_NOMINAL, np.array(Q0_CART))):
        ref = Sinusoid(q0, 0.3, 1.5)
        cases[f"{label}-pd"] = (robot, PD(50.0, [10.0, 12.0, 8.0], q0 + 0.2), q0)
        cases[f"{label}-pd-gravity"] = (robot, PDGravityCancellation(nominal, 50.0, 10.0,
                                                                     q0 + 0.2), q0)
        cases[f"{label}-fl"] = (robot, FeedbackLinearization(nominal, 100.0, 20.0, ref), q0)
        # the exact model: the plant reuses the law's M, S q̇ + g where it can
        cases[f"{label}-fl-exact"] = (robot, FeedbackLinearization(robot, 100.0, 20.0, ref), q0)
    return cases


@pytest.mark.slow  # the same agreement runs in test_compiled.py (CASES); this sweep adds both loops
@pytest.mark.parametrize("name", list(_joint_cases()))
def test_joint_laws_agree_with_numpy(name):
    robot, law, q0 = _joint_cases()[name]
    if not callable(getattr(law, "kernel", None)):
        pytest.skip(f"{type(law).__name__} has no kernel yet")
    a, _ = _both(robot, law, q0, disturbance=np.linspace(0.5, -0.3, robot.n))
    assert np.ptp(a.q[:, 0]) > 1e-3


# ----------------------------------------------------------------------------- refusals --
class _Wandering(CartesianReference):
    """A task reference without a kernel."""

    n = 2

    def derivatives(self, t, order):
        return Circle([1.0, 0.5], 0.3, 2.0).derivatives(t, order)


class _NoKinematics(Planar2R):
    """A model whose kernel has no forward kinematics (as a model without them)."""

    def kernel(self):
        return dataclasses.replace(super().kernel(), forward_kinematics=None)


def test_cartesian_parts_without_kernels_fall_back():
    circle = Circle([1.0, 0.5], 0.3, 2.0)
    cart3 = CartesianRobot(m=(1.0, 1.0, 1.0))
    cases = [
        (CartesianFeedbackLinearization(_NoKinematics(), 100.0, 20.0, circle), R2,
         "compiles on nominal models whose kernel has forward_kinematics"),
        (CartesianFeedbackLinearization(cart3, 100.0, 20.0, Segment([0, 0, 0], [1, 1, 1], 1.0)),
         cart3, "compiles for a planar (2-D) task, got dimension 3"),
        (CartesianFeedbackLinearization(R2, 100.0, 20.0, _Wandering()), R2,
         "the task reference _Wandering has no compiled kernel (Segment, Ellipse and Circle "
         "have)"),
        (TaskFrameControl(R2, 100.0, 20.0, REFERENCES["ellipse-reversing"]), R2,
         "TaskFrameControl: the ellipse's phase speed may vanish (the path frame is undefined "
         "there)"),
        (CartesianFeedbackLinearization(cart3, 100.0, 20.0, circle,
                                        null_space=lambda t, q, dq: -np.asarray(dq)), cart3,
         "the null-space term function of CartesianFeedbackLinearization has no compiled "
         "kernel (JointDamping has)"),
    ]
    for law, robot, match in cases:
        p = compiled.plan(robot, law)
        assert not p.ok and match in p.reason, p.reason
