"""Property-based fuzzing of every file the command line reads, built from the shipped
examples: keys deleted, types and shapes changed, NaN / inf / huge values, deep nesting,
hostile formulas, raw text no dict can hold (5000-digit integers, 400 levels of nesting).

Each case runs ``roboctrl COMMAND FILE`` in-process through :func:`roboctrl.cli.main.main`
(and a few in a fresh interpreter) and must end as a user would want:

- exit status 0, 1 (a divergence) or 2 (bad input) — never an uncaught exception, never a
  traceback on stderr;
- a failure is one line on stderr, at most 300 characters; exit 2 names a key path (or the
  file, or the option) before its first colon;
- each case within CASE_SECONDS of wall time and CASE_MEMORY bytes of peak resident memory
  above what the process held before it (the peak is reset before each case).

The runs are kept short by setting ``simulation.t_final`` to 0.05 s on the NumPy backend
(unless the case mutates those keys: then only values that validation must refuse are
drawn). Hypothesis is derandomised (a fixed seed) and the budgets below keep the whole file
under a minute of ``make test``.
"""

import contextlib
import copy
import importlib.util
import io
import math
import os
import pathlib
import re
import resource
import signal
import subprocess
import sys
import time
import tomllib

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st

from roboctrl.cli.examples import list_examples
from roboctrl.cli.main import MAX_MESSAGE, build_parser, main

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"
CASE_SECONDS = 20.0          # wall time of one case (a loaded two-core machine)
CASE_MEMORY = 512 * 2**20    # growth of the process's peak resident memory in one case


def _load_toml_helpers():
    """tests/_toml.py (the tests folder is not on sys.path: importlib mode)."""
    name = "_roboctrl_toml"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, pathlib.Path(__file__).with_name("_toml.py"))
        sys.modules[name] = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(sys.modules[name])
    return sys.modules[name]


Raw, to_toml = _load_toml_helpers().Raw, _load_toml_helpers().to_toml

#: the commands whose files the harness mutates; an example read by another command (e.g.
#: identify, which optimises and simulates: tests/test_identification_cli.py) has its own tests
TOOL_COMMANDS = ("analyse-force", "derive", "time-scaling", "contact-force", "redundancy")
# the command of each file as `roboctrl examples` tells it (simulate: a scenario)
FILES = {EXAMPLES / f"{name}.toml": "scenario" if cmd == "simulate" else cmd
         for name, (cmd, _) in list_examples().items()}
SCENARIOS = [p for p, k in FILES.items() if k == "scenario"]
TOOLS = [p for p, k in FILES.items() if k in TOOL_COMMANDS]
SWEEPS = [p for p, k in FILES.items() if k == "sweep"]


# -- mutations -------------------------------------------------------------------------------
SIN40 = "sin(" * 40 + "t" + ")" * 40
HOSTILE_FORMULAS = [
    SIN40, "pi**1000", "9**9**9", "t**t**t**t", "exp(exp(exp(exp(t))))", "exp(800)",
    "(" * 200 + "t" + ")" * 200, "tan(" * 30 + "t" + ")" * 30, "1/0", "1/t", "log(0*t)",
    "sqrt(-1 - t)", "__import__('os').system('true')", "t.__class__", "lambda: 1", "t" * 600,
    "+".join(["sin(t)"] * 80), "abs(t)**0.5", "(-1)**t", "1e400*t", "10**400", "",
]
FUNCS = ["sin", "cos", "tan", "exp", "log", "sqrt", "tanh", "atan", "abs", "open", "eval"]
formulas = st.recursive(
    st.sampled_from(["t", "pi", "e", "1", "0", "2.5", "1e308", "-3", "x"]),
    lambda s: st.one_of(
        st.builds(lambda f, a: f"{f}({a})", st.sampled_from(FUNCS), s),
        st.builds(lambda a, op, b: f"({a}{op}{b})", s, st.sampled_from("+-*/") | st.just("**"),
                  s)),
    max_leaves=24)

SPECIAL = [
    math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 0, -1, 1, 2, 7,
    10**18, 2**63, 10**309, Raw("9" * 400), Raw("9" * 5000), Raw("1e400"), Raw("-1e999"),
    "100", "", "robot", "auto", "x" * 100_000, True, False, [], {}, [[]], [1.0], [1.0] * 3,
    [[1.0, 2.0], [3.0, 4.0]], [[1.0], [2.0, 3.0]], [math.nan, 1.0], ["1", "2"], {"a": 1},
    [0.0] * 10_000, [[1.0] * 300] * 300, [[[1.0]]], {"dist": "normal"},
]
junk = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10**30, 10**30),
    st.text(max_size=12).filter(lambda s: s not in ("auto", "compiled")),
    st.lists(st.floats(-1e6, 1e6), max_size=5),
    st.lists(st.lists(st.floats(-1e3, 1e3), max_size=3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(-3, 3), max_size=2),
)
# values of the keys that set a run's length: only what validation must refuse, so that
# no case is a legitimately long run
refused_length = st.sampled_from([
    1e30, Raw("1" * 30), -1.0, 0.0, math.nan, math.inf, "100", 10**400, 1e-12, [1.0],
    Raw("9" * 5000), True, {"a": 1}])
