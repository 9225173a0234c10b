"""The command line and scenario files: examples run, malformed files fail cleanly."""

import copy
import importlib.util
import pathlib
import re
import sys
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roboctrl.cli.main import build_parser, main
from roboctrl.scenario import ScenarioError, build_scenario, load_scenario

EXAMPLES = sorted((pathlib.Path(__file__).parent.parent / "examples").glob("*.toml"))
# simulation scenarios (sweep files also have a [law] table but run with `roboctrl sweep`)
SCENARIOS = [p for p in EXAMPLES
             if "[law]" in p.read_text() and "\n[sweep" not in "\n" + p.read_text()]


# Each example compiles its own loop (3–5 s on a cold cache): make test runs every example
# for 0.1 s on the NumPy backend (read, built, run, outputs written) and two as shipped; the
# slow tests run every one as shipped (compiled, its whole t_final). The laws' compiled loops
# are checked against the NumPy path in tests/test_compiled.py.
AS_SHIPPED = ("pd_gravity_compensation", "cartesian_circle")


def _short_numpy(text: str) -> str:
    text = re.sub(r"(?m)^t_final = .*$", "t_final = 0.1", text, count=1)
    return text.replace("[simulation]\n", '[simulation]\nbackend = "numpy"\n', 1)


@pytest.mark.parametrize("path, shipped", [
    pytest.param(p, shipped, id=f"{p.stem}-{'shipped' if shipped else 'numpy-0.1s'}",
                 marks=() if not shipped or p.stem in AS_SHIPPED else (pytest.mark.slow,))
    for p in SCENARIOS for shipped in (False, True)])
def test_every_example_scenario_runs(path, shipped, capsys, tmp_path, monkeypatch):
    # a copy: [output] paths are relative to the file, and the suite must not write into
    # the source tree (examples/out/)
    monkeypatch.chdir(tmp_path)
    copy_ = tmp_path / path.name
    text = path.read_text()
    copy_.write_text(text if shipped else _short_numpy(text))
    assert shipped or 'backend = "numpy"' in copy_.read_text()
    assert main(["simulate", str(copy_), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"final_error"' in out or '"peak_torque"' in out
    for written in re.findall(r'"(/[^"]+)"', out.split('"written"', 1)[-1].split("]")[0]):
        assert pathlib.Path(written).is_relative_to(tmp_path), written


def test_simulate_writes_outputs_and_summary_matches_library(tmp_path, capsys):
    src = (pathlib.Path(__file__).parent.parent / "examples" / "pd_gravity_compensation.toml")
    text = src.read_text() + '[output]\njson = "s.json"\nplot = "s.png"\ncsv = "s.csv"\n'
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["simulate", str(f)]) == 0
    for name in ("s.json", "s.png", "s.csv"):
        assert (tmp_path / name).stat().st_size > 0
    res = load_scenario(f).run()
    assert f"{float(res.final_error()):.6g}" in capsys.readouterr().out


def test_check_prints_verdict(capsys):
    path = next(p for p in SCENARIOS if p.stem == "pd_gravity_compensation")
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "PDGravityCompensation" in out and "satisfied" in out


BAD = [
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = [[1, 2], [3, 4]]\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n", r"law\.Kp: expected a symmetric 2×2 matrix"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\nfoo = 1\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n", r"law\.foo: unknown key for PD"),
    ("[robot]\nmodel = '2r'\nmass = 3\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n", r"robot\.mass: unknown key"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = -1\nq0 = [0, 0]\n", r"simulation\.t_final: expected a positive"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0, 0]\n", r"simulation\.q0: expected 2 values"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'Magic'\n[simulation]\nt_final = 1\nq0 = [0, 0]\n",
     r"law\.type: unknown law 'Magic'"),
    ("[robot]\nmodel = '2r'\nl = [1, -1]\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n", r"robot\.l: expected positive values"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'FeedbackLinearization'\nKp = 1\nKd = 1\n"
     "[reference]\ntype = 'expression'\nexpressions = ['sin(t)', '__import__(1)']\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n", r"reference\.expressions\[1\]: .*unknown function"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\n[simulation]\nt_final = 1\nq0 = [0, 0]\n",
     r"law\.Kp: missing"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\n[extra]\nx = 1\n", r"extra: unknown section"),
    ("[robot\nmodel = '2r'\n", r"invalid TOML"),
    # these named no key (simulate's own argument names) or were silently ignored:
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\nstate_bound = -1\n",
     r"simulation\.state_bound: expected a positive number"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\ndt = 2\n", r"simulation\.dt: expected at most t_final"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[reference]\ntype = 'constant'\nq_d = [1, 1]\n[simulation]\nt_final = 1\nq0 = [0, 0]\n",
     r"reference: law\.q_d is given as well"),
    ("[robot]\nmodel = '2r'\n[nominal]\nm = [1, 2]\nfoo = 1\n[law]\ntype = 'PDGravityCompensation'\n"
     "Kp = 1\nKd = 1\nq_d = [0, 0]\n[simulation]\nt_final = 1\nq0 = [0, 0]\n",
     r"nominal\.foo: unknown parameter"),
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\nrtol = 1e-3\n",
     r"simulation\.rtol: a tolerance of method = \"adaptive\""),         # was ignored
    ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\nq_d = [0, 0]\n"
     "[simulation]\nt_final = 1\nq0 = [0, 0]\nmethod = 'adaptive'\nbackend = 'compiled'\n",
     r"simulation\.backend: \"compiled\" runs fixed-step RK4"),
    ("[robot]\nmodel = '2r'\ng0 = 0.0\n[law]\ntype = 'ImpedanceControl'\nMd = 2.0\nDd = 60.0\n"
     "Kd = 200.0\np_d = [1.4, 0.3]\nenvironment = 'x'\n[simulation]\nt_final = 1\n"
     "q0 = [1.2, -1.7]\n", r"law\.environment: unknown key for ImpedanceControl \(give an "
     r"\[environment\] section\)"),                    # was law.ImpedanceControl: environment
    ("[robot]\nmodel = '2r'\n[nominal]\n\":\" = 'x'\n[law]\ntype = 'PD'\nKp = 1\nKd = 1\n"
     "q_d = [0, 0]\n[simulation]\nt_final = 1\nq0 = [0, 0]\n", r'nominal\.":": expected a number'),
]


