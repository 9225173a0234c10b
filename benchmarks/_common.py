"""Shared helpers of the benchmark scripts: timing, peer detection, the W2/W3 workloads.

Not a test: the scripts print figures. Timings are the minimum over repeats of the wall
time (the machine is shared; the minimum is the least disturbed run) and the process CPU
time of that run.
"""

from __future__ import annotations

import importlib
import json
import math
import time

import numpy as np

KP, KD, DT, T_W2, T_W3, B_W3 = 100.0, 20.0, 1e-3, 10.0, 2.0, 1000
Q0_2R = np.array([0.3, 0.6])
Q0_UR5 = np.array([0.0, -1.2, 1.2, -1.5, -1.5, 0.0])


def emit(**kw):
    print(json.dumps(kw), flush=True)


def best_of(fn, repeats=5):
    """``(min wall, cpu of that run, last return value)`` of ``fn()`` over ``repeats`` calls."""
    best, cpu, out = math.inf, math.nan, None
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        t1, c1 = time.perf_counter(), time.process_time()
        if t1 - t0 < best:
            best, cpu = t1 - t0, c1 - c0
    return best, cpu, out


def peer(name):
    """The module ``name`` when it is importable in this interpreter, else ``None``."""
    try:
        return importlib.import_module(name)
    except ImportError:
        return None


def not_installed(tool, workload):
    emit(workload=workload, tool=tool, status="not installed in this interpreter "
         "(`make bench-peers` runs the scripts in an environment that has it)")


def sinusoid_reference(q0):
    from roboctrl.trajectory import Sinusoid

    return Sinusoid(q0, 0.5, 1.0)


# -------------------------------------------------------------------- Pinocchio peer --
def pin_model_from_data(pin, data):
    """A Pinocchio model of a roboctrl :class:`~roboctrl.models.robots.RobotData` (DH arm).

    Joint i turns about the z axis of DH frame i-1; link i is rigid with frame i, which
    sits at Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i) after the joint.
    """
    model = pin.Model()
    model.gravity.linear = np.array(data.gravity, float)
    parent, placement = 0, pin.SE3.Identity()
    for i, (row, link) in enumerate(zip(data.dh, data.links)):
        jm = pin.JointModelRZ() if row.joint_type == "R" else pin.JointModelPZ()
        jid = model.addJoint(parent, jm, placement, f"j{i + 1}")
        ct, st, ca, sa = math.cos(row.theta), math.sin(row.theta), math.cos(row.alpha), \
            math.sin(row.alpha)
        R = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
        p = np.array([row.a * ct, row.a * st, row.d])
        dh = pin.SE3(R, p)
        inertia = pin.Inertia(link.mass, np.array(link.com, float), np.array(link.inertia, float))
        model.appendBodyToJoint(jid, dh.act(inertia), pin.SE3.Identity())
        parent, placement = jid, dh
    return model


def rk4_python(acc, q0, T, dt=DT):
    """Fixed-step RK4 written in Python of q̈ = acc(t, q, v) from rest at q0; the final q."""
    q = np.array(q0, float)
    v = np.zeros_like(q)
    h2, h6 = 0.5 * dt, dt / 6.0
    for k in range(int(round(T / dt))):
        t = k * dt
        a1 = acc(t, q, v)
        q2, v2 = q + h2 * v, v + h2 * a1
        a2 = acc(t + h2, q2, v2)
        q3, v3 = q + h2 * v2, v + h2 * a2
        a3 = acc(t + h2, q3, v3)
        q4, v4 = q + dt * v3, v + dt * a3
        a4 = acc(t + dt, q4, v4)
        q = q + h6 * (v + 2.0 * (v2 + v3) + v4)
        v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return q


def pin_w2(pin, model, q0, T=T_W2, dt=DT, kp=KP, kd=KD):
    """W2 through Pinocchio: Python RK4, computed torque by rnea, plant by aba."""
    dc, dp = model.createData(), model.createData()
    rnea, aba, sin, cos = pin.rnea, pin.aba, math.sin, math.cos
    ones = np.ones(model.nv)

    def acc(t, q, v):
        s, c = sin(t), cos(t)
        a = (-0.5 * s) * ones + kp * (q0 + 0.5 * s - q) + kd * (0.5 * c - v)
        return aba(model, dp, q, v, rnea(model, dc, q, v, a))

    return rk4_python(acc, q0, T, dt)


def track_error(q, q0, T):
    return float(np.max(np.linalg.norm(np.asarray(q) - (np.asarray(q0) + 0.5 * math.sin(T)),
                                       axis=-1)))
