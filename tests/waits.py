"""Bounds on waits for events that must happen, scaled for slow or loaded machines.

A bound here only stops a test that would otherwise hang; it is never what a test asserts.
``LAWN_SWIPT_TEST_TIMEOUT_SCALE`` (default 1) multiplies every bound, for machines slower
than a loaded 2-core one.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

__all__ = ["scaled_s", "wait_until"]


def scaled_s(seconds: float) -> float:
    """``seconds`` times ``LAWN_SWIPT_TEST_TIMEOUT_SCALE`` (a positive number; default 1)."""
    raw = os.environ.get("LAWN_SWIPT_TEST_TIMEOUT_SCALE", "1")
    try:
        scale = float(raw)
    except ValueError:
        raise ValueError(f"LAWN_SWIPT_TEST_TIMEOUT_SCALE must be a number, got {raw!r}") from None
    if not scale > 0:
        raise ValueError(f"LAWN_SWIPT_TEST_TIMEOUT_SCALE must be > 0, got {raw!r}")
    return seconds * scale


def wait_until(done: Callable[[], bool], timeout_s: float, what: str, poll_s: float = 0.02) -> None:
    """Return once ``done()`` is true; fail naming ``what`` after ``scaled_s(timeout_s)`` of wall time."""
    deadline = time.monotonic() + scaled_s(timeout_s)
    while not done():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {scaled_s(timeout_s):.0f} s waiting for {what}")
        time.sleep(poll_s)
