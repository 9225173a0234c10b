"""examples/tour.ipynb runs from top to bottom in a fresh kernel (nbclient), and its
objects show themselves as tables, MathML and figures."""

from __future__ import annotations

import pathlib

import pytest

nbformat = pytest.importorskip("nbformat", reason="the dev extra (nbformat, nbclient, ipykernel)")
nbclient = pytest.importorskip("nbclient", reason="the dev extra (nbformat, nbclient, ipykernel)")
pytest.importorskip("ipykernel", reason="the dev extra (nbformat, nbclient, ipykernel)")

# a Jupyter kernel in a fresh process running every cell: with the slow tests (make test-slow)
pytestmark = pytest.mark.slow

NOTEBOOK = pathlib.Path(__file__).resolve().parent.parent / "examples" / "tour.ipynb"


@pytest.fixture(scope="module")
def executed(tmp_path_factory):
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for cell in nb.cells:
        assert not cell.get("outputs"), "the notebook is stored without outputs"
    client = nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path_factory.mktemp("tour"))}})
    client.execute()
    return [c for c in nb.cells if c.cell_type == "code"]


def _data(cell, mime):
    return "".join(o.get("data", {}).get(mime, "") for o in cell.outputs)


def test_every_cell_runs_without_error(executed):
    for i, cell in enumerate(executed):
        for out in cell.outputs:
            assert out.output_type != "error", f"cell {i}: {out.get('ename')}: {out.get('evalue')}"
            if out.output_type == "stream":
                assert out.name != "stderr", f"cell {i} wrote to stderr: {out.text[:300]}"


def test_the_rich_displays(executed):
    by_source = {c.source.strip().splitlines()[-1]: c for c in executed}
    model = _data(by_source["model"], "text/html")
    assert "<math" in model and "$$" not in model
    report = _data(by_source["check_conditions(law, robot)"], "text/html")
    assert "PDGravityCompensation: satisfied" in report
    run = _data(by_source["run"], "text/html")
    assert "PDGravityCompensation" in run and " rad</td>" in run and " N·m</td>" in run
    assert "[rad]" in _data(by_source["table"], "text/html")
    frame = _data(by_source['df.groupby("member")[["e1", "e2"]].last()'], "text/plain")
    assert frame.splitlines()[1].startswith("member") and len(frame.splitlines()) == 7
    assert "member" in _data(by_source['ds["q"].sel(joint=1).isel(time=-1)'], "text/plain")
    assert _data(by_source["fig"], "image/png")
