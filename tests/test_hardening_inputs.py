"""Hostile and careless files on the command line: bounded before any work, one-line errors
naming the key path, exit 2 for bad input and 1 for a divergence only, outputs kept inside
the scenario's folder and never overwritten without --force."""

import json
import pathlib
import re
import time
import tomllib

import pytest

from roboctrl.cli.main import MAX_MESSAGE, main

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"
BASE = ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 10.0\nKd = 5.0\nq_d = [0.1, 0.2]\n"
        "[simulation]\nt_final = 0.02\nq0 = [0.0, 0.0]\n")


def run(tmp_path, capsys, text, *argv, command="simulate", name="f.toml"):
    """Run ``roboctrl COMMAND FILE ARGV`` on ``text``: (status, stdout, stderr, seconds)."""
    f = tmp_path / name
    f.write_text(text)
    start = time.perf_counter()
    status = main([command, str(f), *argv])
    seconds = time.perf_counter() - start
    out, err = capsys.readouterr()
    if status:
        assert err.count("\n") == 1 and "Traceback" not in err, err
        assert len(err.rstrip("\n")) <= MAX_MESSAGE, len(err)
    return status, out, err, seconds


def refused(tmp_path, capsys, text, pattern, *argv, command="simulate", within=5.0):
    status, _, err, seconds = run(tmp_path, capsys, text, *argv, command=command)
    assert status == 2, err
    assert re.search(pattern, err), err
    assert seconds < within, seconds
    return err


# -- TOML: nesting, number range, number of digits ------------------------------------------
@pytest.mark.parametrize("value, pattern", [
    ("[" * 20 + "1" + "]" * 20, r"error: law\.Kp(\[0\])+: nested deeper than 16 levels"),
    ("[" * 400 + "]" * 400, r"error: law\.Kp(\[0\])+: nested deeper than 16 levels"),
    # inline tables: the parser itself recursed too deep (RecursionError, exit 1)
    ("{a = " * 400 + "1" + "}" * 400, r"error: law\.Kp: nested deeper than 16 levels"),
    ("9" * 400, r"error: law\.Kp: an integer of 400 digits; expected a number within "
     r"the float range"),                                                 # was OverflowError
    ("[1, " + "9" * 5000 + "]", r"error: law\.Kp: an integer of more than 4300 digits"),  # no key
    ("1e400", r"error: law\.Kp: expected a number.*got inf"),
    ("'100'", r"error: law\.Kp: expected a number, a list of numbers or a matrix, got a string "
     r"'100'"),                                                           # was accepted as 100
    ("true", r"error: law\.Kp: expected a number.*got true/false True"),
])
def test_bad_numbers_and_nesting_name_the_key(value, pattern, tmp_path, capsys):
    refused(tmp_path, capsys, BASE.replace("Kp = 10.0", f"Kp = {value}"), pattern)


def test_a_string_for_a_number_is_refused_by_the_api_too():
    from roboctrl.control import PD
    from roboctrl.errors import DimensionError

    with pytest.raises(DimensionError, match=r"Kp: expected numbers, got a string '100'"):
        PD(Kp="100", Kd=1.0, q_d=[0.0, 0.0])
    with pytest.raises(DimensionError, match=r"q_d: expected numbers"):
        PD(Kp=1.0, Kd=1.0, q_d=["1", "2"])


