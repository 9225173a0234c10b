"""docs/extending.md: a law that is not built in runs on both paths, and the page shows
the code that runs (its example block is examples/custom_law.py, its other blocks run)."""

import importlib.util
import pathlib
import re
import sys

import numpy as np
import pytest

import roboctrl
from roboctrl.models import Planar2R
from roboctrl.simulation import compiled

ROOT = pathlib.Path(__file__).parent.parent
DOC = ROOT / "docs" / "extending.md"
EXAMPLE = ROOT / "examples" / "custom_law.py"


def _import_example():
    """``import custom_law`` from examples/ (a module imported by name, as a user's is)."""
    if "custom_law" not in sys.modules:
        spec = importlib.util.spec_from_file_location("custom_law", EXAMPLE)
        module = importlib.util.module_from_spec(spec)
        sys.modules["custom_law"] = module
        spec.loader.exec_module(module)
    return sys.modules["custom_law"]


SaturatedPD = _import_example().SaturatedPD
ROBOT = Planar2R(fv=(0.3, 0.2))
BLOCKS = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)


def test_the_page_shows_the_example_file_verbatim():
    assert BLOCKS[0] == EXAMPLE.read_text()


def test_the_page_shows_the_entry_of_the_test_list():
    # (an indented block of the page: its lines as they stand in the list of the file)
    entry = re.search(r"\n\n(    Case\(.*?)\n\n", DOC.read_text(), flags=re.S).group(1)
    assert entry.count("\n") == 1 and entry in (ROOT / "tests" / "test_compiled.py").read_text()


def test_the_other_blocks_of_the_page_run(capsys):
    namespace = {"__name__": "extending_md"}
    for i, code in enumerate(BLOCKS[1:], 1):
        exec(compile(code, f"{DOC.name}[block {i}]", "exec"), namespace)  # noqa: S102 - our own doc
    assert "Spring has no compiled kernel" in capsys.readouterr().out


def _both(law, q0, t_final=0.4, **kw):
    a = roboctrl.simulate(ROBOT, law, t_final, q0, backend="compiled", **kw)
    b = roboctrl.simulate(ROBOT, law, t_final, q0, backend="numpy", **kw)
    assert a.backend == "compiled" and a.backend_reason == ""
    for name in ("q", "dq", "tau"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-10,
                                   err_msg=name)
    return a, b


def test_the_example_law_runs_compiled_and_agrees_with_numpy():
    nominal = ROBOT.with_parameters(m=(1.3, 0.8))
    law = SaturatedPD(nominal, Kp=[200.0, 100.0], Kd=[30.0, 15.0], eps=0.25, q_d=[0.8, -0.4])
    a, _ = _both(law, [0.0, 0.0], disturbance=[0.5, -0.3])
    assert compiled.plan(ROBOT, law).ok
    # far from the set-point the proportional torque saturates at k_P ε (the rest is
    # damping and gravity): the law's point
    g = nominal.gravity(a.q)
    assert np.all(np.abs(a.tau - g + law.Kd * a.dq) <= law.Kp * law.eps + 1e-12)


def test_a_batch_of_gains_and_states_agrees_and_matches_single_runs():
    s = np.linspace(0.0, 1.0, 6)
    Kp = (100.0 + 200.0 * s)[:, None] * [1.0, 0.5]
    law = SaturatedPD(ROBOT, Kp=Kp, Kd=[30.0, 15.0], eps=[0.25, 0.4], q_d=[0.8, -0.4])
    q0 = s[:, None] * [0.2, -0.1]
    a, _ = _both(law, q0)
    assert a.q.shape == (401, 6, 2)
    one = SaturatedPD(ROBOT, Kp=Kp[4], Kd=[30.0, 15.0], eps=[0.25, 0.4], q_d=[0.8, -0.4])
    c = roboctrl.simulate(ROBOT, one, 0.4, q0[4], backend="compiled")
    np.testing.assert_array_equal(a.q[:, 4], c.q)


def test_the_kernel_computes_the_numpy_torque(rng):
    law = SaturatedPD(ROBOT, Kp=[200.0, 100.0], Kd=[30.0, 15.0], eps=0.25, q_d=[0.8, -0.4])
    lk = law.kernel(2)
    P = lk.params.rows(())[0]
    assert lk.params.offset("q_d") == 6 and P.shape == (8 + ROBOT.kernel().p.size,)
    u, dz, w = np.empty(2), np.empty(0), np.full(lk.work, np.nan)
    for q, dq in rng.uniform(-2.0, 2.0, (5, 2, 2)):
        lk.fn(0.0, q, dq, np.empty(0), P, u, dz, w)
        np.testing.assert_allclose(u, law.torque(0.0, q, dq, None), rtol=1e-14, atol=1e-13)


def test_the_lyapunov_function_does_not_increase():
    # independent route (the module notes): with ĝ = g, V = ½q̇ᵀMq̇ + Σ k_P ε² ln cosh(e/ε)
    # has V̇ = −q̇ᵀ(K_D + F_v)q̇ ≤ 0 along the closed loop
    law = SaturatedPD(ROBOT, Kp=[200.0, 100.0], Kd=[30.0, 15.0], eps=0.25, q_d=[0.8, -0.4])
    res = roboctrl.simulate(ROBOT, law, 2.0, [-0.5, 0.6], dt=2e-3)
    M = ROBOT.inertia(res.q)
    e = law.q_d - res.q
    V = 0.5 * np.einsum("ti,tij,tj->t", res.dq, M, res.dq) + np.sum(
        law.Kp * law.eps**2 * np.log(np.cosh(e / law.eps)), axis=-1)
    assert np.all(np.diff(V) <= 1e-9 * V[0]) and V[-1] < 1e-3 * V[0]


def test_without_a_nominal_kernel_the_law_runs_on_numpy_and_says_why():
    class Model(Planar2R):
        kernel = None  # a model of the user's without a compiled form

    law = SaturatedPD(Model(), Kp=200.0, Kd=30.0, eps=0.25, q_d=[0.8, -0.4])
    why = "the nominal model Model of SaturatedPD has no compiled kernel"
    assert compiled.plan(ROBOT, law).reason == why
    assert roboctrl.simulate(ROBOT, law, 0.01, [0.0, 0.0]).backend_reason == why
    with pytest.raises(roboctrl.errors.ModelError, match=why):
        roboctrl.simulate(ROBOT, law, 0.01, [0.0, 0.0], backend="compiled")
