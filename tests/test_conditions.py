"""check_conditions: the sufficient conditions of the tracking, adaptive and Cartesian laws."""

from __future__ import annotations

import numpy as np
import pytest

from roboctrl.analysis import check_conditions, check_regulation
from roboctrl.control import (
    PID,
    CartesianFeedbackLinearization,
    FeedbackLinearization,
    PadenPanja,
    SlotineLi,
)
from roboctrl.models import Planar2R
from roboctrl.trajectory import Circle, Sinusoid

ROBOT = Planar2R()
REF = Sinusoid([0.2, -0.1], 0.3, 1.0)


def test_slotine_li_lambda_needs_right_half_plane_eigenvalues_not_symmetry():
    """Λ = K_D⁻¹K_P is not symmetric when K_P, K_D do not commute; its eigenvalues are
    real and positive (a product of SPD matrices), which is what s → 0 ⇒ e → 0 needs. The
    report once demanded Λ = Λᵀ and called this law not guaranteed."""
    Kp, Kd = np.array([[60.0, 20.0], [20.0, 40.0]]), np.diag([10.0, 30.0])
    law = SlotineLi(ROBOT, Kp, Kd, 1.0, REF)
    assert not np.allclose(law.Lambda, law.Lambda.T)
    rep = check_conditions(law, ROBOT)
    assert rep.satisfied
    cond = rep["Lambda Re λ > 0"]
    # independently: the eigenvalues of Kd^{-1/2} Kp Kd^{-1/2} (similar to Λ, symmetric)
    w = np.diag(1 / np.sqrt(np.diag(Kd)))
    assert cond.value == pytest.approx(np.linalg.eigvalsh(w @ Kp @ w).min(), rel=1e-12)
    # a user's Λ with complex eigenvalues of positive real part is fine as well
    rot = SlotineLi(ROBOT, 50.0, 10.0, 1.0, REF, Lambda=[[2.0, 3.0], [-3.0, 2.0]])
    assert check_conditions(rot, ROBOT)["Lambda Re λ > 0"].value == pytest.approx(2.0)
    # the exact model is information only for an adaptive law
    wrong = check_conditions(SlotineLi(ROBOT.with_parameters(m=(2.0, 0.5)), 50.0, 10.0, 1.0,
                                       REF), ROBOT)
    assert wrong.satisfied and not wrong["exact model"].satisfied
    assert not wrong["exact model"].required


@pytest.mark.parametrize("Law", [FeedbackLinearization, PadenPanja])
def test_tracking_laws_need_the_exact_model(Law):
    assert check_conditions(Law(ROBOT, 25.0, 10.0, REF), ROBOT).satisfied
    rep = check_conditions(Law(ROBOT.with_parameters(m=(1.3, 1.0)), 25.0, 10.0, REF), ROBOT)
    assert not rep.satisfied and rep["exact model"].required
    gap = rep["exact model"].value
    a, b = ROBOT.with_parameters(m=(1.3, 1.0)).parameters, ROBOT.parameters
    assert gap == pytest.approx(np.linalg.norm(a - b) / np.linalg.norm(b), rel=1e-12)


def test_cartesian_law_needs_the_exact_kinematics():
    """l₂ does not enter a₁ … a₅: a nominal arm with a longer forearm has the same dynamic
    parameters, yet Cartesian feedback linearisation on it does not impose ë + K_D ė + K_P e
    = 0 on the real arm."""
    ref = Circle([1.2, 0.3], 0.2, omega=1.0)
    long = ROBOT.with_parameters(l=(1.0, 1.3))
    np.testing.assert_array_equal(long.parameters, ROBOT.parameters)
    good = check_conditions(CartesianFeedbackLinearization(ROBOT, 25.0, 10.0, ref), ROBOT)
    bad = check_conditions(CartesianFeedbackLinearization(long, 25.0, 10.0, ref), ROBOT)
    assert good.satisfied and good["exact kinematics"].value == 0.0
    assert bad["exact model"].satisfied and not bad["exact kinematics"].satisfied
    assert not bad.satisfied
    # p̂ − p = 0.3 (cos(q₁+q₂), sin(q₁+q₂)) at every q
    assert bad["exact kinematics"].value == pytest.approx(0.3, rel=1e-12)


def test_subclasses_dispatch_like_their_base():
    class MyPID(PID):
        pass

    class MyFL(FeedbackLinearization):
        pass

    pid = MyPID(30.0, 5.0, 8.0, [0.3, 0.1])
    assert check_conditions(pid, ROBOT).conditions == check_regulation(pid, ROBOT).conditions
    rep = check_conditions(MyFL(ROBOT.with_parameters(m=(1.3, 1.0)), 25.0, 10.0, REF), ROBOT)
    assert rep.law == "MyFL" and not rep.satisfied  # the FL theorem, exact model required
