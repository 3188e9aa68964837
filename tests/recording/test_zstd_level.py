"""The chunks' zstd level (``zstd_level``): only the compressed bytes change, never what our
reader or the official MCAP reader (the reference, ``mcap.reader``) decode."""

from __future__ import annotations

import pytest
from mcap.reader import make_reader

from motorlab.errors import RecordingError
from motorlab.recording import encode_trial, read_trial, write_trial
from motorlab.recording.writer import FAST_ZSTD_LEVEL, ZSTD_LEVEL

from .conftest import make_record


def _messages(path):
    with open(path, "rb") as fh:
        return [(c.topic, m.log_time, m.data) for _, c, m in make_reader(fh).iter_messages()]


@pytest.mark.parametrize("level", [FAST_ZSTD_LEVEL, -5, 9])
def test_another_level_decodes_to_the_same_samples_timing_and_events(tmp_path, level):
    record = make_record(3000)
    default = tmp_path / "default.mcap"
    other = tmp_path / "other.mcap"
    write_trial(default, record)
    write_trial(other, record, zstd_level=level)
    assert default.read_bytes() != other.read_bytes()  # the level did reach zstd
    a, b = read_trial(default), read_trial(other)
    assert a.samples.tobytes() == b.samples.tobytes() == record.samples.tobytes()
    assert a.timing.tobytes() == b.timing.tobytes()
    assert a.events == b.events and a.metadata == b.metadata
    assert a.attachments == b.attachments
    assert _messages(default) == _messages(other)


def test_the_default_level_is_zstds_default():
    record = make_record(500)
    assert encode_trial(record) == encode_trial(record, zstd_level=ZSTD_LEVEL)
    assert ZSTD_LEVEL == 3


@pytest.mark.parametrize("bad", ["3", True, 1.5, None, 10**6, -(2**20)])
def test_a_level_zstd_has_not_is_refused_in_one_line(tmp_path, bad):
    with pytest.raises(RecordingError, match="zstd_level: expected") as info:
        write_trial(tmp_path / "t.mcap", make_record(200), zstd_level=bad)
    assert "\n" not in str(info.value)
    assert not list(tmp_path.iterdir())  # nothing written
