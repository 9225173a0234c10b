"""The closed loops of the benchmark cases (a)–(e) of ``benchmarks/README.md``.

One definition per workload, shared by ``bench_closed_loop.py``, ``bench_ur5.py``,
``bench_scaling.py`` and ``bench_ab.py`` (which runs them on two versions of roboctrl).
Only public API is used (``roboctrl.simulate``, ``roboctrl.models``, ``roboctrl.control``,
``roboctrl.trajectory``), so the same code measures any version that has it; roboctrl is
imported inside the functions, so importing this module does not import it.
"""

from __future__ import annotations

import numpy as np
from _common import B_W3, KD, KP, Q0_2R, Q0_UR5, sinusoid_reference


def _computed_torque(robot, q0, Kp=KP):
    """W2's law on ``robot``: feedback linearisation with its exact model, q_d = q0 + 0.5 sin t."""
    from roboctrl.control import FeedbackLinearization

    return FeedbackLinearization(robot, Kp=Kp, Kd=KD, reference=sinusoid_reference(q0))


def w2_2r():
    """(a) ``(robot, law, q0)``: the closed-form planar 2R under W2."""
    from roboctrl.models import Planar2R

    robot = Planar2R()
    return robot, _computed_torque(robot, Q0_2R), Q0_2R


def w3_2r(B=B_W3):
    """(b) ``(robot, law, q0)``: W3, ``B`` members with Kp = linspace(50, 200, B) (batched law)."""
    from roboctrl.models import Planar2R

    robot = Planar2R()
    Kp = np.linspace(50.0, 200.0, B)[:, None, None] * np.eye(2)
    return robot, _computed_torque(robot, Q0_2R, Kp), Q0_2R


def w2_ur5():
    """(c) ``(robot, law, q0)``: the UR5's generated symbolic model under W2."""
    from roboctrl.models import derive_robot

    robot = derive_robot("ur5").numeric()
    return robot, _computed_torque(robot, Q0_UR5), Q0_UR5


def planar_arm(n, total=2.0, mass=1.0):
    """(e) The planar nR arm of uniform thin rods (total length ``total``), as a DH table."""
    from roboctrl.models.robots import DHRow, Link, RobotData

    l = total / n
    rod = mass * l**2 / 12.0  # transverse inertia of a thin rod about its centre
    inertia = ((0.0, 0.0, 0.0), (0.0, rod, 0.0), (0.0, 0.0, rod))
    dh = tuple(DHRow("R", l, 0.0, 0.0) for _ in range(n))
    links = tuple(Link(mass, (-l / 2, 0.0, 0.0), inertia) for _ in range(n))
    return RobotData(f"planar_{n}r_uniform", dh, links, (0.0, -9.81, 0.0))


def scaling_2r():
    """(e) ``(robot, law, q0)`` of the n = 2 baseline: the closed-form Planar2R of the rods."""
    from roboctrl.models import Planar2R

    robot = Planar2R(l=(1.0, 1.0), m=(1.0, 1.0), dc=(0.5, 0.5), I=(1 / 12, 1 / 12))
    return scaling_loop(robot, 2)


def scaling_loop(robot, n):
    """(e) ``(robot, law, q0)``: W2's law on an n-joint arm from q0 = linspace(0.3, -0.3, n)."""
    q0 = np.linspace(0.3, -0.3, n)
    return robot, _computed_torque(robot, q0), q0


def scaling_generated(n):
    """(e) ``(robot, law, q0)``: the generated symbolic model of :func:`planar_arm`."""
    from roboctrl.models import derive

    return scaling_loop(derive(planar_arm(n)).numeric(), n)


#: (d) the first calls of a fresh process: import, one 2R run, a batch of the same loop, a
#: second law (its own loop); prints one JSON line of seconds (wall; CPU of the single run)
#: and where roboctrl came from
PROBE = r"""
import time, json
t0 = time.perf_counter()
import roboctrl
from roboctrl.control import FeedbackLinearization
from roboctrl.models import Planar2R
from roboctrl.trajectory import Sinusoid
import numpy as np
t1, c1 = time.perf_counter(), time.process_time()
robot = Planar2R()
law = FeedbackLinearization(robot, 100.0, 20.0, Sinusoid([0.3, 0.6], 0.5, 1.0))
roboctrl.simulate(robot, law, 0.01, [0.3, 0.6], backend="compiled")
t2, c2 = time.perf_counter(), time.process_time()
law = FeedbackLinearization(robot, np.linspace(50, 200, 8)[:, None, None] * np.eye(2), 20.0,
                            Sinusoid([0.3, 0.6], 0.5, 1.0))
roboctrl.simulate(robot, law, 0.01, [0.3, 0.6], backend="compiled")
t3 = time.perf_counter()
# another closed loop (its own specialisation; the shared leaf kernels are compiled)
from roboctrl.control import PDGravityCompensation
roboctrl.simulate(robot, PDGravityCompensation(robot, 50.0, 10.0, [0.5, 0.5]), 0.01,
                  [0.3, 0.6], backend="compiled")
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_single_s": t2 - t1, "first_batch_s": t3 - t2,
                  "first_other_law_s": t4 - t3, "first_single_cpu_s": c2 - c1,
                  "roboctrl_file": roboctrl.__file__}))
"""


def run_probe(env, python):
    """Run :data:`PROBE` in a fresh process with ``env``: ``(its dict, process seconds)``."""
    import json
    import subprocess
    import time

    c0 = time.perf_counter()
    out = subprocess.run([python, "-c", PROBE], env=env, capture_output=True, text=True,
                         check=True).stdout
    return json.loads(out.strip().splitlines()[-1]), time.perf_counter() - c0
