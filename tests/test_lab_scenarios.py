"""Scenario and sweep files of the lab: [control], [actuator], [sensor], [joint_limits],
[robot.friction], [nominal.friction]; key-path errors; hardware sweep axes; per-member
noise streams in a sweep."""

import pathlib
import tomllib

import numpy as np
import pytest

from roboctrl.control import PDGravityCompensation
from roboctrl.models import FrictionModel, Planar2R
from roboctrl.scenario import ScenarioError, build_scenario
from roboctrl.scenario.sweep import load_sweep
from roboctrl.simulation import Actuator, Sensor
from roboctrl.study import sweep

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"
BASE = tomllib.loads((EXAMPLES / "lab_pd_gravity_compensation.toml").read_text())


def _with(**sections):
    spec = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    spec["robot"] = dict(BASE["robot"])
    for path, value in sections.items():
        section, _, key = path.partition("__")
        if value is None:
            spec.get(section, {}).pop(key, None) if key else spec.pop(section, None)
        elif key:
            spec.setdefault(section, {})[key] = value
        else:
            spec[section] = value
    return spec


def test_the_lab_example_builds_what_it_says():
    sc = build_scenario(BASE, EXAMPLES)
    assert isinstance(sc.robot, FrictionModel) and type(sc.nominal) is Planar2R  # friction = false
    sim = sc.simulation
    assert sim["control_period"] == 0.01
    assert isinstance(sim["actuator"], Actuator) and isinstance(sim["sensor"], Sensor)
    res = sc.run()
    assert np.all(np.abs(res.tau) <= [40.0, 15.0])
    step = 2 * np.pi / 4096
    np.testing.assert_allclose(res.q_measured / step, np.round(res.q_measured / step),
                               atol=1e-6)
    # the unmodelled Coulomb friction leaves a steady error below F_c / K_P per joint
    e = np.abs(res.q[-1] - [0.7854, 0.5236])
    assert np.all(e < np.array([1.0, 0.5]) / 100.0 + 2 * step) and e.max() > 1e-4


def test_nominal_friction():
    robot_only = _with(nominal=None)
    sc = build_scenario(robot_only, EXAMPLES)
    assert sc.nominal is sc.robot  # the law's model keeps the robot's friction
    own = build_scenario(_with(nominal={"m": [1.2, 1.0], "friction": {"coulomb": 0.3}}),
                         EXAMPLES)
    assert isinstance(own.nominal, FrictionModel) and own.nominal.law.coulomb == 0.3
    assert own.nominal.base.m == (1.2, 1.0) and own.robot.law.coulomb == (1.0, 0.5)


@pytest.mark.parametrize("change, message", [
    ({"control__period": -0.01}, r"^control\.period: expected a positive number"),
    ({"control__period": 0.0015}, r"^control\.period: expected a positive integer multiple "
                                  r"of dt"),
    ({"control__delay": 1.5}, r"^control\.delay: expected an integer"),
    ({"control__rate": 1.0}, r"^control\.rate: unknown key; expected some of \['delay', "),
    ({"actuator__torque_limit": -1.0}, r"^actuator\.torque_limit: expected positive"),
    ({"actuator__torque_limit": [1.0, 2.0, 3.0]}, r"^actuator\.torque_limit: expected 2 "
                                                  r"values \(one per joint\), got 3"),
    ({"actuator__torque_limit": "big"}, r"^actuator\.torque_limit: expected a number or a "
                                        r"list of 2 numbers"),
    ({"sensor__counts_per_rev": None, "sensor__resolution": 0.0},
     r"^sensor\.resolution: expected positive"),
    ({"sensor__velocity": "magic"}, r"^sensor\.velocity: expected one of"),
    ({"sensor__velocity": "filtered", "sensor__cutoff": 80.0},
     r"^sensor\.cutoff: expected below the Nyquist frequency"),
    ({"sensor__seed": -3}, r"^sensor\.seed: expected a non-negative integer"),
    ({"joint_limits": {"lower": [1.0, 1.0], "upper": [0.0, 0.0]}},
     r"^joint_limits\.lower: expected below upper"),
    ({"robot__friction": {"coulomb": -1.0}},
     r"^robot\.friction\.coulomb: expected non-negative"),
    ({"robot__friction": {"coulomb": [1.0, 2.0, 3.0]}},
     r"^robot\.friction\.coulomb: expected 2 values \(one per joint\)"),
    ({"robot__friction": {"smoothing": 0.0}}, r"^robot\.friction\.smoothing: expected positive"),
    ({"robot__friction": {"sticky": 1.0}}, r"^robot\.friction\.sticky: unknown key"),
    ({"robot__friction": 2.0}, r"^robot\.friction: expected a table"),
    ({"nominal": {"friction": True}}, r"^nominal\.friction: expected a table"),
    ({"nominal": {"friction": {"coulomb": "x"}}}, r"^nominal\.friction\.coulomb: expected"),
    ({"simulation__method": "adaptive"}, r"^simulation\.method: the sampled controller"),
])
def test_key_path_errors(change, message):
    with pytest.raises(ScenarioError, match=message):
        build_scenario(_with(**change), EXAMPLES)


