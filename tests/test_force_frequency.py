"""Frequency-domain views of the force loops: margins, root locus and the Routh range agree.

Independent routes: the imaginary-axis crossing of the root locus by bisection on the largest
real part of the closed-loop poles (numpy roots of the characteristic polynomial, not
python-control), the gain margin against the Routh limit of the scaled controller, the phase
crossover against the imaginary part of the poles at that limit, the phase margin from
L(jω) evaluated by SymPy.
"""

import pathlib

import numpy as np
import pytest
import sympy as sp

from roboctrl.analysis.force import ForceLoop, mass_spring_plant, p_control, pi_control, s, two_mass_plant
from roboctrl.cli.main import main
from roboctrl.scenario.force import analyse_force_file

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples"


def _crossing_by_bisection(loop, name, lo, hi):
    """The gain in (lo, hi) where max Re of the closed-loop poles changes sign."""
    k = next(x for x in loop.parameters if str(x) == name)
    coeffs = sp.lambdify(k, sp.Poly(loop.characteristic_polynomial, s).all_coeffs())
    f = lambda g: np.roots(np.array(coeffs(g), dtype=float)).real.max()
    assert f(lo) < 0 < f(hi)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
    return 0.5 * (lo + hi)


def test_root_locus_crosses_the_imaginary_axis_at_the_routh_limit_of_analyse_force():
    report = analyse_force_file(EXAMPLES / "force_p_symbolic.toml")
    line = dict((label, text) for label, text, _ in report.lines)["stable range of K_I"]
    routh = float(report.loop.stable_range("K_I").sup)
    assert str(report.loop.stable_range("K_I").sup) in line  # the limit the command printed
    crossing = _crossing_by_bisection(report.loop, "K_I", 0.5 * routh, 2.0 * routh)
    assert crossing == pytest.approx(routh, abs=1e-6)
    (from_locus,) = report.loop.locus_crossings("K_I")  # python-control's locus
    assert from_locus == pytest.approx(routh, abs=1e-6)
    assert report.loop.locus_system("K_I")["routh"] == pytest.approx((0.0, routh), abs=1e-12)


@pytest.mark.parametrize("P, C, name, design", [
    (mass_spring_plant(1, 100, 10), sp.Symbol("K", positive=True) * pi_control(1, 15), "K",
     1.5),                                                            # K (1 + 15/s): limit 2
    (two_mass_plant(1, 0.5, 200, 100, 2), p_control("K"), "K", 0.5),  # two masses under P
])
def test_gain_margin_is_the_routh_limit_over_the_design_gain(P, C, name, design):
    loop = ForceLoop(P, C)
    K_routh = float(loop.stable_range(name).sup)
    numeric = loop.subs(**{name: design})
    m = numeric.margins()
    assert m["gain_margin"] == pytest.approx(K_routh / design, rel=1e-6)
    # scaling the whole controller by k: the same limit (C is linear in the gain here)
    assert numeric.locus_system()["routh"][1] == pytest.approx(K_routh / design, rel=1e-9)
    # the phase crossover is the frequency of the poles on the imaginary axis at the limit
    at_limit = loop.poles(**{name: K_routh})
    on_axis = at_limit[np.abs(at_limit.real) < 1e-6 * np.abs(at_limit).max()]
    assert m["phase_crossover"] == pytest.approx(np.abs(on_axis.imag).max(), rel=1e-6)
    # the phase margin: |L(jω_gc)| = 1 and 180° + ∠L(jω_gc)
    L = sp.lambdify(s, numeric.open_loop)(1j * m["gain_crossover"])
    assert abs(L) == pytest.approx(1.0, rel=1e-6)
    assert m["phase_margin"] == pytest.approx((180.0 + np.degrees(np.angle(L))) % 360.0,
                                              abs=1e-6)


def test_the_margins_are_printed_and_drawn(capsys):
    """analyse-force prints the margins of a numeric loop; the Bode figure's title carries
    the same line (python-control's read "Gm = inf (at nan rad/s)" without a crossing)."""
    from roboctrl.analysis.frequency import margins_text

    finite = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(1.5, 22.5))  # K = 1.5 above
    m = finite.margins()
    assert margins_text(m) == (f"gain margin {m['gain_margin']:.3g} "
                               f"({20 * np.log10(m['gain_margin']):.1f} dB) at ω = "
                               f"{m['phase_crossover']:.3g} rad/s; phase margin "
                               f"{m['phase_margin']:.1f}° at ω = {m['gain_crossover']:.3g} rad/s")
    assert m["gain_margin"] == pytest.approx(2.0 / 1.5, rel=1e-6)
    assert "nan" not in finite.bode().axes[0].get_title()
    assert main(["analyse-force", str(EXAMPLES / "force_pi.toml")]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if "margins of L = PC" in x]
    assert len(line) == 1 and "gain margin ∞ (the phase never reaches −180°)" in line[0]
    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, 20))  # force_pi.toml
    assert line[0].endswith(margins_text(loop.margins()))
    assert loop.bode().axes[0].get_title().split("\n")[1:] == margins_text(loop.margins()).split("; ")


