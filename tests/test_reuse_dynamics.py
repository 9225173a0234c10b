"""simulate(reuse_dynamics=False): the compiled member loop evaluates the plant's terms
itself instead of reusing the law's (what a simulator without the shortcut does); the
trajectory is the same to rounding, and the switch reaches the loop."""

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import FeedbackLinearization
from roboctrl.errors import ParameterError
from roboctrl.models import PlanarArm
from roboctrl.simulation import loop
from roboctrl.trajectory import Sinusoid


def _setup():
    robot = PlanarArm(l=[1.0, 0.8, 0.5])  # not the 2R: the member loop, where the reuse lives
    law = FeedbackLinearization(robot, Kp=100.0, Kd=20.0,
                                reference=Sinusoid(offset=np.zeros(3), amplitude=0.5, omega=1.0))
    return robot, law


def test_reuse_off_reaches_the_loop_and_changes_nothing_but_rounding(monkeypatch):
    robot, law = _setup()
    seen = []
    run = loop.run

    def spy(mk, lk, share, *args, **kw):
        seen.append(share)
        return run(mk, lk, share, *args, **kw)

    monkeypatch.setattr(loop, "run", spy)
    on = simulate(robot, law, 0.5, np.full(3, 0.1), backend="compiled")
    off = simulate(robot, law, 0.5, np.full(3, 0.1), backend="compiled", reuse_dynamics=False)
    assert seen == [True, False]
    assert np.max(np.abs(on.q - off.q)) < 1e-12
    assert on.backend == off.backend == "compiled"


def test_reuse_dynamics_must_be_a_bool():
    robot, law = _setup()
    with pytest.raises(ParameterError, match="reuse_dynamics"):
        simulate(robot, law, 0.1, np.zeros(3), reuse_dynamics="no")
