"""Helpers of the browser tests that drive the dashboard."""

from __future__ import annotations

import time

from playwright.sync_api import Error


def wait_js(page, expression: str, timeout: float = 15_000) -> None:
    """Poll a JavaScript expression until it is truthy. Through page.evaluate (the DevTools
    protocol), which the dashboard's Content-Security-Policy leaves alone; wait_for_function
    evaluates its string with eval(), which that policy refuses, as it should."""
    deadline = time.monotonic() + timeout / 1000
    last = None
    while time.monotonic() < deadline:
        try:
            if page.evaluate(expression):
                return
        except Error as e:  # the element is not there yet
            last = e
        time.sleep(0.1)
    raise AssertionError(f"still false after {timeout / 1000:.0f} s: {expression}" + (f" ({last})" if last else ""))
