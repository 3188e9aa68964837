"""The resonance trial-validity rule (motorlab.analysis.trial_status) on trials built here.

Every trial is written out below from its definition (a sine of known amplitude, a switch at a
known tick, events as the session writes them), so each expected status follows from the
numbers in the test, not from the code under test.  Catch times and durations are not the
shipped protocol's (switch at 6 s of a 12 s trial at 1 kHz), thresholds and exclude lists not
its defaults.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.analysis.settings import SeatingSettings
from motorlab.analysis.trial_status import catch_trial_status, validity_rule
from motorlab.protocol.models import ResonanceValidity
from motorlab.recording import empty_samples
from motorlab.recording.trialmeta import SystemParams, TrialMeta

RATE = 1000.0
SWITCH = 6.0
DURATION = 12.0
SYSTEMS = (SystemParams("a", 1.0, 2.4, 40.0, 0.272), SystemParams("b", 0.8, 2.4, 64.0, 0.32))


def settings(switch: float = SWITCH) -> SeatingSettings:
    return SeatingSettings(
        seating="X", switch_time_s=switch, catch_duration_s=DURATION,
        l0_window_s=(switch - 2.0, switch), learning_duration_s=8.0, washout_duration_s=8.0,
        haptic_hz=RATE, display_hz=50.0, tolerance=0.05, window=10, required=8, target="fn",
        catch_blocks=2, start_system="a", learning_system="a", washout_system="a",
        levels=("b",),
    )  # fmt: skip


def trial(
    *, amplitude_m=0.03, kind="catch", switch_tick=None, switch_time=SWITCH, extra=None,
    events=None, still_before_s=None,
):  # fmt: skip
    """A trial: x1 = A sin(2 pi 1.2 t) (RMS A / sqrt 2), the system code 1 from the switch."""
    n = int(DURATION * RATE)
    s = empty_samples(n)
    t = np.arange(n) / RATE
    s["t_s"] = t
    x = amplitude_m * np.sin(2 * np.pi * 1.2 * t)
    if still_before_s is not None:  # moves only before this time
        x[t >= still_before_s] = 0.0
    s["x1_m"] = x
    tick = round(SWITCH * RATE) if switch_tick is None else switch_tick
    if kind == "catch" and tick is not False:
        s["system"][tick:] = 1
    meta = TrialMeta(
        participant="P01", seating="X", run=3, kind=kind,
        systems=SYSTEMS if kind == "catch" else SYSTEMS[:1], duration_s=DURATION, rate_hz=RATE,
        switch_time_s=switch_time if kind == "catch" else None, extra=extra or {},
    )  # fmt: skip
    if events is None:
        events = [{"t_s": 0.0, "type": "start"}]
        if kind == "catch":
            events.append({"t_s": SWITCH, "type": "switch", "to": "b"})
        events.append({"t_s": DURATION, "type": "end"})
    return meta, s, events


def status(meta, samples, events, *, seat="default", **validity):
    seat = settings() if seat == "default" else seat
    return catch_trial_status(
        meta, samples, events, settings=seat, validity=ResonanceValidity(**validity)
    )


def test_a_moving_catch_trial_switched_on_time_is_valid():
    got = status(*trial())
    assert got.valid and got.reason == ""


def test_no_movement_is_the_rms_excursion_below_the_threshold():
    # A sine's RMS is A / sqrt(2): 1 mm amplitude is 0.71 mm RMS.
    assert status(*trial(amplitude_m=0.001)).status == "no_movement"
    assert status(*trial(amplitude_m=0.001), no_movement_rms_m=0.0007).valid
    assert status(*trial(amplitude_m=0.001), no_movement_rms_m=0.00072).status == "no_movement"
    reason = status(*trial(amplitude_m=0.001)).reason
    assert "0.71 mm RMS" in reason and "2 mm" in reason and "\n" not in reason


def test_no_movement_looks_only_at_the_analysed_window():
    # Moving until 3.9 s, still from then on: the window starts at 4 s (switch 6 s - 2 s).
    assert status(*trial(still_before_s=3.9)).status == "no_movement"
    # Moving until 7.9 s: still in the window of a catch at 10 s (from 8 s) ...
    meta, s, ev = trial(still_before_s=7.9, switch_tick=10000, switch_time=10.0)
    ev[1]["t_s"] = 10.0
    assert status(meta, s, ev, seat=settings(10.0)).status == "no_movement"
    # ... but not in that of a catch at 6 s (from 4 s: it moved for 3.9 s of the 8).
    assert status(*trial(still_before_s=7.9)).valid


def test_a_learning_trial_is_judged_on_the_whole_trial():
    assert status(*trial(kind="learning")).valid
    assert status(*trial(kind="learning", amplitude_m=1e-4)).status == "no_movement"


def test_nan_in_the_window_is_left_to_the_measurement():
    meta, s, ev = trial()
    s["x1_m"][9000] = math.nan
    assert status(meta, s, ev).valid


def test_catch_not_applied_when_the_file_or_the_samples_disagree_with_the_protocol():
    # Switch time of the file differs from the seating's by more than half a tick.
    got = status(*trial(), seat=settings(6.002))
    assert got.status == "catch_not_applied" and "6.002 s" in got.reason
    assert status(*trial(), seat=settings(6.0004)).valid  # within half a tick at 1 kHz
    assert status(*trial(switch_time=None)).status == "catch_not_applied"
    no_event = [{"t_s": 0.0, "type": "start"}, {"t_s": DURATION, "type": "end"}]
    got = status(*trial(events=no_event))
    assert got.status == "catch_not_applied" and "no switch event" in got.reason
    got = status(*trial(switch_tick=False))
    assert got.status == "catch_not_applied" and "stay on the first" in got.reason
    got = status(*trial(switch_tick=6100))
    assert got.status == "catch_not_applied" and "6.1 s" in got.reason
    # Switched from the first tick on: found there, not taken for "never switched".
    got = status(*trial(switch_tick=0))
    assert got.status == "catch_not_applied" and "switch at 0 s" in got.reason
    # A seating the protocol lacks: the file's own switch time is the reference.
    assert status(*trial(), seat=None).valid


def held_back(samples, ticks: range, *, envelope=1.0, phase=0):
    """The guard held the command below the task's force on ``ticks`` (a 12 N request cut
    to a 10 N limit); elsewhere it sent what the task asked."""
    samples["force_n"] = 3.0 * np.sin(samples["t_s"])
    samples["force_cmd_n"] = samples["force_n"]
    samples["envelope"] = 1.0
    samples["force_n"][ticks] = 12.0
    samples["force_cmd_n"][ticks] = 10.0
    samples["envelope"][ticks] = envelope
    samples["phase"][ticks] = phase
    return samples


def test_force_saturated_is_the_time_the_guard_held_the_force_back():
    # 1 kHz: the default 0.25 s is 250 ticks.
    meta, s, ev = trial()
    assert status(meta, held_back(s, range(100, 349)), ev).valid
    got = status(meta, held_back(s, range(100, 350)), ev)
    assert got.status == "force_saturated" and "0.25 s" in got.reason
    # Two stretches add up; another threshold.
    s = held_back(s, range(100, 150))
    s["force_n"][5000:5030], s["force_cmd_n"][5000:5030] = -12.0, -10.0
    assert status(meta, s, ev, saturated_s=0.08).status == "force_saturated"
    assert status(meta, s, ev, saturated_s=0.081).valid
    # A fade (envelope below 1) or the guard's ramp after a trip is not the limit holding.
    meta, s, ev = trial()
    assert status(meta, held_back(s, range(0, 2000), envelope=0.5), ev).valid
    assert status(meta, held_back(s, range(0, 2000), phase=2), ev).valid
    # A paced run records the guard's own count: the larger of the two is taken.
    meta, s, ev = trial(extra={"force_saturated_ticks": 300})
    assert status(meta, s, ev).status == "force_saturated"
    assert status(*trial(extra={"force_saturated_ticks": 300}), saturated_s=0.31).valid


@pytest.mark.parametrize("seed", range(20))
def test_the_held_ticks_are_those_of_the_guards_definition_on_every_tick(seed):
    # The status tests only the ticks whose sent force differs from the one asked; the count
    # must be the definition's over every tick, whatever the file holds (sign flips, NaN,
    # infinities, fades, ramps, equal values).
    from motorlab.analysis.trial_status import _saturated_ticks
    from motorlab.analysis.validity import guard_held_ticks
    from motorlab.recording import Phase

    rng = np.random.default_rng(seed)
    meta, s, _ = trial()
    n = len(s)
    pool = np.array([0.0, -0.0, 1.0, -1.0, 2.5, 1e300, np.inf, -np.inf, np.nan, 1e-13])
    asked = np.where(rng.random(n) < 0.5, rng.normal(0, 5, n), rng.choice(pool, n))
    how = rng.integers(0, 5, n)  # sent: as asked, flipped, scaled down, scaled up, anything
    sent = np.select(
        [how == 0, how == 1, how == 2, how == 3],
        [asked, -asked, asked * rng.uniform(0, 1, n), asked * (1 + 1e-10)],
        rng.choice(pool, n),
    )
    s["force_n"], s["force_cmd_n"] = asked, sent
    s["envelope"] = np.where(rng.random(n) < 0.8, 1.0, rng.choice([0.5, np.nan, 0.0], n))
    s["phase"] = rng.integers(0, 3, n)
    want = guard_held_ticks(np.abs(asked), np.abs(sent), s["envelope"],
                            ramping=s["phase"] == Phase.RAMP_DOWN)  # fmt: skip
    assert want > 0
    with np.errstate(invalid="ignore", over="ignore"):
        assert _saturated_ticks(meta, s) == want


def test_an_abort_is_dropped_before_anything_else():
    meta, s, ev = trial(amplitude_m=0.0)
    ev.insert(1, {"t_s": 2.0, "type": "abort"})
    assert status(meta, s, ev).status == "dropped"


def test_first_status_wins_in_the_documented_order():
    # Not switched, saturated and still: catch_not_applied is checked first.
    saturated = {"force_saturated_ticks": 9000}
    got = status(*trial(switch_tick=False, amplitude_m=0.0, extra=saturated))
    assert got.status == "catch_not_applied"
    got = status(*trial(amplitude_m=0.0, extra=saturated))
    assert got.status == "force_saturated"


def test_the_rule_excludes_the_chosen_statuses_and_always_the_unmeasurable():
    default = validity_rule(ResonanceValidity())
    for name in ("no_movement", "force_saturated", "catch_not_applied", "dropped", "unreadable"):
        assert default.excludes(name)
    assert not default.excludes("valid")
    chosen = validity_rule(ResonanceValidity(exclude=["force_saturated"]))
    assert chosen.excludes("force_saturated") and not chosen.excludes("no_movement")
    assert chosen.excludes("dropped") and chosen.excludes("not_analysable")
    assert not validity_rule(ResonanceValidity(exclude=[])).excludes("catch_not_applied")
    assert (
        validity_rule(ResonanceValidity(warn_excluded_fraction=0.05)).warn_excluded_fraction == 0.05
    )


@pytest.mark.parametrize(
    "section",
    [
        {"exclude": ["no_move"]},
        {"exclude": ["valid"]},
        {"exclude": "no_movement"},
        {"no_movement_rms_m": 1e300},
        {"no_movement_rms_m": math.nan},
        {"no_movement_rms_m": 0},
        {"saturated_s": 0},
        {"saturated_s": 1e300},
        {"saturated_s": -math.inf},
        {"warn_excluded_fraction": 1.5},
        {"warn_excluded_fraction": "a lot"},
        {"unknown": 1},
    ],
)
def test_hostile_settings_are_refused(section):
    with pytest.raises(ValueError):
        ResonanceValidity(**section)
