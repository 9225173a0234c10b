"""The report's typesetting pieces: MathML, Markdown, units, "—", sets as inequalities,
figures at 2×, and the tour summary's one-quantity-per-column table."""

from __future__ import annotations

import math
import re

import matplotlib
import pytest
import sympy as sp

matplotlib.use("Agg")

from roboctrl.report.document import (  # noqa: E402
    FIGURE_DPI,
    Formula,
    Report,
    Table,
    latex_mathml,
    markdown_html,
    set_text,
    split_unit,
)


def test_sets_read_as_inequalities_with_decimals():
    k = sp.Symbol("K_I")
    upper = -sp.Rational(166125, 4418) + 525 * sp.sqrt(101209) / 4418
    assert set_text(sp.Interval.open(0, upper), k) == f"0 < K_I < {float(upper):.4g}"
    assert set_text(sp.Interval(1, 2), "x") == "1 ≤ x ≤ 2"
    assert set_text(sp.Interval.Lopen(-sp.oo, 3), "x") == "x ≤ 3"
    assert set_text(sp.Interval.open(0, 1) | sp.Interval.open(2, 3), "x") == "0 < x < 1 or 2 < x < 3"
    assert set_text(sp.S.EmptySet, "x") == "no value" and set_text(sp.S.Reals) == "any value"
    assert set_text(sp.FiniteSet(sp.Rational(1, 3)), "x") == "x = 0.3333"
    assert set_text(sp.Interval.open(1, sp.oo), "k") == "k > 1"


def test_set_text_is_the_displays_inequality_with_decimal_bounds():
    """One writer of sets: the report's cells and the CLI's stable range read alike, the
    CLI adding the exact bound before its decimal."""
    from roboctrl._display import set_as_inequality

    region = sp.Interval.open(0, sp.sqrt(2)) | sp.Interval(3, 4)
    assert set_text(region, "K_I") == set_as_inequality(region, "K_I", exact=False)
    assert set_text(region, "K_I") == "0 < K_I < 1.414 or 3 ≤ K_I ≤ 4"
    assert set_as_inequality(region, "K_I") == "0 < K_I < sqrt(2) ≈ 1.414 or 3 ≤ K_I ≤ 4"


def test_writing_a_report_clears_only_the_figures_an_earlier_one_left(tmp_path):
    """A longer report then a shorter one into the same folder: no stale figNN.png; the
    files a report does not write stay."""
    import matplotlib.pyplot as plt

    def report(n):
        rep = Report("r")
        sec = rep.section("s")
        for _ in range(n):
            fig, _ax = plt.subplots()
            sec.figure(fig, caption="c")
            plt.close(fig)
        return rep

    report(3).write(tmp_path)
    figures = tmp_path / "figures"
    assert sorted(p.name for p in figures.iterdir()) == ["fig00.png", "fig01.png", "fig02.png"]
    (figures / "mine.png").write_bytes(b"x")
    (figures / "fig_extra.png").write_bytes(b"x")
    report(1).write(tmp_path)
    assert sorted(p.name for p in figures.iterdir()) == ["fig00.png", "fig_extra.png", "mine.png"]


def test_latex_becomes_mathml_without_a_namespace_url():
    out = latex_mathml(r"\frac{a}{b} + \dot q")
    assert out.startswith("<math") and "<mfrac>" in out and "http" not in out
    assert 'display="block"' in out and 'display="inline"' in latex_mathml("x", display=False)


def test_a_sympy_formula_is_typeset_by_sympys_printer_with_dotted_symbols():
    q2, qd1, a2 = sp.symbols("q_2 qdot_1 a2")
    f = Formula(sp.Matrix([[a2 * sp.sin(q2) * qd1]]), lhs="S(q, \\dot q)")
    ml = f.to_mathml()
    assert ml.count("<math") == 1 and "<mtable>" in ml and "qdot" not in ml
    assert "&#775;" in ml or "\u0307" in ml                        # the dot over q
    assert f.to_latex().startswith("S(q, \\dot q) = ") and "\\dot{q}_{1}" in f.to_latex()


