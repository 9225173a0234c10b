"""Frequency-domain figures of a force loop (formulary §15): Bode and Nyquist plots of the
loop gain :math:`L = PC`, the root locus over a controller gain with the Routh range marked.

The drawing lives with the loop (:mod:`roboctrl.analysis.frequency`, so that
:meth:`~roboctrl.analysis.force.ForceLoop.bode` and friends need no upper layer); this module
gathers the views: one panel figure, or one PNG file per view (``roboctrl analyse-force
--plot DIR``). Numbers through python-control; figures without pyplot state.
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

from ..analysis.frequency import draw_bode, draw_nyquist, draw_root_locus
from ..errors import ParameterError
from .timeseries import new_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..analysis.force import ForceLoop

__all__ = ["plot_bode", "plot_nyquist", "plot_root_locus", "plot_force_frequency",
           "write_force_figures", "force_figure_names"]


def plot_bode(loop: ForceLoop, ax: list[Axes] | None = None) -> Figure:
    """Bode plot of :math:`L(j\\omega)` with gain and phase margins (python-control)."""
    return loop.bode(ax)


def plot_nyquist(loop: ForceLoop, ax: Axes | None = None) -> Figure:
    """Nyquist plot of :math:`L(j\\omega)` around −1 (python-control)."""
    return loop.nyquist(ax)


def plot_root_locus(loop: ForceLoop, ax: Axes | None = None, gain: str | None = None) -> Figure:
    """Root locus over ``gain`` (default: the scaling :math:`C \\to kC`), the Routh range
    and the design marked."""
    return loop.root_locus(ax, gain=gain)


def plot_force_frequency(loop: ForceLoop, fig: Figure | None = None, gain: str | None = None,
                         *, ax: Sequence[Axes] | None = None, **values: float) -> Figure:
    """One figure: Bode (magnitude, phase), Nyquist and root locus of the loop with
    ``values`` substituted; the root locus over ``gain`` (default :math:`C \\to kC`), its
    design value taken from ``values``. ``ax``: four Axes of the caller's (magnitude,
    phase, Nyquist, root locus) instead of a new figure."""
    free = loop.subs(**values).parameters if values else loop.parameters
    if free:
        raise ParameterError(f"loop: give numbers for {sorted(map(str, free))} to "
                             "draw its frequency response")
    if ax is not None:
        fig, axes = new_figure(4, 1, ax=ax)
        mag_phase, nyquist, locus = axes[:2, 0], axes[2, 0], axes[3, 0]
    else:
        fig, axes = new_figure(2, 3, fig=fig, figsize=(13.0, 5.6))
        gs = axes[0, 1].get_gridspec()
        for a in (*axes[:, 1], *axes[:, 2]):
            a.remove()
        mag_phase, nyquist, locus = axes[:, 0], fig.add_subplot(gs[:, 1]), fig.add_subplot(gs[:, 2])
    L = loop.to_control("L", **values)
    ls = loop.locus_system(gain, **values)
    draw_bode(L, mag_phase)
    draw_nyquist(L, nyquist)
    draw_root_locus(ls["G"], design=ls["design"], routh=ls["routh"],
                    crossings=loop.locus_crossings(gain, **values), name=ls["name"], ax=locus)
    return fig


def force_figure_names(gain: str | None = None) -> list[str]:
    """The files :func:`write_force_figures` writes (for a refusal to overwrite them)."""
    return ["bode.png", "nyquist.png", "root_locus.png"] if gain is None else \
        [f"root_locus_{gain}.png"]


def write_force_figures(loop: ForceLoop, directory: str | os.PathLike[str],
                        gain: str | None = None, dpi: int = 96) -> list[str]:
    """Write ``bode.png``, ``nyquist.png`` and ``root_locus.png`` (over :math:`kC`) of a
    numeric loop into ``directory``; with a symbolic ``gain`` (every other parameter a
    number) only ``root_locus_<gain>.png``. Returns the paths written."""
    if gain is None and loop.parameters:
        raise ParameterError(f"loop: give numbers for {sorted(map(str, loop.parameters))} (or "
                             "name one as the gain) to draw its frequency response")
    draw = {"bode.png": loop.bode, "nyquist.png": loop.nyquist,
            "root_locus.png": loop.root_locus} if gain is None else {
        f"root_locus_{gain}.png": lambda: loop.root_locus(gain=gain)}
    figures = {name: draw[name] for name in force_figure_names(gain)}
    out = pathlib.Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, draw in figures.items():
        path = out / name
        draw().savefig(path, dpi=dpi)
        written.append(str(path))
    return written
