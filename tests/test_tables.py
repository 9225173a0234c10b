"""A run as tables: its short repr, its HTML summary, a batch as a DataFrame and as an
xarray Dataset (roboctrl.simulation.tables)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from roboctrl import simulate
from roboctrl.control import PD, PDGravityCompensation
from roboctrl.models import CartesianRobot, Planar2R


class ZeroTorque:
    """A law without a reference (the protocol's four members)."""

    state_size = 0

    def initial_state(self):
        return np.zeros(0)

    def torque(self, t, q, dq, z):
        return np.zeros_like(q)

    def state_derivative(self, t, q, dq, z):
        return np.zeros(np.shape(q)[:-1] + (0,))


ROBOT = Planar2R()
LAW = PDGravityCompensation(ROBOT, Kp=np.diag([100.0, 100.0]), Kd=np.diag([20.0, 20.0]),
                            q_d=[1.0, 0.5])
Q0 = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, -0.1]])


@pytest.fixture(scope="module")
def single():
    return simulate(ROBOT, LAW, 0.3, q0=[0.0, 0.0], dt=2e-3, backend="numpy")


@pytest.fixture(scope="module")
def batch():
    return simulate(ROBOT, LAW, 0.3, q0=Q0, dt=2e-3, backend="numpy")


def _value(text, key):
    m = re.search(re.escape(key) + r"=([-0-9.e+]+) ([^,)]+)", text)
    assert m, text
    return float(m.group(1)), m.group(2)


def test_repr_is_a_short_summary_with_units(single):
    text = repr(single)
    assert len(text) < 400 and "array" not in text and "\n" not in text
    assert "law=PDGravityCompensation" in text and "robot=Planar2R" in text
    final, unit = _value(text, "final ‖e‖")
    # independently: the error norm at the last sample
    assert unit == "rad"
    assert final == pytest.approx(np.linalg.norm(np.array([1.0, 0.5]) - single.q[-1]), rel=1e-3)
    peak, unit = _value(text, "peak |τ|")
    assert unit == "N·m" and peak == pytest.approx(np.abs(single.tau).max(), rel=1e-3)
    assert "duration=0.3 s" in text and "batch=single run" in text


def test_html_summary_is_a_table_not_arrays(single, batch):
    html = batch._repr_html_()
    assert html.count("<tr>") == 9 and "PDGravityCompensation" in html and " rad" in html
    assert "(3,) (3 members)" in html and "worst member" in html and "[[" not in html
    worst = np.linalg.norm(np.array([1.0, 0.5]) - batch.q[-1], axis=-1).max()
    assert f"{worst:.4g} rad" in html


def test_summary_only_and_a_law_without_reference():
    s = simulate(ROBOT, LAW, 0.1, q0=Q0, dt=2e-3, summary_only=True, backend="numpy")
    assert "SimulationSummary(" in repr(s) and _value(repr(s), "final ‖e‖")[1] == "rad"
    free = simulate(ROBOT, ZeroTorque(), 0.02, [0.1, 0.0], backend="numpy")
    assert "final ‖e‖=—" in repr(free) and "law=ZeroTorque" in repr(free)


def test_prismatic_units():
    robot = CartesianRobot(m=(1.0, 1.0), g0=9.81)
    res = simulate(robot, PD(10.0, 2.0, [0.1, 0.0]), 0.02, [0.0, 0.0], backend="numpy")
    assert _value(repr(res), "final ‖e‖")[1] == "m" and _value(repr(res), "peak |τ|")[1] == "N"
    assert res.to_xarray()["tau"].attrs["units"] == "N"