@pytest.mark.parametrize("text, pattern", BAD)
def test_malformed_files_give_one_line_errors(text, pattern, tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    assert main(["simulate", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert re.search(pattern, err), err


def test_divergence_exits_1_with_time(tmp_path, capsys):
    f = tmp_path / "div.toml"
    f.write_text("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 1e4\nKd = 1e-6\nq_d = [1, 1]\n"
                 "[simulation]\nt_final = 5\nq0 = [0, 0]\ndt = 0.05\ntorque_bound = 1e5\n")
    assert main(["simulate", str(f)]) == 1
    assert re.search(r"diverged at t = [0-9.e+-]+ s", capsys.readouterr().err)


def _mutations(spec):
    """Paths of every leaf value in a parsed scenario."""
    out = []
    for sec, table in spec.items():
        for key in table:
            out.append((sec, key))
    return out


JUNK = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
    st.text(max_size=8), st.lists(st.floats(-1e3, 1e3), max_size=4),
    st.lists(st.lists(st.integers(-5, 5), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_mutated_examples_never_traceback(data):
    path = data.draw(st.sampled_from(SCENARIOS))
    spec = tomllib.loads(path.read_text())
    spec.pop("output", None)
    mutated = copy.deepcopy(spec)
    action = data.draw(st.sampled_from(["replace", "delete", "add", "section"]))
    sec, key = data.draw(st.sampled_from(_mutations(spec)))
    if action == "replace":
        value = data.draw(JUNK)
        if value is None:
            del mutated[sec][key]
        else:
            mutated[sec][key] = value
    elif action == "delete":
        del mutated[sec][key]
    elif action == "add":
        mutated[sec][data.draw(st.text(min_size=1, max_size=6))] = data.draw(JUNK)
    else:
        mutated[sec] = data.draw(JUNK)
    try:
        sc = build_scenario(mutated)
    except ScenarioError as exc:
        msg = str(exc)
        assert "\n" not in msg.strip()
        # bare, or quoted with escapes (TOML); a long one cut, saying its length
        key = r'([A-Za-z_][\w-]*…?|"(?:[^"\\]|\\.)*")( \(\d+ characters\))?'
        assert re.match(rf'^{key}(\.{key})*(\[\d+\])?: ', msg) \
            or msg.startswith("scenario:"), msg
        return
    # a mutation that stays valid must still build objects that run
    assert sc.law is not None and np.all(np.isfinite(sc.simulation["q0"]))


def test_help_is_complete(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert set(sub.choices) >= {"tour", "simulate", "check", "derive", "analyse-force", "sweep",
                                "time-scaling", "contact-force", "redundancy", "jerk",
                                "lyapunov"}
    for name, p in sub.choices.items():
        text = p.format_help()
        assert p.description and len(p.description) > 40, name
        for action in p._actions:
            if action.dest != "help":
                assert action.help, (name, action.dest)
        assert "usage:" in text
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    assert "tour" in capsys.readouterr().out


def test_derive_command(capsys):
    assert main(["derive", "2r", "--markdown"]) == 0
    out = capsys.readouterr().out
    assert "a_{2} = dc_{2} l_{1} m_{2}" in out
    assert main(["derive", "examples/robot_rp.toml", "--latex"]) == 0
    out = capsys.readouterr().out
    assert "m_{2}" in out and "q_{2}^{2}" in out  # the RP inertia grows with the extension


def test_derive_bad_robot_file(tmp_path, capsys):
    f = tmp_path / "r.toml"
    f.write_text("[[dh]]\ntype = 'R'\na = 1.0\nalpha = 0.0\nfoo = 2\n")
    assert main(["derive", str(f)]) == 2
    assert "dh[0].foo: unknown key" in capsys.readouterr().err


def test_redundancy_command(capsys):
    assert main(["redundancy", "examples/redundancy_3r.toml", "--markdown"]) == 0
    assert "null" in capsys.readouterr().out.lower()


def test_gif_of_a_robot_that_cannot_be_drawn_fails_cleanly(tmp_path, capsys):
    """arm_gif raised a bare TypeError, which the CLI let through as a traceback."""
    f = tmp_path / "c.toml"
    f.write_text("[robot]\nmodel = 'cartesian'\n[law]\ntype = 'PD'\nKp = 10.0\nKd = 5.0\n"
                 "q_d = [0.1, 0.2]\n[simulation]\nt_final = 0.02\nq0 = [0.0, 0.0]\n"
                 "[output]\ngif = 'a.gif'\n")
    assert main(["simulate", str(f)]) == 2
    assert "arm_gif: expected a planar arm with link_points(q)" in capsys.readouterr().err


SEGMENT = ("[robot]\nmodel = '2r'\n[law]\ntype = 'CartesianFeedbackLinearization'\nKp = 100.0\n"
           "Kd = 20.0\n[reference]\ntype = 'segment'\np0 = [1.0, 0.5]\npf = [1.2, 0.8]\n"
           "T = 1.0\ndegree = {}\n[simulation]\nt_final = 0.05\nq0 = [0.3, 1.2]\n")


def test_segment_degree_is_an_integer_key(tmp_path, capsys):
    """`degree = 5` used to reach Polynomial as 5.0 and fail with a bare TypeError text."""
    sc = build_scenario(tomllib.loads(SEGMENT.format(7)))
    assert sc.reference.degree == 7 and isinstance(sc.reference.degree, int)
    with pytest.raises(ScenarioError, match=r"reference\.degree: expected an integer, got 5.5"):
        build_scenario(tomllib.loads(SEGMENT.format(5.5)))
    f = tmp_path / "seg.toml"
    f.write_text(SEGMENT.format(5))
    assert main(["simulate", str(f)]) == 0


def test_jerk_and_lyapunov_commands(capsys, tmp_path):
    assert main(["jerk", "1.0", "--v-max", "1.0", "--a-max", "10", "--j-max", "100"]) == 0
    assert "T = 1.875 s (binding: velocity)" in capsys.readouterr().out  # 1.875 Δ / v_max
    assert main(["jerk", "2.0", "--j-max", "60", "--markdown"]) == 0
    assert "**T = 1.25992 s**" in capsys.readouterr().out               # (60 · 2 / 60)^(1/3)
    png = tmp_path / "v.png"
    assert main(["lyapunov", "examples/paden_panja.toml", "--plot", str(png)]) == 0
    assert "non-increasing" in capsys.readouterr().out and png.stat().st_size > 0
    assert main(["lyapunov", "examples/pid.toml"]) == 2
    assert "no Lyapunov function is recorded for PID" in capsys.readouterr().err


def test_environment_section_errors(tmp_path, capsys):
    base = (pathlib.Path(__file__).parent.parent / "examples" / "hybrid_wall.toml").read_text()
    for old, new, pattern in [
        ("stiffness = 5000.0", "stiffness = -5.0", r"environment\.stiffness"),
        ("type = \"surface\"", "type = \"floor\"", r"environment\.type: expected \"surface\""),
        ("damping = 20.0", "damping = 20.0\nfriction = 0.3", r"environment\.friction: unknown key"),
    ]:
        f = tmp_path / "h.toml"
        f.write_text(base.replace(old, new))
        assert main(["check", str(f)]) == 2
        assert re.search(pattern, capsys.readouterr().err)
    f.write_text(base.split("[environment]")[0] + "[simulation]\nt_final = 1.0\nq0 = [1.0, -1.0]\n")
    assert main(["check", str(f)]) == 2
    assert "environment: HybridForceMotion needs a contact environment" in capsys.readouterr().err


def _toml(spec: dict) -> str:
    """TOML text of ``spec`` (tests/_toml.py; the tests folder is not on sys.path)."""
    name = "_roboctrl_toml"
    if name not in sys.modules:
        spec_ = importlib.util.spec_from_file_location(name, pathlib.Path(__file__).with_name("_toml.py"))
        sys.modules[name] = importlib.util.module_from_spec(spec_)
        spec_.loader.exec_module(sys.modules[name])
    return sys.modules[name].to_toml(spec)


@pytest.mark.slow  # fuzz: many command-line runs
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_fuzz_mutated_examples_run_through_the_command_line_cleanly(data):
    """The run itself (not only the build) of a mutated file, through ``roboctrl simulate``:
    exit 0, or 1 (diverged) / 2 (bad input) with one line on stderr — no traceback and no
    NumPy warning lines (a huge gain overflowed with three RuntimeWarnings before the
    divergence message)."""
    import contextlib
    import io
    import tempfile

    path = data.draw(st.sampled_from(SCENARIOS))
    spec = tomllib.loads(path.read_text())
    spec.pop("output", None)
    sec, key = data.draw(st.sampled_from(_mutations(spec)))
    spec[sec][key] = data.draw(JUNK.filter(lambda v: v is not None))
    sim = spec.get("simulation")
    if isinstance(sim, dict):  # keep the runs short
        sim["t_final"] = 0.05
        sim.pop("dt", None)
        sim["backend"] = "numpy"
    text = _toml(spec)
    assert tomllib.loads(text) == spec or any(x != x for x in _leaves(spec))  # (nan != nan)
    with tempfile.TemporaryDirectory() as d:
        f = pathlib.Path(d) / "m.toml"
        f.write_text(text)
        err, out = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            status = main(["simulate", str(f)])
    err = err.getvalue()
    assert status in (0, 1, 2), status
    assert "Traceback" not in err and "Warning" not in err, err
    if status:
        assert err.count("\n") == 1 and err.startswith("roboctrl simulate: "), err


def _leaves(x):
    if isinstance(x, dict):
        for v in x.values():
            yield from _leaves(v)
    elif isinstance(x, list):
        for v in x:
            yield from _leaves(v)
    else:
        yield x


def test_outputs_that_cannot_be_written_are_one_line_errors(tmp_path, capsys):
    """A folder as json output was an IsADirectoryError traceback; an unknown image format
    named no key."""
    (tmp_path / "d").mkdir()
    base = ("[robot]\nmodel = '2r'\n[law]\ntype = 'PD'\nKp = 10.0\nKd = 5.0\nq_d = [0.1, 0.2]\n"
            "[simulation]\nt_final = 0.02\nq0 = [0.0, 0.0]\n[output]\n")
    f = tmp_path / "o.toml"
    for out, pattern in (("json = 'd'", r"output\.json: '.*d' is a folder; expected a file path"),
                         ("plot = 'a.xyz'", r"output\.plot: cannot write .*'xyz' is not supported")):
        f.write_text(base + out + "\n")
        assert main(["simulate", str(f)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.search(pattern, err), err
    f.write_text(base)
    assert main(["simulate", str(f), "--plot", "/proc/no/such.png"]) == 2
    assert re.search(r"--plot: cannot write", capsys.readouterr().err)
    assert main(["tour", "--out", str(f), "--quiet"]) == 2  # a file, not a folder
    assert "error:" in capsys.readouterr().err


def test_the_sweep_examples_run_as_shipped(tmp_path, capsys):
    """The two [sweep] examples were never run as shipped. Checked against theory: on the
    grid every K_P with λ_min(K_P) > α converges (the sufficient condition of §8), none
    with K_P + ∂g/∂q(q_d) indefinite (q_d is then an unstable equilibrium); under
    the same model error (same draw) the stiffer gain leaves the smaller residual error
    (K_P e = g(q) − ĝ(q_d) at the equilibrium)."""
    import pandas as pd

    from roboctrl.models import Planar2R

    root = pathlib.Path(__file__).parent.parent / "examples"
    assert main(["sweep", str(root / "sweep_pd_gravity_compensation.toml"), "--out",
                 str(tmp_path / "grid")]) == 0
    grid = pd.read_csv(tmp_path / "grid" / "samples.csv")
    alpha = Planar2R().gravity_gradient_bound()
    assert len(grid) == 144 and not grid["diverged"].any()
    above = np.minimum(grid["Kp1"], grid["Kp2"]) > alpha
    assert above.sum() > 50 and grid.loc[above, "converged"].all()
    H = Planar2R().gravity_jacobian(np.array([np.pi / 4, 0.0]))
    unstable = [np.linalg.eigvalsh(np.diag([a, b]) + H)[0] < 0 for a, b in zip(grid["Kp1"],
                                                                          grid["Kp2"])]
    assert sum(unstable) > 5 and not grid.loc[unstable, "converged"].any()
    assert main(["sweep", str(root / "sweep_monte_carlo_masses.toml"), "--out",
                 str(tmp_path / "mc")]) == 0
    mc = pd.read_csv(tmp_path / "mc" / "samples.csv")
    assert len(mc) == 200 and not mc["diverged"].any()
    err = mc.pivot(index="draw", columns="Kp", values="final_error")
    assert (err[200.0] < err[50.0]).all()
    assert (tmp_path / "mc" / "distribution.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    # every statistic with its unit, the median from the table
    final = f"{mc['final_error'].median():.4g} rad, 5–95 % ["
    assert f"final_error: median {final}" in printed, printed
    assert re.search(r"settling_time: median \S+ s, 5–95 % \[\S+, \S+\] s", printed)
    assert re.search(r"peak_torque: median \S+ N·m, 5–95 % \[\S+, \S+\] N·m", printed)


DH = "[[dh]]\ntype = 'R'\na = 1.0\n"


@pytest.mark.parametrize("text, pattern", [
    ("link = 3\n" + DH, r"link: expected \[\[link\]\] tables"),                 # was TypeError
    ("link = [1]\n" + DH, r"link\[0\]: expected a table"),                      # was TypeError
    ("name = 3\n" + DH, r"name: expected a string, got 3"),
    (DH + "[[link]]\nmass = 'm1'\ncom = [0.5]\n", r"link\[0\]\.com: expected 3 coordinates"),
    ("[[dh]]\ntype = 'X'\na = 1.0\n", r"dh\[0\]: unknown joint type 'X'"),
    ("[[dh]]\na = 1e400\n", r"dh\[0\]\.a: expected a number"),
    (DH + "[[link]]\nmass = -1.0\ninertia = [1, 1, 1]\n", r"link\[0\]\.mass: expected a positive"),
    (DH + "[[link]]\nmass = 1.0\ninertia = [1, -1, 1]\n", r"link\[0\]\.inertia: expected principal"),
    (DH + "[[link]]\nmass = 1.0\ninertia = [[1, 2, 0], [2, 1, 0], [0, 0, 1]]\n",
     r"link\[0\]\.inertia: expected a positive semidefinite tensor"),
    (DH + "[[link]]\nmass = 1.0\ndamping = -0.5\ninertia = [1, 1, 1]\n",
     r"link\[0\]\.damping: expected a non-negative"),
])
def test_derive_robot_file_errors_name_the_key(text, pattern, tmp_path, capsys):
    """Non-physical numbers were derived silently; a non-table [[link]] was a traceback;
    the derivation's row names (dh_table row 1, links[0]) are the file's keys."""
    f = tmp_path / "r.toml"
    f.write_text(text)
    assert main(["derive", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.search(pattern, err), err


def test_derive_a_link_without_inertia(tmp_path, capsys):
    f = tmp_path / "r.toml"
    f.write_text(DH + "[[link]]\nmass = 1.0\n")
    assert main(["derive", str(f), "--markdown"]) == 0
    # the missing inertia becomes a symbol: a₁ = I_zz + m((a + c_x)² + c_y²), a = 1
    out = capsys.readouterr().out
    assert "a_{1} = Izz_{1} + cx_{1}^{2} m_{1} + 2 cx_{1} m_{1} + cy_{1}^{2} m_{1} + m_{1}" in out


@pytest.mark.parametrize("command, example", [
    ("time-scaling", "time_scaling.toml"), ("contact-force", "contact_force.toml"),
    ("redundancy", "redundancy_3r.toml"), ("analyse-force", "force_pi.toml"),
    ("simulate", "pd_gravity_compensation.toml")])
def test_help_names_the_sections_of_the_shipped_example(command, example):
    """contact-force's help described top-level q, tau_max keys; the file has [contact]."""
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    text = " ".join(sub.choices[command].format_help().split())
    spec = tomllib.loads((pathlib.Path(__file__).parent.parent / "examples" / example).read_text())
    for section in spec:
        assert f"[{section}]" in text, (command, section)


def test_the_urdf_2r_scenario_matches_the_closed_form_2r(tmp_path, capsys):
    """model = "2r_urdf" was accepted by the schema and then refused by the URDF loader
    ('robot.model.name: ...'); now it is the shipped URDF of the 2R, and the same scenario
    on it (Pinocchio) and on the closed-form 2R gives the same motion."""
    text = (pathlib.Path(__file__).parent.parent / "examples" / "pd_gravity_compensation.toml"
            ).read_text().split("[output]")[0].replace("t_final = 3.0", "t_final = 0.5")
    a = build_scenario(tomllib.loads(text)).run()
    b = build_scenario(tomllib.loads(text.replace('model = "2r"', 'model = "2r_urdf"'))).run()
    assert type(b.robot).__name__ == "URDFRobot"
    np.testing.assert_allclose(b.q, a.q, atol=1e-8)
    f = tmp_path / "u.toml"
    f.write_text(text.replace('model = "2r"', 'model = "nothere.urdf"'))
    assert main(["simulate", str(f)]) == 2
    assert re.search(r"error: robot\.model: \S*nothere\.urdf: no such URDF file", capsys.readouterr().err)
