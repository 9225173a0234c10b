"""The browser harness itself: a page's console errors and failed requests are recorded."""

import pathlib

import pytest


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


@pytest.mark.slow  # two pytest sessions in subprocesses (6 s): checked by make test-slow
def test_without_a_browser_the_test_is_skipped_with_a_hint_and_fails_in_ci(tmp_path):
    """ROBOCTRL_CHROMIUM naming no binary stands for a machine without Chromium."""
    import os
    import subprocess
    import sys

    node = f"{__file__}::test_harness_clean_page"
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "PYTEST_XDIST_WORKER")}
    env["ROBOCTRL_CHROMIUM"] = str(tmp_path / "no-chromium")
    cmd = [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "-p", "no:xdist",
           node]
    skipped = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert skipped.returncode == 0 and "1 skipped" in skipped.stdout, skipped.stdout[-800:]
    assert "apt-get install chromium" in skipped.stdout
    failed = subprocess.run(cmd, env={**env, "CI": "true"}, capture_output=True, text=True,
                            timeout=120)
    assert failed.returncode == 1 and "no Chromium found" in failed.stdout, failed.stdout[-800:]
