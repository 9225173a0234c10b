"""PlanarArm (closed-form planar nR): the protocol identities by independent routes."""

import numpy as np
import pytest

from roboctrl.errors import DimensionError, ParameterError
from roboctrl.models import ModelBase, Planar2R, PlanarArm, RobotModel, matvec

ARMS = [
    PlanarArm(l=(1.0, 0.8, 0.5), m=(1.0, 2.0, 0.5)),
    PlanarArm(l=(0.6, 0.5, 0.4, 0.3), m=(1.5, 1.0, 0.8, 0.4), dc=(0.2, 0.3, 0.1, 0.15),
              I=(0.05, 0.02, 0.01, 0.03), g0=9.81, fv=(0.1, 0.0, 0.2, 0.05)),
]


def states(arm, rng, k=10):
    n = arm.n
    return rng.uniform(-np.pi, np.pi, (k, n)), rng.normal(0, 2, (k, n)), rng.normal(0, 2, (k, n))


def fd(fn, x, h=1e-6):
    """Central differences of fn along each coordinate of x (last axis)."""
    return np.stack([(fn(x + h * e) - fn(x - h * e)) / (2 * h) for e in np.eye(x.shape[-1])], -1)


@pytest.mark.parametrize("arm", ARMS, ids=lambda a: f"{a.n}R")
class TestPlanarArm:
    def test_protocol(self, arm):
        assert isinstance(arm, RobotModel) and isinstance(arm, ModelBase)
        assert arm.task_dim == 2 and arm.joint_types == ("R",) * arm.n

    def test_inertia_spd_and_kinetic_energy_by_link_velocities(self, arm, rng):
        """T = ½Σ(m_i|v_ci|² + I_i φ̇_i²) from the link centres' velocities (FD of positions)."""
        q, dq, _ = states(arm, rng)
        M = arm.inertia(q)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        l, m, d, In = map(np.asarray, (arm.l, arm.m, arm.dc, arm.I))

        def centres(qq):
            pts = arm.link_points(qq)  # joints
            u = pts[..., 1:, :] - pts[..., :-1, :]
            return pts[..., :-1, :] + (d / l)[:, None] * u

        h = 1e-6
        v = (centres(q + h * dq) - centres(q - h * dq)) / (2 * h)
        T = 0.5 * np.sum(m * np.sum(v**2, -1) + In * np.cumsum(dq, -1) ** 2, -1)
        np.testing.assert_allclose(arm.kinetic_energy(q, dq), T, rtol=1e-8)

    def test_christoffel_and_skew(self, arm, rng):
        q, dq, _ = states(arm, rng, k=4)
        n, h = arm.n, 1e-6
        Mdot = (arm.inertia(q + h * dq) - arm.inertia(q - h * dq)) / (2 * h)
        N = Mdot - 2 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(N + np.swapaxes(N, -1, -2), 0, atol=1e-7)
        for qs, dqs in zip(q, dq):
            dM = np.stack([(arm.inertia(qs + h * e) - arm.inertia(qs - h * e)) / (2 * h)
                           for e in np.eye(n)])
            S = np.array([[sum(0.5 * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * dqs[i]
                               for i in range(n)) for j in range(n)] for k in range(n)])
            np.testing.assert_allclose(arm.coriolis_matrix(qs, dqs), S, atol=1e-7)

    def test_gravity_kinematics_fd(self, arm, rng):
        q, dq, _ = states(arm, rng)
        np.testing.assert_allclose(arm.gravity(q), fd(arm.potential_energy, q), atol=1e-7)
        np.testing.assert_allclose(arm.jacobian(q), fd(arm.forward_kinematics, q), atol=1e-8)
        h = 1e-6
        Jd = (arm.jacobian(q + h * dq) - arm.jacobian(q - h * dq)) / (2 * h)
        np.testing.assert_allclose(arm.jacobian_dot(q, dq), Jd, atol=1e-7)
        np.testing.assert_allclose(arm.link_points(q)[..., -1, :], arm.forward_kinematics(q))

    def test_regressor_identity(self, arm, rng):
        q, dq, ddq = states(arm, rng)
        dqr, ddqr = rng.normal(size=dq.shape), rng.normal(size=dq.shape)
        lhs = arm.regressor(q, dq, dqr, ddqr) @ arm.parameters
        rhs = (matvec(arm.inertia(q), ddqr) + matvec(arm.coriolis_matrix(q, dq), dqr)
               + arm.gravity(q) + arm.friction(dqr))
        np.testing.assert_allclose(lhs, rhs, atol=1e-12)

    def test_energy_rate_is_power(self, arm, rng):
        q, dq, _ = states(arm, rng)
        tau = rng.normal(size=q.shape)
        ddq = arm.forward_dynamics(q, dq, tau)
        h = 1e-6
        E = lambda s: arm.total_energy(q + s * dq + 0.5 * s**2 * ddq, dq + s * ddq)
        np.testing.assert_allclose((E(h) - E(-h)) / (2 * h),
                                   np.einsum("...i,...i", dq, tau - arm.friction(dq)), atol=1e-6)

    def test_batch_equals_single(self, arm, rng):
        q, dq, _ = states(arm, rng, k=6)
        for name, args in [("inertia", (q,)), ("coriolis_matrix", (q, dq)),
                           ("jacobian_dot", (q, dq)), ("gravity", (q,))]:
            fn = getattr(arm, name)
            batch = fn(*(a.reshape(2, 3, -1) for a in args))
            single = np.stack([fn(*(a[i] for a in args)) for i in range(6)])
            np.testing.assert_allclose(batch.reshape(single.shape), single, atol=1e-14)


