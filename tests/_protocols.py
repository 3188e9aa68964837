"""Variants of the shipped protocol for tests that must hold for more than one protocol."""

from __future__ import annotations

from pathlib import Path

SHIPPED = Path(__file__).resolve().parents[1] / "protocols" / "erdogan2014-resonance.yaml"

#: (catch time, catch-trial length) in s: the shipped protocol's, and two others.
TIMINGS = [(10, 20), (5, 12), (15, 25)]


def timed_protocol(folder: Path, switch_s: int, duration_s: int) -> Path:
    """The shipped protocol with its catch at ``switch_s`` of ``duration_s`` s catch trials,
    and a short learning session (10 trials, no extension), written into ``folder``."""
    text = SHIPPED.read_text()
    for old, new in (
        ("trial_duration_s: 20\n    switch_time_s: 10",
         f"trial_duration_s: {duration_s}\n    switch_time_s: {switch_s}"),
        ("trials_first_day: 40", "trials_first_day: 10"),
        ("trials_later_days: 20", "trials_later_days: 10"),
        ("max_extensions: 3", "max_extensions: 0"),
    ):  # fmt: skip
        assert old in text, old
        text = text.replace(old, new)
    path = Path(folder) / f"catch-{switch_s}-of-{duration_s}.yaml"
    path.write_text(text)
    return path
