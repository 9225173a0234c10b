"""Every figure of roboctrl.plot can be drawn on Axes the caller owns (``ax=``)."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import roboctrl.plot as rplot
from roboctrl import simulate
from roboctrl.analysis import lyapunov_along
from roboctrl.control import CartesianFeedbackLinearization, PDGravityCompensation
from roboctrl.errors import ParameterError
from roboctrl.models import Planar2R
from roboctrl.plot import new_figure
from roboctrl.trajectory import Circle

ROBOT = Planar2R()
#: figures that are not Matplotlib figures (an animated GIF's bytes)
NOT_A_FIGURE = {"arm_gif"}
MODULES = {"timeseries", "cartesian", "interaction", "learning", "lyapunov", "tracking", "vision"}


@pytest.fixture(scope="module")
def run():
    law = PDGravityCompensation(ROBOT, Kp=np.diag([100.0, 100.0]), Kd=np.diag([20.0, 20.0]),
                                q_d=[1.0, 0.5])
    return simulate(ROBOT, law, 0.3, q0=[0.0, 0.0], dt=2e-3, backend="numpy")


def test_every_figure_function_takes_ax():
    names = [n for n in rplot.__all__ if n.startswith("plot_") and n not in NOT_A_FIGURE
             and getattr(rplot, n).__module__.rsplit(".", 1)[-1] in MODULES]
    assert len(names) >= 15
    missing = [n for n in names if "ax" not in inspect.signature(getattr(rplot, n)).parameters]
    assert not missing, f"no ax= parameter: {missing}"


def test_plot_result_on_given_axes(run):
    fig, axes = new_figure(3, 1)
    assert rplot.plot_result(run, ax=axes[:, 0]) is fig
    np.testing.assert_allclose(axes[0, 0].lines[0].get_ydata(), run.q[:, 0])
    np.testing.assert_allclose(axes[2, 0].lines[1].get_ydata(), run.tau[:, 1])
    assert len(fig.axes) == 3  # nothing added
    assert axes[0, 0].get_ylabel() == "joint position [rad]"
    assert axes[2, 0].get_ylabel() == "torque [N·m]"


def test_ax_of_the_wrong_count_or_with_fig_is_refused(run):
    fig, axes = new_figure(2, 1)
    with pytest.raises(ParameterError, match=r"^ax: expected 3 matplotlib Axes \(3 × 1"):
        rplot.plot_result(run, ax=axes[:, 0])
    with pytest.raises(ParameterError, match=r"^fig, ax: expected one of them"):
        rplot.plot_result(run, fig=fig, ax=list(axes[:, 0]) + [axes[0, 0]])
    with pytest.raises(ParameterError, match=r"^ax: expected 1 matplotlib Axes"):
        new_figure(1, 1, ax="not axes")


def test_torques_and_lyapunov_on_given_axes(run):
    fig, axes = new_figure(1, 2)
    assert rplot.plot_torques(run, ax=axes[0]) is fig
    np.testing.assert_allclose(axes[0, 1].lines[0].get_ydata(), run.tau[:, 1])
    trace = lyapunov_along(run)
    fig, axes = new_figure(2, 1)
    assert rplot.plot_lyapunov(trace, ax=axes[:, 0]) is fig
    np.testing.assert_allclose(axes[1, 0].lines[0].get_ydata(), trace.dV)


def test_cartesian_overview_on_four_axes():
    ref = Circle([1.3, 0.0], 0.5, omega=1.5)
    p0 = ref.evaluate(0.0)[0]
    # the elbow-down inverse kinematics of the unit-link arm
    c2 = (p0 @ p0 - 2.0) / 2.0
    q2 = np.arccos(c2)
    q1 = np.arctan2(p0[1], p0[0]) - np.arctan2(np.sin(q2), 1.0 + c2)
    law = CartesianFeedbackLinearization(ROBOT, 100.0, 20.0, ref)
    res = simulate(ROBOT, law, 0.2, [q1, q2], dt=5e-3, backend="numpy")
    fig, axes = new_figure(2, 2)
    assert rplot.plot_cartesian(res, ax=axes) is fig
    np.testing.assert_allclose(axes[0, 0].lines[1].get_xydata(), res.p)
    assert len(fig.axes) == 4


def test_the_servo_result_methods_take_ax_too():
    """The deprecated VisualServoResult.plot_* shims pass ax= on, like plot_servo_signals."""
    import warnings

    from roboctrl.report.vision import tour_section
    from roboctrl.vision.ibvs import VisualServoResult

    methods = [n for n in vars(VisualServoResult) if n.startswith("plot")]
    assert len(methods) == 3
    assert all("ax" in inspect.signature(getattr(VisualServoResult, n)).parameters for n in methods)
    servo, _ = tour_section(T=0.2, dt=0.05)
    fig, axes = new_figure(2, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        assert servo.plot_errors(ax=axes[:, 0]) is fig
    np.testing.assert_allclose(axes[0, 0].lines[0].get_ydata(), servo.e[:, 0])
    np.testing.assert_allclose(axes[1, 0].lines[5].get_ydata(), servo.twist[:, 5])
    assert len(fig.axes) == 2
