"""Frequency-domain views of a force loop: margins, Bode, Nyquist, root locus (formulary §15).

The loop gain is :math:`L(s) = P(s)C(s)`; with unity feedback the closed-loop poles are the
roots of the characteristic polynomial :math:`n_P n_C + d_P d_C`. A parameter :math:`k`
entering it linearly splits it as :math:`a(s) + k\\,b(s)`, so the poles are those of
:math:`1 + k\\,G(s) = 0` with :math:`G = b/a` — the root locus over :math:`k` (Evans;
Ogata, *Modern Control Engineering*, ch. 6). For the scaling :math:`kC` of the controller,
:math:`G = L` and the design is :math:`k = 1`; the gain margin of :math:`L` is then the
Routh limit of :math:`k` (Ogata, ch. 7: :math:`K_g = 1/|L(j\\omega_{pc})|`).

Numbers go through python-control (``stability_margins``, ``bode_plot``, ``nyquist_plot``,
``root_locus_map``); drawing is matplotlib on figures without pyplot state. The functions
take the polynomials and transfer functions a :class:`~roboctrl.analysis.force.ForceLoop`
hands out (its ``bode``, ``nyquist``, ``root_locus`` and ``margins`` methods call them).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from .._figure import new_figure
from ..errors import ParameterError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["margins_of", "margins_text", "locus_crossings", "draw_bode", "draw_nyquist", "draw_root_locus"]


def _axes(ax, shape, figsize):
    """``(figure, axes)``: the caller's axes, else a new pyplot-free figure."""
    return new_figure(*shape, ax=ax, figsize=figsize)


def margins_of(L: Any) -> dict:
    """Gain and phase margins of the loop gain ``L`` (a ``control.TransferFunction``).

    ``gain_margin`` :math:`K_g = 1/|L(j\\omega_{pc})|` at the phase crossover
    :math:`\\angle L(j\\omega_{pc}) = -180°` (``inf`` when the phase never crosses),
    ``phase_margin`` :math:`180° + \\angle L(j\\omega_{gc})` at the gain crossover
    :math:`|L(j\\omega_{gc})| = 1` (``inf`` when the gain never crosses 1), the stability
    margin :math:`\\min_\\omega|1 + L(j\\omega)|` and the frequencies [rad/s]
    (python-control ``stability_margins``; Ogata, *Modern Control Engineering*, §7-6).
    """
    import control

    gm, pm, sm, w_pc, w_gc, w_sm = control.stability_margins(L)
    f = lambda x: float("inf") if x is None or not np.isfinite(x) else float(x)
    nan = lambda x: float("nan") if x is None or not np.isfinite(x) else float(x)
    gm = f(gm)
    return {"gain_margin": gm,
            "gain_margin_db": 20 * math.log10(gm) if 0 < gm < float("inf") else
            (float("inf") if gm == float("inf") else float("nan")),
            "phase_margin": f(pm), "stability_margin": f(sm),
            "phase_crossover": nan(w_pc), "gain_crossover": nan(w_gc),
            "stability_margin_frequency": nan(w_sm)}


def margins_text(m: dict) -> str:
    """One line of the margins of :func:`margins_of`: each with its crossover frequency, or
    why it is infinite."""
    gm = (f"gain margin {m['gain_margin']:.3g} ({m['gain_margin_db']:.1f} dB) at "
          f"ω = {m['phase_crossover']:.3g} rad/s" if np.isfinite(m["gain_margin"]) else
          "gain margin ∞ (the phase never reaches −180°)")
    pm = (f"phase margin {m['phase_margin']:.1f}° at ω = {m['gain_crossover']:.3g} rad/s"
          if np.isfinite(m["phase_margin"]) else "phase margin ∞ (|L| never crosses 1)")
    return f"{gm}; {pm}"


def _max_real(G, k: float) -> float:
    """The largest real part of the closed-loop poles of :math:`1 + kG = 0`
    (python-control ``root_locus_map`` at the single gain ``k``)."""
    import control

    loci = control.root_locus_map(G, [k]).loci
    return float(np.max(loci.real))


def locus_crossings(G: Any, k_max: float, *, samples: int = 400, tol: float = 1e-12) -> list:
    """The gains in ``(0, k_max]`` where a branch of the root locus of ``G`` crosses the
    imaginary axis: sign changes of :math:`\\max\\mathrm{Re}\\,p(k)` on a log grid, each
    refined by bisection to the relative tolerance ``tol`` (poles from python-control
    ``root_locus_map``)."""
    if not (np.isfinite(k_max) and k_max > 0):
        raise ParameterError(f"k_max: expected a positive finite gain, got {k_max!r}")
    ks = np.geomspace(k_max * 1e-6, k_max, samples)
    import control

    r = control.root_locus_map(G, ks).loci.real.max(axis=1)
    out = []
    for i in np.flatnonzero(np.sign(r[:-1]) != np.sign(r[1:])):
        lo, hi, rlo = ks[i], ks[i + 1], r[i]
        while hi - lo > tol * hi:
            mid = 0.5 * (lo + hi)
            rm = _max_real(G, mid)
            if np.sign(rm) == np.sign(rlo):
                lo, rlo = mid, rm
            else:
                hi = mid
        out.append(float(0.5 * (lo + hi)))
    return out


