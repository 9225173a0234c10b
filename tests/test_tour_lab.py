"""The tour's section "From the formulary to the lab" runs and shows what its text says."""

import numpy as np

from roboctrl.models import Planar2R
from roboctrl.report import tour
from roboctrl.report.document import Report
from roboctrl.report.tour_context import Context
from roboctrl.report.tour_lab import section_lab


def _tables(section):
    return {b[1].caption.split(",")[0].split(" (")[0]: b[1].rows
            for b in section.blocks if b[0] == "table"}


def test_the_lab_section(tmp_path):
    assert ("From the formulary to the lab", section_lab) in tour.SECTIONS
    report = Report("t")
    ctx = Context(Planar2R(), "2r", report, tmp_path)
    sec = report.section("lab")
    section_lab(ctx, sec)
    assert sum(b[0] == "figure" for b in sec.blocks) == 3
    rho = 2 * np.pi / 4096
    pd = {r[0]: np.array(r[1:], float) for r in _tables(sec)["PD + g(q_d)"]}
    ideal, fast, slow = pd["ideal (continuous, exact q, q̇)"], pd["1 kHz"], pd["100 Hz"]
    assert ideal[:2].max() < 1e-5 and ideal[2:4].max() < 1e-5  # converges, no cycle
    assert slow[2:4].max() > 5 * rho > fast[2:4].max()  # a limit cycle of many counts at 100 Hz
    assert fast[:2].max() > 1e-3  # a steady error of a few counts at 1 kHz
    assert fast[4:].min() > 0.0  # the derivative kicks saturate the actuators
    pid = {r[0]: np.array(r[1:], float) for r in _tables(sec)["PID"]}
    plain = pid["PID, no anti-windup"]
    for name in ("clamping", "back-calculation k_aw = 0.05"):
        assert pid[name][0] < 0.5 * plain[0] and pid[name][2] < plain[2]  # overshoot, max |z₁|
    drift = {r[0]: np.array(r[1:], float) for r in _tables(sec)["Slotine–Li from a wrong model"]}
    exact, low, high = drift["exact q, q̇"], drift["σ = 2e-4 rad"], drift["σ = 1e-3 rad"]
    assert exact[1] < exact[0]  # without noise â approaches a
    assert low[1] > low[0] and high[1] > high[0] > low[0]  # with noise it drifts, faster with σ
    assert {r.section for r in ctx.rows} == {"lab"} and len(ctx.rows) == 10
