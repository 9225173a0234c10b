"""The tour's report.html in a real browser (headless Chromium, tests/_browser.py): what a
reader sees is typeset — MathML formulas, rendered Markdown, figures that decode, units in
every summary column, tables that scroll on a phone instead of being cut off. Screenshots of
the first screen (desktop and phone width) go to report/ for a reviewer."""

from __future__ import annotations

import pathlib
import re

import pytest

REPO = pathlib.Path(__file__).resolve().parent.parent
SHOTS = REPO / "report"


@pytest.fixture(scope="module")
def report_html(tmp_path_factory):
    """A small tour: the model section (SymPy matrices), §14 (a worked solution in Markdown
    with its maths), §15 (a Routh range, a units table, a simulation, figures)."""
    from roboctrl.report.tour import run_tour

    out = tmp_path_factory.mktemp("tour")
    assert run_tour(out, only=["Models", "§14", "§15"], jobs=1, progress=False) == 0
    return out / "report.html"


def test_report_reads_as_typeset_maths_and_text(browser_page, report_html, browser_tools):
    b = browser_tools
    browser_page.goto(report_html)
    b.assert_reads_well(browser_page, min_maths=10)
    text = browser_page.page.inner_text("body")
    assert "nan" not in re.findall(r"\b\w+\b", text)                 # "—" where nothing applies
    assert re.search(r"0 < K_I < \d+(\.\d+)?", text), "the stable range as an inequality"
    assert "Interval" not in text and "**" not in text
    # the page is one file: nothing but data: URIs is loaded
    assert browser_page.page.evaluate(
        "performance.getEntriesByType('resource').filter(r => !r.name.startsWith('data:')).length") == 0
    browser_page.screenshot(SHOTS / "browser-report-first-screen.png")


def test_report_figures_are_twice_the_screen_resolution(browser_page, report_html):
    browser_page.goto(report_html)
    ratios = browser_page.page.evaluate("""Array.from(document.images)
        .filter(i => i.src.startsWith('data:image/png'))
        .map(i => i.naturalWidth / i.getBoundingClientRect().width)""")
    assert ratios and min(ratios) >= 1.9, ratios


def test_every_summary_column_names_its_unit(browser_page, report_html):
    browser_page.goto(report_html)
    heads = browser_page.page.evaluate("""() => {
        const h2 = Array.from(document.querySelectorAll('h2')).find(h => h.textContent === 'Summary');
        const table = h2.parentElement.querySelector('table');
        return Array.from(table.querySelectorAll('thead th')).map(th => th.innerText);
    }""")
    assert len(heads) >= 6
    for head in heads:
        assert re.search(r"\[[^\]]+\]|no unit", head), f"summary column without a unit: {head!r}"
    joined = " | ".join(heads)
    assert "[rad]" in joined and "[m]" in joined and "[s]" in joined, joined
    assert "final error\n" not in joined          # no column mixing quantities


def test_report_on_a_phone_scrolls_its_tables_not_the_page(chromium_browser, report_html, browser_tools):
    b = browser_tools
    context = chromium_browser.new_context(viewport={"width": 390, "height": 844},
                                           device_scale_factor=2)
    try:
        bp = b.attach(context.new_page())
        bp.goto(report_html)
        bp.assert_clean()
        page_width = bp.page.evaluate("document.documentElement.scrollWidth")
        assert page_width <= 391, f"the page is {page_width}px wide on a 390px screen"
        wide = bp.page.evaluate("""Array.from(document.querySelectorAll('.table-wrap'))
            .filter(w => w.scrollWidth > w.clientWidth)
            .map(w => getComputedStyle(w).overflowX)""")
        assert wide and set(wide) == {"auto"}, wide      # the summary is wider than a phone
        bp.screenshot(SHOTS / "browser-report-phone.png")
    finally:
        context.close()


@pytest.mark.slow
def test_the_whole_tour_report_reads_well(browser_page, browser_tools, tmp_path):
    """Every section of the tour, as `make tour` writes it."""
    from roboctrl.report.tour import run_tour

    assert run_tour(tmp_path, progress=False) == 0
    browser_page.goto(tmp_path / "report.html")
    browser_tools.assert_reads_well(browser_page, min_maths=20)
    heads = browser_page.page.evaluate("""() => {
        const h2 = Array.from(document.querySelectorAll('h2')).find(h => h.textContent === 'Summary');
        return Array.from(h2.parentElement.querySelector('table').querySelectorAll('thead th'))
                    .map(th => th.innerText);
    }""")
    assert all(re.search(r"\[[^\]]+\]|no unit", h) for h in heads), heads
    assert "nan" not in re.findall(r"\b\w+\b", browser_page.page.inner_text("body"))
    browser_page.screenshot(SHOTS / "browser-report-full-tour.png")