def test_batch_dataframe_has_the_member_column(single, batch):
    df = batch.to_dataframe()
    T = len(batch.t)
    assert list(df.columns[:4]) == ["member", "t", "q1", "q2"]
    assert df.shape[0] == 3 * T and sorted(set(df["member"])) == [0, 1, 2]
    one = df[df["member"] == 2]
    np.testing.assert_array_equal(one["q2"].to_numpy(), batch.q[:, 2, 1])
    np.testing.assert_array_equal(one["t"].to_numpy(), batch.t)
    np.testing.assert_array_equal(one["e1"].to_numpy(), batch.e[:, 2, 0])
    # a single run keeps the historical layout: t first, no member column
    assert list(single.to_dataframe().columns[:3]) == ["t", "q1", "q2"]
    # every column but the member index has its unit in attrs
    units = df.attrs["units"]
    assert set(units) == set(df.columns) - {"member"}
    assert (units["t"], units["q2"], units["dq1"], units["tau2"], units["e1"]) == (
        "s", "rad", "rad/s", "N·m", "rad")


def test_xarray_dims_include_the_batch(batch):
    ds = batch.to_xarray()
    assert ds["q"].dims == ("time", "member", "joint")
    assert ds.sizes["member"] == 3 and ds.sizes["time"] == len(batch.t)
    np.testing.assert_array_equal(ds["tau"].sel(member=1, joint=2).values, batch.tau[:, 1, 1])
    assert ds["q"].attrs["units"] == "rad" and ds["time"].attrs["units"] == "s"
    assert ds["diverged"].dims == ("member",) and ds.attrs["law"] == "PDGravityCompensation"
    # the batch's index survives the round trip through a DataFrame
    assert ds["q"].to_dataframe().index.names == ["time", "member", "joint"]


def test_a_batch_of_two_axes():
    q0 = np.zeros((2, 3, 2)) + 0.05 * np.arange(3)[None, :, None]
    res = simulate(ROBOT, LAW, 0.02, q0=q0, dt=2e-3, backend="numpy")
    ds = res.to_xarray()
    assert ds["q"].dims == ("time", "member_0", "member_1", "joint")
    df = res.to_dataframe()
    assert df.shape[0] == 6 * len(res.t)
    row = df[(df["member_0"] == 1) & (df["member_1"] == 2)]
    np.testing.assert_array_equal(row["q1"].to_numpy(), res.q[:, 1, 2, 0])


def test_measured_fields_are_exported_when_present(batch):
    fields = {f.name for f in dataclasses.fields(batch)}
    if "q_measured" not in fields:
        pytest.skip("this SimulationResult has no q_measured field")
    noisy = dataclasses.replace(batch, q_measured=batch.q + 1e-3)
    ds = noisy.to_xarray()
    np.testing.assert_allclose(ds["q_measured"].values, batch.q + 1e-3)
    assert "q_measured1" in noisy.to_dataframe().columns


def test_simulate_prints_units(capsys):
    from roboctrl.cli.main import main

    assert main(["simulate", "examples/pd.toml"]) == 0
    out = capsys.readouterr().out
    assert re.search(r"final_error: [-0-9.e+]+ rad\n", out), out
    assert re.search(r"peak_torque: [-0-9.e+]+ N·m\n", out) and re.search(r"wall_time: \S+ s\n", out)


def test_the_summary_tells_the_seconds_an_actuator_clipped():
    """Per joint, the worst member, from the stored torques (independently: the samples
    at the limit times dt); absent when nothing clipped."""
    from roboctrl import Actuator
    from roboctrl.simulation.tables import summary_rows

    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=30.0, Kd=10.0, q_d=[0.8, 0.0])
    res = simulate(robot, law, 0.5, [[0.0, 0.0], [0.3, 0.0]], dt=1e-3, backend="numpy",
                   actuator=Actuator(torque_limit=[20.0, 10.0]))
    rows = dict(summary_rows(res))
    at_limit = (np.abs(res.tau) >= np.array([20.0, 10.0]) - 1e-12).sum(axis=0) * 1e-3  # (B, n)
    cells = rows["saturated time per joint (worst member)"].split(", ")
    assert len(cells) == 2 and all(c.endswith(" s") for c in cells)
    assert at_limit.max(axis=0)[0] > 0.1
    np.testing.assert_allclose([float(c[:-2]) for c in cells], at_limit.max(axis=0), atol=2e-3)
    assert not any(k.startswith("saturated") for k, _ in summary_rows(
        simulate(robot, law, 0.1, [0.0, 0.0], dt=1e-3, backend="numpy")))
