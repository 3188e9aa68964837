"""Waiting in a test for something another process or thread does, bounded against a hang."""

from __future__ import annotations

import time


def wait_for(predicate, what: str, timeout_s: float = 120.0) -> None:
    """Return once ``predicate()`` is true; fail naming ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s  # a bound against a hang, not a timing claim
    while not predicate():
        assert time.monotonic() < deadline, f"never happened: {what}"
        time.sleep(0.05)
