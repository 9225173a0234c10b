"""``roboctrl identify FILE.toml``: outputs, exit statuses and key-path errors."""

from __future__ import annotations

import json
import pathlib

import pytest

from roboctrl.cli.main import main

EXAMPLE = pathlib.Path(__file__).resolve().parent.parent / "examples" / "identify_2r.toml"

FAST = """
[robot]
model = "2r"
[limits]
q_min = [-2.0, -2.0]
q_max = [2.0, 2.0]
dq_max = 2.0
ddq_max = 8.0
[excitation]
harmonics = 3
period = 4.0
samples = 30
maxiter = 5
[estimator]
method = "ols"
"""


def _file(tmp_path, text, name="id.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_noise_free_file_prints_the_estimates_and_writes_reports(tmp_path, capsys):
    f = _file(tmp_path, FAST)
    assert main(["identify", f, "--report", str(tmp_path / "r.html"), "--plot",
                 str(tmp_path / "p.png")]) == 0
    out = capsys.readouterr().out
    assert "base parameters: 5 of 5" in out and "a5" in out
    assert (tmp_path / "p.png").stat().st_size > 1000
    html = (tmp_path / "r.html").read_text()
    assert "Dynamic identification" in html and "<table" in html
    assert main(["identify", f, "--json", "--report", str(tmp_path / "r.md")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rank"] == 5 and summary["method"] == "ols"
    assert summary["max_error_in_std"] < 1e-3 or max(summary["rms"]) < 1e-9
    assert summary["condition"] <= summary["condition_initial"]
    md = (tmp_path / "r.md").read_text()
    assert "| a1 |" in md and (tmp_path / "r_figures" / "fig00.png").is_file()


def test_existing_output_is_kept_without_force(tmp_path, capsys):
    f = _file(tmp_path, FAST)
    (tmp_path / "p.png").write_text("keep")
    assert main(["identify", f, "--plot", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and "--force" in err and (tmp_path / "p.png").read_text() == "keep"


@pytest.mark.parametrize("change, expected", [
    (("[estimator]\nmethod = \"ols\"", "[estimator]\nmethod = \"ml\""), "estimator.method"),
    (("harmonics = 3", "harmonics = 1"), "excitation.harmonics: expected an integer from 2"),
    (("harmonics = 3", "harmonics = 3\nwobble = 1"), "excitation.wobble: unknown key"),
    (("q_max = [2.0, 2.0]", "q_max = [2.0]"), "limits.q_max: expected 2 values"),
    (("q_max = [2.0, 2.0]", "q_max = [-3.0, -3.0]"), "limits.q_max: expected above q_min"),
    (("dq_max = 2.0", "dq_max = -2.0"), "limits.dq_max: expected positive"),
    (("ddq_max = 8.0", ""), "limits.ddq_max: missing"),
    (("[estimator]", "[sensing]\ncutoff = 900.0\n[estimator]"), "sensing.cutoff: expected below"),
    (("[estimator]", "[sensing]\ncounts_per_rev = 0\n[estimator]"), "sensing.counts_per_rev"),
    (("[estimator]", "[sensing]\ntau_noise = [1.0, 2.0, 3.0]\n[estimator]"), "sensing.tau_noise"),
    (("[excitation]", "[excite]"), "excite: unknown section"),
    (("period = 4.0", "period = -4.0"), "excitation.period: expected a positive number"),
    (("samples = 30", "samples = 4"), "excitation.samples: expected at least 5"),
    (("dq_max = 2.0", "dq_max = 1e-300"), "limits: no excitation within these limits"),
])
def test_bad_values_exit_2_with_the_key_path(tmp_path, capsys, change, expected):
    old, new = change
    assert old in FAST
    f = _file(tmp_path, FAST.replace(old, new))
    assert main(["identify", f]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and len(err.splitlines()) == 1, err


def test_missing_excitation_section_is_named(tmp_path, capsys):
    f = _file(tmp_path, FAST.split("[excitation]")[0])
    assert main(["identify", f]) == 2
    assert "excitation: missing section" in capsys.readouterr().err


@pytest.mark.slow
def test_the_shipped_example_identifies_the_2r_within_one_percent(capsys):
    assert main(["identify", str(EXAMPLE), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rank"] == 5 and max(summary["relative_rms"]) < 0.01
