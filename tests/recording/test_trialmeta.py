"""The trial metadata type: one frozen value, written and read by one pair of functions."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.errors import RecordingError
from motorlab.recording import TrialRecord, empty_samples, read_trial, write_trial
from motorlab.recording.trialmeta import (
    SystemParams,
    TrialMeta,
    trial_meta_from_dict,
    trial_meta_to_dict,
)

META = TrialMeta(
    participant="P01",
    seating="S1",
    run=41,
    kind="catch",
    systems=(
        SystemParams("low", m=1.0, b=2.4, k=40.0, G=0.272, label="low nominal"),
        SystemParams("S1-G-lowest", m=0.8, b=2.4, k=64.0, G=0.128),
    ),
    duration_s=20.0,
    rate_hz=500.0,
    switch_time_s=10.0,
    level="S1-G-lowest",
    block=3,
    position=2,
    frequency_hz=math.nan,
    device="phenomenological",
    protocol="p",
    protocol_sha256="a" * 64,
    extra={"note": "kept"},
)


def test_round_trip_through_a_trial_file(tmp_path):
    path = tmp_path / "t.mcap"
    write_trial(path, TrialRecord(samples=empty_samples(10), metadata=trial_meta_to_dict(META)))
    back = trial_meta_from_dict(read_trial(path).metadata)
    assert back.system_names == ("low", "S1-G-lowest")
    assert back.frequency_hz is None  # NaN is stored as null
    assert back == TrialMeta(**{**META.__dict__, "frequency_hz": None})


def test_a_wrong_shape_is_a_recording_error_naming_the_key():
    d = trial_meta_to_dict(META)
    with pytest.raises(RecordingError, match="missing run"):
        trial_meta_from_dict({k: v for k, v in d.items() if k != "run"})
    with pytest.raises(RecordingError, match=r"switch_time_s: expected float"):
        trial_meta_from_dict({**d, "switch_time_s": "10"})
    with pytest.raises(RecordingError, match=r"systems\[0\]"):
        trial_meta_from_dict({**d, "systems": [5]})
    with pytest.raises(RecordingError, match="expected an object"):
        trial_meta_from_dict([1, 2])
    assert trial_meta_from_dict({**d, "run": np.int64(41).item()}).run == 41
