"""The tour's identification section: a1 … a5 from a noisy experiment, then tracking."""

from __future__ import annotations

import re

from roboctrl.report.tour import run_tour


def test_identification_section_identifies_and_tracks(tmp_path):
    assert run_tour(tmp_path, only=["Dynamic identification"], jobs=1, progress=False) == 0
    text = (tmp_path / "report.md").read_text()
    body = text.split("## Dynamic identification", 1)[1].split("\n## ", 1)[0]
    assert "| parameter | estimate | std | true | error / std |" in body
    # every a_k within 1 % of the truth, and the errors in units of the reported std shown
    for k in range(1, 6):
        row = next(r for r in body.splitlines() if r.startswith(f"| a{k} |"))
        est, std, true = (float(x) for x in row.split("|")[2:5])
        assert abs(est - true) < 0.01 * abs(true) and std > 0
    assert "| law | RMS ‖e‖ [rad] | final ‖e‖ [rad] | max ‖e‖ [rad] | peak \\|u\\| [N·m] |" in body
    assert "rms_error" not in body  # readable headers with units, not the column keys
    rows = {r.split("|")[1].strip(): r.split("|")[2:] for r in body.splitlines()
            if r.startswith("| FL ")}
    rms = {k: float(v[0]) for k, v in rows.items()}
    final = {k: float(v[1]) for k, v in rows.items()}
    true_, ident, wrong = (rms["FL true model"], rms["FL identified model"],
                           rms["FL wrong model (+30 %)"])
    assert abs(ident - true_) < 0.05 * true_ < wrong - true_
    assert final["FL identified model"] < 0.05 * final["FL wrong model (+30 %)"]
    assert re.search(r"held-out torque RMS", text)  # the summary's quantity column
    assert "FAILED" not in text