@pytest.mark.parametrize("key, value, pattern", [
    ("t_final", "1" * 30, r"simulation: t_final = 1\.11111e\+29 s at dt = 0\.001 s: .* over "
     r"memory_budget = 2 GiB"),
    ("t_final", "'100'", r"simulation\.t_final: expected a finite number, got '100'"),
    ("t_final", "nan", r"simulation\.t_final: expected a finite number, got nan"),
    ("dt", "1e-12", r"simulation: t_final = 0\.02 s at dt = 1e-12 s: 2e\+10 steps"),
    ("memory_budget", "1e3", r"simulation: .* over memory_budget = 1000 B"),
    ("memory_budget", "-1.0", r"simulation\.memory_budget: expected a positive number"),
    ("record_every", "0", r"simulation\.record_every: expected a positive number"),
])
def test_simulation_values_are_bounded(key, value, pattern, tmp_path, capsys):
    text = BASE if key == "t_final" else BASE.replace("t_final = 0.02", f"t_final = 0.02\n{key} = 1")
    text = re.sub(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
    refused(tmp_path, capsys, text, pattern)


def test_the_memory_budget_is_the_api_one_and_overridable(tmp_path, capsys):
    """The CLI's own cap (5e6 steps, t_final ≤ 3600 s) is gone: the check is simulate()'s
    memory budget, before anything is built, and simulation.memory_budget raises it."""
    long = BASE.replace("t_final = 0.02", "t_final = 5000.0\ndt = 1e-4")
    refused(tmp_path, capsys, long, r"simulation: t_final = 5000 s at dt = 0\.0001 s: 5e\+07 "
            r"steps, .* need 2\.61 GiB, over memory_budget = 2 GiB")
    from roboctrl import simulate
    from roboctrl.errors import ParameterError
    from roboctrl.scenario import build_scenario

    sc = build_scenario(tomllib.loads(long + "memory_budget = 3e9\n"))  # builds: within 3 GB
    assert sc.simulation["memory_budget"] == 3e9
    with pytest.raises(ParameterError, match=r"over memory_budget = 2 GiB"):  # the API: same
        simulate(sc.robot, sc.law, 5000.0, [0.0, 0.0], dt=1e-4)


def test_a_file_over_one_mebibyte_is_refused_before_parsing(tmp_path, capsys):
    big = BASE + "# " + "x" * (2**20) + "\n"
    refused(tmp_path, capsys, big, r"f\.toml: \d+ bytes; expected a file of at most 1 MiB")


# -- lengths against robot.n before any gain is built ------------------------------------------
N = ", ".join(["0.0"] * 10_000)


@pytest.mark.parametrize("law", ["PD", "PID", "PDGravityCompensation", "IterativeLearning"])
def test_ten_thousand_set_points_on_two_joints_fail_fast(law, tmp_path, capsys):
    """PD took n = 10 000 from q_d and built 10⁴×10⁴ gains (minutes, GB) before the robot's
    n = 2 was compared."""
    extra = {"PID": "Ki = 1.0\n", "IterativeLearning": "gamma = 2.0\n"}.get(law, "")
    text = BASE.replace("type = 'PD'", f"type = '{law}'\n{extra}").replace(
        "q_d = [0.1, 0.2]", f"q_d = [{N}]")
    refused(tmp_path, capsys, text, r"error: law\.q_d: expected 2 values \(one per joint\), "
            r"got 10000", within=3.0)


def test_a_matrix_of_set_points_fails_fast(tmp_path, capsys):
    """IterativeLearning took n = np.size(q_d): 1000 rows of 2 built 2000×2000 gains (30 s)
    and 10 000 rows ran for minutes before the shape was refused."""
    rows = ", ".join(["[0.7854, 0.5236]"] * 10_000)
    text = BASE.replace("type = 'PD'", "type = 'IterativeLearning'\ngamma = 2.0").replace(
        "q_d = [0.1, 0.2]", f"q_d = [{rows}]")
    refused(tmp_path, capsys, text, r"law\.q_d: expected 2 values \(one per joint\), got a "
            r"matrix of 10000 rows", within=3.0)


@pytest.mark.parametrize("reference, pattern", [
    (f"type = 'constant'\nq_d = [{N}]", r"reference\.q_d: expected 2 values \(one per joint\)"),
    (f"type = 'quintic'\nq0 = [0.0, 0.0]\nqf = [{N}]\nT = 1.0", r"reference\.qf: expected 2"),
    ("type = 'waypoints'\ntimes = [0.0, 1.0]\npoints = [[0.0, 0.0], [" + N + "]]",
     r"reference\.points: expected 2 values"),
    ("type = 'expression'\nexpressions = [" + ", ".join(["'t'"] * 2000) + "]",
     r"reference\.expressions: expected 2 formulas \(one per joint\), got 2000"),
])
def test_reference_lengths_are_checked_before_it_is_built(reference, pattern, tmp_path, capsys):
    text = BASE.replace("type = 'PD'", "type = 'FeedbackLinearization'").replace(
        "q_d = [0.1, 0.2]\n", "") + f"[reference]\n{reference}\n"
    refused(tmp_path, capsys, text, pattern, within=3.0)


def test_a_task_space_path_has_at_most_six_formulas(tmp_path, capsys):
    text = (BASE.replace("type = 'PD'", "type = 'CartesianFeedbackLinearization'")
            .replace("q_d = [0.1, 0.2]\n", "").replace("q0 = [0.0, 0.0]", "q0 = [0.3, 1.2]")
            + "[reference]\ntype = 'expression'\nspace = 'task'\nexpressions = ["
            + ", ".join(["'1 + 0*t'"] * 50) + "]\n")
    refused(tmp_path, capsys, text, r"reference\.expressions: expected at most 6 formulas")


def test_pi_to_the_thousand_names_the_formula(tmp_path, capsys):
    text = BASE.replace("type = 'PD'", "type = 'FeedbackLinearization'").replace(
        "q_d = [0.1, 0.2]\n", "") + "[reference]\ntype = 'expression'\nexpressions = " \
        "['pi**1000', 't']\n"
    refused(tmp_path, capsys, text, r"error: reference\.expressions")  # was OverflowError


# -- messages: one line, elided ---------------------------------------------------------------
@pytest.mark.parametrize("text", [
    BASE.replace("type = 'PD'", "type = '" + "x" * 1_000_000 + "'"),
    BASE.replace("Kp = 10.0", "Kp = 10.0\n" + "k" * 100_000 + " = 1"),
    BASE.replace("model = '2r'", "model = '" + "y" * 900_000 + ".urdf'"),
    BASE.replace("Kp = 10.0", "Kp = [" + ", ".join(["1"] * 100_000) + "]"),
    BASE + "[output]\njson = '../" + "z" * 500_000 + "'\n",
])
def test_a_huge_value_is_never_echoed(text, tmp_path, capsys):
    status, _, err, _ = run(tmp_path, capsys, text)
    assert status == 2 and re.search(r"error: (law|robot|output)\.", err), err[:400]


# -- the exercise and force files --------------------------------------------------------------
TIME_SCALING = (EXAMPLES / "time_scaling.toml").read_text()


@pytest.mark.parametrize("samples", ["inf", "100000000000", "1.5", "'4001'", "1"])
def test_time_scaling_samples_are_bounded(samples, tmp_path, capsys):
    """inf was an OverflowError and 1e11 a 745 GiB MemoryError."""
    refused(tmp_path, capsys, TIME_SCALING + f"samples = {samples}\n",
            r"error: limits\.samples: expected an integer from 2 to 1000000", command="time-scaling")


@pytest.mark.parametrize("old, new, command, pattern", [
    ("tau_max = [60.0, 25.0]", "tau_max = [60.0, 25.0, 1.0]", "time-scaling",
     r"limits\.tau_max: expected 2 values"),
    ("tau_max = [60.0, 25.0]", "tau_max = '60'", "time-scaling", r"limits\.tau_max: expected a non-empty"),
    ("q = [0.0, 1.5708]", f"q = [{N}]", "contact-force", r"contact\.q: expected 2 values"),
    ("direction = [0.0, -1.0]", f"direction = [{N}]", "contact-force",
     r"contact\.direction: expected at most 6"),
    ("l = [1.0, 0.8, 0.6]", f"l = [{', '.join(['1.0'] * 5000)}]", "redundancy",
     r"robot\.l: expected at most 64 links"),
    ("q = [0.3, 0.6, 0.9]", "q = [0.3, 0.6]", "redundancy", r"redundancy\.q: expected 3 values"),
    ('primary = { task = "position", target = [0.1, 0.0] }', "primary = 3", "redundancy",
     r"redundancy\.primary: expected a table"),
])
def test_exercise_files_check_their_lists(old, new, command, pattern, tmp_path, capsys):
    example = {"time-scaling": "time_scaling.toml", "contact-force": "contact_force.toml",
               "redundancy": "redundancy_3r.toml"}[command]
    text = (EXAMPLES / example).read_text()
    assert old in text
    refused(tmp_path, capsys, text.replace(old, new), pattern, command=command)


FORCE = (EXAMPLES / "force_pi.toml").read_text()


@pytest.mark.parametrize("old, new, pattern", [
    ('type = "mass_spring"', "type = {a = 1}", r"plant\.type: expected one of \['mass_spring', "
     r"'two_mass'\], got \{'a': 1\}"),                                   # was TypeError: unhashable
    ('type = "mass_spring"', "type = [1]", r"plant\.type: expected one of"),
    ('type = "PI"', "type = {b = 2}", r"controller\.type: expected one of \['P', 'PI'\]"),
    ("t_final = 5.0", "t_final = " + "1" * 30, r"analysis\.t_final: expected a positive number "
     r"of at most 1e\+06 s"),
    ("Ki = 20.0", "Ki = '" + "K" * 1000 + "'", r"controller\.Ki: expected a number or a symbol "
     r"name \(at most 40 characters\)"),
])
def test_force_file_types(old, new, pattern, tmp_path, capsys):
    refused(tmp_path, capsys, FORCE.replace(old, new), pattern, command="analyse-force")


ROBOT_RP = (EXAMPLES / "robot_rp.toml").read_text()


@pytest.mark.parametrize("old, new, pattern", [
    ('gravity = [0.0, "g0", 0.0]', 'gravity = [[0.0], "g0", 0.0]',
     r"gravity\[0\]: expected a number or a symbol name"),                # was AttributeError
    ('gravity = [0.0, "g0", 0.0]', "gravity = 9.81", r"gravity: expected 3 components"),
    ('inertia = ["I2", "I2", 0.0]', "inertia = [[0.0], []]",                # ZeroDivisionError
     r"link\[1\]\.inertia: expected 3 principal moments or a 3×3 tensor"),
    ('inertia = ["I2", "I2", 0.0]', "inertia = [[1, 0, 0], [0, 1], [0, 0, 1]]",
     r"link\[1\]\.inertia\[1\]: expected 3 entries"),
    ("a = 0.0\nalpha = -1.5707963267948966", "a = [1.0, 2.0]\nalpha = 0.0",
     r"dh\[0\]\.a: expected a number or a symbol name"),
    ('mass = "m1"', "mass = '" + "m" * 5000 + "'", r"link\[0\]\.mass: expected a number or a "
     r"symbol name \(at most 40"),
    ("[[dh]]\ntype = \"R\"", "[[dh]]\ntype = {x = 1}", r"dh\[0\]\.type: expected \"R\" or \"P\""),
])
def test_robot_file_values_name_the_key(old, new, pattern, tmp_path, capsys):
    assert old in ROBOT_RP
    refused(tmp_path, capsys, ROBOT_RP.replace(old, new, 1), pattern, command="derive")


def test_a_robot_file_has_at_most_six_joints(tmp_path, capsys):
    text = "".join("[[dh]]\ntype = 'R'\na = 1.0\n" for _ in range(50))
    refused(tmp_path, capsys, text, r"error: dh: expected at most 6 \[\[dh\]\] rows, got 50",
            command="derive")


# -- outputs: inside the folder, never overwritten without --force ------------------------------
@pytest.mark.parametrize("path", ["/tmp/roboctrl-abs.json", "../escape.json", "a/../../b.json",
                                  ""])
def test_outputs_stay_inside_the_scenario_folder(path, tmp_path, capsys):
    (tmp_path / "sub").mkdir()
    f = tmp_path / "sub" / "s.toml"
    f.write_text(BASE + f"[output]\njson = {json.dumps(path)}\n")
    assert main(["simulate", str(f)]) == 2
    err = capsys.readouterr().err
    assert re.search(r"error: output\.json: expected a relative path inside .*sub.* \(no "
                     r"absolute path, no '\.\.'\)", err), err
    assert not (tmp_path / "escape.json").exists() and not (tmp_path / "b.json").exists()


def test_an_output_through_a_symbolic_link_out_of_the_folder_is_refused(tmp_path, capsys):
    (tmp_path / "sub").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "sub" / "link").symlink_to(tmp_path / "elsewhere")
    f = tmp_path / "sub" / "s.toml"
    f.write_text(BASE + "[output]\njson = 'link/run.json'\n")
    assert main(["simulate", str(f)]) == 2
    assert "leads outside" in capsys.readouterr().err
    assert not (tmp_path / "elsewhere" / "run.json").exists()


