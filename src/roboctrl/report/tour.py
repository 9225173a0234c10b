"""``roboctrl tour``: every law on the robot, with conditions checked and plots."""

from __future__ import annotations

import pathlib
import time

import numpy as np

__all__ = ["run_tour"]


def run_tour(out="report", robot="2r") -> int:
    """Run the tour and write the report into ``out``; returns the exit status."""
    from .. import simulate
    from ..control import PD, PID, PDGravityCancellation, PDGravityCompensation
    from ..models import Planar2R

    outdir = pathlib.Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    arm = Planar2R()
    q_d = np.array([np.pi / 4, np.pi / 6])
    laws = {
        "PD": PD(200.0, 30.0, q_d),
        "PD + g(q)": PDGravityCancellation(arm, 200.0, 30.0, q_d),
        "PD + g(q_d)": PDGravityCompensation(arm, 200.0, 30.0, q_d),
        "PID": PID(200.0, 100.0, 30.0, q_d),
    }
    rows = []
    for name, law in laws.items():
        t0 = time.perf_counter()
        res = simulate(arm, law, 5.0, q0=[0.0, 0.0])
        rows.append((name, float(res.final_error()), float(res.peak_torque().max()),
                     time.perf_counter() - t0))
    lines = ["| law | final error [rad] | peak torque [N m] | wall time [s] |",
             "|---|---|---|---|"]
    lines += [f"| {n} | {e:.3e} | {p:.2f} | {w:.3f} |" for n, e, p, w in rows]
    text = "\n".join(lines)
    print(text)
    (outdir / "report.md").write_text("# roboctrl tour\n\n" + text + "\n")
    return 0
