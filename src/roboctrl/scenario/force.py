"""``roboctrl analyse-force FILE``: read a Laplace-domain force loop from a TOML file.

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

Every key is checked here (errors start with the key path); the analysis and what its
report gives are those of :func:`roboctrl.analysis.force_file.analyse_force`.
"""

from __future__ import annotations

import os
import pathlib

from ..analysis.force_file import ForceReport, analyse_force
from .build import ScenarioError, _is_number, _table, parse_toml

__all__ = ["analyse_force_file"]

_PLANTS = {"mass_spring": ("m", "k_e", "d", "d_e"),
           "two_mass": ("m1", "m2", "k", "k_e", "d", "d_e", "d1")}
_CONTROLLERS = {"P": ("Kp",), "PI": ("Kp", "Ki")}


def analyse_force_file(path: str | os.PathLike[str]) -> ForceReport:
    """Read, validate (errors with key paths) and analyse a force-loop file."""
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