def test_existing_outputs_need_force_and_out_moves_them(tmp_path, capsys):
    text = BASE + "[output]\njson = 'out/run.json'\ncsv = 'out/run.csv'\n"
    status, out, _, _ = run(tmp_path, capsys, text)
    assert status == 0 and (tmp_path / "out" / "run.json").is_file()
    (tmp_path / "out" / "run.json").write_text("keep me")
    status, out, err, _ = run(tmp_path, capsys, text)
    assert status == 2 and re.search(r"output\.json: '.*run\.json' exists; pass --force to "
                                     r"overwrite it \(or --out DIR", err), err
    assert (tmp_path / "out" / "run.json").read_text() == "keep me"
    status, *_ = run(tmp_path, capsys, text, "--force")
    assert status == 0 and json.loads((tmp_path / "out" / "run.json").read_text())["final_error"]
    status, *_ = run(tmp_path, capsys, text, "--out", str(tmp_path / "other"))
    assert status == 0 and (tmp_path / "other" / "out" / "run.csv").is_file()
    # --plot is an explicit path: anywhere, but not over a file without --force
    png = tmp_path / "p.png"
    png.write_text("x")
    status, _, err, _ = run(tmp_path, capsys, BASE, "--plot", str(png))
    assert status == 2 and "--plot: " in err and "--force" in err


