"""The compiled form of the generated symbolic models (issue 18): ``GeneratedModel.kernel()``
agrees with the model's numpy methods, and closed loops on a generated arm run compiled in
agreement with the numpy path."""

from __future__ import annotations

import ast
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

import roboctrl
from roboctrl._cache import source_hash
from roboctrl.control import PD, PDGravityCancellation
from roboctrl.errors import CacheWarning
from roboctrl.models.symbolic import derive_robot, planar
from roboctrl.models.symbolic.codegen import _code
from roboctrl.models.symbolic.generated import _KERNEL_NAMES, _translator

pytest.importorskip("numba")
# the models come from the user's cache (as in test_compiled): their compiled kernels are
# then cached on disk beside them, and a second run does not compile the UR5 again


def _general_arm():
    """A prismatic joint, DH offsets, twists that are no multiple of π/2, full inertias, an
    oblique gravity: every term of the Newton–Euler recursion of k_dynamics."""
    from roboctrl.models import derive
    from roboctrl.models.robots import DHRow, Link, RobotData

    rng = np.random.default_rng(11)

    def tensor():
        A = rng.normal(size=(3, 3))
        return tuple(tuple(float(x) for x in row) for row in 0.02 * A @ A.T + 0.01 * np.eye(3))

    dh = (DHRow("R", 0.1, 0.3, 0.2, 0.4), DHRow("P", 0.05, -np.pi / 2, 0.1, 0.2),
          DHRow("R", 0.3, 1.1, 0.07, -0.1), DHRow("P", 0.0, 0.0, 0.05, 0.0))
    links = tuple(Link(m, tuple(float(x) for x in rng.normal(scale=0.1, size=3)), tensor())
                  for m in (2.0, 1.5, 0.8, 0.4))
    return derive(RobotData("rprp", dh, links, (0.5, -1.0, -9.6))).numeric()


@pytest.fixture(scope="module")
def models():
    return {
        "3r": derive_robot("3r").numeric(),
        "ur5": derive_robot("ur5").numeric(),
        "rprp": _general_arm(),
        "2r_friction": planar(2, friction=True).numeric(
            l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35, dc2=0.25, I1=0.07, I2=0.04, g0=9.81,
            fv1=0.3, fv2=0.2),
    }


def _state(n, seed):
    rng = np.random.default_rng(seed)
    return tuple(rng.uniform(-2, 2, n) for _ in range(5))


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction"])
def test_kernel_functions_equal_the_numpy_methods(models, name):
    num = models[name]
    k = num.kernel()
    n, m, r = num.n, num.task_dim, num.parameters.size
    assert (k.n, k.task_dim, k.regressor_columns) == (n, m, r)
    assert k.reuses_dynamics and not k.lane
    # the physical values, then the coefficients a computed once from them (numpy route)
    P = len(num.p)
    np.testing.assert_array_equal(k.p[:P], num.p)
    np.testing.assert_allclose(k.p[P:P + r], num.parameters, rtol=1e-15, atol=1e-15)
    # then the Newton–Euler terms' parameter-only quantities, computed once
    assert len(k.p) == P + r + num.module.META["hoisted_quantities"]
    q, dq, dqr, ddqr, _ = _state(n, 1)
    calls = {
        "inertia": ((q, k.p), (n, n), num.inertia(q)),
        "coriolis_matrix": ((q, dq, k.p), (n, n), num.coriolis_matrix(q, dq)),
        "gravity": ((q, k.p), (n,), num.gravity(q)),
        "friction": ((dq, k.p), (n,), num.friction(dq)),
        "regressor": ((q, dq, dqr, ddqr, k.p), (n, r), num.regressor(q, dq, dqr, ddqr)),
        "forward_kinematics": ((q, k.p), (m,), num.forward_kinematics(q)),
        "jacobian": ((q, k.p), (m, n), num.jacobian(q)),
        "jacobian_dot": ((q, dq, k.p), (m, n), num.jacobian_dot(q, dq)),
    }
    for what, (args, shape, expected) in calls.items():
        out = np.full(shape, np.nan)
        getattr(k, what)(*args, out)
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12, err_msg=what)


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction", "rprp"])
def test_forward_dynamics_kernel(models, name):
    """M q̈ = τ − S q̇ − g − F_v q̇, on its own scratch and with M, S q̇ + g left in w by a
    law on the same model (``share``)."""
    num = models[name]
    k = num.kernel()
    n = num.n
    assert k.work >= n * n + n
    for seed in range(3):
        q, dq, _, _, tau = _state(n, 10 + seed)
        tau = 20.0 * tau
        expected = num.forward_dynamics(q, dq, tau)
        own = np.full(n, np.nan)
        k.forward_dynamics(q, dq, tau, k.p, own, np.full(k.work, np.nan), False)
        np.testing.assert_allclose(own, expected, rtol=1e-10, atol=1e-10)
        w = np.full(max(k.work, n * n + n) + 5, np.nan)  # a law's scratch is larger
        w[:n * n] = num.inertia(q).ravel()
        w[n * n:n * n + n] = num.coriolis_matrix(q, dq) @ dq + num.gravity(q)
        shared = np.full(n, np.nan)
        k.forward_dynamics(q, dq, tau, k.p, shared, w, True)
        np.testing.assert_allclose(shared, expected, rtol=1e-10, atol=1e-10)
        assert np.all(np.isnan(w[n * n + n:]))  # nothing beyond M, S q̇ + g is touched