def test_markdown_is_rendered_and_its_maths_typeset():
    out = markdown_html("**Step 1.** the model\n\n$$M\\ddot q = u$$\n\nwith $K_P > 0$ and a_b_c")
    assert "<strong>Step 1.</strong>" in out and "**" not in out
    assert out.count("<math") == 2 and "$" not in out
    assert "math-block" in out                                     # a display formula scrolls
    assert "a_b_c" in out                                          # no emphasis inside words
    table = markdown_html("| a | b |\n|---|---|\n| 1 | $x$ |")
    assert "<div class='table-wrap'><table>" in table and "<math" in table


def test_table_units_and_not_applicable_cells():
    t = Table(["law", "error [rad]", "peak torque", "note"], [["PD", float("nan"), 1.5, None]],
              units=None)
    assert t.columns() == [("law", None), ("error", "rad"), ("peak torque", None), ("note", None)]
    t = Table(["law", "error", "peak torque"], [["PD", float("nan"), 2.0]], "cap", ["", "rad", "N·m"])
    html = t.to_html()
    assert "no unit" in html and "[rad]" in html and "[N·m]" in html
    assert "nan" not in html and "—" in html
    assert "<p class='caption'>cap</p>" in html and "table-wrap" in html
    md = t.to_markdown()
    assert "| law | error [rad] | peak torque [N·m] |" in md and "| PD | — | 2 |" in md
    text = t.to_text()
    assert text.splitlines()[0].split() == ["law", "error", "[rad]", "peak", "torque", "[N·m]"]
    assert split_unit("feature error [px]") == ("feature error", "px")
    assert split_unit("12 trials") == ("12 trials", None)


def test_sympy_cells_are_maths_in_html_and_latex_in_markdown():
    dc1, m1 = sp.symbols("dc1 m1")
    t = Table(["coefficient", "expression"], [[sp.Symbol("a1"), dc1**2 * m1]])
    assert "dc1**2" not in t.to_html() and t.to_html().count("<math") == 2
    assert "$dc_{1}^{2} m_{1}$" in t.to_markdown()


def test_figures_are_twice_the_screen_resolution():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4, 3))
    fig.add_subplot().plot([0, 1], [0, 1])
    report = Report("r")
    report.section("s").figure(fig, "a line")
    html = report.to_html()
    width = int(re.search(r"<img[^>]* width='(\d+)'", html).group(1))
    assert width == 4 * 96 and FIGURE_DPI == 192
    png = report.sections[0].blocks[0][1][0]
    assert int.from_bytes(png[16:20], "big") == 4 * FIGURE_DPI     # pixels: 2× the CSS width
    assert "<meta name='viewport'" in html


def test_summary_has_one_error_column_per_quantity_named_by_the_notes():
    from roboctrl.report.tour import JOINT_ERROR, TIP_ERROR, summary_table
    from roboctrl.report.tour_context import Row

    rows = [Row("§8", "PD", "satisfied", 1e-3, 20.0, 0.1, JOINT_ERROR),
            Row("§13", "Cartesian FL", "satisfied", 2e-4, 30.0, 0.2, TIP_ERROR),
            Row("§17", "IBVS", "—", 0.5, float("nan"), 0.3, "feature error [px]"),
            Row("models", "identities", "skew ✓", float("nan"), float("nan"), 0.05),
            Row("§9", "ILC", "satisfied", 3e-6, float("nan"), 0.4, "12 trials")]
    t = summary_table(rows)
    names = [n for n, _ in t.columns()]
    units = [u for _, u in t.columns()]
    assert names[:3] == ["section", "law", "conditions"] and names[-1] == "wall time"
    assert units[3:6] == ["rad", "m", "px"] and "" in units and None not in units
    assert "final error" in names and "note" in names              # a note without a unit
    cells = {r[1]: r for r in t.rows}
    assert cells["PD"][3] == 1e-3 and cells["PD"][4] is None       # one quantity per column
    assert cells["Cartesian FL"][4] == 2e-4 and cells["IBVS"][5] == 0.5
    assert math.isnan(rows[3].final_error) and cells["identities"][3:6] == [None, None, None]
    assert "nan" not in t.to_html() and "nan" not in t.to_markdown()


@pytest.mark.parametrize("cls", [sp.Interval.open(0, 50)])
def test_a_set_in_a_cell_reads_as_an_inequality(cls):
    assert "<td>0 &lt; x &lt; 50</td>" in Table(["stable for"], [[cls]]).to_html()


