"""A trial file is written part by part as the writer made it, never joined into one copy of the
whole file first: the file on disk and the SHA-256 ``write_trial`` returns are those of
``encode_trial``'s bytes (the join of the same parts, what ``write_trial`` wrote before), and
``write_new_file`` takes the parts as it takes bytes, crash guarantees alike.  The reference
digest is ``hashlib``'s over the whole file read back."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from motorlab.errors import DataExistsError
from motorlab.recording import writer
from motorlab.recording.atomic import is_temp_name, replace_file_atomic, write_new_file
from motorlab.recording.model import SAMPLE_DTYPE, TrialRecord, empty_timing
from motorlab.recording.writer import FAST_ZSTD_LEVEL, encode_trial, write_trial


def _record(n: int, seed: int, *, timing: bool) -> TrialRecord:
    rng = np.random.default_rng(seed)
    rows = np.zeros(n, dtype=SAMPLE_DTYPE)
    for name in SAMPLE_DTYPE.names:
        if SAMPLE_DTYPE[name].kind == "f":
            rows[name] = rng.normal(size=n)
    rows["t_s"] = np.arange(n) / 500.0
    tim = empty_timing(n if timing else 0)
    if timing:
        tim["t_s"] = rows["t_s"]
        tim["period_s"] = 0.002
    events = [{"t_s": 0.0, "type": "start"}, {"t_s": float(rows["t_s"][-1]), "type": "end"}]
    attachments = {"schedule.json": rng.bytes(20_000), "protocol.yaml": b"name: x\n"}
    return TrialRecord(rows, tim, events, {"participant": "P01", "run": seed}, attachments)


@pytest.mark.parametrize(
    ("n", "seed", "kw"),
    [
        (1, 0, {}),
        (999, 1, {}),
        (5000, 2, {"zstd_level": FAST_ZSTD_LEVEL}),
        (7301, 3, {"chunk_ticks": 333}),
    ],
)
def test_the_file_and_its_digest_are_encode_trials_bytes(tmp_path, n, seed, kw):
    record = _record(n, seed, timing=seed % 2 == 1)
    want = encode_trial(record, **kw)
    path = tmp_path / "trial.mcap"
    digest = write_trial(path, record, **kw)
    on_disk = path.read_bytes()
    assert on_disk == want
    assert digest == hashlib.sha256(on_disk).hexdigest()
    parts = writer._encode_parts(
        record,
        chunk_ticks=kw.get("chunk_ticks", writer.DEFAULT_CHUNK_TICKS),
        zstd_level=kw.get("zstd_level", writer.ZSTD_LEVEL),
    )
    assert len(parts) > 10 and all(isinstance(p, bytes) for p in parts)
    assert not [p.name for p in tmp_path.iterdir() if is_temp_name(p.name)]


def test_parts_are_written_as_their_join_and_never_overwrite(tmp_path):
    parts = [b"ab", bytearray(b"cd"), memoryview(b"efgh")[1:3], b"", b"x" * 100_000]
    path = write_new_file(tmp_path / "f.bin", parts)
    assert path.read_bytes() == b"".join(bytes(p) for p in parts)
    with pytest.raises(DataExistsError):
        write_new_file(path, [b"other"])
    assert path.read_bytes() == b"".join(bytes(p) for p in parts)
    write_new_file(path, (b"new", b"er"), overwrite=True)
    assert path.read_bytes() == b"newer"
    replace_file_atomic(path, b"bytes still work")
    assert path.read_bytes() == b"bytes still work"


@pytest.mark.parametrize("bad", [["text, not bytes"], [b"ok", 3], [b"ok", np.zeros(4)], "abc"])
def test_parts_that_are_not_bytes_are_refused_before_anything_is_written(tmp_path, bad):
    path = tmp_path / "f.bin"
    with pytest.raises(TypeError, match="bytes"):
        write_new_file(path, bad)
    assert list(tmp_path.iterdir()) == []  # no file, no temporary left behind