def test_a_loop_stable_for_every_gain_has_an_infinite_gain_margin():
    loop = ForceLoop(mass_spring_plant(1, 100, 10), p_control(4))
    assert loop.margins()["gain_margin"] == float("inf")
    assert loop.locus_system()["routh"] == (0.0, float("inf"))
    assert loop.locus_crossings() == []


def test_root_locus_figure_marks_the_routh_limit_on_the_imaginary_axis():
    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(1, 15))
    fig = loop.root_locus()
    (ax,) = fig.axes
    marks = [ln for ln in ax.lines if ln.get_label().startswith("Routh limit")]
    assert len(marks) == 1 and "k = 2" in marks[0].get_label()
    x, y = marks[0].get_data()
    axis = np.abs(np.asarray(x)) < 1e-6
    assert axis.sum() == 2 and np.allclose(np.abs(np.asarray(y)[axis]), np.sqrt(300), rtol=1e-6)
    bode = loop.bode()
    assert len(bode.axes) == 2 and "gain margin 2 (6.0 dB)" in bode.axes[0].get_title()
    assert loop.nyquist().axes


def test_a_far_zero_is_named_not_drawn_into_the_view():
    """The two-mass loop's zero at −100 (a branch ends there only as K_I → ∞) no longer
    squeezes the crossings near the imaginary axis into a corner."""
    loop = ForceLoop(two_mass_plant(1, 0.5, 200, 100, 2), pi_control(0.5, "K_I"))  # the file's
    (ax,) = loop.root_locus(gain="K_I").axes
    lo, hi = ax.get_xlim()
    assert lo > -10 and hi > 0  # the poles at −3 … 0 and the crossings fill the view
    labels = [ln.get_label() for ln in ax.lines]
    assert "zeros off the view: -100" in labels and "zeros" not in labels
    (ax,) = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, 20)).root_locus().axes
    assert "zeros" in [ln.get_label() for ln in ax.lines]  # the zero at −5 is in view


def test_bad_gain_is_refused_with_its_name():
    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control("K_P", "K_I"))
    with pytest.raises(ValueError, match=r"gain: 'x' is not a parameter"):
        loop.locus_system("x")
    with pytest.raises(ValueError, match=r"values: give numbers for \['K_P'\]"):
        loop.locus_system("K_I")


def test_cli_writes_the_figures(tmp_path, capsys):
    assert main(["analyse-force", str(EXAMPLES / "force_pi.toml"), "--plot", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bode.png", "nyquist.png",
                                                         "root_locus.png"]
    capsys.readouterr()
    assert main(["analyse-force", str(EXAMPLES / "force_pi.toml"), "--plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plot:" in err[0] and "bode.png" in err[0] and "--force" in err[0]
    assert main(["analyse-force", str(EXAMPLES / "force_pi.toml"), "--plot", str(tmp_path),
                 "--force"]) == 0
    f = tmp_path / "free.toml"
    f.write_text('[plant]\ntype = "mass_spring"\nm = 1.0\nk_e = 100.0\nd = 10.0\n'
                 '[controller]\ntype = "P"\nKp = "K_P"\n')
    capsys.readouterr()
    assert main(["analyse-force", str(f), "--plot", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--plot: loop: give numbers for ['K_P']" in err[0]
    # --plot into a file: refused before the analysis, with or without --force
    (tmp_path / "afile").write_text("")
    for force in ((), ("--force",)):
        assert main(["analyse-force", str(EXAMPLES / "force_pi.toml"), "--plot",
                     str(tmp_path / "afile"), *force]) == 2
        out, err = capsys.readouterr()
        assert out == "" and err.count("\n") == 1
        assert f"--plot: '{tmp_path / 'afile'}' is a file, not a folder" in err


@pytest.mark.slow
def test_cli_draws_the_root_locus_over_the_named_gain(tmp_path, capsys):
    assert main(["analyse-force", str(EXAMPLES / "force_p_symbolic.toml"), "--plot",
                 str(tmp_path)]) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["root_locus_K_I.png"]
    assert "no Bode or Nyquist plot: they need a number for K_I" in capsys.readouterr().out


def test_the_panel_figure_draws_on_the_callers_axes():
    """plot_force_frequency(ax=four Axes): magnitude, phase, Nyquist, root locus there."""
    from roboctrl.plot import new_figure
    from roboctrl.plot.frequency import plot_force_frequency

    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, "K_I"))
    fig, axes = new_figure(2, 2)
    assert plot_force_frequency(loop, gain="K_I", K_I=20, ax=axes.ravel()) is fig
    assert len(fig.axes) == 4  # nothing added
    assert axes[0, 0].get_ylabel() == "|L(jω)|" and axes[0, 1].get_ylabel() == "∠L(jω) [deg]"
    assert axes[1, 0].get_xlabel() == "Re L(jω)"
    assert axes[1, 1].get_title().startswith("root locus over K_I; stable for K_I ∈ (0, 50)")
