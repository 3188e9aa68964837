"""excitation_frequency split around its tracking gives its numbers to the bit.

The batch decimates each learning trial with ``decimated_for_frequency``, tracks a session's
trials as rows of one array and takes each one's median with ``frequency_over_window``; the
reference is ``excitation_frequency`` itself, the function the session's feedback used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.analysis.frequency import track_frequency_rows
from motorlab.analysis.learning import (
    VERDICT_METHOD,
    decimated_for_frequency,
    excitation_frequency,
    frequency_over_window,
)


def _hand(rng, f_hz: float, seconds: float, rate: float = 500.0) -> np.ndarray:
    t = np.arange(int(seconds * rate)) / rate
    return 0.02 * np.sin(2 * np.pi * f_hz * t + rng.uniform(0, 6)) + 1e-4 * rng.standard_normal(
        t.size
    )


@pytest.mark.parametrize("seconds", [10.0, 2.5])  # 2.5 s: too short to settle, window from 0
def test_split_and_batched_equals_excitation_frequency(seconds):
    rng = np.random.default_rng(4)
    trials = [_hand(rng, f, seconds) for f in (0.8, 1.1, 1.6, 2.3)]
    prepared = [decimated_for_frequency(x, 500.0) for x in trials]
    y = np.stack([p[0] for p in prepared])
    t, f = track_frequency_rows(y, prepared[0][1], method=VERDICT_METHOD)
    for i, x in enumerate(trials):
        got = frequency_over_window(t, f[i], prepared[i][2])
        assert got == excitation_frequency(x, 500.0)
        assert math.isfinite(got)
    assert prepared[0][2] == ((2.0, seconds) if seconds > 3.0 else (0.0, seconds))


@pytest.mark.parametrize(
    "x",
    [np.full(5000, 0.01), np.array([0.0]), np.r_[np.zeros(100), np.nan, np.zeros(100)]],
    ids=["no-movement", "one-sample", "nan"],
)
def test_what_needs_no_tracking_is_none_where_excitation_frequency_is_nan(x):
    assert decimated_for_frequency(x, 500.0) is None
    assert math.isnan(excitation_frequency(x, 500.0))


def test_a_window_with_nothing_tracked_is_nan():
    t = np.arange(10) / 50.0
    assert math.isnan(frequency_over_window(t, np.full(10, np.nan), (0.0, 1.0)))
    assert math.isnan(frequency_over_window(t, np.ones(10), (5.0, 6.0)))
    assert frequency_over_window(t, np.r_[np.nan, np.ones(9)], (0.0, 1.0)) == 1.0
