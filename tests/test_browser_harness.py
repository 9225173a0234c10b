"""The browser harness itself: a page's console errors and failed requests are recorded."""

import pathlib


def test_harness_records_console_errors_and_failed_requests(browser_page, tmp_path):
    page = tmp_path / "p.html"
    page.write_text("<!DOCTYPE html><html><body><math><mi>x</mi></math>"
                    "<img src='missing.png'><script>console.error('boom')</script></body></html>")
    browser_page.goto(page)
    assert browser_page.page.evaluate("document.querySelectorAll('math').length") == 1
    assert any("boom" in m for m in browser_page.console_errors)
    assert any("missing.png" in m for m in browser_page.failed_requests)
    problems = browser_page.problems()
    try:
        browser_page.assert_clean()
    except AssertionError as exc:
        assert "boom" in str(exc)
    else:
        raise AssertionError(f"assert_clean passed with {problems}")


def test_harness_clean_page(browser_page, tmp_path):
    page = tmp_path / "ok.html"
    page.write_text("<!DOCTYPE html><html><body><p>fine</p></body></html>")
    browser_page.goto(pathlib.Path(page))
    browser_page.assert_clean()
    shot = browser_page.screenshot(tmp_path / "shot.png")
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