def test_the_overwrite_check_comes_before_the_run(tmp_path, capsys):
    """A long run must not be simulated only to be refused at the end."""
    text = BASE.replace("t_final = 0.02", "t_final = 3000.0\ndt = 0.001") + \
        "[output]\njson = 'run.json'\n"
    (tmp_path / "run.json").write_text("{}")
    refused(tmp_path, capsys, text, r"output\.json: .* exists", within=3.0)


def test_lyapunov_plot_and_sweep_need_force(tmp_path, capsys):
    png = tmp_path / "v.png"
    png.write_text("x")
    assert main(["lyapunov", str(EXAMPLES / "paden_panja.toml"), "--plot", str(png)]) == 2
    assert re.search(r"--plot: .*v\.png' exists; pass --force", capsys.readouterr().err)
    sweep = BASE.replace("[robot]", "[robot]", 1) + "[sweep.gains]\nKp = [5.0, 10.0]\n"
    f = tmp_path / "s.toml"
    f.write_text(sweep)
    out = tmp_path / "sw"
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    assert (out / "samples.csv").is_file()
    capsys.readouterr()
    assert main(["sweep", str(f), "--out", str(out)]) == 2
    assert re.search(r"--out: .*samples\.csv' exists; pass --force", capsys.readouterr().err)
    assert main(["sweep", str(f), "--out", str(out), "--force"]) == 0