def test_two_links_equal_the_formulary_2r(rng):
    kw = dict(l=(1.0, 0.8), m=(1.2, 0.7), dc=(0.4, 0.35), I=(0.1, 0.05), fv=(0.1, 0.2))
    arm, r2 = PlanarArm(**kw), Planar2R(**kw)
    q, dq, _ = states(arm, rng)
    for name, args in [("inertia", (q,)), ("gravity", (q,)), ("jacobian", (q,)),
                       ("coriolis_matrix", (q, dq)), ("jacobian_dot", (q, dq))]:
        np.testing.assert_allclose(getattr(arm, name)(*args), getattr(r2, name)(*args),
                                   atol=1e-13)
    c = arm.coefficients
    a = r2.coefficients
    np.testing.assert_allclose([c["alpha1"] + c["alpha2"], 1.0 * c["beta2"], c["alpha2"],
                                9.81 * c["beta1"], 9.81 * c["beta2"]],
                               [a["a1"], a["a2"], a["a3"], a["a4"], a["a5"]], rtol=1e-14)


def test_errors():
    with pytest.raises(DimensionError, match="m: expected shape \\(3,\\)"):
        PlanarArm(l=(1, 1, 1), m=(1, 1))
    with pytest.raises(ParameterError, match="l: expected positive values"):
        PlanarArm(l=(1, -1))
    with pytest.raises(ParameterError, match="dc: expected dc_i ≤ l_i"):
        PlanarArm(l=(1, 1), dc=(0.5, 1.5))
    with pytest.raises(ParameterError, match="unknown parameter"):
        PlanarArm().with_parameters(mass=1)
    assert PlanarArm().with_parameters(m=(2, 1, 1)).m == (2.0, 1.0, 1.0)


def test_planar_3r_equals_pinocchio_on_the_shipped_urdf(rng):
    """The closed form against Pinocchio (RNEA/CRBA) on the same robot (robots.planar_3r)."""
    pytest.importorskip("pinocchio")
    from roboctrl.models.urdf import URDFRobot

    urdf = URDFRobot.builtin("3r")
    arm = PlanarArm(l=(1.0, 1.0, 1.0), m=(1.0, 1.0, 1.0))  # uniform rods, like the table
    q, dq = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(arm.inertia(q), urdf.inertia(q), atol=1e-12)
    np.testing.assert_allclose(arm.gravity(q), urdf.gravity(q), atol=1e-12)
    np.testing.assert_allclose(arm.coriolis(q, dq), urdf.coriolis(q, dq), atol=1e-12)
    np.testing.assert_allclose(arm.forward_kinematics(q), urdf.forward_kinematics(q)[..., :2],
                               atol=1e-12)
    np.testing.assert_allclose(arm.jacobian(q), urdf.jacobian(q)[..., :2, :], atol=1e-12)


@pytest.mark.parametrize("arm", ARMS, ids=lambda a: f"{a.n}R")
def test_exact_gravity_jacobian(arm):
    """The closed form (it was a step-1e-6 difference quotient) against a fourth-order
    difference of g, symmetric, batched; and the 2R case against Planar2R's closed form."""
    rng = np.random.default_rng(21)
    q = rng.uniform(-np.pi, np.pi, (3, 4, arm.n))
    G = arm.gravity_jacobian(q)
    h = 1e-3
    fd4 = np.stack([(8 * (arm.gravity(q + h * e) - arm.gravity(q - h * e))
                     - (arm.gravity(q + 2 * h * e) - arm.gravity(q - 2 * h * e))) / (12 * h)
                    for e in np.eye(arm.n)], -1)
    np.testing.assert_allclose(G, fd4, atol=1e-9 * max(1.0, np.abs(G).max()))
    np.testing.assert_array_equal(G, np.swapaxes(G, -1, -2))
    two = PlanarArm(l=(0.7, 0.5), m=(2.0, 1.0), dc=(0.35, 0.2), I=(0.1, 0.03))
    ref = Planar2R(l=(0.7, 0.5), m=(2.0, 1.0), dc=(0.35, 0.2), I=(0.1, 0.03))
    np.testing.assert_allclose(two.gravity_jacobian(q[..., :2]), ref.gravity_jacobian(q[..., :2]),
                               atol=1e-13)
