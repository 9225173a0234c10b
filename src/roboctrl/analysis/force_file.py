"""A Laplace-domain force loop analysed as a worked solution (``roboctrl analyse-force``).

:func:`analyse_force` builds the loop of a ``"mass_spring"`` (m, k_e, d, d_e) or
``"two_mass"`` (m1, m2, k, k_e, d, d_e, d1) plant under a ``"P"`` (Kp) or ``"PI"`` (Kp,
Ki) controller — a parameter may be a symbol name — and reports P(s), C(s), W(s), W_e(s),
the characteristic polynomial, the Routh conditions, the stable range of the named gain,
and — when every parameter is a number — the poles, the verdict and the steady-state error
by the final value theorem (refused, with the reason, when the loop is not asymptotically
stable), checked against the step response. The TOML file of the command is read by
:func:`roboctrl.scenario.force.analyse_force_file`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .._deprecated import moved
from ..errors import InfeasibleError

if TYPE_CHECKING:
    from .force import ForceLoop

__all__ = ["ForceReport", "analyse_force"]


@dataclass
class ForceReport:
    lines: list = field(default_factory=list)  # (label, text, latex)
    loop: ForceLoop | None = None  # the loop analysed
    gain: str | None = None  # the gain whose stable range is reported

    def add(self, label: str, text: str, latex: str | None = None) -> None:
        self.lines.append((label, text, latex))

    def to_text(self) -> str:
        w = max(len(label) for label, _, _ in self.lines)
        return "\n".join(f"{label.rjust(w)}: {text}" for label, text, _ in self.lines)

    def to_markdown(self) -> str:
        out = ["### Force loop in the Laplace domain (formulary §15)", ""]
        for label, text, latex in self.lines:
            out.append(f"- **{label}**: " + (f"${latex}$" if latex else text))
        return "\n".join(out)


def analyse_force(plant: str, plant_params: dict, controller: str, gains: dict, *,
                  F_d: float = 1.0, t_final: float | None = None, gain: str | None = None
                  ) -> tuple[ForceLoop, ForceReport]:
    """Analyse the loop; returns ``(ForceLoop, ForceReport)``."""
    import sympy as sp

    from .._display import set_as_inequality, with_decimal
    from . import force

    exact = lambda v: sp.nsimplify(v, rational=True) if isinstance(v, int | float) else v
    plant_params = {k: exact(v) for k, v in plant_params.items()}
    gains = {k: exact(v) for k, v in gains.items()}
    make_plant = force.mass_spring_plant if plant == "mass_spring" else force.two_mass_plant
    P = make_plant(**plant_params)
    C = force.p_control(**{"Kp": gains["Kp"]}) if controller == "P" else force.pi_control(
        Kp=gains["Kp"], Ki=gains["Ki"])
    loop = force.ForceLoop(P, C)
    rep = ForceReport(loop=loop, gain=gain)
    rep.add("P(s)", str(loop.P), sp.latex(loop.P))
    rep.add("C(s)", str(loop.C), sp.latex(loop.C))
    rep.add("W(s) = PC/(1+PC)", str(loop.W), sp.latex(loop.W))
    rep.add("W_e(s) = 1/(1+PC)", str(loop.We), sp.latex(loop.We))
    rep.add("characteristic polynomial", str(loop.characteristic_polynomial),
            sp.latex(loop.characteristic_polynomial))
    conds = loop.routh_conditions()
    if conds == [0]:
        rep.add("Routh conditions (> 0)", "never satisfied: a first-column entry of the Routh "
                "array vanishes identically (a closed-loop pole with Re ≥ 0 for every value "
                "of the parameters)")
    elif conds:
        rep.add("Routh conditions (> 0)", "; ".join(with_decimal(c) for c in conds),
                r",\ ".join(sp.latex(c) + " > 0" for c in conds))
    else:
        rep.add("Routh conditions (> 0)", "none left to impose: every coefficient is a number")
    if gain is not None:
        rng = loop.stable_range(gain)
        rep.add(f"stable range of {gain}", set_as_inequality(rng, gain), sp.latex(rng))
    if not loop.parameters:
        st = loop.stability()
        rep.add("poles", np.array2string(st["poles"], precision=5))
        rep.add("verdict", st["verdict"])
        from .frequency import margins_text

        rep.add("margins of L = PC", margins_text(loop.margins()))
        try:
            e_inf = loop.steady_state_error(F_d)
            rep.add("steady-state error (FVT)", f"F_e,∞ = W_e(0)·F_d = {e_inf:.6g} for F_d = {F_d:g}")
            if t_final:
                t = np.linspace(0.0, t_final, 2001)
                _, y = loop.step_response(t, F_d=F_d, which="We")
                rep.add("step response check", f"F_e({t_final:g} s) = {y[-1]:.6g} (simulated)")
        except InfeasibleError as exc:
            rep.add("steady-state error (FVT)", f"refused: {exc}")
    else:
        rep.add("steady-state error (FVT)", f"W_e(0)·F_d = {loop.steady_state_error_symbolic()}·F_d, "
                "valid only where the Routh conditions hold")
        if t_final:
            rep.add("step response check", "not simulated: the parameters "
                    f"{', '.join(sorted(map(str, loop.parameters)))} are symbols")
    return loop, rep


def _new_home():  # the deprecation shim's lazy import (listed in tests/test_layers.py)
    from ..scenario import force

    return force


__getattr__ = moved(__name__, ("analyse_force_file",), _new_home)
