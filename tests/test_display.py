"""What a person reads: the terminal output of derive / analyse-force / --version and the
helpers of roboctrl._display (inequalities with decimals, pretty equations, HTML tables)."""

from __future__ import annotations

import importlib.metadata
import re

import numpy as np
import pytest
import sympy as sp

from roboctrl._display import (
    html_table,
    number,
    plain_lhs,
    pretty_equation,
    set_as_inequality,
    with_decimal,
)
from roboctrl.cli.main import main


def test_derive_prints_a_unicode_drawing_by_default(capsys):
    assert main(["derive", "2r"]) == 0
    out = capsys.readouterr().out
    assert "$$" not in out and "\\begin" not in out and "_{" not in out
    assert "a₂ = dc₂⋅l₁⋅m₂" in out
    # M(q) drawn as a bracketed 2×2 block, its name on the middle line
    lines = out.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("M(q) = "))
    assert lines[i - 1].lstrip().startswith("⎡") and lines[i + 1].lstrip().startswith("⎣")
    assert "a₁ + 2⋅a₂⋅cos(q₂)" in lines[i - 1]


def test_derive_latex_and_markdown_on_request(capsys):
    assert main(["derive", "2r", "--latex"]) == 0
    out = capsys.readouterr().out
    assert "\\begin{align*}" in out and "a_{2} &= dc_{2} l_{1} m_{2}" in out and "$$" not in out
    assert main(["derive", "2r", "--markdown"]) == 0
    assert "$$" in capsys.readouterr().out
    assert main(["derive", "2r", "--markdown", "--latex"]) == 2
    assert "--latex, --markdown" in capsys.readouterr().err


