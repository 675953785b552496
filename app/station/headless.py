"""A real browser without a screen: Debian's Chromium driven by Playwright (the bench and the tests use it).

Playwright's own browser download is not used (no network here): ``executable_path`` points at
Debian's ``/usr/bin/chromium`` (``apt-get install chromium``). WebGL then runs on SwiftShader, on
the CPU, as it would in a browser without a GPU.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from twinscope.twin.errors import TwinscopeError

if TYPE_CHECKING:  # Playwright is a test dependency: imported where a page is opened
    from playwright.sync_api import ViewportSize

__all__ = ["CHROMIUM", "CHROMIUM_ARGS", "BrowserError", "chromium_page", "wait_for_station"]

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT: ViewportSize = {"width": 1400, "height": 900}


class BrowserError(TwinscopeError):
    """No headless browser to use, or the page did not come up."""


@contextmanager
def chromium_page(url: str, *, viewport: ViewportSize | None = None, timeout_s: float = 90.0) -> Iterator[Any]:
    """A Playwright page of headless Chromium showing `url`, the page's canvas present."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise BrowserError("this needs Playwright for Python: pip install '.[test]'") from None
    if not CHROMIUM.is_file():
        raise BrowserError(f"this needs Debian's Chromium at {CHROMIUM}: apt-get install chromium")
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport=viewport or VIEWPORT)
            page.set_default_timeout(timeout_s * 1e3)  # a loaded machine draws slowly in software
            page.goto(url, timeout=timeout_s * 1e3)
            page.wait_for_selector("canvas", timeout=timeout_s * 1e3)
            yield page
        finally:
            browser.close()


def wait_for_station(page: Any, timeout_s: float = 90.0) -> None:
    """Until the station's panel is there and the scene has been drawn (the viser client is connected)."""
    page.get_by_role("button", name="Start").wait_for(timeout=timeout_s * 1e3)
    page.get_by_text("Connected").first.wait_for(timeout=timeout_s * 1e3)
    time.sleep(1.0)  # the first frames of the scene
