"""Symbolic modelling (issue 6): DH table → M, S, g, regressor, LaTeX, generated code.

Every check goes through an independent route: the closed-form 2R typed from the
formulary, Pinocchio on the same robot data (built here from the DH transforms, not from
any URDF), finite differences (Ṁ, J, J̇, ∂U/∂q, ∂g/∂q) and structural identities.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import sympy as sp

from roboctrl.errors import ModelError, ParameterError
from roboctrl.models import Planar2R
from roboctrl.models.robots import DHRow, Link, RobotData, planar_2r, planar_3r, ur5
from roboctrl.models.symbolic import (
    DERIVATIONS,
    GeneratedModel,
    SymbolicModel,
    derive,
    derive_robot,
    planar,
)

pin = pytest.importorskip("pinocchio")


# ---------------------------------------------------------------------------------------
# fixtures
# ---------------------------------------------------------------------------------------
def _rpr_data() -> RobotData:
    """A general arm: a prismatic joint, DH offsets, odd twists, full inertias, oblique g."""
    rng = np.random.default_rng(7)

    def tensor():
        A = rng.normal(size=(3, 3))
        I = 0.02 * A @ A.T + 0.01 * np.eye(3)
        return tuple(tuple(float(x) for x in row) for row in I)

    dh = (
        DHRow("R", 0.1, 0.3, 0.2, 0.4),
        DHRow("P", 0.05, -np.pi / 2, 0.1, 0.2),
        DHRow("R", 0.3, np.pi / 2, 0.0, -0.1),
    )
    links = tuple(
        Link(float(m), tuple(float(x) for x in rng.normal(scale=0.1, size=3)), tensor())
        for m in (2.0, 1.5, 0.8)
    )
    return RobotData("rpr", dh, links, (0.5, -1.0, -9.6))


@pytest.fixture(scope="module")
def ur5_sym():
    return derive_robot("ur5")


@pytest.fixture(scope="module")
def models(ur5_sym):
    """Generated numeric models, by name, with their robot data (None for symbolic ones)."""
    out = {
        "2r": (planar(2).numeric(l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35, dc2=0.25,
                                 I1=0.07, I2=0.04, g0=9.81), None),
        "2r_friction": (planar(2, friction=True).numeric(
            l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35, dc2=0.25, I1=0.07, I2=0.04, g0=9.81,
            fv1=0.3, fv2=0.2), None),
        "3r": (derive_robot("3r").numeric(), planar_3r()),
        "rpr": (derive(_rpr_data()).numeric(), _rpr_data()),
        "ur5": (ur5_sym.numeric(), ur5()),
    }
    return out


def _states(rng, n, size=()):
    return tuple(rng.uniform(-2, 2, size=size + (n,)) for _ in range(4))


# ---------------------------------------------------------------------------------------
# the 2R against the closed form of the formulary
# ---------------------------------------------------------------------------------------
def test_2r_symbolic_equals_closed_form():
    model = planar(2)
    l1, m1, m2, dc1, dc2, I1, I2, g0 = sp.symbols("l1 m1 m2 dc1 dc2 I1 I2 g0")
    q1, q2 = model.q
    d1, d2 = model.dq
    # formulary "Robot 2R" (+ corrections): typed here, independently of the derivation
    a = [I1 + m1 * dc1**2 + I2 + m2 * dc2**2 + m2 * l1**2, m2 * l1 * dc2, I2 + m2 * dc2**2,
         g0 * (m1 * dc1 + m2 * l1), g0 * m2 * dc2]
    M = sp.Matrix([[a[0] + 2 * a[1] * sp.cos(q2), a[2] + a[1] * sp.cos(q2)],
                   [a[2] + a[1] * sp.cos(q2), a[2]]])
    S = a[1] * sp.sin(q2) * sp.Matrix([[-d2, -(d1 + d2)], [d1, 0]])
    g = sp.Matrix([a[3] * sp.cos(q1) + a[4] * sp.cos(q1 + q2), a[4] * sp.cos(q1 + q2)])
    for derived, closed in ((model.M, M), (model.S, S), (model.g, g)):
        diff = (model.in_parameters(derived) - closed).applyfunc(sp.simplify)
        assert diff == sp.zeros(*closed.shape)
    # exactly five coefficients, each one of a1…a5 (here even in the course's order)
    coefs = list(model.coefficients.values())
    assert len(coefs) == 5
    assert [sp.expand(c - ak) for c, ak in zip(coefs, a)] == [0] * 5
    # the Christoffel symbols of the formulary: c_112 = c_121 = c_122 = -a2 s2, c_211 = a2 s2
    a2 = sp.Symbol("a_2")
    C = model.christoffel
    assert sp.simplify(C[0, 0, 1] + a2 * sp.sin(q2)) == 0
    assert sp.simplify(C[0, 1, 1] + a2 * sp.sin(q2)) == 0
    assert sp.simplify(C[1, 0, 0] - a2 * sp.sin(q2)) == 0
    assert C[0, 0, 0] == 0 and C[1, 1, 1] == 0


def test_2r_numeric_equals_planar2r():
    rng = np.random.default_rng(1)
    ref = Planar2R(l=(0.8, 0.6), m=(1.3, 0.9), dc=(0.35, 0.25), I=(0.07, 0.04), g0=9.81)
    num = planar(2).numeric(l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35, dc2=0.25, I1=0.07,
                            I2=0.04, g0=9.81)
    q, dq, dqr, ddqr = _states(rng, 2, (20,))
    for name in ("inertia", "gravity", "gravity_jacobian", "potential_energy",
                 "forward_kinematics", "jacobian"):
        np.testing.assert_allclose(getattr(num, name)(q), getattr(ref, name)(q), atol=1e-12)
    for name in ("coriolis_matrix", "coriolis", "jacobian_dot"):
        np.testing.assert_allclose(getattr(num, name)(q, dq), getattr(ref, name)(q, dq),
                                   atol=1e-12)
    np.testing.assert_allclose(num.parameters, ref.parameters, rtol=1e-14)
    np.testing.assert_allclose(num.regressor(q, dq, dqr, ddqr), ref.regressor(q, dq, dqr, ddqr),
                               atol=1e-12)
    # the published table of roboctrl.models.robots gives the default Planar2R
    data = derive(planar_2r()).numeric()
    assert data.parameter_names == ("a1", "a2", "a3", "a4", "a5")
    np.testing.assert_allclose(data.parameters, Planar2R().parameters, rtol=1e-14)
    np.testing.assert_allclose(data.inertia(q), Planar2R().inertia(q), atol=1e-12)


def test_all_numeric_entries_as_parameters():
    """structural_zeros=False: every entry is a parameter; more coefficients, same robot."""
    full = derive(planar_2r(), structural_zeros=False)
    assert {"cy1", "cz2", "Ixy1", "Ixx2"} <= {str(s) for s in full.parameters}
    num = full.numeric()
    ref = Planar2R()
    q, dq, dqr, ddqr = _states(np.random.default_rng(13), 2, (6,))
    np.testing.assert_allclose(num.inertia(q), ref.inertia(q), atol=1e-12)
    np.testing.assert_allclose(num.coriolis(q, dq), ref.coriolis(q, dq), atol=1e-12)
    np.testing.assert_allclose(num.gravity(q), ref.gravity(q), atol=1e-12)
    # an off-axis centre of mass (cy2) adds the sin q2 coupling the course model lacks
    off = num.with_parameters(cy2=0.1)
    Y = off.regressor(q, dq, dqr, ddqr)
    mv = lambda A, x: np.einsum("...ij,...j->...i", A, x)
    np.testing.assert_allclose(
        mv(Y, off.parameters),
        mv(off.inertia(q), ddqr) + mv(off.coriolis_matrix(q, dq), dqr) + off.gravity(q),
        atol=1e-12)
    assert len(full.coefficients) > 5
    assert not np.allclose(off.inertia(q), num.inertia(q))


def test_no_gravity():
    num = derive(planar_2r(), gravity=None).numeric()
    q = np.random.default_rng(14).uniform(-2, 2, (3, 2))
    assert np.all(num.gravity(q) == 0) and len(num.parameters) == 3


def test_friction_columns_match_planar2r():
    rng = np.random.default_rng(2)
    ref = Planar2R(l=(0.8, 0.6), m=(1.3, 0.9), dc=(0.35, 0.25), I=(0.07, 0.04), fv=(0.3, 0.2))
    num = planar(2, friction=True).numeric(l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35,
                                           dc2=0.25, I1=0.07, I2=0.04, g0=9.81, fv1=0.3,
                                           fv2=0.2)
    q, dq, dqr, ddqr = _states(rng, 2, (5,))
    np.testing.assert_allclose(num.regressor(q, dq, dqr, ddqr), ref.regressor(q, dq, dqr, ddqr),
                               atol=1e-12)
    np.testing.assert_allclose(num.friction(dq), ref.friction(dq), atol=1e-15)
    np.testing.assert_allclose(num.parameters, ref.parameters, rtol=1e-14)


# ---------------------------------------------------------------------------------------
# Pinocchio on the same robot data
# ---------------------------------------------------------------------------------------
def _dh_se3(row: DHRow):
    ct, st, ca, sa = np.cos(row.theta), np.sin(row.theta), np.cos(row.alpha), np.sin(row.alpha)
    R = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
    return pin.SE3(R, np.array([row.a * ct, row.a * st, row.d]))


def _pinocchio(data: RobotData):
    """Joint i rotates/slides about z of DH frame i-1; link i hangs at the DH transform."""
    model = pin.Model()
    parent, placement = 0, pin.SE3.Identity()
    for i, (row, link) in enumerate(zip(data.dh, data.links)):
        joint = pin.JointModelRZ() if row.joint_type == "R" else pin.JointModelPZ()
        jid = model.addJoint(parent, joint, placement, f"joint{i + 1}")
        X = _dh_se3(row)
        model.appendBodyToJoint(
            jid, pin.Inertia(link.mass, np.array(link.com), np.array(link.inertia)), X)
        parent, placement = jid, X
    fid = model.addFrame(pin.Frame("tip", parent, placement, pin.FrameType.OP_FRAME))
    model.gravity.linear = np.array(data.gravity, dtype=float)
    return model, fid


@pytest.mark.parametrize("name", ["3r", "rpr", "ur5"])
def test_agrees_with_pinocchio(models, name):
    num, data = models[name]
    model, fid = _pinocchio(data)
    pdata = model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, dq, _, _ = _states(rng, num.n)
        M = pin.crba(model, pdata, q)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(model, pdata, q)
        c = pin.rnea(model, pdata, q, dq, np.zeros(num.n)) - g
        np.testing.assert_allclose(num.inertia(q), M, atol=1e-9, rtol=1e-9)
        np.testing.assert_allclose(num.gravity(q), g, atol=1e-9, rtol=1e-9)
        np.testing.assert_allclose(num.coriolis(q, dq), c, atol=1e-9, rtol=1e-9)
        pin.forwardKinematics(model, pdata, q)
        pin.updateFramePlacements(model, pdata)
        np.testing.assert_allclose(num.pose(q), pdata.oMf[fid].homogeneous, atol=1e-9)
        Jg = pin.computeFrameJacobian(model, pdata, q, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(num.geometric_jacobian(q), Jg, atol=1e-9)
        p = pdata.oMf[fid].translation
        np.testing.assert_allclose(num.forward_kinematics(q), p[:num.task_dim], atol=1e-9)


def test_symbolic_lengths_and_links_agree_with_pinocchio():
    """Anthropomorphic arm, every length and inertial quantity a symbol, then numbers."""
    d1, a2, a3 = sp.symbols("d1 a2 a3")
    model = derive([("R", 0, np.pi / 2, d1), ("R", a2, 0, 0), ("R", a3, 0, 0)])
    rng = np.random.default_rng(15)
    links, values = [], {"d1": 0.4, "a2": 0.5, "a3": 0.35, "g0": 9.81}
    for k in (1, 2, 3):
        m, c = rng.uniform(0.5, 2.0), rng.normal(scale=0.1, size=3)
        A = rng.normal(size=(3, 3))
        I = 0.01 * A @ A.T + 0.01 * np.eye(3)
        values.update({f"m{k}": m, f"cx{k}": c[0], f"cy{k}": c[1], f"cz{k}": c[2]})
        values.update({f"I{ab}{k}": I["xyz".index(ab[0]), "xyz".index(ab[1])]
                       for ab in ("xx", "xy", "xz", "yy", "yz", "zz")})
        links.append(Link(m, tuple(c), tuple(map(tuple, I))))
    num = model.numeric(**values)
    data = RobotData("anthropomorphic", (DHRow("R", 0.0, np.pi / 2, 0.4), DHRow("R", 0.5, 0, 0),
                                         DHRow("R", 0.35, 0, 0)), tuple(links), (0, 0, -9.81))
    pm, fid = _pinocchio(data)
    pd = pm.createData()
    for _ in range(3):
        q, dq, _, _ = _states(rng, 3)
        M = pin.crba(pm, pd, q)
        np.testing.assert_allclose(num.inertia(q), np.triu(M) + np.triu(M, 1).T, atol=1e-9)
        np.testing.assert_allclose(num.inertia(q[None])[0], num.inertia(q), atol=1e-12)
        g = pin.computeGeneralizedGravity(pm, pd, q)
        np.testing.assert_allclose(num.gravity(q), g, atol=1e-9)
        np.testing.assert_allclose(num.coriolis(q, dq), pin.rnea(pm, pd, q, dq, np.zeros(3)) - g,
                                   atol=1e-9)
        pin.framesForwardKinematics(pm, pd, q)
        np.testing.assert_allclose(num.pose(q), pd.oMf[fid].homogeneous, atol=1e-9)


# ---------------------------------------------------------------------------------------
# structural identities on every generated model
# ---------------------------------------------------------------------------------------
ALL = ["2r", "2r_friction", "3r", "rpr", "ur5"]


@pytest.mark.parametrize("name", ALL)
def test_structure(models, name):
    num, _ = models[name]
    n, h = num.n, 1e-6
    rng = np.random.default_rng(4)
    for _ in range(3):
        q, dq, dqr, ddqr = _states(rng, n)
        M, S = num.inertia(q), num.coriolis_matrix(q, dq)
        assert np.allclose(M, M.T, atol=1e-14) and np.linalg.eigvalsh(M).min() > 0
        np.testing.assert_allclose(S @ dq, num.coriolis(q, dq), atol=1e-12)
        Mdot = (num.inertia(q + h * dq) - num.inertia(q - h * dq)) / (2 * h)
        N = Mdot - 2 * S
        np.testing.assert_allclose(N + N.T, 0, atol=1e-7)
        # Y a == M q̈_r + S q̇_r + g + F_v q̇_r
        Ya = num.regressor(q, dq, dqr, ddqr) @ num.parameters
        rhs = M @ ddqr + S @ dqr + num.gravity(q) + num.friction(dqr)
        np.testing.assert_allclose(Ya, rhs, atol=1e-10, rtol=1e-10)
        # finite differences: g = ∂U/∂q, ∂g/∂q, J = ∂p/∂q, J̇ = dJ/dt
        E = np.eye(n) * h
        dU = [(num.potential_energy(q + e) - num.potential_energy(q - e)) / (2 * h) for e in E]
        np.testing.assert_allclose(num.gravity(q), dU, atol=1e-6)
        dg = np.stack([(num.gravity(q + e) - num.gravity(q - e)) / (2 * h) for e in E], -1)
        np.testing.assert_allclose(num.gravity_jacobian(q), dg, atol=1e-6)
        J = np.stack([(num.forward_kinematics(q + e) - num.forward_kinematics(q - e)) / (2 * h)
                      for e in E], -1)
        np.testing.assert_allclose(num.jacobian(q), J, atol=1e-7)
        Jd = (num.jacobian(q + h * dq) - num.jacobian(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(num.jacobian_dot(q, dq), Jd, atol=1e-7)


@pytest.mark.parametrize("name", ["3r", "rpr"])
def test_free_motion_conserves_energy(models, name):
    """τ = 0, no friction: T + U constant along the integrated M q̈ + c + g = 0."""
    from scipy.integrate import solve_ivp

    num, _ = models[name]
    n = num.n
    rhs = lambda t, x: np.concatenate([x[n:], num.forward_dynamics(x[:n], x[n:], np.zeros(n))])
    x0 = np.concatenate(_states(np.random.default_rng(12), n)[:2]) * 0.5
    sol = solve_ivp(rhs, (0.0, 1.0), x0, rtol=1e-10, atol=1e-12, t_eval=[0.0, 0.5, 1.0])
    E = [num.total_energy(x[:n], x[n:]) for x in sol.y.T]
    np.testing.assert_allclose(E, E[0], rtol=1e-7, atol=1e-8)
    assert np.ptp(sol.y[0]) > 0.1  # it did move


@pytest.mark.parametrize("name", ALL)
def test_coefficients_are_minimal(models, name):
    """The regressor's columns are linearly independent on random samples."""
    num, _ = models[name]
    rng = np.random.default_rng(5)
    q, dq, dqr, ddqr = _states(rng, num.n, (40,))
    Y = num.regressor(q, dq, dqr, ddqr).reshape(-1, num.parameters.size)
    sv = np.linalg.svd(Y, compute_uv=False)
    assert sv[-1] / sv[0] > 1e-8, sv
    assert len(num.parameter_names) == num.parameters.size