def draw_bode(L: Any, ax: Any = None, *, omega: Any = None, title: str = "") -> Figure:
    """Bode plot of the loop gain ``L`` with its margins marked (python-control
    ``bode_plot``); ``ax`` a pair (magnitude, phase) of axes, else a new figure."""
    import control

    fig, axes = _axes(ax, (2, 1), (6.4, 4.8))
    L = control.tf(L, name="L")
    control.bode_plot(L, omega, ax=axes, display_margins=True)
    # the title python-control writes there reads "Gm = inf (at nan rad/s)" without a crossing
    lines = [title or "Bode plot of the loop gain L = PC",
             *margins_text(margins_of(L)).split("; ")]  # a line each: narrow panels
    axes[0, 0].set_title("\n".join(lines), fontsize=9)
    axes[0, 0].set_ylabel("|L(jω)|")
    axes[1, 0].set_ylabel("∠L(jω) [deg]")
    axes[1, 0].set_xlabel("ω [rad/s]")
    return fig


def draw_nyquist(L: Any, ax: Axes | None = None, *, title: str = "") -> Figure:
    """Nyquist plot of the loop gain ``L`` (python-control ``nyquist_plot``, the unit
    circle and the critical point −1 drawn)."""
    import control

    fig, axes = _axes(ax, (1, 1), (5.0, 4.6))
    a = axes[0, 0]
    control.nyquist_plot(L, ax=a, unit_circle=True)
    a.set_title(title or "Nyquist plot of the loop gain L = PC", fontsize=9)
    a.set_xlabel("Re L(jω)")
    a.set_ylabel("Im L(jω)")
    return fig


def draw_root_locus(G: Any, *, design: float | None, routh: tuple[float, float],
                    crossings: list, name: str, ax: Axes | None = None,
                    k_max: float | None = None, samples: int = 300,
                    title: str = "") -> Figure:
    """The root locus of :math:`1 + kG(s) = 0` for :math:`k \\in (0, k_{max}]`: branches
    stable (Re < 0) in blue, unstable in red; open-loop poles ×, zeros ○; the poles at the
    ends of the Routh range ``routh`` (its finite ends) and at the ``design`` gain marked.
    Poles from python-control ``root_locus_map``."""
    import control

    fig, axes = _axes(ax, (1, 1), (5.6, 4.6))
    a = axes[0, 0]
    lo, hi = routh
    ends = [x for x in (lo, hi) if np.isfinite(x) and x > 0]
    top = k_max or 10.0 * max([*ends, *crossings, design or 1.0, 1.0])
    ks = np.concatenate([[0.0], np.geomspace(top * 1e-5, top, samples)])
    loci = control.root_locus_map(G, ks).loci  # (gains, branches)
    stable = (ks > lo) & (ks < hi)
    for j in range(loci.shape[1]):
        z = loci[:, j]
        a.plot(np.where(stable, z.real, np.nan), np.where(stable, z.imag, np.nan),
               color="tab:blue", lw=1.2)
        a.plot(np.where(~stable, z.real, np.nan), np.where(~stable, z.imag, np.nan),
               color="tab:red", lw=1.2)
    p, zz = control.poles(G), control.zeros(G)
    a.plot(p.real, p.imag, "x", color="k", ms=8, label="open-loop poles (k = 0)")
    # the view: the drawn branches and the poles; a zero far beyond them (where a branch
    # ends only as k → ∞) would squeeze the crossing into a corner, so it is named instead
    seen = np.concatenate([loci[np.isfinite(loci)], p])
    lo_x, hi_x = min(seen.real.min(), 0.0), max(seen.real.max(), 0.0)
    half_y = max(np.abs(seen.imag).max(), 1e-9)
    pad_x, pad_y = 0.08 * (hi_x - lo_x) + 1e-9, 0.08 * half_y
    inside = ((zz.real >= lo_x - pad_x) & (zz.real <= hi_x + pad_x)
              & (np.abs(zz.imag) <= half_y + pad_y))
    if inside.any():
        a.plot(zz[inside].real, zz[inside].imag, "o", mfc="none", color="k", ms=7,
               label="zeros")
    if (~inside).any():
        far = ", ".join(f"{z.real:.3g}" + (f"{z.imag:+.3g}j" if z.imag else "")
                        for z in zz[~inside])
        a.plot([], [], " ", label=f"zeros off the view: {far}")
    a.set_xlim(lo_x - pad_x, hi_x + pad_x)
    a.set_ylim(-half_y - pad_y, half_y + pad_y)
    rng = f"{name} ∈ ({lo:.6g}, {'∞' if hi == float('inf') else f'{hi:.6g}'})"
    for x in ends:
        r = control.root_locus_map(G, [x]).loci[0]
        a.plot(r.real, r.imag, "D", color="tab:purple", ms=7,
               label=f"Routh limit {name} = {x:.6g}")
    if design is not None:
        r = control.root_locus_map(G, [design]).loci[0]
        a.plot(r.real, r.imag, "s", color="tab:green", ms=6, label=f"design {name} = {design:g}")
    a.axvline(0.0, color="0.4", lw=0.8)
    a.axhline(0.0, color="0.8", lw=0.6)
    a.set_xlabel("Re s [1/s]")
    a.set_ylabel("Im s [rad/s]")
    a.set_title(title or f"root locus over {name}; stable for {rng}", fontsize=9)
    a.legend(loc="best", fontsize="x-small")
    a.grid(True, alpha=0.3)
    return fig