def test_a_quantity_named_with_or_without_its_norm_is_one_column():
    from roboctrl.report.tour import summary_table
    from roboctrl.report.tour_context import Row

    t = summary_table([Row("a", "x", "—", 1.0, 2.0, 0.1, "joint error ‖e‖ [rad]"),
                       Row("b", "y", "—", 3.0, 4.0, 0.1, "joint error [rad]")])
    assert [n for n, _ in t.columns()].count("joint error") == 1
    assert [r[3] for r in t.rows] == [1.0, 3.0]


def test_figure_png_is_the_pixels_of_savefig_in_one_draw():
    """figure_png draws the canvas once (layout included) and writes its pixels: the image,
    the dpi and the metadata of fig.savefig at that dpi; the figure's own dpi is kept."""
    import io

    import numpy as np
    from matplotlib.figure import Figure
    from PIL import Image

    from roboctrl.report.document import figure_png

    def figure():
        fig = Figure(figsize=(4.2, 2.6), layout="constrained")
        ax = fig.subplots(1, 2)
        t = np.linspace(0, 3, 400)
        ax[0].plot(t, np.sin(7 * t), label="$\\sin 7t$")
        ax[0].set(xlabel="t [s]", ylabel="q [rad]", title="a long title that needs room")
        ax[0].legend()
        ax[1].semilogy(t, np.exp(-t) + 1e-6)
        return fig

    fig = figure()
    data = figure_png(fig, dpi=150)
    assert fig.dpi == 100.0  # matplotlib's default, unchanged
    buf = io.BytesIO()
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    ref = figure()
    FigureCanvasAgg(ref)
    ref.savefig(buf, format="png", dpi=150)
    ours, theirs = Image.open(io.BytesIO(data)), Image.open(io.BytesIO(buf.getvalue()))
    assert ours.size == theirs.size == (630, 390)
    assert ours.info["dpi"] == theirs.info["dpi"]
    assert ours.info.get("Software") == theirs.info.get("Software")
    np.testing.assert_array_equal(np.asarray(ours.convert("RGBA")),
                                  np.asarray(theirs.convert("RGBA")))
    assert ours.mode == "RGB"  # opaque: no alpha channel written
    clear = figure()  # a transparent figure keeps its alpha
    clear.patch.set_alpha(0.0)
    ours = Image.open(io.BytesIO(figure_png(clear, dpi=150)))
    buf = io.BytesIO()
    ref = figure()
    ref.patch.set_alpha(0.0)
    FigureCanvasAgg(ref)
    ref.savefig(buf, format="png", dpi=150)
    assert ours.mode == "RGBA"
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(Image.open(buf).convert("RGBA")))


def test_a_rendered_section_writes_the_same_pages_and_holds_only_text(tmp_path):
    """``Section.rendered()`` (what a tour worker sends to the parent): the report's HTML
    and Markdown are those of the section as made, and its blocks hold no SymPy object."""
    import pickle

    import matplotlib.pyplot as plt

    k = sp.Symbol("K_I")
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])

    def made():
        rep = Report("r")
        sec = rep.section("s")
        sec.text("**bold** with $K_P > 0$\n\n- one\n- two")
        sec.equation(r"M\ddot q + n = u")
        sec.equation(sp.Matrix([[sp.sin(k)]]), lhs="g(q)")
        sec.table(["gain", "set"], [[k ** 2, sp.Interval.open(0, 3)], [1.5, None]], caption="c")
        sec.figure(fig, caption="f")
        sec.page("<p>page</p>", caption="p")
        return rep

    a, b = made(), made()
    b.sections[0] = b.sections[0].rendered()
    assert a.to_html() == b.to_html()
    assert a.to_markdown() == b.to_markdown()
    kinds = [kind for kind, _ in b.sections[0].blocks]
    assert kinds == ["rendered"] * 4 + ["figure", "page"]
    data = pickle.dumps(b.sections[0])
    assert b"sympy" not in data and b"Formula" not in data
    plt.close(fig)


def test_markdown_converter_is_reused_without_state_between_texts():
    """One converter per thread, reset between texts: a list or a footnote-like reference in
    one text leaves nothing in the next."""
    first = markdown_html("- a\n- b\n\n[x]: http://example.org")
    second = markdown_html("[x] alone")
    assert "<li>a</li>" in first and "href" not in second
    assert markdown_html("- a\n- b\n\n[x]: http://example.org") == first