def test_kernel_key_names_the_structure_not_the_values(models):
    num = models["3r"]
    k, heavier = num.kernel(), num.with_parameters(m2=2.5).kernel()
    assert k.key == heavier.key and k.forward_dynamics is heavier.forward_dynamics
    assert not np.array_equal(k.p, heavier.p)
    assert k.key != models["ur5"].kernel().key
    # it names the generated text and the translator that compiles it
    assert source_hash(num.module) in k.key and _translator(num.module) in k.key
    assert _translator(num.module).startswith("llvm@")
    plain, p = num.compiled_kernels()
    assert np.array_equal(p, k.p)


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction"])
def test_compiled_kernels_equal_the_generated_python_to_rounding(models, name):
    """The kernels are translated from the text of the generated functions (through LLVM,
    no reassociation): the same operations in the same order, a product and the sum it
    feeds fused into one multiply–add (one rounding instead of two)."""
    num = models[name]
    k, (plain, p) = num.kernel(), num.compiled_kernels()
    n, m, r = num.n, num.task_dim, num.parameters.size
    shapes = {"inertia": (n, n), "coriolis_matrix": (n, n), "gravity": (n,), "friction": (n,),
              "regressor": (n, r), "forward_kinematics": (m,), "jacobian": (m, n),
              "jacobian_dot": (m, n)}
    args = {"inertia": "q", "coriolis_matrix": "q dq", "gravity": "q", "friction": "dq",
            "regressor": "q dq dqr ddqr", "forward_kinematics": "q", "jacobian": "q",
            "jacobian_dot": "q dq"}
    for seed in range(4):
        state = dict(zip(("q", "dq", "dqr", "ddqr"), _state(n, 20 + seed)))
        state["q"] = state["q"] * 3.0  # beyond one turn's half too
        for what, shape in shapes.items():
            xs = [state[a] for a in args[what].split()]
            fast, slow = np.full(shape, np.nan), np.full(shape, np.nan)
            getattr(k, what)(*xs, k.p, fast)
            plain[what](*xs, p, slow)
            scale = max(1.0, float(np.abs(slow).max()))
            np.testing.assert_allclose(fast, slow, rtol=1e-13, atol=1e-13 * scale,
                                       err_msg=what)
            assert not np.isnan(fast).any(), what


def test_kernel_text_is_straight_line_arithmetic(models):
    """The compiled kernels use only what the translator reads: assignments, + - *,
    math.sin/cos, float constants (no division, no powers)."""
    source = Path(models["ur5"].module.__file__).read_text(encoding="utf-8")
    functions = {f.name: f for f in ast.parse(source).body if isinstance(f, ast.FunctionDef)}
    for name in _KERNEL_NAMES:
        for node in ast.walk(functions["k_" + name]):
            if isinstance(node, ast.BinOp):
                assert isinstance(node.op, (ast.Add, ast.Sub, ast.Mult)), (name, ast.dump(node))
            if isinstance(node, ast.Call):
                assert ast.unparse(node.func) in ("math.sin", "math.cos"), (name, ast.dump(node))
    # the numpy functions keep their powers (the printer of the kernels differs)
    assert any(isinstance(node, ast.Pow) for node in ast.walk(functions["v_inertia"]))


