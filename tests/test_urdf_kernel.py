"""The compiled form of URDF robots (models/urdf_kernel.py, models/_straightline.py).

Routes: the generated code against Pinocchio (M, S, g, S q̇ + g, FK, J, J̇, forward
dynamics) on the UR5, a pendulum, an arm with a prismatic joint, tilted placements and an
unaligned axis (damping and armature too) and a branching tree; the compiled functions
against the interpreted generated Python (to rounding: the LLVM translation, with fused
multiply-adds); the Christoffel
structure by finite differences of M, independent of Pinocchio; compiled against numpy
simulations; the fallback with its reason; sin/cos against libm.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")
pytest.importorskip("numba")

from roboctrl import simulate  # noqa: E402
from roboctrl.control import PD, FeedbackLinearization  # noqa: E402
from roboctrl.models import URDFRobot  # noqa: E402
from roboctrl.models import urdf_kernel as uk  # noqa: E402
from roboctrl.models._straightline import compile_function  # noqa: E402

LIMIT = '<limit lower="-3" upper="3" effort="100" velocity="10"/>'


def _link(name, mass, xyz, rpy, inertia):
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{xyz}" rpy="{rpy}"/>'
            f'<mass value="{mass}"/><inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" '
            f'iyz="{iyz}" izz="{izz}"/></inertial></link>')


def _joint(name, kind, parent, child, xyz, rpy, axis, damping=0.0):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            f'{LIMIT}<dynamics damping="{damping}"/></joint>')


def _tool(parent, xyz):
    return (f'<joint name="tool" type="fixed"><parent link="{parent}"/><child link="ee"/>'
            f'<origin xyz="{xyz}" rpy="0 0 0"/></joint><link name="ee"/>')


def pendulum_text():
    return ('<robot name="pendulum"><link name="base"/>'
            + _joint("j1", "revolute", "base", "arm", "0 0 0.1", "0 0 0", "0 0 1")
            + _link("arm", 1.5, "0.4 0 0", "0 0 0", (0.02, 0, 0, 0.02, 0, 0.02))
            + _tool("arm", "0.8 0 0") + "</robot>")


def rpr_text():
    """Revolute (unaligned axis, tilted placement) – prismatic – revolute (axis −y), with
    damping, full inertia tensors in tilted inertial frames."""
    full = (0.05, 0.002, -0.001, 0.06, 0.003, 0.07)
    return ('<robot name="rpr"><link name="base"/>'
            + _joint("j1", "revolute", "base", "l1", "0.1 0 0.2", "0.2 -0.3 0.4", "0 0.6 0.8",
                     0.3)
            + _link("l1", 2.0, "0.05 0.1 -0.02", "0.1 0.2 0.3", full)
            + _joint("j2", "prismatic", "l1", "l2", "0 0.3 0.1", "1.5707963267948966 0 0",
                     "1 0 0", 0.5)
            + _link("l2", 1.0, "0.1 0 0.02", "0 0 0", (0.01, 0, 0, 0.02, 0, 0.02))
            + _joint("j3", "revolute", "l2", "l3", "0.2 0 0", "0 0.5 0", "0 -1 0")
            + _link("l3", 0.5, "0.05 0.02 0", "0.3 0 0", (0.004, 0.0002, 0, 0.005, 0, 0.006))
            + _tool("l3", "0.1 0.05 0") + "</robot>")


def tree_text():
    """A torso on a vertical joint carrying two arms (a branching tree); the tool on the
    left hand."""
    rod = (0.02, 0, 0, 0.02, 0, 0.004)
    return ('<robot name="tree"><link name="base"/>'
            + _joint("waist", "revolute", "base", "torso", "0 0 0", "0 0 0", "0 0 1")
            + _link("torso", 5.0, "0 0 0.3", "0 0 0", (0.2, 0, 0, 0.2, 0, 0.05))
            + _joint("left", "revolute", "torso", "arm_l", "0 0.2 0.5", "0 0 0", "0 1 0")
            + _link("arm_l", 1.0, "0.15 0 0", "0 1.5707963267948966 0", rod)
            + _joint("wrist", "revolute", "arm_l", "hand", "0.3 0 0", "0 0 0", "1 0 0")
            + _link("hand", 0.3, "0.05 0 0", "0 0 0", (0.001, 0, 0, 0.001, 0, 0.001))
            + _joint("right", "revolute", "torso", "arm_r", "0 -0.2 0.5", "0 0 0", "0 1 0")
            + _link("arm_r", 1.0, "0.15 0 0", "0 1.5707963267948966 0", rod)
            + _tool("hand", "0.1 0 0") + "</robot>")


def _with_armature(robot, armature):
    model = robot.pinocchio_model
    model.armature = np.asarray(armature, float)
    return URDFRobot(model, source="rpr with armature")


def _robots():
    rpr = URDFRobot.from_xml(rpr_text(), gravity=(0.0, 0.0, -9.81))
    return {
        "ur5": URDFRobot.builtin("ur5"),
        "pendulum": URDFRobot.from_xml(pendulum_text(), gravity=(0.0, -9.81, 0.0)),
        "rpr": _with_armature(rpr, [0.05, 0.02, 0.01]),
        "tree": URDFRobot.from_xml(tree_text(), gravity=(0.0, 0.0, -9.81)),
    }


ROBOTS = _robots()
NAMES = sorted(ROBOTS)


def _states(robot, rng, k=3):
    return [(rng.uniform(-np.pi, np.pi, robot.n), rng.normal(size=robot.n),
             rng.normal(size=robot.n)) for _ in range(k)]


def _pinocchio_terms(robot, q, dq):
    return {"inertia": robot.inertia(q), "coriolis_matrix": robot.coriolis_matrix(q, dq),
            "gravity": robot.gravity(q), "bias": robot.coriolis(q, dq) + robot.gravity(q),
            "friction": robot.friction(dq), "forward_kinematics": robot.forward_kinematics(q),
            "jacobian": robot.jacobian(q), "jacobian_dot": robot.jacobian_dot(q, dq)}


def _call(fn, name, q, dq, p, out):
    args = {"friction": (dq,)}.get(name, (q, dq) if name in ("coriolis_matrix", "bias",
                                                             "jacobian_dot") else (q,))
    fn(*args, p, out)
    return out


def test_the_trees():
    trees = {k: uk.tree_of(r) for k, r in ROBOTS.items()}
    assert trees["ur5"].parents == (-1, 0, 1, 2, 3, 4)
    assert trees["tree"].parents == (-1, 0, 1, 0) and trees["tree"].frame_joint == 2
    assert trees["rpr"].kinds == ("R", "P", "R")
    assert trees["rpr"].axes[0] == pytest.approx((0.0, 0.6, 0.8))
    # quarter turns are exact constants of the code
    assert trees["rpr"].rotations[1] == ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))


@pytest.mark.parametrize("name", NAMES)
def test_generated_code_equals_pinocchio(rng, name):
    robot = ROBOTS[name]
    tree, p = uk.tree_of(robot), uk.parameter_vector(robot)
    module = uk.module_of(tree)
    assert uk.check(robot, module, p) == ""
    for q, dq, _ in _states(robot, rng):
        for term, ref in _pinocchio_terms(robot, q, dq).items():
            out = _call(getattr(module, "k_" + term), term, q, dq, p, np.empty(np.shape(ref)))
            np.testing.assert_allclose(out, ref, rtol=0, atol=1e-12 * max(1.0, abs(ref).max()),
                                       err_msg=term)
            # the algorithm on numbers (no code generated) is the same computation
            np.testing.assert_allclose(uk.evaluate(tree, term, p, q, dq).reshape(out.shape),
                                       out, rtol=1e-13, atol=1e-15, err_msg=term)


@pytest.fixture(scope="module")
def kernels():
    return {name: robot.kernel() for name, robot in ROBOTS.items()}


@pytest.mark.parametrize("name", NAMES)
def test_compiled_functions_equal_the_generated_python_to_rounding(kernels, rng, name):
    robot, mk = ROBOTS[name], kernels[name]
    module = uk.module_of(uk.tree_of(robot))
    for q, dq, _ in _states(robot, rng, 2):
        for term, ref in _pinocchio_terms(robot, q, dq).items():
            if term == "bias":
                continue  # compiled inside forward_dynamics, checked below
            out = _call(getattr(mk, term), term, q, dq, mk.p, np.full(np.shape(ref), np.nan))
            py = _call(getattr(module, "k_" + term), term, q, dq, mk.p, np.empty(np.shape(ref)))
            # fused multiply-adds in the compiled code: one rounding where Python has two
            scale = max(1.0, float(np.abs(py).max()))
            np.testing.assert_allclose(out, py, rtol=1e-13, atol=1e-13 * scale, err_msg=term)


@pytest.mark.parametrize("name", NAMES)
def test_compiled_forward_dynamics_equals_pinocchio(kernels, rng, name):
    robot, mk = ROBOTS[name], kernels[name]
    n = robot.n
    for q, dq, tau in _states(robot, rng):
        ddq, w = np.empty(n), np.full(mk.work, np.nan)
        mk.forward_dynamics(q, dq, tau, mk.p, ddq, w, False)
        ref = robot.forward_dynamics(q, dq, tau)  # Pinocchio's ABA
        np.testing.assert_allclose(ddq, ref, rtol=1e-9, atol=1e-9 * abs(ref).max())
        # with a law's M and S q̇ + g left in w (share), only friction and the solve remain
        w[:n * n] = robot.inertia(q).ravel()
        w[n * n:n * n + n] = robot.coriolis(q, dq) + robot.gravity(q)
        mk.forward_dynamics(q, dq, tau, mk.p, ddq, w, True)
        np.testing.assert_allclose(ddq, ref, rtol=1e-9, atol=1e-9 * abs(ref).max())


@pytest.mark.parametrize("name", ["rpr", "tree"])
def test_compiled_coriolis_is_the_christoffel_factorisation(kernels, rng, name):
    """Independent of Pinocchio: Ṁ = S + Sᵀ with Ṁ by central differences of the compiled
    M along q̇, and the symmetry S(q, v)w = S(q, w)v of the Christoffel form."""
    robot, mk = ROBOTS[name], kernels[name]
    n, h = robot.n, 1e-6
    M = lambda x: _M(mk, x, n)
    S = lambda x, v: _S(mk, x, v, n)
    for q, dq, w in _states(robot, rng):
        Mdot = (M(q + h * dq) - M(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(S(q, dq) + S(q, dq).T, Mdot, atol=1e-7)
        np.testing.assert_allclose(S(q, dq) @ w, S(q, w) @ dq, atol=1e-12)


def _M(mk, q, n):
    out = np.empty((n, n))
    mk.inertia(q, mk.p, out)
    return out


def _S(mk, q, dq, n):
    out = np.empty((n, n))
    mk.coriolis_matrix(q, dq, mk.p, out)
    return out


# -- simulations --------------------------------------------------------------------------
def _both(robot, law, T, q0):
    fast = simulate(robot, law, T, q0, dt=1e-3)
    slow = simulate(robot, law, T, q0, dt=1e-3, backend="numpy")
    assert fast.backend == "compiled" and fast.backend_reason == ""
    return fast, slow


def test_ur5_computed_torque_compiled_equals_pinocchio():
    robot = ROBOTS["ur5"]
    q0 = np.array([0.0, -1.2, 1.2, -1.5, -1.5, 0.0])
    law = FeedbackLinearization(robot, Kp=100.0, Kd=20.0, reference=q0 + 0.1)
    fast, slow = _both(robot, law, 0.3, q0)
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)
    np.testing.assert_allclose(fast.tau, slow.tau, atol=1e-7)
    # the error obeys ë + 20ė + 100e = 0
    e = q0 + 0.1 - fast.q
    t = fast.t[:, None]
    np.testing.assert_allclose(e, 0.1 * (1 + 10 * t) * np.exp(-10 * t) * np.ones(6), atol=1e-8)


@pytest.mark.parametrize("name, law", [
    ("pendulum", lambda r: PD(Kp=40.0, Kd=6.0, q_d=[0.5])),
    ("rpr", lambda r: PD(Kp=[30.0, 80.0, 10.0], Kd=[6.0, 10.0, 2.0], q_d=[0.3, 0.1, -0.4])),
    ("rpr", lambda r: FeedbackLinearization(r, Kp=50.0, Kd=14.0, reference=[0.3, 0.1, -0.4])),
    # the hand's inertia about the wrist is 10⁻³ kg m²: gains scaled to it
    ("tree", lambda r: PD(Kp=[60.0, 30.0, 0.5, 30.0], Kd=[8.0, 4.0, 0.05, 4.0],
                          q_d=[0.2, -0.3, 0.4, 0.5])),
])
def test_compiled_simulation_equals_numpy(name, law):
    robot = ROBOTS[name]
    fast, slow = _both(robot, law(robot), 0.5, np.zeros(robot.n))
    assert np.abs(fast.q[-1]).max() > 1e-2  # it moved
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)
    np.testing.assert_allclose(fast.dq, slow.dq, atol=1e-9)


def test_a_perturbed_copy_shares_the_structure_or_gets_its_own():
    robot = ROBOTS["ur5"]
    heavy = robot.with_parameters(scale=1.3)  # same zero pattern: the same generated code
    assert heavy.kernel().key == robot.kernel().key
    np.testing.assert_allclose(heavy.kernel().p[:60], 1.3 * robot.kernel().p[:60])
    a = robot.parameters.copy()
    a[1] = 0.01  # a zero first moment becomes non-zero: a new structure
    moved = robot.with_parameters(parameters=a)
    assert moved.kernel().key != robot.kernel().key
    law = FeedbackLinearization(heavy, Kp=100.0, Kd=20.0, reference=np.full(6, 0.2))
    fast, slow = _both(moved, law, 0.1, np.zeros(6))  # nominal ≠ plant
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)


# -- the fallback --------------------------------------------------------------------------
def test_fallback_when_the_check_fails(monkeypatch):
    # a fresh robot: no kernel built yet
    robot = URDFRobot.from_xml(pendulum_text(), gravity=(0.0, -9.81, 0.0))
    monkeypatch.setattr(uk, "RTOL", -1.0)  # nothing can agree
    res = simulate(robot, PD(Kp=10.0, Kd=2.0, q_d=[0.1]), 0.01, [0.0])
    assert res.backend == "numpy"
    assert res.backend_reason.startswith("the URDF robot ")
    assert "runs on Pinocchio: its generated inertia differs from Pinocchio's" in \
        res.backend_reason


def test_fallback_when_the_tree_is_too_large(monkeypatch):
    robot = URDFRobot.from_xml(pendulum_text(), gravity=(0.0, -9.81, 0.0))
    monkeypatch.setattr(uk, "MAX_JOINTS", 0)
    res = simulate(robot, PD(Kp=10.0, Kd=2.0, q_d=[0.1]), 0.01, [0.0])
    assert res.backend == "numpy"
    assert "has 1 joints, more than the 0 of a generated kernel: it runs on Pinocchio" in \
        res.backend_reason


def test_a_robot_is_checked_once(monkeypatch):
    robot = URDFRobot.from_xml(pendulum_text(), gravity=(0.0, -9.81, 0.0))
    calls = []
    check = uk.check
    monkeypatch.setattr(uk, "check", lambda *a, **k: calls.append(1) or check(*a, **k))
    for law in (PD(Kp=10.0, Kd=2.0, q_d=[0.1]),
                FeedbackLinearization(robot, Kp=10.0, Kd=5.0, reference=[0.2])):
        assert simulate(robot, law, 0.01, [0.0]).backend == "compiled"
    assert robot.kernel().key == robot.kernel().key and len(calls) == 1
    # and a refusal is remembered with its reason
    monkeypatch.setattr(uk, "MAX_JOINTS", 0)
    other = URDFRobot.from_xml(pendulum_text(), gravity=(0.0, -9.81, 0.0))
    for _ in range(2):
        with pytest.raises(uk.NoKernel, match="more than the 0 of a generated kernel"):
            other.kernel()


# -- the pieces ----------------------------------------------------------------------------
def test_sincos_is_within_an_ulp_of_libm():
    xs = np.concatenate([np.linspace(-40.0, 40.0, 40001),
                         np.random.default_rng(3).uniform(-1e5, 1e5, 2000),
                         [0.0, -0.0, 1e-300, math.pi / 2, -math.pi, 3e5, -1e7]])
    eps = np.finfo(float).eps
    for x in xs:
        s, c = uk.sincos(x)
        for got, ref in ((s, math.sin(x)), (c, math.cos(x))):
            assert abs(got - ref) <= eps * max(abs(ref), 2.0 ** -20), (x, got, ref)


def test_straight_line_translation_is_bit_for_bit():
    src = "\n".join([
        "def k_f(x, y, out):",
        "    t0 = x[0] * x[1] - -x[2]",
        "    t1 = math.floor(t0 * 0.3 + 0.5)",
        "    t2 = math.sin(t0) if abs(t0) > 2.0 else (math.cos(t1) if t1 == 1.0 else t0 - t1)",
        "    out[0, 0] = t2 * y[0]",
        "    out[1, 1] = (t0 + t1) * (t2 - 1.5)",
        "    out[0, 1] = 0.0",
        "    out[1, 0] = -t2",
        "    return out",
        ""])
    env = {"math": math}
    exec(src, env)
    f = compile_function(src, "k_f")
    rng = np.random.default_rng(0)
    for x in rng.normal(scale=2.0, size=(200, 3)):
        y = np.array([1.3])
        a, b = np.empty((2, 2)), np.empty((2, 2))
        f(x, y, a)
        env["k_f"](x, y, b)
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="name: no function 'k_g'"):
        compile_function(src, "k_g")


def test_compiled_sincos_propagates_nan_and_handles_large_angles():
    from roboctrl.models.urdf_kernel import _Code, _text

    code = _Code()
    s, c = code.sincos(uk._Sym("x[0]", True))
    src = "def k_sc(x, p, out):\n" + "\n".join(code.lines) + \
        f"\n    out[0] = {_text(s)}\n    out[1] = {_text(c)}\n"
    f = compile_function(src, "k_sc")
    out = np.empty(2)
    for x in (0.7, -2.5, 12.0, 2e5, -3e6):
        f(np.array([x]), np.zeros(1), out)
        np.testing.assert_allclose(out, [math.sin(x), math.cos(x)], rtol=0, atol=3e-16)
    f(np.array([np.nan]), np.zeros(1), out)
    assert np.isnan(out).all()
    f(np.array([np.inf]), np.zeros(1), out)
    assert np.isnan(out).all()
    # as the kernels compile it (fused multiply-adds): still within an ulp of libm
    fused = compile_function(src, "k_sc", contract=True)
    eps = np.finfo(float).eps
    for x in np.concatenate([np.linspace(-40.0, 40.0, 4001),
                             np.random.default_rng(5).uniform(-1e5, 1e5, 500)]):
        fused(np.array([x]), np.zeros(1), out)
        for got, ref in zip(out, (math.sin(x), math.cos(x))):
            assert abs(got - ref) <= eps * max(abs(ref), 2.0 ** -20), (x, got, ref)
    fused(np.array([np.nan]), np.zeros(1), out)
    assert np.isnan(out).all()


def test_generated_module_is_cached_by_structure(tmp_path, monkeypatch):
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path))
    # a tree no other test generates (this process keeps the modules it loaded)
    text = pendulum_text().replace('xyz="0.8 0 0"', 'xyz="0.7 0.01 0"')
    tree = uk.tree_of(URDFRobot.from_xml(text, gravity=(0.0, -9.81, 0.0)))
    module = uk.module_of(tree)
    files = list(tmp_path.glob("roboctrl_urdf_*.py"))
    assert [f.name for f in files] == [module.__name__ + ".py"]
    assert uk.module_of(tree) is module
    assert module.META["n"] == 1 and "k_coriolis_matrix" in files[0].read_text()


# -- the regressor and an adaptive law -------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_regressor_equals_pinocchio_compiled_and_generated(kernels, rng, name):
    robot, mk = ROBOTS[name], kernels[name]
    module = uk.module_of(uk.tree_of(robot))
    assert mk.regressor_columns == len(robot.parameters)
    for q, dq, a in _states(robot, rng):
        b = rng.normal(size=robot.n)
        ref = robot.regressor(q, dq, a, b)
        Y, Ypy = np.full(ref.shape, np.nan), np.empty(ref.shape)
        mk.regressor(q, dq, a, b, mk.p, Y)
        module.k_regressor(q, dq, a, b, mk.p, Ypy)
        np.testing.assert_allclose(Y, Ypy, rtol=1e-13, atol=1e-13 * max(1.0, abs(Ypy).max()))
        np.testing.assert_allclose(Y, ref, rtol=0, atol=1e-12 * abs(ref).max())
        # Y a = M q̈_r + S q̇_r + g (+ F_v q̇_r), the identity the regressor stands for
        np.testing.assert_allclose(
            Y @ robot.parameters, robot.inertia(q) @ b + robot.coriolis_matrix(q, dq) @ a
            + robot.gravity(q) + robot.friction(a), atol=1e-11 * abs(ref).max())


def test_slotine_li_on_a_urdf_runs_compiled():
    from roboctrl.control import SlotineLi
    from roboctrl.trajectory.joint import Sinusoid

    robot = ROBOTS["rpr"]
    ref = Sinusoid(offset=[0.2, 0.0, -0.3], amplitude=0.3, omega=[1.0, 1.5, 0.8])
    law = SlotineLi(robot, Kp=20.0, Kd=5.0, Gamma=0.2, reference=ref,
                    a_hat0=0.7 * robot.parameters)
    q0 = ref.evaluate(0.0)[0]
    fast, slow = _both(robot, law, 0.5, q0)
    np.testing.assert_allclose(fast.q, slow.q, atol=1e-10)
    np.testing.assert_allclose(fast.z, slow.z, atol=1e-10)
    assert np.abs(fast.z[-1] - fast.z[0]).max() > 1e-3  # the estimate moved
