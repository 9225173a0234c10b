"""``roboctrl analyse-force FILE``: a Laplace-domain force loop from a TOML file.

.. code-block:: toml

    [plant]                 # type: "mass_spring" (m, k_e, d, d_e) or "two_mass" (m1, m2, k, k_e, d, d_e, d1)
    type = "mass_spring"
    m = 1.0
    k_e = 100.0
    d = 10.0
    [controller]            # type: "P" (Kp) or "PI" (Kp, Ki); a gain may be a name (a symbol)
    type = "PI"
    Kp = 4.0
    Ki = "K_I"
    [analysis]
    F_d = 10.0              # the force step
    t_final = 3.0           # for the step response (needs every parameter numeric)
    gain = "K_I"            # report the range of this symbol that keeps the loop stable

The report gives P(s), C(s), W(s), W_e(s), the characteristic polynomial, the Routh
conditions, the stable range of the named gain, and — when every parameter is a number —
the poles, the verdict and the steady-state error by the final value theorem (refused, with
the reason, when the loop is not asymptotically stable), checked against the step response.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import numpy as np

from ..errors import InfeasibleError

__all__ = ["ForceReport", "analyse_force", "analyse_force_file"]

_PLANTS = {"mass_spring": ("m", "k_e", "d", "d_e"),
           "two_mass": ("m1", "m2", "k", "k_e", "d", "d_e", "d1")}
_CONTROLLERS = {"P": ("Kp",), "PI": ("Kp", "Ki")}


@dataclass
class ForceReport:
    lines: list = field(default_factory=list)  # (label, text, latex)

    def add(self, label, text, latex=None):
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
                  F_d: float = 1.0, t_final: float | None = None, gain: str | None = None):
    """Analyse the loop; returns ``(ForceLoop, ForceReport)``."""
    import sympy as sp

    from . import force

    exact = lambda v: sp.nsimplify(v, rational=True) if isinstance(v, int | float) else v
    plant_params = {k: exact(v) for k, v in plant_params.items()}
    gains = {k: exact(v) for k, v in gains.items()}
    make_plant = force.mass_spring_plant if plant == "mass_spring" else force.two_mass_plant
    P = make_plant(**plant_params)
    C = force.p_control(**{"Kp": gains["Kp"]}) if controller == "P" else force.pi_control(
        Kp=gains["Kp"], Ki=gains["Ki"])
    loop = force.ForceLoop(P, C)
    rep = ForceReport()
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
        rep.add("Routh conditions (> 0)", "; ".join(str(c) for c in conds),
                r",\ ".join(sp.latex(c) + " > 0" for c in conds))
    else:
        rep.add("Routh conditions (> 0)", "none left to impose: every coefficient is a number")
    if gain is not None:
        rng = loop.stable_range(gain)
        rep.add(f"stable range of {gain}", str(rng), sp.latex(rng))
    if not loop.parameters:
        st = loop.stability()
        rep.add("poles", np.array2string(st["poles"], precision=5))
        rep.add("verdict", st["verdict"])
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


def analyse_force_file(path) -> ForceReport:
    """Read, validate (errors with key paths) and analyse a force-loop file."""
    from ..scenario.build import ScenarioError, _is_number, _table, parse_toml

    spec = parse_toml(pathlib.Path(path))
    for k in spec:
        if k not in ("plant", "controller", "analysis"):
            raise ScenarioError(f"{k}: unknown section; expected plant, controller, analysis")

    def params(section, allowed, required=()):
        t = _table(spec, section, True)
        out = {}
        for k, v in t.items():
            if k == "type":
                continue
            if k not in allowed:
                raise ScenarioError(f"{section}.{k}: unknown key; expected some of {list(allowed)}")
            if not (_is_number(v) or (isinstance(v, str) and v.isidentifier())):
                raise ScenarioError(f"{section}.{k}: expected a number or a symbol name, got {v!r}")
            if v == "s":  # it would print as, but not be, the Laplace variable
                raise ScenarioError(f"{section}.{k}: the symbol name 's' is the Laplace "
                                    f"variable; choose another name")
            if _is_number(v) and v < 0:
                raise ScenarioError(f"{section}.{k}: expected a non-negative value, got {v}")
            out[k] = v
        for r in required:
            if r not in out:
                raise ScenarioError(f"{section}.{r}: missing")
        return t.get("type"), out

    ptype, pp = params("plant", sum(_PLANTS.values(), ()))
    if ptype not in _PLANTS:
        raise ScenarioError(f"plant.type: expected one of {sorted(_PLANTS)}, got {ptype!r}")
    bad = set(pp) - set(_PLANTS[ptype])
    if bad:
        raise ScenarioError(f"plant.{sorted(bad)[0]}: not a parameter of a {ptype} plant "
                            f"({list(_PLANTS[ptype])})")
    ctype, cc = params("controller", ("Kp", "Ki"))
    if ctype not in _CONTROLLERS:
        raise ScenarioError(f"controller.type: expected \"P\" or \"PI\", got {ctype!r}")
    for r in _CONTROLLERS[ctype]:
        if r not in cc:
            raise ScenarioError(f"controller.{r}: missing for a {ctype} controller")
    if ctype == "P" and "Ki" in cc:
        raise ScenarioError("controller.Ki: a P controller has no Ki; use type = \"PI\"")
    if ctype == "P" and cc["Kp"] == 0:
        raise ScenarioError("controller.Kp: expected a positive gain for a P controller "
                            "(C = K_P > 0, formulary §15), got 0")
    an = _table(spec, "analysis", False)
    for k in an:
        if k not in ("F_d", "t_final", "gain"):
            raise ScenarioError(f"analysis.{k}: unknown key; expected F_d, t_final, gain")
    F_d = an.get("F_d", 1.0)
    if not _is_number(F_d):
        raise ScenarioError(f"analysis.F_d: expected a number, got {F_d!r}")
    t_final = an.get("t_final")
    if t_final is not None and (not _is_number(t_final) or t_final <= 0):
        raise ScenarioError(f"analysis.t_final: expected a positive number, got {t_final!r}")
    gain = an.get("gain")
    if gain is not None:
        names = sorted({v for v in (*pp.values(), *cc.values()) if isinstance(v, str)})
        if not isinstance(gain, str) or gain not in names:
            raise ScenarioError(f"analysis.gain: expected the name of a symbolic parameter of "
                                f"the file ({', '.join(names) or 'none: every value is a number'}"
                                f"), got {gain!r}")
    try:
        return analyse_force(ptype, pp, ctype, cc, F_d=float(F_d), t_final=t_final, gain=gain)[1]
    except ValueError as exc:
        raise ScenarioError(f"analysis: {exc}") from None