def _calls_and_reads(fn: ast.FunctionDef):
    """The sine/cosine calls of a generated function and the items of ``p`` it reads."""
    calls = [ast.unparse(n) for n in ast.walk(fn) if isinstance(n, ast.Call)]
    reads = [n.slice.value for n in ast.walk(fn) if isinstance(n, ast.Subscript)
             and isinstance(n.value, ast.Name) and n.value.id == "p"]
    return calls, reads


def test_kernels_read_the_coefficients_and_share_sines_and_cosines(models):
    """Each kernel reads the coefficients a_k (and the Newton–Euler terms' parameter-only
    quantities) from p (no parameter-only arithmetic at a call), and the plant's one
    kernel k_dynamics evaluates each distinct sine and cosine of the joint angles once
    where k_inertia, k_coriolis_matrix and k_gravity call them apart (the UR5: 28 calls,
    10 distinct)."""
    num = models["ur5"]
    source = Path(num.module.__file__).read_text(encoding="utf-8")
    functions = {f.name: f for f in ast.parse(source).body if isinstance(f, ast.FunctionDef)}
    P = len(num.p)
    for name in ("inertia", "coriolis_matrix", "gravity", "dynamics"):
        fn = functions["k_" + name]
        for stmt in fn.body:  # a coefficient is loaded, never computed
            target = stmt.targets[0] if isinstance(stmt, ast.Assign) else None
            if isinstance(target, ast.Name) and target.id.startswith("a_"):
                assert isinstance(stmt.value, ast.Subscript), ast.unparse(stmt)
        assert all(j >= P for j in _calls_and_reads(fn)[1]), name
    apart = [c for nm in ("inertia", "coriolis_matrix", "gravity")
             for c in _calls_and_reads(functions["k_" + nm])[0]]
    fused = _calls_and_reads(functions["k_dynamics"])[0]
    assert (len(apart), len(set(apart))) == (28, 10)
    # once each, joint 1's too (Newton–Euler rotates through it; the closed form's terms
    # do not depend on it)
    assert len(fused) == len(set(fused)) <= 12 and set(apart) <= set(fused)
    # M eliminated with SymPy's subtraction pass, h = S q̇ + g by Newton–Euler: k_dynamics
    # prints 664 products and 453 sums (M and the sum S q̇ + g of the Christoffel terms:
    # 828 and 705; their plain elimination: 1213 and 734)
    ops = lambda fn, *kinds: sum(isinstance(x, ast.BinOp) and isinstance(x.op, kinds)
                                 for x in ast.walk(fn))
    assert ops(functions["k_dynamics"], ast.Mult) <= 700
    assert ops(functions["k_dynamics"], ast.Add, ast.Sub) <= 480
    # k_coefficients computes what the kernels read: the model's coefficients
    kernels, p = num.compiled_kernels()
    a = np.empty(len(p) - P)
    kernels["coefficients"](p, a)
    np.testing.assert_array_equal(a, p[P:])


