"""Variants of the shipped protocol for tests that must hold for more than one protocol, and a
short tracking protocol."""

from __future__ import annotations

from pathlib import Path

SHIPPED = Path(__file__).resolve().parents[1] / "protocols" / "erdogan2014-resonance.yaml"
SHORT = Path(__file__).resolve().parent / "data" / "protocols" / "short.yaml"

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


#: short.yaml's trial lengths, and 1 s ones (the catch at 0.5 s): for live sessions that check
#: a mechanism (what is streamed, adopted or refused), not how long a trial lasts.
ONE_SECOND_TRIALS = (
    ("    trial_duration_s: 2\n    criterion", "    trial_duration_s: 1\n    criterion"),
    (
        "    trial_duration_s: 2\n    switch_time_s: 1",
        "    trial_duration_s: 1\n    switch_time_s: 0.5",
    ),
    ("washout: {trials: 1, duration_s: 2}", "washout: {trials: 1, duration_s: 1}"),
)


def short_protocol(folder: Path, *replacements: tuple[str, str], name: str = "short.yaml") -> Path:
    """short.yaml with 1 s trials (:data:`ONE_SECOND_TRIALS`) and then ``replacements`` (old,
    new; each must be there), written into ``folder``; the protocol's name stays ``short``."""
    text = SHORT.read_text(encoding="utf-8")
    for old, new in (*ONE_SECOND_TRIALS, *replacements):
        assert old in text, old
        text = text.replace(old, new)
    path = Path(folder) / name
    path.write_text(text, encoding="utf-8")
    return path


#: A short tracking protocol (2 baseline and 3 exposure trials of 6 s at 100 Hz); ``{plant}``
#: is the exposure's plant.
SHORT_TRACKING = """\
format_version: 1
task: tracking
name: short
seed: 2
trial_s: 6.0
target:
  period_s: 4.0
  lead_in_s: 2.0
  x_frequencies_hz: [0.5, 1.25]
  y_frequencies_hz: [0.75, 1.75]
  peak_speed_m_s: 0.1
phases:
  - {{name: baseline, trials: 2, plant: {{kind: direct}}}}
  - {{name: exposure, trials: 3, plant: {plant}}}
rates: {{haptic_hz: 100, display_hz: 50}}
"""


def short_tracking_protocol(
    folder: Path, plant: str = "{kind: rotation, angle_deg: 30}", name: str = "short.yaml"
) -> Path:
    """:data:`SHORT_TRACKING` with ``plant`` in its exposure, written into ``folder``."""
    path = Path(folder) / name
    path.write_text(SHORT_TRACKING.format(plant=plant))
    return path