def test_planar_chains_have_two_dimensional_kinematics(models, ur5_sym):
    assert models["2r"][0].task_dim == 2 and models["3r"][0].task_dim == 2
    assert models["ur5"][0].task_dim == 3 and models["rpr"][0].task_dim == 3
    assert planar(3).planar_chain and not ur5_sym.planar_chain


@pytest.mark.parametrize("name", ["3r", "ur5"])
def test_batch_matches_single(models, name):
    num, _ = models[name]
    rng = np.random.default_rng(6)
    q, dq, dqr, ddqr = _states(rng, num.n, (4, 3))
    Y = num.regressor(q, dq, dqr, ddqr)
    M, S, g, P = num.inertia(q), num.coriolis_matrix(q, dq), num.gravity(q), num.pose(q)
    assert Y.shape == (4, 3, num.n, num.parameters.size) and M.shape == (4, 3, num.n, num.n)
    for i, j in [(0, 0), (3, 2)]:
        np.testing.assert_allclose(M[i, j], num.inertia(q[i, j]), rtol=1e-15)
        np.testing.assert_allclose(S[i, j], num.coriolis_matrix(q[i, j], dq[i, j]), rtol=1e-15)
        np.testing.assert_allclose(g[i, j], num.gravity(q[i, j]), rtol=1e-15)
        np.testing.assert_allclose(P[i, j], num.pose(q[i, j]), rtol=1e-15)
        np.testing.assert_allclose(Y[i, j], num.regressor(q[i, j], dq[i, j], dqr[i, j],
                                                          ddqr[i, j]), rtol=1e-15)
    # one state against a batch of parameters is not needed; a constant q broadcasts
    assert num.jacobian_dot(q[0, 0], dq).shape == (4, 3) + num.jacobian(q[0, 0]).shape


