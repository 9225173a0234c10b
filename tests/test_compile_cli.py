"""`roboctrl compile`: the examples' closed loops compiled ahead of their first run."""

import os
import subprocess
import sys

import pytest

from roboctrl.cli import compile as compile_cli
from roboctrl.cli.main import main

# a fresh process: the numba compilations the example's run makes (a cache load is none)
COUNT = """
from numba.core import event
n = []
class L(event.Listener):
    def on_start(self, ev): pass
    def on_end(self, ev): n.append(ev.data["dispatcher"])
event.register("numba:compile", L())
from roboctrl.cli.compile import compile_example
name, backend, _ = compile_example("pd")
print(backend, len(n))
"""


def _fresh(code, cache):
    env = dict(os.environ, ROBOCTRL_CACHE=str(cache))
    env.pop("NUMBA_CACHE_DIR", None)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


@pytest.mark.slow  # two fresh processes, one compiling on an empty cache
def test_a_compiled_example_runs_in_a_fresh_process_without_compiling(tmp_path):
    cold = _fresh(COUNT, tmp_path / "cache")
    warm = _fresh(COUNT, tmp_path / "cache")
    assert cold[0] == warm[0] == "compiled"
    assert int(cold[1]) > 0  # the empty cache: the lane loop, the law's kernel, …
    assert int(warm[1]) == 0  # everything loaded from the cache


def test_every_simulate_example_is_listed_and_nothing_else():
    names = compile_cli.simulate_examples()
    assert "pd" in names and "slotine_li" in names and "lab_pid_anti_windup" in names
    assert "sweep_monte_carlo_masses" not in names  # read by `roboctrl sweep`
    assert "force_pi" not in names  # read by `roboctrl analyse-force`
    assert names == sorted(names)


def test_the_command_reports_each_example_and_a_failure(monkeypatch, capsys):
    monkeypatch.setattr(compile_cli, "simulate_examples", lambda: ["pd", "no_such_example"])
    assert main(["compile", "--jobs", "1"]) == 1
    out, err = capsys.readouterr()
    assert out.splitlines()[0].split()[0] == "pd" and out.splitlines()[0].endswith("compiled")
    assert "1 of 2 examples" in out
    assert err.startswith("no_such_example:")
    monkeypatch.setattr(compile_cli, "simulate_examples", lambda: ["pd"])
    assert main(["compile", "--jobs", "1", "--quiet"]) == 0
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("jobs", ["0", "-2"])
def test_a_bad_number_of_jobs_is_named(jobs, capsys):
    assert main(["compile", "--jobs", jobs]) == 2
    err = capsys.readouterr().err
    assert "--jobs" in err and "positive" in err
