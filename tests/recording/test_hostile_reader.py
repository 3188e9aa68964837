"""The reader never trusts a declared size and turns every malformed file into CorruptFileError.

The same hostile files as ``tests/hostile`` (which runs them through the CLI and measures the
child's memory), read in this process: before the bounds, the huge declared chunk raised
MemoryError, deep JSON RecursionError, wrong-typed JSON TypeError, and the zstd bomb was
accepted as a 3.5-million-tick trial.
"""

from __future__ import annotations

import struct

import pytest
import zstandard
from hostile import corpus

from motorlab import limits
from motorlab.errors import CorruptFileError, MissingFileError, RecordingError
from motorlab.recording import read_trial, read_trial_bytes, write_trial
from motorlab.recording import reader as reader_module
from motorlab.recording.reader import MAX_CONTENT_BYTES, MAX_FILE_BYTES


@pytest.mark.parametrize("name", sorted(corpus.TRIAL_FILES))
def test_every_hostile_trial_file_is_a_corrupt_file_error(tmp_path, name):
    path = corpus.TRIAL_FILES[name](tmp_path)
    with pytest.raises(CorruptFileError) as info:
        read_trial(path)
    assert str(info.value).startswith(f"{path}: damaged trial file: ")
    assert "\n" not in str(info.value)


def test_the_content_bound_comes_from_the_protocol_bounds():
    # 2000 Hz x 120 s x 1.25 margin = 300 000 ticks; a sample record is 9 (opcode, length)
    # + 22 (message head) + 4 (CDR header) + 90 (eleven float64 and two uint8, format 2) =
    # 125 bytes, the widest a layout may declare 9 + 22 + 4 + 160 = 195 (twenty float64), and
    # a timing record 9 + 22 + 4 + 25 = 60 bytes (schemas in motorlab/recording/schemas.py).
    assert limits.MAX_TICKS_PER_TRIAL == 300_000
    assert reader_module.SAMPLE_RECORD_BYTES == 125
    assert reader_module.MAX_SAMPLE_RECORD_BYTES == 195
    assert reader_module.TIMING_RECORD_BYTES == 60
    assert MAX_CONTENT_BYTES >= 300_000 * (195 + 60)
    assert MAX_CONTENT_BYTES < 100 << 20  # what the 300 MB bound of the CLI tests leaves room for


def test_a_declared_size_is_checked_before_anything_is_allocated(tmp_path, monkeypatch):
    calls = []
    real = reader_module._decompressor

    def spy():
        calls.append(1)
        return real()

    monkeypatch.setattr(reader_module, "_decompressor", spy)
    with pytest.raises(CorruptFileError, match="declares 1099511627776 uncompressed bytes"):
        read_trial(corpus.huge_declared_chunk(tmp_path))
    assert calls == []  # refused before the decompressor was even asked


class _CountingDecompressor:
    """Counts every call that decompresses (old and new reader code paths alike)."""

    def __init__(self, inner, counter):
        self.inner, self.counter = inner, counter

    def decompress(self, *args, **kwargs):
        self.counter.append("decompress")
        return self.inner.decompress(*args, **kwargs)

    def stream_reader(self, *args, **kwargs):
        self.counter.append("stream_reader")
        return self.inner.stream_reader(*args, **kwargs)


def test_a_damaged_file_is_decompressed_at_most_once_per_read(tmp_path, monkeypatch, record):
    path = tmp_path / "trial.mcap"
    write_trial(path, record, chunk_ticks=300)
    data = bytearray(path.read_bytes())
    # Break the data-section CRC (DataEnd sits just before the summary): the strict pass
    # decompresses every chunk before it finds that, then the salvage pass walks them again.
    summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    data[summary_start - 4] ^= 0xFF
    path.write_bytes(bytes(data))
    n_chunks = sum(1 for _ in _chunk_offsets(bytes(data)))
    counter: list[str] = []
    plain = zstandard.ZstdDecompressor()
    monkeypatch.setattr(
        reader_module, "_decompressor", lambda: _CountingDecompressor(plain, counter)
    )
    with pytest.raises(CorruptFileError, match="data section CRC mismatch") as info:
        read_trial(path)
    assert info.value.salvageable
    assert len(counter) == n_chunks  # before: twice as many (strict pass, then salvage)


def _chunk_offsets(data: bytes):
    from motorlab.recording import _mcap as m

    pos = len(m.MAGIC)
    while True:
        opcode, _start, end = m.read_record_at(data, pos, len(data))
        if opcode == m.OP_DATA_END:
            return
        if opcode == m.OP_CHUNK:
            yield pos
        pos = end


def test_a_file_larger_than_a_trial_can_be_is_refused_unread(tmp_path):
    path = tmp_path / "big.mcap"
    with path.open("wb") as fh:  # sparse: nothing on disk
        fh.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(RecordingError) as info:
        read_trial(path)
    assert str(info.value) == (
        f"{path}: expected a trial file of at most {MAX_FILE_BYTES} bytes, "
        f"found {MAX_FILE_BYTES + 1} bytes"
    )


def test_missing_and_non_regular_paths(tmp_path):
    with pytest.raises(MissingFileError, match="no such trial file"):
        read_trial_bytes(tmp_path / "nothing.mcap")
    assert issubclass(MissingFileError, FileNotFoundError)
    with pytest.raises(RecordingError, match="expected a regular trial file, found a folder"):
        read_trial(corpus.folder_named_like_a_file(tmp_path))
    with pytest.raises(RecordingError, match="found a character device"):
        read_trial(corpus.link_to_dev_zero(tmp_path))
    with pytest.raises(RecordingError, match=r"found a FIFO \(named pipe\)"):
        read_trial(corpus.fifo(tmp_path))  # checked before open: no writer needed, no hang


def test_intact_files_still_read(tmp_path, record):
    path = tmp_path / "trial.mcap"
    write_trial(path, record, chunk_ticks=300)
    back = read_trial(path)
    assert back.n_ticks == record.n_ticks and back.events == record.events
