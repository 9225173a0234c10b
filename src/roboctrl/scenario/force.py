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
from .build import BAD_VALUE, ScenarioError, _first_line, _fmt, _is_number, _k, _table, parse_toml

__all__ = ["analyse_force_file"]

_PLANTS = {"mass_spring": ("m", "k_e", "d", "d_e"),
           "two_mass": ("m1", "m2", "k", "k_e", "d", "d_e", "d1")}
_CONTROLLERS = {"P": ("Kp",), "PI": ("Kp", "Ki")}
MAX_SYMBOL = 40       # characters of a symbol name
MAX_T_FINAL = 1e6     # s, of the step response (sampled on a fixed number of points)


def analyse_force_file(path: str | os.PathLike[str]) -> ForceReport:
    """Read, validate (errors with key paths) and analyse a force-loop file."""
    spec = parse_toml(pathlib.Path(path))
    for k in spec:
        if k not in ("plant", "controller", "analysis"):
            raise ScenarioError(f"{_k(k)}: unknown section; expected plant, controller, analysis")

    def params(section, allowed, names):
        t = _table(spec, section, True)
        out = {}
        for k, v in t.items():
            if k == "type":
                continue
            if k not in allowed:
                raise ScenarioError(f"{section}.{_k(k)}: unknown key; expected some of "
                                    f"{list(allowed)}")
            if not (_is_number(v) or (isinstance(v, str) and v.isidentifier()
                                      and len(v) <= MAX_SYMBOL)):
                raise ScenarioError(f"{section}.{k}: expected a number or a symbol name (at most "
                                    f"{MAX_SYMBOL} characters), got {_fmt(v)}")
            if v == "s":  # it would print as, but not be, the Laplace variable
                raise ScenarioError(f"{section}.{k}: the symbol name 's' is the Laplace "
                                    f"variable; choose another name")
            if _is_number(v) and v < 0:
                raise ScenarioError(f"{section}.{k}: expected a non-negative value, got {v}")
            out[k] = v
        kind = t.get("type")
        if not isinstance(kind, str) or kind not in names:
            raise ScenarioError(f"{section}.type: expected one of {names}, got {_fmt(kind)}")
        return kind, out

    ptype, pp = params("plant", sum(_PLANTS.values(), ()), sorted(_PLANTS))
    bad = set(pp) - set(_PLANTS[ptype])
    if bad:
        raise ScenarioError(f"plant.{sorted(bad)[0]}: not a parameter of a {ptype} plant "
                            f"({list(_PLANTS[ptype])})")
    ctype, cc = params("controller", ("Kp", "Ki"), sorted(_CONTROLLERS))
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
            raise ScenarioError(f"analysis.{_k(k)}: unknown key; expected F_d, t_final, gain")
    F_d = an.get("F_d", 1.0)
    if not _is_number(F_d):
        raise ScenarioError(f"analysis.F_d: expected a number, got {_fmt(F_d)}")
    t_final = an.get("t_final")
    if t_final is not None and (not _is_number(t_final) or not 0 < t_final <= MAX_T_FINAL):
        raise ScenarioError(f"analysis.t_final: expected a positive number of at most "
                            f"{MAX_T_FINAL:g} s, got {_fmt(t_final)}")
    gain = an.get("gain")
    if gain is not None:
        names = sorted({v for v in (*pp.values(), *cc.values()) if isinstance(v, str)})
        if not isinstance(gain, str) or gain not in names:
            raise ScenarioError(f"analysis.gain: expected the name of a symbolic parameter of "
                                f"the file ({', '.join(names) or 'none: every value is a number'}"
                                f"), got {_fmt(gain)}")
    try:
        return analyse_force(ptype, pp, ctype, cc, F_d=float(F_d), t_final=t_final, gain=gain)[1]
    except BAD_VALUE as exc:
        raise ScenarioError(f"analysis: {_first_line(exc)}") from None
