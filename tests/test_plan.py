"""The compiled plan asks each part for its kernel, and says why when it cannot run one."""

import numpy as np

from roboctrl import simulate
from roboctrl.control import PD
from roboctrl.models import Planar2R
from roboctrl.simulation.compiled import plan


class DampedMorePD(PD):
    """A user's subclass that changes the torque but keeps PD's kernel."""

    def torque(self, t, q, dq, z):
        return super().torque(t, q, dq, z) - 3.0 * np.asarray(dq)


class HeavierArm(Planar2R):
    def gravity(self, q):
        return 2.0 * super().gravity(q)


def test_a_subclass_that_overrides_what_the_kernel_restates_runs_its_own_code():
    law = DampedMorePD(Kp=40.0, Kd=8.0, q_d=[0.3, 0.1])
    p = plan(Planar2R(), law)
    assert not p.ok
    assert "DampedMorePD overrides torque() of PD" in p.reason
    res = simulate(Planar2R(), law, 0.2, q0=[0.0, 0.0])
    assert res.backend == "numpy" and "overrides torque()" in res.backend_reason
    # the override is what ran: τ(0) = PD's torque at rest, and q̇ differs from plain PD's
    plain = simulate(Planar2R(), PD(Kp=40.0, Kd=8.0, q_d=[0.3, 0.1]), 0.2, q0=[0.0, 0.0])
    assert np.abs(res.dq[-1] - plain.dq[-1]).max() > 1e-3
    p = plan(HeavierArm(), PD(Kp=40.0, Kd=8.0, q_d=[0.3, 0.1]))
    assert not p.ok and "HeavierArm overrides gravity() of Planar2R" in p.reason


def test_the_compiled_path_has_no_reason_and_the_numpy_path_names_it():
    law = PD(Kp=40.0, Kd=8.0, q_d=[0.3, 0.1])
    assert simulate(Planar2R(), law, 0.05, q0=[0.0, 0.0]).backend_reason == ""
    res = simulate(Planar2R(), law, 0.05, q0=[0.0, 0.0], method="adaptive")
    assert res.backend == "numpy" and "method='adaptive'" in res.backend_reason
