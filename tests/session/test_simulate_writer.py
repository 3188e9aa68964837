"""The trial file of a simulated study is the same bytes whichever way its message records are
packed: one block copy of the rows when their bytes are the payload's, field by field otherwise
(the only way before).  The reference is the field-by-field packing, forced by making the
writer find no payload layout."""

from __future__ import annotations

import numpy as np
import pytest

from motorlab.recording import writer
from motorlab.recording.model import SAMPLE_DTYPE, TrialRecord, empty_timing
from motorlab.recording.samples import SampleLayout
from motorlab.recording.writer import FAST_ZSTD_LEVEL, SAMPLE_RECORD_DTYPE, encode_trial

#: A lab's own row with narrower fields (float32, int16) between the float64 and uint8 ones.
HOLD = SampleLayout(
    "lab_msgs/msg/HoldSample",
    "/hold_sample",
    "float64 t_s\nfloat64 x_m\nfloat32 grip_n\nint16 level\nuint8 phase\n",
)


def field_by_field(monkeypatch, record: TrialRecord, **kw) -> bytes:
    with monkeypatch.context() as m:
        m.setattr(writer, "_payload_offset", lambda rows, record_dtype: None)
        return encode_trial(record, **kw)


def hostile_samples(n: int, seed: int, dtype=SAMPLE_DTYPE) -> np.ndarray:
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=dtype)
    for name in dtype.names:
        kind = dtype[name].kind
        if kind == "f":
            values = rng.normal(scale=10.0 ** rng.integers(-6, 6), size=n)
            values[rng.integers(0, n, 3)] = [np.nan, -0.0, np.inf]
            rows[name] = values
        else:
            rows[name] = rng.integers(0, 3, size=n)
    rows["t_s"] = np.arange(n) / 500.0
    return rows


def resonance_record(samples: np.ndarray, *, timing: bool = False) -> TrialRecord:
    rows = empty_timing(samples.shape[0] if timing else 0)
    if timing:
        rows["t_s"] = samples["t_s"]
        rows["period_s"] = 0.002
        rows["overrun"] = np.arange(rows.shape[0]) % 2
    events = [{"t_s": 0.0, "type": "start"}, {"t_s": float(samples["t_s"][-1]), "type": "end"}]
    return TrialRecord(samples, rows, events, {"participant": "P01", "run": 1})


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("n", [1, 999, 1000, 1001, 5000, 7301])
def test_a_resonance_file_is_the_same_bytes_either_way(monkeypatch, seed, n):
    record = resonance_record(hostile_samples(n, seed), timing=seed % 2 == 1)
    for kw in ({}, {"zstd_level": FAST_ZSTD_LEVEL, "chunk_ticks": 333}):
        assert encode_trial(record, **kw) == field_by_field(monkeypatch, record, **kw)


def test_rows_that_are_not_one_block_are_packed_field_by_field(monkeypatch):
    # A strided view (every other tick) is not a contiguous block: the fall-back packs it.
    samples = hostile_samples(4000, 1)[::2]
    assert not samples.flags.c_contiguous
    record = resonance_record(samples)
    assert encode_trial(record) == field_by_field(monkeypatch, record)


def test_a_layout_of_its_own_is_the_same_bytes_either_way(monkeypatch):
    rows = hostile_samples(2500, 3, HOLD.dtype)
    record = TrialRecord(rows, empty_timing(0), [{"t_s": 0.0, "type": "start"}], {}, layout=HOLD)
    assert encode_trial(record) == field_by_field(monkeypatch, record)


@pytest.mark.parametrize(
    "rows",
    [
        np.dtype([(n, SAMPLE_DTYPE[n]) for n in SAMPLE_DTYPE.names], align=True),  # padded
        np.dtype([(n, SAMPLE_DTYPE[n].newbyteorder(">")) for n in SAMPLE_DTYPE.names]),
        np.dtype([(n, SAMPLE_DTYPE[n]) for n in reversed(SAMPLE_DTYPE.names)]),  # reordered
        np.dtype([("t_s", "<f8")]),  # a part of the payload only
    ],
)
def test_rows_whose_bytes_are_not_the_payload_get_no_block_copy(rows):
    assert writer._payload_offset(rows, SAMPLE_RECORD_DTYPE) is None


def test_the_resonance_row_is_the_payload_after_the_message_header():
    # The fast path is the one simulated studies take (else the copy is silently per field):
    # the payload follows the 31-byte message header and the 4-byte CDR header.
    assert writer._payload_offset(SAMPLE_DTYPE, SAMPLE_RECORD_DTYPE) == 35
    assert SAMPLE_RECORD_DTYPE.itemsize == 35 + SAMPLE_DTYPE.itemsize
