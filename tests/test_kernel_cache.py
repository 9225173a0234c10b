"""The compiled loops' on-disk cache: loops of one factory built by different processes
load side by side into a third and each still runs its own kernels.

numba names a function's machine code by its qualified name and a per-process counter;
the kernels a cached loop calls are stored with it, so two loops cached by two processes
could carry different closures under one symbol name, and the second loaded would run the
first's code. Each closure's name is made unique (``roboctrl.kernel.jit``) and each loop's
name follows its key (``cached_jit``); this test fails if either is undone.
"""

import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np
    import roboctrl
    from roboctrl.control import CartesianFeedbackLinearization
    from roboctrl.control.cartesian import JointDamping
    from roboctrl.models import CartesianRobot, PlanarArm
    from roboctrl.trajectory import Circle

    CART = CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=1, fv=(0.5, 0.0, 0.2))
    ARM = PlanarArm(l=(1.0, 0.8, 0.6))
    CASES = {  # one law factory, two structures
        "cart3": (CART, CartesianFeedbackLinearization(
            CART.with_parameters(m=(2.3, 0.8, 0.6)), 100.0, 20.0, Circle([0.9, 0.5], 0.3, 2.0),
            null_space=JointDamping([3.0, 1.0, 2.0])), [0.9, 0.7, -0.1]),
        "arm3": (ARM, CartesianFeedbackLinearization(ARM, 25.0, 10.0,
                                                     Circle([1.2, 0.5], 0.4, omega=2.0)),
                 [0.3, 0.6, 0.8]),
    }
    for name in sys.argv[1:]:
        robot, law, q0 = CASES[name]
        a = roboctrl.simulate(robot, law, 0.3, q0, backend="compiled")
        b = roboctrl.simulate(robot, law, 0.3, q0, backend="numpy")
        print(name, float(np.abs(a.q - b.q).max()))
""")


@pytest.mark.slow
def test_loops_cached_by_different_processes_keep_their_own_kernels(tmp_path):
    env_cache = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"),
                 "ROBOCTRL_CACHE": str(tmp_path / "roboctrl")}
    import os

    env = {**os.environ, **env_cache}
    script = tmp_path / "run.py"
    script.write_text(SCRIPT)

    def run(*names):
        out = subprocess.run([sys.executable, str(script), *names], env=env, check=True,
                             capture_output=True, text=True).stdout.split()
        return dict(zip(out[::2], map(float, out[1::2])))

    # two processes each compile and cache one loop of the same factories
    run("cart3")
    run("arm3")
    # a third loads both from the cache, in both orders
    for order in (("cart3", "arm3"), ("arm3", "cart3")):
        errors = run(*order)
        assert max(errors.values()) < 1e-10, errors
