"""The example files ship with the package (one copy: roboctrl/data/scenarios links to
examples/) and ``roboctrl examples`` lists them and copies one out."""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

from roboctrl.cli.examples import list_examples, scenario_folder
from roboctrl.cli.main import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
EXAMPLES = sorted(p.stem for p in (ROOT / "examples").glob("*.toml"))


def test_the_package_folder_is_the_examples_folder():
    link = ROOT / "src" / "roboctrl" / "data" / "scenarios"
    assert link.is_symlink() and link.resolve() == (ROOT / "examples").resolve()
    assert sorted(list_examples()) == EXAMPLES and len(EXAMPLES) >= 20
    assert scenario_folder().joinpath("pd.toml").is_file()
    spec = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "data/scenarios/*.toml" in spec["package-data"]["roboctrl"]


def test_listing_names_the_command_and_the_first_sentence(capsys):
    assert main(["examples"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(EXAMPLES)
    rows = {line.split()[0]: line.split(None, 2)[1:] for line in lines}
    assert rows["force_pi"][0] == "analyse-force" and rows["robot_rp"][0] == "derive"
    assert rows["sweep_pd_gravity_compensation"][0] == "sweep"
    assert rows["pd"] == ["simulate", "Plain PD under gravity (formulary §8): settles where "
                          "K_P(q_d − q) = g(q), not at q_d."]
    assert all(len(line) < 200 for line in lines)


def test_copy_one_out(tmp_path, capsys):
    assert main(["examples", "pd_gravity_compensation.toml", "--to", str(tmp_path)]) == 0
    out = tmp_path / "pd_gravity_compensation.toml"
    assert capsys.readouterr().out.strip() == f"wrote: {out}"
    assert out.read_bytes() == (ROOT / "examples" / "pd_gravity_compensation.toml").read_bytes()
    assert main(["examples", "pd_gravity_compensation", "--to", str(tmp_path)]) == 2
    assert "exists; --force" in capsys.readouterr().err
    assert main(["examples", "pd_gravity_compensation", "--to", str(tmp_path), "--force"]) == 0
    assert main(["examples", "pd_gravity_compensaton"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean pd_gravity_compensation" in err
    # the copy runs as it is
    assert main(["check", str(out)]) == 0


@pytest.mark.slow
def test_the_wheel_carries_every_example(tmp_path):
    """Built from a clean copy of the tree (no stale build/), the wheel holds each
    examples/*.toml once, under roboctrl/data/scenarios, and no example Python module."""
    src = tmp_path / "src_tree"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", "*.nbi", "*.nbc", "out")
    shutil.copytree(ROOT / "src", src / "src", symlinks=True, ignore=ignore)
    shutil.copytree(ROOT / "examples", src / "examples", ignore=ignore)
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    (src / "examples" / "zz_added_later.toml").write_text("# A file added later.\n")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q",
                    "-w", str(tmp_path / "dist")], check=True, timeout=600)
    (wheel,) = (tmp_path / "dist").glob("roboctrl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    shipped = sorted(n.rsplit("/", 1)[1][:-5] for n in names
                     if n.startswith("roboctrl/data/scenarios/"))
    assert shipped == sorted(EXAMPLES + ["zz_added_later"])
    assert not [n for n in names if n.startswith("roboctrl/data/scenarios/") and
                not n.endswith(".toml")]
