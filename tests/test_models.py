"""The model protocol on the closed-form models: identities checked by independent routes."""

import numpy as np
import pytest

from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import CartesianRobot, ModelBase, Planar2R, RobotModel, matvec

ROBOTS = [
    Planar2R(),
    Planar2R(l=(0.8, 0.6), m=(3.0, 1.5), dc=(0.3, 0.25), I=(0.2, 0.05), g0=9.81, fv=(0.4, 0.2)),
    CartesianRobot(m=(2.0, 1.0, 0.5), g0=9.81, gravity_axis=2, fv=(0.1, 0.0, 0.3)),
]


def states(robot, rng, k=20):
    n = robot.n
    return rng.uniform(-np.pi, np.pi, (k, n)), rng.normal(0, 2, (k, n)), rng.normal(0, 2, (k, n))


@pytest.mark.parametrize("robot", ROBOTS, ids=lambda r: type(r).__name__)
class TestProtocol:
    def test_protocol_membership(self, robot):
        assert isinstance(robot, RobotModel) and isinstance(robot, ModelBase)

    def test_inertia_spd(self, robot, rng):
        q, _, _ = states(robot, rng)
        M = robot.inertia(q)
        assert M.shape == (20, robot.n, robot.n)
        np.testing.assert_allclose(M, np.swapaxes(M, -1, -2), atol=1e-14)
        assert np.all(np.linalg.eigvalsh(M) > 0)

    def test_S_dq_is_c(self, robot, rng):
        q, dq, _ = states(robot, rng)
        np.testing.assert_allclose(matvec(robot.coriolis_matrix(q, dq), dq),
                                   robot.coriolis(q, dq), atol=1e-12)

    def test_Mdot_minus_2S_skew(self, robot, rng):
        q, dq, _ = states(robot, rng)
        h = 1e-6
        Mdot = (robot.inertia(q + h * dq) - robot.inertia(q - h * dq)) / (2 * h)
        N = Mdot - 2 * robot.coriolis_matrix(q, dq)
        np.testing.assert_allclose(N + np.swapaxes(N, -1, -2), 0, atol=1e-7)

    def test_coriolis_from_christoffel(self, robot, rng):
        """c_k = Σ_ij Γ_kij dq_i dq_j with Γ from finite differences of M."""
        q, dq, _ = states(robot, rng, k=5)
        n, h = robot.n, 1e-6
        for qs, dqs in zip(q, dq):
            dM = np.stack([(robot.inertia(qs + h * e) - robot.inertia(qs - h * e)) / (2 * h)
                           for e in np.eye(n)])  # dM[i] = ∂M/∂q_i
            c = np.array([sum(0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dqs[i] * dqs[j]
                              for i in range(n) for j in range(n)) for k in range(n)])
            np.testing.assert_allclose(robot.coriolis(qs, dqs), c, atol=1e-7)

    def test_gravity_is_gradient_of_potential(self, robot, rng):
        q, _, _ = states(robot, rng)
        h = 1e-6
        fd = np.stack([(robot.potential_energy(q + h * e) - robot.potential_energy(q - h * e))
                       / (2 * h) for e in np.eye(robot.n)], -1)
        np.testing.assert_allclose(robot.gravity(q), fd, atol=1e-7)

    def test_gravity_jacobian_fd(self, robot, rng):
        q, _, _ = states(robot, rng)
        h = 1e-6
        fd = np.stack([(robot.gravity(q + h * e) - robot.gravity(q - h * e)) / (2 * h)
                       for e in np.eye(robot.n)], -1)
        G = robot.gravity_jacobian(q)
        np.testing.assert_allclose(G, fd, atol=1e-7)
        np.testing.assert_allclose(G, np.swapaxes(G, -1, -2), atol=1e-12)  # a Hessian

    def test_jacobian_fd(self, robot, rng):
        q, dq, _ = states(robot, rng)
        h = 1e-6
        fd = np.stack([(robot.forward_kinematics(q + h * e) - robot.forward_kinematics(q - h * e))
                       / (2 * h) for e in np.eye(robot.n)], -1)
        np.testing.assert_allclose(robot.jacobian(q), fd, atol=1e-8)
        Jdot_fd = (robot.jacobian(q + h * dq) - robot.jacobian(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(robot.jacobian_dot(q, dq), Jdot_fd, atol=1e-7)

    def test_regressor_identity(self, robot, rng):
        q, dq, ddq = states(robot, rng)
        dqr, ddqr = rng.normal(size=dq.shape), rng.normal(size=dq.shape)
        Y = robot.regressor(q, dq, dqr, ddqr)
        lhs = Y @ robot.parameters
        rhs = (matvec(robot.inertia(q), ddqr) + matvec(robot.coriolis_matrix(q, dq), dqr)
               + robot.gravity(q) + robot.friction(dqr))
        np.testing.assert_allclose(lhs, rhs, atol=1e-12)
        assert Y.shape == (20, robot.n, len(robot.parameter_names))

    def test_inverse_forward_dynamics_roundtrip(self, robot, rng):
        q, dq, ddq = states(robot, rng)
        tau = robot.inverse_dynamics(q, dq, ddq)
        np.testing.assert_allclose(robot.forward_dynamics(q, dq, tau), ddq, atol=1e-10)

    def test_energy_rate_is_power(self, robot, rng):
        """dE/dt = dqᵀ(τ − F_v dq) along the dynamics (a second route to M, c, g)."""
        q, dq, _ = states(robot, rng)
        tau = rng.normal(size=q.shape)
        ddq = robot.forward_dynamics(q, dq, tau)
        h = 1e-6
        E = lambda s: robot.total_energy(q + s * dq + 0.5 * s**2 * ddq, dq + s * ddq)
        dE = (E(h) - E(-h)) / (2 * h)
        np.testing.assert_allclose(dE, np.einsum("...i,...i", dq, tau - robot.friction(dq)),
                                   atol=1e-6)

    def test_batch_equals_single(self, robot, rng):
        q, dq, ddq = states(robot, rng, k=6)
        qb = q.reshape(2, 3, -1)
        dqb = dq.reshape(2, 3, -1)
        for name, args, argsb in [
            ("inertia", (q,), (qb,)),
            ("coriolis_matrix", (q, dq), (qb, dqb)),
            ("gravity", (q,), (qb,)),
            ("jacobian_dot", (q, dq), (qb, dqb)),
            ("forward_dynamics", (q, dq, ddq), (qb, dqb, ddq.reshape(2, 3, -1))),
        ]:
            fn = getattr(robot, name)
            batch = fn(*argsb)
            single = np.stack([fn(*(a[i] for a in args)) for i in range(6)])
            np.testing.assert_allclose(batch.reshape(single.shape), single, atol=1e-14)


def test_planar2r_formulary_terms():
    """The formulary's c(q, dq) and the corrections' g(q) with the named coefficients."""
    r = Planar2R(l=(0.7, 0.5), m=(2.0, 1.0), dc=(0.35, 0.2), I=(0.1, 0.03))
    a = r.coefficients
    assert a["a1"] == pytest.approx(0.1 + 2 * 0.35**2 + 0.03 + 1 * 0.2**2 + 1 * 0.7**2)
    assert a["a2"] == pytest.approx(0.7 * 0.2)
    assert a["a3"] == pytest.approx(0.03 + 0.2**2)
    assert a["a4"] == pytest.approx(9.81 * (2 * 0.35 + 0.7))
    assert a["a5"] == pytest.approx(9.81 * 0.2)
    q, dq = np.array([0.3, -1.1]), np.array([0.7, 1.9])
    s2 = np.sin(q[1])
    np.testing.assert_allclose(
        r.coriolis(q, dq), [-a["a2"] * s2 * (2 * dq[0] + dq[1]) * dq[1], a["a2"] * s2 * dq[0] ** 2]
    )
    # M from the kinetic energy of two point-inertia links, computed from the geometry
    l1, d1, d2 = 0.7, 0.35, 0.2
    q1, q2 = q
    def T(dq):
        v1 = d1 * dq[0]
        w1, w2 = dq[0], dq[0] + dq[1]
        pc2_dot = np.array([-l1 * np.sin(q1) * w1 - d2 * np.sin(q1 + q2) * w2,
                            l1 * np.cos(q1) * w1 + d2 * np.cos(q1 + q2) * w2])
        return 0.5 * (2.0 * v1**2 + 0.1 * w1**2 + 1.0 * pc2_dot @ pc2_dot + 0.03 * w2**2)
    M_fd = np.array([[T(ei + ej) - T(ei) - T(ej) for ej in np.eye(2)] for ei in np.eye(2)])
    np.testing.assert_allclose(r.inertia(q), M_fd, atol=1e-12)
    assert r.regressor(q, dq, dq, dq).shape == (2, 5)
    assert Planar2R(fv=(0.1, 0.1)).regressor(q, dq, dq, dq).shape == (2, 7)


def test_with_parameters_makes_a_different_nominal_model():
    r = Planar2R()
    wrong = r.with_parameters(m=(1.5, 0.6))
    assert wrong.m == (1.5, 0.6) and r.m == (1.0, 1.0)
    assert not np.allclose(wrong.parameters, r.parameters)
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass'\]"):
        r.with_parameters(mass=(1.0, 1.0))


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(l=(1.0, -1.0)), ParameterError, r"l: expected positive values, got \[ 1., -1.\]"),
        (dict(m=(0.0, 1.0)), ParameterError, r"m: expected positive values"),
        (dict(m=(1.0, 2.0, 3.0)), DimensionError, r"m: expected shape \(2,\), got shape \(3,\)"),
        (dict(I=(np.nan, 1.0)), DimensionError, r"I: expected finite values"),
        (dict(g0=-1.0), ParameterError, r"g0: expected a non-negative scalar"),
        (dict(dc=(2.0, 0.5)), ParameterError, r"dc1 ≤ l1"),
    ],
)
def test_bad_parameters(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        Planar2R(**kwargs)


def test_bad_state_shapes():
    r = Planar2R()
    with pytest.raises(DimensionError, match=r"q: expected shape \(\.\.\., 2\), got shape \(3,\)"):
        r.inertia([0.0, 0.0, 0.0])
    with pytest.raises(DimensionError, match=r"dq: expected finite values"):
        r.coriolis([0.0, 0.0], [np.inf, 0.0])
    with pytest.raises(DimensionError, match=r"tau: expected shape"):
        r.forward_dynamics([0.0, 0.0], [0.0, 0.0], [1.0])
    with pytest.raises(ParameterError, match="gravity_axis"):
        CartesianRobot(m=(1.0,), g0=9.81, gravity_axis=3)


# -- batch contract with broadcasting between arguments, and argument checks --------------

_METHODS = [("inertia", 1), ("coriolis_matrix", 2), ("coriolis", 2), ("gravity", 1),
            ("gravity_jacobian", 1), ("friction", 1), ("bias", 2), ("inverse_dynamics", 3),
            ("forward_dynamics", 3), ("kinetic_energy", 2), ("potential_energy", 1),
            ("forward_kinematics", 1), ("jacobian", 1), ("jacobian_dot", 2),
            ("jacobian_dot_dq", 2), ("regressor", 4)]


def _all_models():
    from roboctrl.models import PlanarArm

    return ROBOTS + [PlanarArm(l=(1.0, 0.8, 0.5), fv=0.1)]


@pytest.mark.parametrize("robot", _all_models(), ids=lambda r: type(r).__name__)
@pytest.mark.parametrize("method, nargs", _METHODS, ids=[m for m, _ in _METHODS])
def test_broadcast_batch_equals_per_sample(robot, method, nargs):
    """Arguments with different leading axes broadcast; each sample equals the single call
    (the CartesianRobot once dropped the batch of q in forward_dynamics and of dq in
    jacobian_dot)."""
    rng = np.random.default_rng(7)
    n, fn = robot.n, getattr(robot, method)
    for shapes in ([(3, 1, n)] + [(4, n)] * (nargs - 1), [(4, n)] + [(n,)] * (nargs - 1),
                   [(n,)] + [(4, n)] * (nargs - 1)):
        args = [rng.normal(size=s) for s in shapes]
        out = np.asarray(fn(*args))
        batch = np.broadcast_shapes(*(s[:-1] for s in shapes))
        assert out.shape[: len(batch)] == batch, (method, shapes, out.shape)
        full = [np.broadcast_to(a, batch + (n,)) for a in args]
        for idx in np.ndindex(*batch):
            np.testing.assert_allclose(out[idx], fn(*(a[idx] for a in full)), atol=1e-12)


@pytest.mark.parametrize("robot", _all_models(), ids=lambda r: type(r).__name__)
@pytest.mark.parametrize("method, nargs", _METHODS, ids=[m for m, _ in _METHODS])
def test_every_argument_is_validated(robot, method, nargs):
    n, fn = robot.n, getattr(robot, method)
    for k in range(nargs):
        args = [np.zeros(n) for _ in range(nargs)]
        args[k] = np.full(n, np.nan)
        with pytest.raises(DimensionError, match="expected finite values"):
            fn(*args)
        args[k] = np.zeros(n + 1)
        with pytest.raises(DimensionError, match=rf"expected shape \(\.\.\., {n}\), got shape"):
            fn(*args)


@pytest.mark.parametrize("make", [lambda: Planar2R(),
                                  lambda: __import__("roboctrl.models", fromlist=["x"])
                                  .PlanarArm(l=(1.0, 0.8, 0.5))],
                         ids=["Planar2R", "PlanarArm"])
def test_with_parameters_of_the_closed_form_arms(make):
    """One replace helper serves both arms: unknown names refused, a non-zero fv turns the
    friction columns on, and the regressor identity holds for the copy."""
    arm = make()
    n = arm.n
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['mass'\]; expected "
                                             r"some of \['I', 'dc', 'fv', 'g0', 'l', 'm', "):
        arm.with_parameters(mass=1.0)
    rough = arm.with_parameters(fv=(0.3,) * n)
    assert rough.regress_friction and not arm.regress_friction
    assert len(rough.parameters) == len(arm.parameters) + n
    rng = np.random.default_rng(11)
    q, dq, dqr, ddqr = rng.normal(size=(4, 3, n))
    rhs = (matvec(rough.inertia(q), ddqr) + matvec(rough.coriolis_matrix(q, dq), dqr)
           + rough.gravity(q) + rough.friction(dqr))
    np.testing.assert_allclose(rough.regressor(q, dq, dqr, ddqr) @ rough.parameters, rhs,
                               atol=1e-12)
    assert not arm.with_parameters(fv=(0.3,) * n, regress_friction=False).regress_friction
