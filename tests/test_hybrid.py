"""Hybrid force/motion (formulary §16, corrections §16): task specification and the planar law."""

import numpy as np
import pytest

import roboctrl
from roboctrl.analysis.hybrid import HybridTaskSpec
from roboctrl.control import HybridForceMotion
from roboctrl.errors import ModelError, ParameterError
from roboctrl.models import Planar2R
from roboctrl.simulation.environment import CompliantSurface
from roboctrl.trajectory import Polynomial

ROBOT = Planar2R()


def ik(p, elbow=-1.0):
    x, y = p
    q2 = elbow * np.arccos((x * x + y * y - 2.0) / 2.0)
    return np.array([np.arctan2(y, x) - np.arctan2(np.sin(q2), 1.0 + np.cos(q2)), q2])


# -- specification ---------------------------------------------------------------------------
def test_K_counts_the_velocity_controlled_directions():
    spec = HybridTaskSpec(velocity=["x", "y", "rz"])  # sliding on a plane z = 0
    assert spec.K == 3 and spec.n_force == 3
    Sv, Sf = spec.selection_matrices()
    assert Sv.shape == (6, 3) and Sf.shape == (6, 3)
    assert np.allclose(Sv.T @ Sf, 0.0)
    assert np.allclose(np.hstack([Sv, Sf]) @ np.hstack([Sv, Sf]).T, np.eye(6))
    twist = np.array([0.1, -0.2, 0.0, 0.0, 0.0, 0.3])  # feasible motion lies in range(Sv)
    assert np.allclose(Sv @ Sv.T @ twist, twist)


def test_constraint_table_pairs_natural_and_artificial_constraints():
    spec = HybridTaskSpec(velocity=["x", "rz"], desired={"z": -10.0, "x": 0.05})
    rows = {d: (nat, art) for d, nat, art in spec.constraints()}
    assert rows["x"] == ("f_x = 0", "v_x = 0.05")  # free motion: no reaction, velocity set
    assert rows["z"] == ("v_z = 0", "f_z = -10")  # blocked: no motion, force set
    assert rows["ry"] == (r"\omega_y = 0", "m_y = m_{y,d}")
    assert rows["rz"] == ("m_z = 0", r"\omega_z = \omega_{z,d}")
    table = spec.table()
    assert table.count("\n") == 7 and table.startswith("| direction | natural")
    # every direction carries one velocity and one force constraint, never two of a kind
    for _, nat, art in spec.constraints():
        kinds = {s.split("_")[0].lstrip("\\") for s in (nat, art)}
        assert kinds in ({"f", "v"}, {"m", "omega"})


def test_planar_spec_and_errors():
    spec = HybridTaskSpec(velocity=["x"], planar=True)
    assert spec.K == 1 and spec.force_directions == ("y", "rz")
    with pytest.raises(ParameterError, match="velocity: expected distinct directions"):
        HybridTaskSpec(velocity=["x", "x"])
    with pytest.raises(ParameterError, match="desired: unknown direction"):
        HybridTaskSpec(velocity=["x"], desired={"w": 1.0})


# -- the planar law --------------------------------------------------------------------------
WALL = CompliantSurface(point=[1.2, 0.0], normal=[-1.0, 0.0], stiffness=5000.0, damping=20.0)


