"""A headless Chromium driven by Playwright for the browser tests.

The system Chromium is used (``/usr/bin/chromium``, Debian's ``chromium`` package, which
``.ci/run`` installs when absent); Playwright's own browser download is not needed. Another
binary can be named by ``ROBOCTRL_CHROMIUM``. Outside CI a missing browser skips the test with
a message saying how to enable it; with ``CI=true`` it fails the test.
"""

from __future__ import annotations

import os
import pathlib
import re
import shutil
from dataclasses import dataclass, field
from typing import Any

import pytest

ENABLE_HINT = ("install Chromium (`sudo apt-get install chromium`, or set ROBOCTRL_CHROMIUM to a "
               "Chromium/Chrome binary) and Playwright (`pip install -c constraints.txt -e '.[dev]'`)")


def find_chromium() -> str | None:
    """Path of a Chromium binary: ``$ROBOCTRL_CHROMIUM``, ``/usr/bin/chromium``, or on PATH."""
    env = os.environ.get("ROBOCTRL_CHROMIUM")
    if env:
        return env if os.access(env, os.X_OK) else None
    for name in ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def unavailable(reason: str) -> None:
    """Skip (or, under ``CI=true``, fail) a test that needs the browser."""
    msg = f"browser test not run: {reason}; to enable it, {ENABLE_HINT}"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg, pytrace=False)
    pytest.skip(msg)


@dataclass
class BrowserPage:
    """A Playwright page with what went wrong on it recorded.

    ``console_errors`` holds console messages of type error and uncaught page exceptions;
    ``failed_requests`` holds requests that failed or answered with HTTP status >= 400.
    """

    page: Any
    console_errors: list[str] = field(default_factory=list)
    failed_requests: list[str] = field(default_factory=list)

    def goto(self, target: str | pathlib.Path, **kw: Any) -> Any:
        """Open a URL or a local file (a path becomes a ``file://`` URL)."""
        url = pathlib.Path(target).resolve().as_uri() if isinstance(target, pathlib.Path) else target
        return self.page.goto(url, wait_until="load", **kw)

    def problems(self) -> list[str]:
        return [f"console: {m}" for m in self.console_errors] + \
               [f"request: {m}" for m in self.failed_requests]

    def assert_clean(self) -> None:
        """Fail when the page logged a console error or a request failed."""
        assert not self.problems(), "\n".join(self.problems())

    def screenshot(self, path: str | pathlib.Path, **kw: Any) -> pathlib.Path:
        path = pathlib.Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(path), **kw)
        return path


def attach(page: Any) -> BrowserPage:
    """Wrap ``page`` and record its console errors and failed requests."""
    bp = BrowserPage(page)

    def on_console(msg: Any) -> None:
        if msg.type == "error":
            bp.console_errors.append(f"{msg.text} ({msg.location.get('url', '')})")

    def on_response(resp: Any) -> None:
        if resp.status >= 400:
            bp.failed_requests.append(f"{resp.status} {resp.url}")

    page.on("console", on_console)
    page.on("pageerror", lambda exc: bp.console_errors.append(f"uncaught: {exc}"))
    page.on("requestfailed", lambda req: bp.failed_requests.append(
        f"{req.url}: {req.failure}"))
    page.on("response", on_response)
    return bp


def launch_browser(playwright: Any) -> Any:
    """The system Chromium, headless, or :func:`unavailable`."""
    exe = find_chromium()
    if exe is None:
        unavailable("no Chromium found")
    try:
        return playwright.chromium.launch(executable_path=exe, headless=True)
    except Exception as exc:  # a broken install: same treatment as a missing one
        unavailable(f"Chromium at {exe} did not start ({str(exc).splitlines()[0]})")


# -- what a page shows a reader ---------------------------------------------------------------
RAW_MARKUP = re.compile(r"\\begin|\\frac|\$\$|\*\*")
"""Raw LaTeX or Markdown that a typeset page must not show as text."""

_VISIBLE_TEXT_JS = """(skip) => {
  const out = [];
  const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
  for (let node = walk.nextNode(); node; node = walk.nextNode()) {
    const el = node.parentElement;
    if (!el || el.closest(skip)) continue;
    if (el.getClientRects().length === 0) continue;          // not rendered
    const style = getComputedStyle(el);
    if (style.visibility === 'hidden' || style.display === 'none') continue;
    out.push(node.nodeValue);
  }
  return out.join(' ');
}"""

PROSE_ONLY = "pre, code, kbd, samp, script, style, math, .sig, .highlight"
"""Elements whose text is code or maths, not prose (raw markup there is legitimate)."""


def visible_prose(bp: BrowserPage, skip: str = PROSE_ONLY) -> str:
    """The rendered text of the page outside code, signatures and maths."""
    return bp.page.evaluate(_VISIBLE_TEXT_JS, skip)


def broken_images(bp: BrowserPage) -> list[str]:
    """Images that did not decode (``naturalWidth == 0``), after waiting for each."""
    return bp.page.evaluate("""async () => {
      const imgs = Array.from(document.images);
      await Promise.all(imgs.map(i => i.decode().catch(() => null)));
      return imgs.filter(i => !i.complete || i.naturalWidth === 0)
                 .map(i => (i.currentSrc || i.src).slice(0, 80));
    }""")


def maths_count(bp: BrowserPage) -> int:
    """Typeset formulas on the page: MathML ``<math>`` elements (or inline SVG maths)."""
    return bp.page.evaluate(
        "document.querySelectorAll('math').length + document.querySelectorAll('svg.math').length")


def assert_reads_well(bp: BrowserPage, min_maths: int = 1) -> None:
    """No console error or failed request, every image decodes, maths typeset, and no raw
    LaTeX or Markdown in the visible prose."""
    bp.assert_clean()
    assert broken_images(bp) == []
    assert maths_count(bp) >= min_maths, "no typeset maths (MathML) on the page"
    text = visible_prose(bp)
    raw = [text[max(0, m.start() - 40):m.end() + 40] for m in RAW_MARKUP.finditer(text)]
    assert raw == [], f"raw LaTeX/Markdown shown: {raw[:5]}"
