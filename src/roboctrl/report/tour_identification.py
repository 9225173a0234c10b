"""The tour's identification section, and the report section of any identification.

:func:`identification_section` writes an :class:`~roboctrl.identification.Identification`
into a report section (Markdown and HTML alike): the base set, the excitation and its
condition number, the estimates with their standard deviations, the held-out torque
prediction. :func:`section_identification` is the tour's: the 2R's :math:`a_1 \\dots a_5`
identified from a noisy simulated experiment, then feedback linearisation with the
identified model against the true and a wrong model.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .document import Section
from .tour_context import Context, Row

__all__ = ["identification_section", "section_identification", "TOUR_LIMITS", "TOUR_SENSING"]

#: the tour's excitation limits and sensors (2R)
TOUR_LIMITS = {"q_min": [-2.0, -2.0], "q_max": [2.0, 2.0], "dq_max": 2.0, "ddq_max": 8.0}
TOUR_SENSING = {"counts_per_rev": 2**16, "q_noise": 1e-4, "tau_noise": 0.05, "cutoff": 8.0}


def identification_section(sec: Section, res: Any) -> None:
    """Write ``res`` (an ``Identification``) into ``sec``."""
    base, exc, est, pred = res.base, res.excitation, res.estimate, res.prediction
    sec.equation(r"\tau = Y(q,\dot q,\ddot q)\,a = Y_B\,\beta,\qquad \beta = a_B + K a_D")
    gap = (f"; the next pivot is {base.pivots[base.rank]:.1e} of the largest"
           if base.rank < base.size else "")
    sec.text(f"Base parameters: {base.rank} of {base.size} (QR with column pivoting of the "
             f"regressor stacked at random states, unit-norm columns, rank tolerance "
             f"{base.rtol:g}{gap}).")
    sec.text(f"Excitation: a Fourier series per joint (Swevers et al. 1997), "
             f"{exc.reference.harmonics} harmonics, period {exc.reference.period:.3g} s, at rest "
             f"at both ends; condition number of the stacked base regressor "
             f"{exc.initial_condition:.3g} (random start) → {exc.condition:.3g} (optimised, "
             f"SLSQP), largest use of a joint limit {exc.limit_ratio:.3f}.")
    sec.equation(r"\hat\beta = (W^T\Sigma^{-1}W)^{-1}W^T\Sigma^{-1}\tau,\qquad "
                 r"\operatorname{cov}\hat\beta = (W^T\Sigma^{-1}W)^{-1}")
    rows = []
    for k, name in enumerate(base.base_names):
        true = res.true_beta[k] if res.true_beta is not None else float("nan")
        rows.append([name, est.beta[k], est.std[k], true,
                     (est.beta[k] - true) / est.std[k] if res.true_beta is not None else "—"])
    sec.table(["parameter", "estimate", "std", "true", "error / std"], rows,
              caption=f"{est.method.upper()} estimate, noise per joint "
                      f"{np.round(est.sigma, 4).tolist()} N m")
    sec.text("Held-out validation (a second, random excitation): RMS torque error per joint "
             + ", ".join(f"{x:.3g}" for x in pred.rms) + " N m ("
             + ", ".join(f"{x:.2%}" for x in pred.relative_rms) + " of the torque).")
    sec.figure(pred.plot(), caption="held-out torque: measured (filtered) and predicted")


def _wrong(arm):
    """Masses and inertias 30 % high: the wrong nominal model."""
    return arm.with_parameters(m=tuple(1.3 * np.asarray(arm.m)), I=tuple(1.3 * np.asarray(arm.I)))


def section_identification(ctx: Context, sec: Section) -> None:
    """Identify the 2R's a1 … a5 from a noisy experiment, then track with the result."""
    from ..control import FeedbackLinearization
    from ..identification import Limits, Sensing, identify
    from ..plot.tracking import plot_tracking_error
    from ..simulation import compare_laws
    from ..trajectory import Sinusoid

    arm = ctx.arm
    t0 = time.perf_counter()
    res = identify(arm, Limits(**TOUR_LIMITS), sensing=Sensing(**TOUR_SENSING), harmonics=4,
                   period=6.0, samples=40, maxiter=15)
    wall_id = time.perf_counter() - t0
    sec.text("The 2R's coefficients a1 … a5 identified from a simulated experiment: a PID "
             "controller (no model) follows an optimised excitation; the encoders "
             f"({TOUR_SENSING['counts_per_rev']} counts per revolution, noise "
             f"{TOUR_SENSING['q_noise']:g} rad) and the torque sensors (noise "
             f"{TOUR_SENSING['tau_noise']:g} N m) are sampled at 1 kHz; positions and "
             f"torques pass a zero-phase Butterworth filter at {TOUR_SENSING['cutoff']:g} Hz, "
             "velocities and accelerations are central differences, and the filtered samples "
             "are decimated so that their noise is nearly uncorrelated (the reported standard "
             "deviations then hold: the last column stays of order one).")
    from ..identification import symbolic_base
    from ..models.symbolic import planar

    sym = symbolic_base(planar(2))
    sec.table(["coefficient", "in the physical parameters", "identified", "true"],
              [[k, v, b, t] for (k, v), b, t in zip(sym.items(), res.estimate.beta, res.true_beta)],
              caption="the symbolic base set (roboctrl.models.symbolic: minimal by construction), "
                      "which the numeric one spans")
    identification_section(sec, res)
    ref = Sinusoid(offset=[0.0, 0.5], amplitude=[0.8, 0.6], omega=[1.5, 2.0])
    q0 = ref.evaluate(0.0)[0] + 0.1
    laws = {"FL true model": FeedbackLinearization(arm, 100.0, 20.0, ref),
            "FL identified model": FeedbackLinearization(res.model, 100.0, 20.0, ref),
            "FL wrong model (+30 %)": FeedbackLinearization(_wrong(arm), 100.0, 20.0, ref)}
    t1 = time.perf_counter()
    table = compare_laws(arm, laws, 4.0, q0)
    wall = time.perf_counter() - t1
    sec.text("Feedback linearisation with the identified model, handed straight to the law "
             "(its a1 … a5 in the 2R's formulas and kernel), tracks like the true model; the "
             "model with masses and inertias 30 % high leaves a residual error.")
    units = table.units()
    sec.table(["law", "RMS ‖e‖", "final ‖e‖", "max ‖e‖", "peak |u|"],
              [[r[c] for c in table.COLUMNS] for r in table.rows],
              units=[units[c] for c in table.COLUMNS],
              caption="joint-error norms over the run and the peak torque over the joints")
    sec.figure(plot_tracking_error(table.results), caption="tracking-error norms")
    ctx.rows.append(Row("Identification", "WLS of a1 … a5 (noisy experiment)", "—",
                        float(np.max(res.prediction.rms)), float("nan"), wall_id,
                        "held-out torque RMS [N m]"))
    for r in table.rows:
        ctx.rows.append(Row("Identification", r["law"], "—", float(r["final_error"]),
                            float(r["peak_torque"]), wall / len(laws), "joint error ‖e‖ [rad]"))