LENGTH_KEYS = {("simulation", "t_final"), ("simulation", "dt"), ("sweep", "samples"),
               ("limits", "samples"), ("analysis", "t_final")}


def scaled(v, factor: float):
    if isinstance(v, bool | str):
        return v
    if isinstance(v, int | float):
        return v * factor
    if isinstance(v, list):
        return [scaled(x, factor) for x in v]
    return {k: scaled(x, factor) for k, x in v.items()}


OUTPUT_PATHS = ["run.json", "out/run.csv", "../run.json", "/tmp/run.json", "a/../../b.json",
                "", ".", "out/", "run.xyz", "x" * 300 + ".json", "nul\0.json", "~/run.json",
                "C:\\run.json", "out/./run.png"]


def nested(depth: int, inline: bool) -> Raw:
    return Raw(("{a = " * depth + "1" + "}" * depth) if inline else
               ("[" * depth + "1" + "]" * depth))


def paths(node, prefix=()):
    """Every key path of a parsed file (tables, lists and leaves)."""
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for k, v in items:
        yield (*prefix, k)
        if isinstance(v, dict | list) and len(v) < 50:
            yield from paths(v, (*prefix, k))


def _get(spec, path):
    for k in path:
        spec = spec[k]
    return spec


@st.composite
def mutated(draw, files):
    """(path of the example, its command, the mutated table, the mutated key path)."""
    src = draw(st.sampled_from(files))
    spec = tomllib.loads(src.read_text())
    spec.pop("output", None)
    where = draw(st.sampled_from(list(paths(spec))))
    parent, key = _get(spec, where[:-1]), where[-1]
    action = draw(st.sampled_from(["delete", "junk", "junk", "junk", "reshape", "nest",
                                   "formula", "add", "scale", "scale", "output"]))
    if where[:2] in LENGTH_KEYS and action != "delete":
        parent[key] = draw(refused_length)
    elif action == "delete":
        del parent[key]
    elif action == "junk":
        parent[key] = draw(junk)
    elif action == "reshape":  # scalar ↔ list, vector → matrix, lengths 0, 1, 3, 10 000
        v = parent[key]
        parent[key] = draw(st.sampled_from([
            [v], [v] * 3, [[v]], [v] * 10_000, [], v[0] if isinstance(v, list) and v else v,
            [v, v] if not isinstance(v, list) else [v, v[:1]]]))
    elif action == "scale":  # every number below the key times a factor: odd but typed
        factor = draw(st.sampled_from([0.0, -1.0, 1e-300, 1e-12, 1e6, 1e12, 1e300, 1.000001]))
        parent[key] = scaled(parent[key], factor)
    elif action == "nest":
        parent[key] = nested(draw(st.sampled_from([2, 16, 17, 40, 400])), draw(st.booleans()))
    elif action == "formula":
        text = draw(st.sampled_from(HOSTILE_FORMULAS) | formulas)
        if isinstance(spec.get("reference"), dict):  # a formula reference, whatever was there
            spec["reference"] = {"type": "expression", "expressions": [text, text]}
        else:
            parent[key] = text
    elif action == "output":  # files of the run: inside the folder, or refused
        kind = draw(st.sampled_from(["json", "csv", "plot", "gif", "html"]))
        spec["output"] = {kind: draw(st.sampled_from(OUTPUT_PATHS) | junk)}
    else:
        target = parent if isinstance(parent, dict) else spec
        target[draw(st.text(min_size=1, max_size=8))] = draw(junk)
    return src, FILES[src], spec, where


def shorten(spec: dict, where: tuple):
    """Short runs: t_final 0.05 s on the NumPy backend, small sweeps (unless the mutation
    is of those keys)."""
    sim = spec.get("simulation")
    if isinstance(sim, dict):
        if where[:2] not in LENGTH_KEYS:
            sim["t_final"] = 0.05
            sim.pop("dt", None)
        if where[:2] != ("simulation", "backend"):
            sim["backend"] = "numpy"
    sweep = spec.get("sweep")
    if isinstance(sweep, dict):
        if where[:2] != ("sweep", "samples") and isinstance(sweep.get("samples"), int):
            sweep["samples"] = 2
        for grid in (sweep.get("gains"), sweep.get("perturbations")):
            if isinstance(grid, dict):
                for k, v in grid.items():
                    if isinstance(v, list):
                        grid[k] = v[:2]