def test_the_lab_examples_are_scenarios_the_cli_runs(tmp_path, capsys):
    """roboctrl simulate on a lab file prints the seconds the actuator clipped, per joint
    (and a file without [actuator] does not)."""
    import json

    from roboctrl.cli.main import main

    names = {p.name for p in EXAMPLES.glob("lab_*.toml")}
    assert {"lab_pd_gravity_compensation.toml", "lab_pid_anti_windup.toml",
            "lab_sweep_sample_rate.toml"} <= names
    text = (EXAMPLES / "lab_pd_gravity_compensation.toml").read_text().replace(
        "t_final = 3.0", "t_final = 0.5\nbackend = \"numpy\"")
    f = tmp_path / "lab.toml"
    f.write_text(text)
    assert main(["simulate", str(f), "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)["saturated_time"]
    expected = build_scenario(tomllib.loads(text), tmp_path).run().saturated_time
    assert len(printed) == 2 and printed[0] > 0.0
    np.testing.assert_allclose(printed, expected, rtol=0, atol=0)
    assert main(["simulate", str(f)]) == 0
    assert f"saturated_time: {printed[0]:.6g}, {printed[1]:.6g} s" in capsys.readouterr().out
    f.write_text(text.replace("[actuator]\ntorque_limit = [40.0, 15.0]\n", ""))
    assert main(["simulate", str(f), "--json"]) == 0
    assert "saturated_time" not in json.loads(capsys.readouterr().out)


def test_sweep_over_the_sample_rate_and_the_torque_limit():
    """The shipped sweep: a fast controller settles, a slow one does not; the swept torque
    limit is the peak torque."""
    sc, kw, _ = load_sweep(EXAMPLES / "lab_sweep_sample_rate.toml")
    kw["hardware"] = {"control_period": [0.001, 0.02], "torque_limit": [20.0]}
    res = sweep(sc.robot, sc.law, **kw).frame
    assert res["converged"].tolist() == [True, False]
    np.testing.assert_allclose(res["peak_torque"], 20.0)


def test_hardware_axis_errors(tmp_path):
    text = (EXAMPLES / "lab_sweep_sample_rate.toml").read_text()
    bad = tmp_path / "s.toml"
    bad.write_text(text.replace("control_period = [", "sample_rate = ["))
    with pytest.raises(ScenarioError, match=r"^sweep\.hardware\.sample_rate: unknown hardware "
                                            r"axis"):
        load_sweep(bad)
    bad.write_text(text.replace("control_period = [0.001,", "control_period = [0.0015,"))
    with pytest.raises(ScenarioError, match=r"^sweep\.hardware\.control_period: the grid "
                                            r"gives 0.0015, which is rejected"):
        load_sweep(bad)


def test_noisy_sweep_members_get_independent_reproducible_noise():
    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=100.0, Kd=20.0, q_d=[0.5, 0.2])
    kw = dict(gains={"Kp": [100.0, 100.0, 100.0]}, t_final=0.3, q0=[0.0, 0.0], dt=1e-3,
              control_period=2e-3, sensor=Sensor(noise_std=1e-3, seed=7),
              metrics=["final_error", "rms_error"])
    a = sweep(robot, law, **kw, chunk_size=3).frame
    b = sweep(robot, law, **kw, chunk_size=1).frame
    np.testing.assert_array_equal(a["final_error"], b["final_error"])  # chunking-free
    assert len(set(a["final_error"])) == 3  # same gains, different noise streams


def test_a_law_with_its_own_limit_follows_the_swept_actuator():
    from roboctrl.control import PID
    from roboctrl.models import CartesianRobot
    from roboctrl.study import prepare

    robot = CartesianRobot(m=(1.0,))
    law = PID(100.0, 400.0, 20.0, [1.0], torque_limit=10.0, anti_windup="clamping")
    spec = prepare(robot, law, hardware={"torque_limit": [5.0, 10.0]}, t_final=0.5, q0=[0.0],
                   actuator=Actuator(torque_limit=10.0), metrics=["peak_torque"])
    var = spec.variables[0]
    for limit in (5.0, 20.0):
        hw = spec.build_hardware({var: limit})
        assert float(hw["actuator"].torque_limit) == limit
        built = spec.build_law([{}], spec.law_overrides(hw))
        np.testing.assert_array_equal(built.torque_limit, [limit])
        assert built.anti_windup == "clamping"
    res = sweep(robot, law, hardware={"torque_limit": [5.0, 10.0]}, t_final=0.5, q0=[0.0],
                actuator=Actuator(torque_limit=10.0), metrics=["peak_torque"]).frame
    np.testing.assert_allclose(res["peak_torque"], [5.0, 10.0])


def test_perturbations_of_a_robot_with_friction():
    """The sweep names the wrapped model's parameters (m2) and keeps the friction."""
    from roboctrl.models import with_friction
    from roboctrl.study import prepare

    robot = with_friction(Planar2R(), coulomb=0.5)
    law = PDGravityCompensation(Planar2R(), 100.0, 20.0, [0.5, 0.2])
    spec = prepare(robot, law, perturbations={"m2": [0.8, 1.2]}, t_final=1.0, q0=[0.0, 0.0],
                   metrics=["final_error"])
    moved = spec.build_robot({spec.variables[0]: 1.2})
    assert isinstance(moved, FrictionModel) and moved.m == (1.0, 1.2)
    assert moved.law == robot.law


def test_the_sweep_heatmap_axes_carry_units(tmp_path, monkeypatch, capsys):
    """control_period [s] × torque_limit [N·m], the colour bar final_error [rad]."""
    from matplotlib.figure import Figure

    from roboctrl.cli.main import main

    labels = {}

    def record(fig, path, **kw):
        if pathlib.Path(path).name == "heatmap.png":
            labels.update(x=fig.axes[0].get_xlabel(), y=fig.axes[0].get_ylabel(),
                          bar=fig.axes[-1].get_ylabel())

    monkeypatch.setattr(Figure, "savefig", record)
    text = (EXAMPLES / "lab_sweep_sample_rate.toml").read_text()
    text = text.replace("t_final = 3.0", "t_final = 0.2").replace(
        "control_period = [0.001, 0.005, 0.01, 0.02, 0.04]", "control_period = [0.001, 0.01]")
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["sweep", str(f), "--out", str(tmp_path / "out")]) == 0
    capsys.readouterr()
    assert labels == {"x": "control_period [s]", "y": "torque_limit [N·m]",
                      "bar": "final_error [rad]"}