# ---------------------------------------------------------------------------------------
# kernels for the compiled path
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["2r_friction", "rpr", "ur5"])
def test_kernels_agree_with_numpy_methods(models, name):
    num, _ = models[name]
    kernels, p = num.compiled_kernels()
    assert p.dtype == np.float64
    n, r, m = num.n, num.parameters.size, num.task_dim
    rng = np.random.default_rng(8)
    q, dq, dqr, ddqr = _states(rng, n)
    Q, DQ, DQR, DDQR = (x[None] for x in (q, dq, dqr, ddqr))  # a batch of one: numpy code
    calls = {
        "inertia": ((q, p), (n, n), num.inertia(Q)[0]),
        "coriolis_matrix": ((q, dq, p), (n, n), num.coriolis_matrix(Q, DQ)[0]),
        "gravity": ((q, p), (n,), num.gravity(Q)[0]),
        "friction": ((dq, p), (n,), num.friction(DQ)[0]),
        "forward_kinematics": ((q, p), (m,), num.forward_kinematics(Q)[0]),
        "jacobian": ((q, p), (m, n), num.jacobian(Q)[0]),
        "jacobian_dot": ((q, dq, p), (m, n), num.jacobian_dot(Q, DQ)[0]),
        "regressor": ((q, dq, dqr, ddqr, p), (n, r), num.regressor(Q, DQ, DQR, DDQR)[0]),
        "coriolis": ((q, dq, p), (n,), num.coriolis(Q, DQ)[0]),
    }
    for key, (args, shape, expected) in calls.items():
        out = np.full(shape, np.nan)
        kernels[key](*args, out)
        np.testing.assert_allclose(out, expected, rtol=1e-13, atol=1e-13, err_msg=key)
    # parameters travel in p: another parameter set through the same kernel
    other = num.with_parameters(m2=1.5 * num.physical_parameters["m2"])
    out = np.empty((n, n))
    kernels["inertia"](q, other.compiled_kernels()[1], out)
    np.testing.assert_allclose(out, other.inertia(Q)[0], rtol=1e-13)
    assert not np.allclose(out, num.inertia(q))