# -- one case --------------------------------------------------------------------------------
KEY = r'(?:[A-Za-z_][\w-]*|"(?:[^"\\]|\\.)*"|\S+… \(\d+ characters\))'
KEY_PATH = re.compile(rf"^(?:{KEY}(?:\.{KEY}|\[\d+\])*|--[a-z-]+|\(top level\)): ")


def _status(key: str) -> int:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) * 1024 for line in f if line.startswith(key))


def peak_memory(reset: bool = False) -> int:
    """The process's peak resident memory [bytes]; ``reset``: start a new peak from the
    current size (Linux: /proc/self/clear_refs), returned. Elsewhere the peak since start
    (getrusage), which a case can only raise."""
    try:
        if reset:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            return _status("VmRSS:")
        return _status("VmHWM:")
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


class CaseTimeout(BaseException):
    """A case ran past its time bound (a BaseException: the command line catches none)."""


def _alarm(signum, frame):
    raise CaseTimeout(f"over {CASE_SECONDS:g} s")


def check_case(command: str, text: str, tmp: pathlib.Path, *argv: str) -> tuple[int, str]:
    """Run one file through the command line; assert the contract; (status, stderr)."""
    f = tmp / "case.toml"
    f.write_text(text)
    if command == "sweep":
        argv = ("--out", str(tmp / "sweep"), "--force", *argv)
    out, err = io.StringIO(), io.StringIO()
    rss = peak_memory(reset=True)
    start = time.perf_counter()
    previous = signal.signal(signal.SIGALRM, _alarm)  # a runaway case fails, not hangs
    signal.setitimer(signal.ITIMER_REAL, CASE_SECONDS)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main([command, str(f), *argv])
            except SystemExit as exc:  # argparse
                status = exc.code
    except CaseTimeout:
        pytest.fail(f"over {CASE_SECONDS:g} s for {text[:300]!r}")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    seconds = time.perf_counter() - start
    grown = peak_memory() - rss
    err = err.getvalue()
    assert status in (0, 1, 2), (status, err)
    assert "Traceback" not in err, err
    assert seconds < CASE_SECONDS, f"{seconds:.1f} s for {text[:300]!r}"
    assert grown < CASE_MEMORY, f"{grown / 2**20:.0f} MiB for {text[:300]!r}"
    if status:
        prefix = f"roboctrl {command}: "
        assert err.count("\n") == 1 and err.startswith(prefix), err[:500]
        assert len(err) - 1 <= MAX_MESSAGE, len(err)
    event(f"{command}: exit {status}")
    if status == 2:
        msg = err[len(f"roboctrl {command}: error: "):]
        event(f"{command}: refused at {msg.split(':', 1)[0][:40]}")
        assert err.startswith(f"roboctrl {command}: error: "), err
        assert msg.startswith(str(f)) or KEY_PATH.match(msg), err
    return status, err


# ROBOCTRL_FUZZ_SCALE=20 runs twenty times the examples, from a random seed (a longer
# search by hand); by default the search is derandomised and sized for make test
SCALE = float(os.environ.get("ROBOCTRL_FUZZ_SCALE", "1"))
FUZZ = dict(deadline=None, derandomize=SCALE == 1, database=None,
            phases=list(Phase) if SCALE == 1 else [Phase.generate],  # a search: no shrinking
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                   HealthCheck.function_scoped_fixture])


def examples(n: int) -> int:
    return max(1, int(n * SCALE))