def test_compiled_sines_and_cosines_agree_with_the_numpy_methods_at_any_angle(models, rng):
    """The compiled kernels take sine and cosine from the polynomial form (libm beyond 1e5
    rad): M(q) against the numpy method (np.sin, np.cos) at large, dense and special
    angles."""
    num = models["3r"]
    k = num.kernel()
    for q in (np.array([2.0e5, -3.0e5, 1.5e5]), np.array([9.0e4, -9.9e4, 4.0e4]),
              rng.uniform(-50, 50, 3), np.array([np.pi / 2, -np.pi, 3 * np.pi / 4])):
        out = np.full((3, 3), np.nan)
        k.inertia(q, k.p, out)
        np.testing.assert_allclose(out, num.inertia(q), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction", "rprp"])
def test_dynamics_kernel_equals_the_numpy_methods(models, name):
    """k_dynamics (the plant's terms in one kernel: M in closed form, h by Newton–Euler)
    against the numpy M(q) and S(q, dq) dq + g(q) of the Christoffel symbols, interpreted
    and compiled."""
    num = models[name]
    n = num.n
    plain, p = num.compiled_kernels()
    for seed in range(3):
        q, dq, *_ = _state(n, 40 + seed)
        Q, DQ = q[None], dq[None]
        expected = np.concatenate([num.inertia(Q)[0].ravel(),
                                   num.coriolis_matrix(Q, DQ)[0] @ dq + num.gravity(Q)[0]])
        out = np.full(n * n + n, np.nan)
        plain["dynamics"](q, dq, p, out)
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
        k = num.kernel()
        compiled = np.full(n * n + n, np.nan)
        k.dynamics(q, dq, k.p, compiled)
        np.testing.assert_allclose(compiled, expected, rtol=1e-12, atol=1e-12)


def test_kernel_printer_folds_constants_and_expands_powers():
    x, y = sp.symbols("x y")
    assert _code(x**3 * y, "kernel") == "y*(x*x*x)" and _code(-x**2, "kernel") == "-(x*x)"
    assert _code((x + y)**2, "kernel") == "((x + y)*(x + y))"
    rng = np.random.default_rng(4)
    for p, q in rng.integers(1, 10**6, (200, 2)):
        text = _code(sp.Rational(int(p), int(q)) * x, "kernel")
        value = float(text.split("*")[0].strip("()"))
        assert value == int(p) / int(q), text  # what Python folds the literal (p/q) to
    assert _code(-sp.Rational(17, 40) * x, "kernel") == "-0.425*x"
    assert _code(sp.Rational(17, 40) * x) == "((17/40))*x"  # numpy text unchanged
    with pytest.raises(ValueError, match="positive integer power"):
        _code(x**-1, "kernel")
    with pytest.raises(ValueError, match="positive integer power"):
        _code(sp.sqrt(x), "kernel")


@pytest.mark.slow  # two fresh processes
def test_a_second_process_loads_the_kernels_without_translating(tmp_path):
    """The kernel key is the same in every process, and the compiled kernels are cached
    on disk under it: a second process neither parses nor translates the text."""
    code = ("import json, numpy as np\n"
            "from roboctrl.models import _straightline\n"
            "from roboctrl.models.symbolic import planar\n"
            "m = planar(2).numeric(l1=1.0, l2=0.7, m1=2.0, m2=1.0, dc1=0.5, dc2=0.3, "
            "I1=0.1, I2=0.05, g0=9.81)\n"
            "k = m.kernel(); M = np.empty((2, 2)); q = np.array([0.3, -1.1])\n"
            "k.inertia(q, k.p, M)\n"
            "print(json.dumps([k.key, M.tolist(), m.inertia(q).tolist(),\n"
            "                  _straightline._functions.cache_info().misses]))")
    env = {**os.environ, "ROBOCTRL_CACHE": str(tmp_path / "rc"),
           "NUMBA_CACHE_DIR": str(tmp_path / "nb")}
    run = lambda: json.loads(subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True,
        check=True).stdout.strip().splitlines()[-1])
    first, second = run(), run()
    assert first[0] == second[0] and first[3] == 1 and second[3] == 0
    assert first[1] == second[1]
    np.testing.assert_allclose(first[1], first[2], rtol=1e-14)
    assert list((tmp_path / "nb").glob("rc-*/roboctrl_sym_*.k_inertia-*.nbi"))