def test_kernels_compile_with_numba(models):
    numba = pytest.importorskip("numba")
    num, _ = models["2r"]
    kernels, p = num.compiled_kernels()
    inertia = numba.njit(cache=False)(kernels["inertia"])
    regressor = numba.njit(cache=False)(kernels["regressor"])
    q, dq, dqr, ddqr = _states(np.random.default_rng(9), 2)
    out = np.empty((2, 2))
    inertia(q, p, out)
    np.testing.assert_allclose(out, num.inertia(q), rtol=1e-14)
    Y = np.empty((2, 5))
    regressor(q, dq, dqr, ddqr, p, Y)
    np.testing.assert_allclose(Y, num.regressor(q, dq, dqr, ddqr), rtol=1e-14)


# ---------------------------------------------------------------------------------------
# parameters
# ---------------------------------------------------------------------------------------
def test_with_parameters_changes_physical_values(models):
    num, _ = models["2r"]
    heavier = num.with_parameters(m2=1.5)
    assert isinstance(heavier, GeneratedModel)
    ref = Planar2R(l=(0.8, 0.6), m=(1.3, 1.5), dc=(0.35, 0.25), I=(0.07, 0.04))
    np.testing.assert_allclose(heavier.parameters, ref.parameters, rtol=1e-14)
    assert heavier.physical_parameters["m2"] == 1.5 and num.physical_parameters["m2"] == 0.9
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass2'\]"):
        num.with_parameters(mass2=1.0)
    ur, _ = models["ur5"]
    with pytest.raises(ParameterError, match="structural"):
        ur.with_parameters(cx1=0.1)  # zero in the published data


