import os

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# -- the browser tests (tests/_browser.py): a headless system Chromium driven by Playwright ----
def _browser():
    """tests/_browser.py as a module (the tests folder is not on sys.path: importlib mode)."""
    import importlib.util
    import sys

    if "_roboctrl_browser" not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            "_roboctrl_browser", os.path.join(os.path.dirname(__file__), "_browser.py"))
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod
        spec.loader.exec_module(mod)
    return sys.modules["_roboctrl_browser"]


@pytest.fixture(scope="session")
def browser_tools():
    """tests/_browser.py: the page checks (``assert_reads_well``, ``visible_prose``, ``attach``)."""
    return _browser()


@pytest.fixture(scope="session")
def chromium_browser():
    """The headless Chromium for the session (skipped outside CI when absent, failed in CI)."""
    launch_browser, unavailable = _browser().launch_browser, _browser().unavailable

    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        unavailable("Playwright is not installed")
    with sync_playwright() as p:
        browser = launch_browser(p)
        yield browser
        browser.close()


@pytest.fixture
def browser_page(chromium_browser):
    """A fresh page (1280×800) recording console errors and failed requests:
    ``bp.goto(path_or_url)``, ``bp.assert_clean()``, ``bp.screenshot(path)``, ``bp.page``."""
    context = chromium_browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        yield _browser().attach(context.new_page())
    finally:
        context.close()