# -- exit status 1 for a divergence, with the partial outputs ---------------------------------
def test_a_divergence_exits_1_and_writes_the_partial_run(tmp_path, capsys):
    text = ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1e4\nKd = 1e-6\nq_d = [1, 1]\n"
            "[simulation]\nt_final = 5\nq0 = [0, 0]\ndt = 0.05\ntorque_bound = 1e5\n"
            "[output]\ncsv = 'div.csv'\njson = 'div.json'\n")
    status, out, err, _ = run(tmp_path, capsys, text)
    assert status == 1 and re.search(r"^roboctrl simulate: simulation diverged at t = ", err)
    assert "(the run up to the divergence)" in out
    summary = json.loads((tmp_path / "div.json").read_text())          # strict JSON (no NaN)
    assert summary["t_diverged"] < 5 and summary["diverged"].startswith("simulation diverged")
    rows = (tmp_path / "div.csv").read_text().strip().splitlines()
    assert 1 < len(rows) < 5 / 0.05                                      # the part that ran


# -- found by tests/test_fuzz_scenarios.py ------------------------------------------------------
@pytest.mark.parametrize("T, qf, pattern", [
    # T**k overflowed (OverflowError at run time) or vanished (ZeroDivisionError): the
    # polynomial refuses the duration, named by its key
    ("2e300", "1.2", r"reference\.T: expected a duration between 1e-30 and 1e\+30 s, got 2e\+300"),
    ("1e-300", "1.2", r"reference\.T: expected a duration between 1e-30 and 1e\+30 s, got 1e-300"),
])
def test_a_reference_is_probed_over_the_run(T, qf, pattern, tmp_path, capsys):
    text = BASE.replace("type = 'PD'", "type = 'PadenPanja'").replace("q_d = [0.1, 0.2]\n", "") \
        + f"[reference]\ntype = 'quintic'\nq0 = [0.0, 0.0]\nqf = [{qf}, -0.8]\nT = {T}\n"
    refused(tmp_path, capsys, text, pattern)


SWEEP = BASE + "[sweep]\nsamples = 2\n[sweep.gains]\nKp = [5.0, 10.0]\n[sweep.perturbations]\n"