def test_pickle_and_equality(models):
    import pickle

    num, _ = models["ur5"]
    back = pickle.loads(pickle.dumps(num))
    q = np.random.default_rng(11).uniform(-2, 2, 6)
    np.testing.assert_array_equal(back.inertia(q), num.inertia(q))
    assert back == num and back != num.with_parameters(m2=1.0)
    other, _ = models["2r"]
    assert other != num and hash(back) == hash(num)


def test_numeric_value_errors():
    model = planar(2)
    with pytest.raises(ParameterError, match=r"missing value\(s\) for parameter\(s\) \['l1'"):
        model.numeric()
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass'\]"):
        derive_robot("2r").numeric(mass=3.0)


def test_non_physical_values_are_refused(models):
    """A negative mass or inertia once gave an indefinite M without a word."""
    vals = dict(l1=0.8, l2=0.6, m1=1.3, m2=0.9, dc1=0.35, dc2=0.25, I1=0.07, I2=0.04, g0=9.81)
    model = planar(2)
    for bad, what in ((dict(m1=-1.0), "m1 = -1"), (dict(I2=-0.5), "I2 = -0.5")):
        with pytest.raises(ParameterError, match=rf"expected non-negative masses, inertias and "
                                                 rf"damping, got {what}"):
            model.numeric(**{**vals, **bad})
    for bad in ("abc", np.nan, np.inf):
        with pytest.raises(ParameterError, match=r"m1: expected a finite number, got"):
            model.numeric(**{**vals, "m1": bad})
    rpr = models["rpr"][0]
    assert "Ixy1" in rpr.physical_parameter_names
    with pytest.raises(ParameterError, match=r"positive semi-definite inertia tensor of link 1"):
        rpr.with_parameters(Ixy1=10.0)  # |Ixy| above √(Ixx Iyy): an indefinite tensor
    with pytest.raises(ParameterError, match=r"fv1 = -0.1"):
        planar(2, friction=True).numeric(**vals, fv1=-0.1, fv2=0.2)
    np.testing.assert_array_equal(np.linalg.eigvalsh(model.numeric(**vals).inertia(
        np.random.default_rng(3).uniform(-3, 3, (20, 2)))) > 0, True)


