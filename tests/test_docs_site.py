"""The documentation site (docs/, Sphinx): it builds with warnings as errors (what `make docs`
does), has the formulary map as its front page, one page per formulary section and an API
page per public package, and reads well in a real browser (tests/_browser.py): maths as
MathML, no raw LaTeX or Markdown, images that decode, nothing fetched from the network.
A screenshot of an API page goes to report/ for a reviewer."""

from __future__ import annotations

import pathlib
import re
import subprocess
import sys
import time

import pytest

# the Sphinx build is 20 CPU-s of make test's budget: the site is checked by make test-slow
# (.ci/run), and built by make docs
pytestmark = pytest.mark.slow

REPO = pathlib.Path(__file__).resolve().parent.parent
DOCS = REPO / "docs"
SHOTS = REPO / "report"


# the build runs no simulation (the section pages show the committed docs/figures; `make
# docs-figures` remakes them): about 20 CPU-s, so make test builds the site, as `make docs` does
@pytest.fixture(scope="module")
def site(tmp_path_factory):
    pytest.importorskip("sphinx", reason="the docs extra is not installed (pip install -e '.[dev]')")
    out = tmp_path_factory.mktemp("docs")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(out / ".doctrees"), str(DOCS), str(out / "html")],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "WARNING" not in proc.stderr, proc.stderr[-3000:]
    return out / "html", time.perf_counter() - t0


def test_the_site_builds_without_warnings(site):
    html, seconds = site
    assert (html / "index.html").exists()
    print(f"docs built in {seconds:.1f} s")


def test_front_page_is_the_formulary_map_and_every_section_has_a_page(site):
    html, _ = site
    index = (html / "index.html").read_text(encoding="utf-8")
    assert "The formulary, mapped to roboctrl" in index
    titles = re.findall(r"^## (.+)$", (DOCS / "formulary.md").read_text(encoding="utf-8"), re.M)
    pages = sorted((html / "_generated" / "formulary").glob("*.html"))
    assert len(pages) == len(titles) >= 10
    regulation = next(p for p in pages if p.name.endswith("-s08.html")).read_text(encoding="utf-8")
    assert "PDGravityCompensation" in regulation and "<img" in regulation   # table + plots


def test_api_reference_documents_every_public_package(site):
    html, _ = site
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from api_pages import PACKAGES
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    for package in PACKAGES:
        page = html / "_generated" / "api" / f"{package}.html"
        assert page.exists(), package
    control = (html / "_generated" / "api" / "roboctrl.control.html").read_text(encoding="utf-8")
    for name in ("PDGravityCompensation", "SlotineLi", "ImpedanceControl"):
        assert f'id="roboctrl.control.{name}"' in control, name
    assert control.count("<math") > 20                     # the docstrings' :math: roles
    for page in html.rglob("*.html"):
        text = page.read_text(encoding="utf-8")
        assert not re.search(r"<script[^>]*(mathjax|katex)", text, re.I), page  # no maths script
        assert not re.search(r"<(script|link)[^>]+(src|href)=\"https?://", text), page


@pytest.mark.parametrize("page, shot", [
    ("index.html", "browser-docs-index.png"),
    ("_generated/api/roboctrl.control.html", "browser-docs-api-control.png"),
])
def test_pages_read_well_in_a_browser(browser_page, site, page, shot, browser_tools):
    b = browser_tools
    html, _ = site
    browser_page.goto(html / page)
    b.assert_reads_well(browser_page, min_maths=1 if page == "index.html" else 20)
    browser_page.screenshot(SHOTS / shot)


def test_a_formulary_page_shows_its_plots(browser_page, site, browser_tools):
    b = browser_tools
    html, _ = site
    page = next((html / "_generated" / "formulary").glob("*-s15.html"))
    browser_page.goto(page)
    b.assert_reads_well(browser_page, min_maths=0)
    assert browser_page.page.evaluate("document.images.length") >= 1
    browser_page.screenshot(SHOTS / "browser-docs-s15.png", full_page=True)


def test_docstring_text_is_escaped_only_outside_maths_and_literals():
    sys.path.insert(0, str(DOCS / "_ext"))
    try:
        from docstring_rst import escape_line, process
    finally:
        sys.path.remove(str(DOCS / "_ext"))
    assert escape_line("q, dq : (T, *batch, n)") == "q, dq : (T, \\*batch, n)"
    assert escape_line("Peak |velocity| and :math:`|e|`") == "Peak \\|velocity\\| and :math:`|e|`"
    assert escape_line("an *emphasis* stays, ``a|b`` too") == "an *emphasis* stays, ``a|b`` too"
    assert escape_line("arrays of shape (T, *batch, k)") == "arrays of shape (T, \\*batch, k)"
    lines = ["Parameters", "----------", "x : float", "    A value.", "", "The rest is prose."]
    process(None, "function", "f", None, None, lines)
    assert lines[-3:] == ["Notes", "-----", "The rest is prose."]    # not read as a field