@pytest.mark.parametrize("line, pattern", [
    ("m2 = {dist = {a = 1}}", r"sweep\.perturbations\.m2\.dist: expected the name of a "
     r"distribution"),                                       # TypeError: unhashable type
    ("m2 = {dist = 'normal', mean = 1.0, std = 0.1, low = 'x'}",
     r"sweep\.perturbations\.m2: .*could not convert string to float"),      # no key path
    ("'.I' = {dist = 'relative', fraction = 0.2}", r'sweep\.perturbations\."\.I": expected the '
     r"name of a gain or a parameter"),                       # the key path was not quoted
])
def test_sweep_variables_name_their_key(line, pattern, tmp_path, capsys):
    refused(tmp_path, capsys, SWEEP + line + "\n", pattern, "--out", str(tmp_path / "o"),
            command="sweep")


def test_huge_link_lengths_and_durations(tmp_path, capsys):
    text = (EXAMPLES / "redundancy_3r.toml").read_text().replace("l = [1.0, 0.8, 0.6]",
                                                                 "l = [1.0, 0.8, 6e299]")
    refused(tmp_path, capsys, text, r"robot: a value is out of the float range \(OverflowError",
            command="redundancy")                             # PlanarArm: l**2 overflowed
    assert main(["jerk", "1e308", "--v-max", "1e-308"]) == 2   # printed T = inf, exit 0
    assert "delta: the shortest duration overflows" in capsys.readouterr().err


def test_a_folder_or_a_device_is_not_a_scenario(tmp_path, capsys):
    assert main(["simulate", str(tmp_path)]) == 2
    assert "a folder, not a TOML file" in capsys.readouterr().err
    assert main(["check", "/dev/null"]) == 2
    assert "/dev/null: not a regular file" in capsys.readouterr().err


@pytest.mark.parametrize("robot, pattern", [
    ("l = [1e300, 1.0]", r"robot: its dynamics at q = 0 fail: a value is out of the float range"),
    ("m = [1e300, 1e300]", r"robot: its dynamics are not finite at q = 0"),  # diverged at 1 ms
])
def test_a_robot_of_unphysical_size_is_refused_at_build(robot, pattern, tmp_path, capsys):
    """Planar2R(l1 = 1e300) built, then its coefficients (l1**2) raised OverflowError in
    the first step of a PD run: a traceback."""
    refused(tmp_path, capsys, BASE.replace("model = '2r'", f"model = '2r'\n{robot}"), pattern)
    refused(tmp_path, capsys, BASE + "[nominal]\nscale = 1e300\n", r"nominal: its dynamics")


def test_a_sweep_whose_draws_overflow_is_bad_input(tmp_path, capsys):
    """A drawn link length of 1e300 raised OverflowError out of sweep(): a traceback."""
    line = "l1 = {dist = 'normal', mean = 1e300, std = 2e298, low = 9e299, high = 1.1e300}\n"
    refused(tmp_path, capsys, SWEEP + line, r"sweep: a run failed on its values: a value is out "
            r"of the float range", "--out", str(tmp_path / "o"), command="sweep", within=30.0)


def test_a_list_where_a_law_takes_a_number_is_not_a_batch_of_laws(tmp_path, capsys):
    """gamma = [1, 1, …] (200 000 entries) made a batch of 200 000 laws: ~1 GB, then
    outputs that need a single run."""
    text = (EXAMPLES / "iterative_learning_trial.toml").read_text().replace(
        "gamma = 2.0", "gamma = [" + ", ".join(["2.0"] * 200_000) + "]")
    refused(tmp_path, capsys, text, r"law\.gamma: a scenario runs one closed loop, got a batch "
            r"of 200000 laws")


def test_time_scaling_probes_its_reference(tmp_path, capsys):
    """A quintic of T = 1e300 overflowed inside the analysis: 'limits.a value is …'."""
    text = TIME_SCALING.replace("qf = [1.5708, -1.0]", "qf = [1.5708e300, -1e300]").replace(
        "T = 1.0", "T = 1e300")
    refused(tmp_path, capsys, text, r"error: reference\.T: expected a duration between 1e-30 "
            r"and 1e\+30 s, got 1e\+300", command="time-scaling")
    text = TIME_SCALING.replace("qf = [1.5708, -1.0]", "qf = [1.5708e300, -1e300]").replace(
        "T = 1.0", "T = 1e-10")  # a duration it accepts, accelerations beyond the float range
    refused(tmp_path, capsys, text, r"error: reference: ", command="time-scaling")