def test_a_model_kept_in_memory_is_jitted_by_numba(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("")
    monkeypatch.setenv("ROBOCTRL_CACHE", str(blocker / "cache"))
    with pytest.warns(CacheWarning):  # (a structure no other test derives)
        num = planar(1, friction=True).numeric(l1=1.0, m1=2.0, dc1=0.5, I1=0.1, g0=9.81,
                                               fv1=0.2)
    assert num.module.__file__ == ""
    k = num.kernel()
    assert _translator(num.module) == "numba" and k.key.endswith(",'numba')")
    M, g, f, q = np.empty((1, 1)), np.empty(1), np.empty(1), np.array([0.3])
    k.inertia(q, k.p, M)
    k.gravity(q, k.p, g)
    k.friction(np.array([1.5]), k.p, f)
    # one link: M = I1 + m1 dc1², g = g0 m1 dc1 cos q1, F_v q̇ = fv1 q̇
    np.testing.assert_allclose(M, [[0.1 + 2.0 * 0.25]], rtol=1e-15)
    np.testing.assert_allclose(g, [9.81 * 2.0 * 0.5 * np.cos(0.3)], rtol=1e-15)
    np.testing.assert_allclose(f, [0.2 * 1.5], rtol=1e-15)


def test_importing_and_using_a_model_does_not_import_numba(tmp_path):
    code = ("import sys, numpy as np\n"
            "from roboctrl.models.symbolic import derive_robot\n"
            "m = derive_robot('3r').numeric()\n"
            "m.inertia(np.zeros(3)); m.forward_dynamics(np.zeros(3), np.zeros(3), np.ones(3))\n"
            "print('numba' in sys.modules)")
    env = {**os.environ, "ROBOCTRL_CACHE": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"


def test_pickled_model_keeps_its_kernel(models):
    num = models["ur5"]
    back = pickle.loads(pickle.dumps(num))
    assert back == num and back.module is num.module
    assert back.kernel().key == num.kernel().key


@pytest.mark.parametrize("law", ["pd", "pd+g"])
def test_pd_laws_on_a_generated_3r_run_compiled(models, law):
    robot = models["3r"]
    q_d = [0.4, -0.3, 0.2]
    if law == "pd":
        ctrl = PD(Kp=60.0, Kd=12.0, q_d=q_d)
    else:  # with a wrong nominal model: the kernel reads its own parameter vector
        ctrl = PDGravityCancellation(robot.with_parameters(m2=1.2 * robot.physical_parameters["m2"]),
                                     Kp=60.0, Kd=12.0, q_d=q_d)
    q0, dq0 = [0.0, 0.2, -0.1], [0.1, 0.0, -0.2]
    fast = roboctrl.simulate(robot, ctrl, 0.5, q0, dq0, dt=1e-3, backend="compiled")
    ref = roboctrl.simulate(robot, ctrl, 0.5, q0, dq0, dt=1e-3, backend="numpy")
    assert fast.backend == "compiled" and ref.backend == "numpy"
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.dq, ref.dq, rtol=0, atol=1e-10)
    np.testing.assert_allclose(fast.tau, ref.tau, rtol=0, atol=1e-10)
    assert np.abs(fast.q[-1] - fast.q[0]).max() > 0.05  # it moved


def test_a_module_file_replaced_since_its_import_is_not_translated(tmp_path, monkeypatch):
    """The kernels are compiled from the text the module was imported from: when its file
    changed since (damaged, or rewritten), numba jits the imported functions instead."""
    monkeypatch.setenv("ROBOCTRL_CACHE", str(tmp_path))
    num = planar(2, gravity=False).numeric(l1=1.0, l2=0.7, m1=2.0, m2=1.0, dc1=0.5, dc2=0.3,
                                           I1=0.1, I2=0.05)  # (a structure of this test only)
    path = Path(num.module.__file__)
    text = path.read_text(encoding="utf-8")
    path.write_text(text.replace("out[0, 0] = ", "out[0, 0] = 1.0 + "), encoding="utf-8")
    k = num.kernel()
    q = np.array([0.3, -1.1])
    M = np.empty((2, 2))
    k.inertia(q, k.p, M)
    np.testing.assert_array_equal(M, num.inertia(q))
    assert k.inertia.py_func.__code__ is num.module.k_inertia.__code__  # numba's route


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction", "rprp"])
def test_inverse_dynamics_kernel_is_m_a_plus_the_christoffel_terms(models, name):
    """k_inverse_dynamics (one Newton–Euler pass) against M(q) a + S(q, dq) dq + g(q) of the
    numpy methods, interpreted and compiled (no friction: the laws add it)."""
    num = models[name]
    n = num.n
    plain, p = num.compiled_kernels()
    k = num.kernel()
    assert k.inverse_dynamics is not None
    for seed in range(3):
        q, dq, a, *_ = _state(n, 60 + seed)
        expected = num.inertia(q) @ a + num.coriolis_matrix(q, dq) @ dq + num.gravity(q)
        out = np.full(n, np.nan)
        num.module.k_inverse_dynamics(q, dq, a, p, out)
        np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)
        compiled = np.full(n, np.nan)
        k.inverse_dynamics(q, dq, a, k.p, compiled)
        np.testing.assert_allclose(compiled, expected, rtol=1e-12, atol=1e-12)