@pytest.fixture(scope="module", autouse=True)
def private_cache(tmp_path_factory):
    """Formulas generate cached modules: keep the fuzzed ones out of the user's cache."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROBOCTRL_CACHE", str(tmp_path_factory.mktemp("cache")))
        yield


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def fuzz_pair(n: int, body, **strategies):
    """``body`` as two tests: a quarter of its budget of ``n`` cases in ``make test`` and the
    whole budget with the slow tests (``make test-slow``); derandomised, both draw the same
    first cases."""
    def test(budget):
        return settings(max_examples=examples(budget), **FUZZ)(given(**strategies)(body))
    return test(max(1, n // 4)), pytest.mark.slow(test(n))


def mutated_scenarios(case, command, tmp):
    """``roboctrl simulate`` (and ``check``, ``lyapunov``) on mutated example scenarios; the
    outputs of a run are written with ``--force`` (a second case would find them)."""
    _, _, spec, where = case
    shorten(spec, where)
    check_case(command, to_toml(spec), tmp, *(("--force",) if command == "simulate" else ()))


test_mutated_scenarios, test_mutated_scenarios_full = fuzz_pair(
    200, mutated_scenarios, case=mutated(SCENARIOS),
    command=st.sampled_from(["simulate"] * 6 + ["check", "check", "lyapunov"]))


def mutated_tool_files(case, tmp):
    """analyse-force, time-scaling, contact-force, redundancy and derive on mutated examples."""
    _, command, spec, where = case
    check_case(command, to_toml(spec), tmp)


test_mutated_tool_files, test_mutated_tool_files_full = fuzz_pair(
    60, mutated_tool_files, case=mutated(TOOLS))


@settings(max_examples=examples(8), **FUZZ)
@given(case=mutated(SWEEPS))
def test_mutated_sweeps(case, tmp):
    _, _, spec, where = case
    shorten(spec, where)
    check_case("sweep", to_toml(spec), tmp)


# raw text: what a dict cannot hold, at a random place of a shipped example
RAW = st.sampled_from([
    nested(400, False), nested(400, True), nested(331, True), nested(5000, False),
    Raw("9" * 5000), Raw("-" + "9" * 4301), Raw("9" * 400), Raw("1e400"), Raw("0x" + "f" * 300),
    Raw("'" + "x" * 1_000_000 + "'"), Raw('"\\ud800"'), Raw("1979-05-27T07:32:00Z"),
    Raw("[" + "1, " * 200_000 + "]"), Raw("'''\n" + "a\n" * 1000 + "'''"),
])


FREE_TEXT = ("name", "plot_metric")  # keys whose value may be any text


@settings(max_examples=examples(40), **FUZZ)
@given(src=st.sampled_from(SCENARIOS + TOOLS), raw=RAW, data=st.data())
def test_raw_values_in_examples(src, raw, data, tmp):
    """A value that no mutation of the parsed table can make, written into the file's text
    in place of one of its values."""
    text = src.read_text()
    values = list(re.finditer(r"(?m)^([A-Za-z_][\w]*)\s*=\s*(.+)$", text))
    m = data.draw(st.sampled_from(values))
    text = text[:m.start(2)] + raw + text[m.end(2):]
    if FILES[src] == "scenario" and m.group(1) != "t_final":
        text = re.sub(r"(?m)^t_final = .*$", "t_final = 0.05", text)
    status, err = check_case(FILES[src] if FILES[src] != "scenario" else "simulate", text, tmp)
    assert status == 2 or m.group(1) in FREE_TEXT, err


def test_a_few_cases_in_a_fresh_interpreter(tmp_path):
    """The installed entry point, with the interpreter's own recursion limit and no test
    harness around it: no traceback, exit 2, one line."""
    base = (EXAMPLES / "pd.toml").read_text()
    cases = [base.replace("Kp = ", "Kp = " + "{a = " * 2000 + "1" + "}" * 2000 + "\nx = ", 1),
             base.replace("Kp = ", "Kp = " + "9" * 5000 + "\nx = ", 1),
             base + "[reference]\ntype = 'expression'\nexpressions = ['" + SIN40 + "', 't']\n"]
    for i, text in enumerate(cases):
        f = tmp_path / f"c{i}.toml"
        f.write_text(text)
        env = {**os.environ, "ROBOCTRL_CACHE": str(tmp_path / "cache")}
        proc = subprocess.run([sys.executable, "-m", "roboctrl.cli.main", "simulate", str(f)],
                              capture_output=True, text=True, timeout=120, env=env)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
        assert proc.stderr.count("\n") == 1 and KEY_PATH.match(
            proc.stderr.split("error: ", 1)[1]), proc.stderr


def test_the_generator_reaches_every_file_and_mutation():
    """The fuzzed cases are what the docstring says: every example file is a source."""
    assert len(SCENARIOS) >= 13 and len(SWEEPS) >= 2 and len(TOOLS) >= 6
    assert {FILES[p] for p in TOOLS} == set(TOOL_COMMANDS)
    assert set(FILES) == set(EXAMPLES.glob("*.toml"))  # every file has a command
    commands = build_parser()._subparsers._group_actions[0].choices
    assert {"simulate" if k == "scenario" else k for k in FILES.values()} <= set(commands)
    spec = tomllib.loads((EXAMPLES / "pd.toml").read_text())
    assert tomllib.loads(to_toml(spec)) == spec
    assert tomllib.loads(to_toml(copy.deepcopy(spec)) + "") == spec