def test_symbolic_by_default_and_plain_rows():
    """Rows as tuples/dicts, no link data: every inertial quantity is a symbol."""
    model = derive([("R", 0, sp.pi / 2, sp.Symbol("d1")), {"joint_type": "P", "a": 0,
                                                           "alpha": 0, "d": 0}])
    names = {str(s) for s in model.parameters}
    assert {"d1", "g0", "m1", "m2", "cx1", "Ixx2", "Izz1"} <= names
    assert model.joint_types == ("R", "P")
    vals = {nm: 0.1 + 0.01 * k for k, nm in enumerate(sorted(names))}
    for nm in ("Ixy1", "Ixz1", "Iyz1", "Ixy2", "Ixz2", "Iyz2"):  # a physical (PSD) tensor
        vals[nm] *= 0.05
    num = model.numeric(**vals)
    q, dq, dqr, ddqr = _states(np.random.default_rng(10), 2)
    Ya = num.regressor(q, dq, dqr, ddqr) @ num.parameters
    np.testing.assert_allclose(Ya, num.inertia(q) @ ddqr + num.coriolis_matrix(q, dq) @ dqr
                               + num.gravity(q), rtol=1e-12)


# ---------------------------------------------------------------------------------------
# bad tables
# ---------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "table, match",
    [
        ([("R", 1.0, 0.0)], r"row 1: expected \(joint_type, a, alpha, d\[, theta\]\) with 4 or 5 "
                            r"entries, got 3"),
        ([("R", 1, 0, 0), ("X", 1, 0, 0)], r"row 2: unknown joint type 'X'; expected 'R'"),
        ([("R", 1, sp.Symbol("alpha"), 0)], r"row 1: alpha: expected a numeric angle"),
        ([], "at least one row"),
        ([{"joint_type": "R", "a": 1, "alfa": 0, "d": 0}], r"unknown key\(s\) \['alfa'\]"),
        (["R10"], "expected a DHRow, a dict or a tuple"),
    ],
)
def test_bad_dh_tables(table, match):
    with pytest.raises(ModelError, match=match):
        derive(table)