def test_version_comes_from_the_metadata(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"roboctrl {importlib.metadata.version('roboctrl')}"


def test_analyse_force_prints_the_bound_with_its_decimal(capsys):
    assert main(["analyse-force", "examples/force_p_symbolic.toml"]) == 0
    out = capsys.readouterr().out
    m = re.search(r"stable range of K_I: 0 < K_I < (.+) ≈ ([0-9.]+)\n", out)
    assert m, out
    exact = float(sp.sympify(m.group(1)))
    # independently: the Routh condition -2209 K² - 166125 K + 33750 > 0 (its numerator)
    # changes sign at the positive root of the quadratic
    root = max(np.roots([-2209.0, -166125.0, 33750.0]).real)
    assert exact == pytest.approx(root, rel=1e-12)
    assert float(m.group(2)) == pytest.approx(root, rel=1e-3)
    assert "Interval" not in out


@pytest.mark.parametrize(("region", "text"), [
    (sp.Interval.open(0, 50), "0 < k < 50"),
    (sp.Interval(0, 50), "0 ≤ k ≤ 50"),
    (sp.Interval.open(1, sp.oo), "k > 1"),
    (sp.Interval(-sp.oo, 2), "k ≤ 2"),
    (sp.S.EmptySet, "no real value of k"),
    (sp.S.Reals, "every real k"),
    (sp.FiniteSet(sp.Rational(1, 3)), "k = 1/3 ≈ 0.3333"),
    (sp.Union(sp.Interval.open(-2, -1), sp.Interval.open(1, 2)), "-2 < k < -1 or 1 < k < 2"),
])
def test_sets_as_inequalities(region, text):
    assert set_as_inequality(region, "k") == text


def test_decimals_only_beside_exact_non_integers():
    assert with_decimal(sp.Rational(-1, 4)) == "-1/4 ≈ -0.25"
    assert with_decimal(sp.Integer(3)) == "3" and with_decimal(sp.oo) == "oo"
    assert with_decimal(sp.Symbol("K") + 1) == "K + 1"
    assert number(float("nan")) == "—" and number(None) == "—"
    assert number(0.012345, unit="rad") == "0.01235 rad"


def test_pretty_equation_and_names():
    text = pretty_equation("M(q)", sp.Matrix([[1, 2], [3, 4]]))
    assert text.splitlines() == ["       ⎡1  2⎤", "M(q) = ⎢    ⎥", "       ⎣3  4⎦"]
    assert plain_lhs(r"S(q, \dot q)") == "S(q, q̇)" and plain_lhs("c_{112}") == "c₁₁₂"


def test_html_table_escapes_its_cells():
    out = html_table(["a<b"], [["<script>"]], title="T & U")
    assert "<script>" not in out and "&lt;script&gt;" in out and "T &amp; U" in out
    assert "overflow-x:auto" in out


# ---------------------------------------------------------------- notebook displays
def _visible_latex(html_text):
    """Raw LaTeX left outside the MathML (what a reader would see as source)."""
    outside = re.sub(r"<math.*?</math>", "", html_text, flags=re.S)
    return re.findall(r"\\(?:frac|dot|begin|left)|\$\$", outside)


def test_symbolic_model_displays():
    from roboctrl.models import symbolic

    m = symbolic.planar(2)
    html = m._repr_html_()
    # 5 coefficients, M(q) and g(q), each a block of MathML
    assert html.count('<math display="block">') == 7 and not _visible_latex(html)
    assert "<mtext>a₂</mtext>" in html and "<mtext>M(q)</mtext>" in html
    tex = m._repr_latex_()
    assert tex.startswith("$$\\begin{aligned}") and "a_{2} &= dc_{2} l_{1} m_{2}" in tex


def test_condition_report_display():
    from roboctrl.analysis import check_conditions
    from roboctrl.control import PDGravityCompensation
    from roboctrl.models import Planar2R

    robot = Planar2R()
    law = PDGravityCompensation(robot, Kp=np.diag([100.0, 100.0]), Kd=np.diag([20.0, 20.0]),
                                q_d=[1.0, 0.5])
    report = check_conditions(law, robot)
    html = report._repr_html_()
    assert html.count("<tr>") == len(report.conditions) + 1
    assert "PDGravityCompensation: satisfied" in html and "<math" in html
    assert not _visible_latex(html) and "λ_min(Kp) &gt; α" in html
    assert repr(report) == (f"ConditionReport(PDGravityCompensation: satisfied; alpha = "
                            f"{report.alpha:.6g} (closed form); 4 of 4 conditions hold)")


def test_force_loop_displays():
    from roboctrl.analysis.force import ForceLoop, mass_spring_plant, pi_control

    loop = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, "K_I"))
    html = loop._repr_html_()
    assert html.count("<math") == 5 and "parameters: K_I" in html and not _visible_latex(html)
    assert "\\frac{100}{s^{2} + 10 s + 100}" in loop._repr_latex_()
    numeric = ForceLoop(mass_spring_plant(1, 100, 10), pi_control(4, 20))._repr_html_()
    assert "asymptotically stable: every closed-loop pole has Re &lt; 0" in numeric


def test_comparison_table_display():
    from roboctrl.control import FeedbackLinearization, PadenPanja
    from roboctrl.models import Planar2R
    from roboctrl.simulation.compare import compare_laws
    from roboctrl.trajectory import Quintic

    robot = Planar2R()
    ref = Quintic([0.0, 0.0], [1.0, 0.5], T=0.2)
    table = compare_laws(robot, {"FL": FeedbackLinearization(robot, 100.0, 20.0, ref),
                                 "PP": PadenPanja(robot, 100.0, 20.0, ref)}, 0.2,
                         q0=[0.1, 0.0], dt=5e-3, backend="numpy")
    html = table._repr_html_()
    for head in ("RMS ‖e‖ [rad]", "final ‖e‖ [rad]", "max ‖e‖ [rad]", "peak |u| [N·m]"):
        assert f"<th>{head}</th>" in html
    assert f"<td>{table['PP']['rms_error']:.4g}</td>" in html and html.count("<tr>") == 3