@pytest.mark.parametrize("k_hat", [5000.0, 2500.0])  # exact and a 50 % wrong stiffness estimate
def test_2r_slides_along_the_wall_at_the_desired_normal_force(k_hat):
    # tangent = (0, -1): s = −y; slide from y = 0.3 down to y = −0.3 in 1.5 s
    s_d = Polynomial(q0=[-0.3], qf=[0.3], T=1.5)
    f_d = 25.0
    law = HybridForceMotion(ROBOT, WALL, f_d=f_d, s_d=s_d, Kp_t=100.0, Kd_t=20.0, Kf=200.0,
                            Ki=1000.0, Kd_n=30.0, stiffness=k_hat)
    res = roboctrl.simulate(ROBOT, law, 2.5, ik([1.2, 0.3]), environment=WALL, dt=2e-3)
    f = -res.extras["contact_force"][:, 0]
    y = ROBOT.forward_kinematics(res.q)[:, 1]
    y_d = -s_d.evaluate(res.t)[0][:, 0]
    e_f, e_t = f_d - f, y_d - y
    late = res.t > 2.0
    assert np.abs(e_f[late]).max() < 1e-2 * f_d  # normal force converges
    assert np.abs(e_t[late]).max() < 1e-4  # tangential motion converges
    assert abs(e_f[-1]) < 0.2 * np.abs(e_f[late]).max() + 1e-6  # still decreasing
    assert np.ptp(y) > 0.55  # it did slide along the wall
    assert res.extras["penetration"][late].min() > 0  # and stayed in contact
    if k_hat == WALL.stiffness:
        # with the exact estimate the tangential error dynamics is the imposed linear one
        assert np.abs(e_t).max() < 1e-6
        # and the recorded reference is the ideal contact point p_0 + t̂ s_d − n̂ f_d/k, where
        # the wall's spring gives f_d: the end effector ends on it
        p_d = res.p_d[late]
        assert np.allclose(p_d[:, 0], 1.2 + f_d / WALL.stiffness)  # inside the wall (n̂ = −x)
        assert np.abs(res.e[late]).max() < 1e-4


def test_force_error_obeys_the_imposed_third_order_dynamics():
    """Spring contact, exact k̂, fixed s_d: e_f(t) solves e‴ + K_Dn e″ + K_F e′ + K_I e = 0."""
    wall = CompliantSurface(point=[1.2, 0.0], normal=[-1.0, 0.0], stiffness=4000.0)
    Kf, Ki, Kdn = 150.0, 600.0, 25.0
    law = HybridForceMotion(ROBOT, wall, f_d=10.0, s_d=-0.2, Kf=Kf, Ki=Ki, Kd_n=Kdn)
    q0 = ik([1.2 + 1e-3, 0.2])  # in contact, 4 N already
    res = roboctrl.simulate(ROBOT, law, 1.0, q0, environment=wall, dt=1e-3)
    e = law.f_d + res.extras["contact_force"][:, 0]
    # analytic solution of the cubic from e(0), ė(0) = 0, ∫e(0) = 0 (ë(0) from the law)
    from scipy.signal import lsim

    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-Ki, -Kf, -Kdn]])
    w0 = np.array([0.0, e[0], 0.0])  # state (∫e, e, ė); ė(0)=0 since at rest
    _, _, w = lsim((A, np.zeros((3, 1)), np.eye(3), np.zeros((3, 1))), np.zeros_like(res.t),
                   res.t, X0=w0)
    assert np.abs(w[:, 1] - e).max() < 1e-4 * abs(e[0])


def test_hybrid_validation():
    with pytest.raises(ModelError, match="planar surface"):
        HybridForceMotion(ROBOT, CompliantSurface([1.0, 0, 0], [1.0, 0, 0], 10.0), 1.0, 0.0)
    with pytest.raises(ParameterError, match="Kf: expected positive"):
        HybridForceMotion(ROBOT, WALL, 1.0, 0.0, Kf=-1.0)


def test_hybrid_plot():
    from roboctrl.plot.interaction import plot_hybrid

    law = HybridForceMotion(ROBOT, WALL, f_d=10.0, s_d=-0.2)
    res = roboctrl.simulate(ROBOT, law, 0.1, ik([1.2, 0.2]), environment=WALL, dt=2e-3)
    fig = plot_hybrid(res, law)
    assert len(fig.axes) == 2 and fig.axes[1].lines[1].get_ydata()[0] == 10.0


def test_spec_rejects_a_string_of_directions_and_non_numeric_targets():
    with pytest.raises(ParameterError, match="velocity: expected a sequence of direction names"):
        HybridTaskSpec(velocity="xy")  # would silently mean ["x", "y"]
    with pytest.raises(ParameterError, match=r"desired\['x'\]: expected a finite number, got 'a'"):
        HybridTaskSpec(velocity=["x"], desired={"x": "a"})