def test_bad_links():
    with pytest.raises(ModelError, match="expected 2 links"):
        derive([("R", 1, 0, 0)] * 2, [{"mass": 1.0}])
    with pytest.raises(ModelError, match="com: expected 3 coordinates"):
        derive([("R", 1, 0, 0)], [{"mass": 1.0, "com": (0, 0)}])
    with pytest.raises(ModelError, match="unknown robot 'ur10'"):
        derive_robot("ur10")


# ---------------------------------------------------------------------------------------
# output and caching
# ---------------------------------------------------------------------------------------
def test_latex_and_markdown():
    model = planar(2)
    tex, md = model.to_latex(), model.to_markdown()
    assert r"a_{1} + 2 a_{2} \cos{\left(q_{2} \right)}" in tex
    assert r"a_{2} &= dc_{2} l_{1} m_{2}" in tex
    assert r"c_{112} &= - a_{2} \sin{\left(q_{2} \right)}" in tex
    for title in ("Dynamic coefficients", "Inertia matrix", "Christoffel", "Gravity vector",
                  "Kinetic energy", "Potential energy", "Jacobian", "Regressor"):
        assert title in tex and f"## {title}" in md
    assert md.count("$$") % 2 == 0 and r"\dot{q}_{1}" in md


def test_from_robot_data_is_derive():
    assert SymbolicModel.from_robot_data(planar_2r()).coefficients == \
        derive(planar_2r()).coefficients


@pytest.mark.slow  # fresh processes
def test_second_process_does_not_derive(tmp_path):
    script = textwrap.dedent("""
        import numpy as np
        from roboctrl.models import symbolic
        num = symbolic.derive_robot("3r").numeric(m2=2.0)
        print(symbolic.DERIVATIONS[0], repr(num.inertia(np.array([0.1, 0.2, 0.3])).tolist()))
    """)
    env = {**os.environ, "ROBOCTRL_CACHE": str(tmp_path), "OMP_NUM_THREADS": "1"}
    run = lambda: subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                                 text=True, check=True).stdout.split(" ", 1)
    first, second = run(), run()
    assert first[0] == "1" and second[0] == "0"  # the second process only imports the code
    assert first[1] == second[1]
    assert len(list(tmp_path.glob("roboctrl_sym_*.py"))) == 1
    # and in this process, a model of the same structure does not derive twice either
    before = DERIVATIONS[0]
    derive_robot("3r").numeric(m1=3.0)
    derive_robot("3r").numeric(m1=4.0)
    assert DERIVATIONS[0] - before <= 1


def test_unwritable_cache_falls_back_to_memory(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("")
    monkeypatch.setenv("ROBOCTRL_CACHE", str(blocker / "cache"))
    num = planar(1).numeric(l1=1.0, m1=2.0, dc1=0.5, I1=0.1, g0=9.81)
    # one link: M = I1 + m1 dc1², g = g0 m1 dc1 cos q1
    np.testing.assert_allclose(num.inertia([0.3]), [[0.1 + 2.0 * 0.25]])
    np.testing.assert_allclose(num.gravity([0.3]), [9.81 * 2.0 * 0.5 * np.cos(0.3)])