def test_feedback_linearisation_without_reuse_runs_its_inverse_dynamics_form(models,
                                                                            monkeypatch):
    """A run whose plant does not reuse the law's terms (reuse off, or a wrong nominal model)
    takes the law's one-pass form (LawKernel.alone): the numbers of the numpy path and of the
    shared run."""
    from roboctrl.control import FeedbackLinearization
    from roboctrl.trajectory import Sinusoid

    num = models["ur5"]
    q0 = np.array([0.1, -1.2, 1.2, -1.5, -1.5, 0.1])
    law = FeedbackLinearization(num, 100.0, 20.0, Sinusoid(q0, 0.5, 1.0))
    alone = law.kernel(6).alone
    assert alone is not None and alone.key != law.kernel(6).key
    from roboctrl.simulation import loop

    ran = []
    real = loop.run
    monkeypatch.setattr(loop, "run", lambda mk, lk, share, *a, **k: (
        ran.append((lk.key, share)), real(mk, lk, share, *a, **k))[1])
    off = roboctrl.simulate(num, law, 0.5, q0, reuse_dynamics=False)
    shared = roboctrl.simulate(num, law, 0.5, q0)
    assert ran == [(alone.key, False), (law.kernel(6).key, True)]
    ref = roboctrl.simulate(num, law, 0.5, q0, backend="numpy")
    np.testing.assert_allclose(off.q, ref.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(off.tau, ref.tau, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(off.q, shared.q, rtol=0, atol=1e-12)
    wrong = num.with_parameters(m3=1.3 * num.physical_parameters["m3"])
    law2 = FeedbackLinearization(wrong, 100.0, 20.0, Sinusoid(q0, 0.5, 1.0))
    a = roboctrl.simulate(num, law2, 0.5, q0)
    b = roboctrl.simulate(num, law2, 0.5, q0, backend="numpy")
    np.testing.assert_allclose(a.q, b.q, rtol=0, atol=1e-10)
    assert a.backend == "compiled" and ran[-1] == (law2.kernel(6).alone.key, False)
    from roboctrl.models import Planar2R

    assert FeedbackLinearization(Planar2R(), 10.0, 5.0, [0.0, 0.0]).kernel(2).alone is None


def test_a_sampled_law_runs_its_inverse_dynamics_form(models, monkeypatch):
    """With hardware parts the plant never reuses the law's terms: a sampled feedback
    linearisation (and one under joint stops) takes the one-pass form, with the numbers of
    the numpy path."""
    from roboctrl.control import FeedbackLinearization
    from roboctrl.simulation import loop
    from roboctrl.trajectory import Sinusoid

    num = models["ur5"]
    q0 = np.array([0.1, -1.2, 1.2, -1.5, -1.5, 0.1])
    law = FeedbackLinearization(num, 100.0, 20.0, Sinusoid(q0, 0.5, 1.0))
    alone = law.kernel(6).alone
    ran = []
    sampled, member = loop.run_sampled, loop.run
    monkeypatch.setattr(loop, "run_sampled", lambda mk, lk, *a, **k: (
        ran.append(lk.key), sampled(mk, lk, *a, **k))[1])
    monkeypatch.setattr(loop, "run", lambda mk, lk, *a, **k: (
        ran.append(lk.key), member(mk, lk, *a, **k))[1])
    a = roboctrl.simulate(num, law, 0.3, q0, control_period=2e-3)
    from roboctrl.simulation import JointLimits

    stops = dict(joint_limits=JointLimits(lower=-10.0, upper=10.0))
    b = roboctrl.simulate(num, law, 0.3, q0, **stops)
    assert ran == [alone.key, alone.key] and a.backend == b.backend == "compiled"
    ref_a = roboctrl.simulate(num, law, 0.3, q0, control_period=2e-3, backend="numpy")
    ref_b = roboctrl.simulate(num, law, 0.3, q0, backend="numpy", **stops)
    np.testing.assert_allclose(a.q, ref_a.q, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.q, ref_b.q, rtol=0, atol=1e-10)
