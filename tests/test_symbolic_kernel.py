"""The compiled form of the generated symbolic models (issue 18): ``GeneratedModel.kernel()``
agrees with the model's numpy methods, and closed loops on a generated arm run compiled in
agreement with the numpy path."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

import roboctrl
from roboctrl.control import PD, PDGravityCancellation
from roboctrl.models.symbolic import derive_robot, planar

pytest.importorskip("numba")
# the models come from the user's cache (as in test_compiled): their compiled kernels are
# then cached on disk beside them, and a second run does not compile the UR5 again


@pytest.fixture(scope="module")
def models():
    return {
        "3r": derive_robot("3r").numeric(),
        "ur5": derive_robot("ur5").numeric(),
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
    np.testing.assert_array_equal(k.p, num.p)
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


@pytest.mark.parametrize("name", ["3r", "ur5", "2r_friction"])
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
    # the compiled kernels wrap the plain functions of compiled_kernels()
    plain, p = num.compiled_kernels()
    assert k.inertia.py_func is plain["inertia"] and np.array_equal(p, k.p)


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
