"""Write a :class:`TrialRecord` as one MCAP file (profile ``ros2``), deterministically.

Layout (all ordinary MCAP; the official reader reads it in log-time order)::

    magic, Header(profile="ros2", library="motorlab-trial/2")
    Schema x3, Channel x3                       /sample (or the layout's topic), /loop_timing (CDR),
                                                /events (JSON)
    Metadata "trial"                            str -> str; non-strings as JSON text
    Attachment per record.attachments entry     sorted by name, times 0
    per window of ``chunk_ticks`` ticks:
        Chunk(sample messages) + MessageIndex
        Chunk(/loop_timing messages) + MessageIndex
        Chunk(/events messages) + MessageIndex  (only if the window has events)
    DataEnd(data section CRC)
    summary: Schemas, Channels, Statistics, ChunkIndexes, AttachmentIndexes, MetadataIndex,
             SummaryOffsets
    Footer(summary CRC), magic

A file holds the sample channel of its record's layout only (``record.layout``: ``/sample``
with ``motorlab_msgs/msg/Sample`` for resonance, the topic and schema a task declares for its
own), under the same schema and channel ids, so resonance files are what they always were.
Each chunk holds a run of one channel's messages, all of one size for the fixed-size CDR
channels, so the reader decodes a chunk with a single ``np.frombuffer``.  Nothing depends on
the clock or on dict order: the same record always gives the same bytes.
"""

from __future__ import annotations

import hashlib
import struct
import threading
import zlib
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np
import zstandard

from motorlab.errors import RecordingError
from motorlab.recording import _mcap as m
from motorlab.recording import schemas
from motorlab.recording.atomic import write_new_file
from motorlab.recording.model import (
    RESERVED_METADATA_KEYS,
    SAMPLE_DTYPE,
    TIMING_DTYPE,
    TrialRecord,
    check_event,
    to_json,
)
from motorlab.recording.samples import SampleLayout

#: Ticks per chunk window: 2 s at 500 Hz.  Smaller windows lose less to a truncation and
#: compress a little worse.
DEFAULT_CHUNK_TICKS = 1000
#: zstd level 3 is zstd's default; higher levels buy ~2 % size for several times the time.
ZSTD_LEVEL = 3
#: The level of simulated studies (``motorlab simulate``), one of zstd's fast levels: a
#: 5,000-tick resonance trial encodes in 2.6 ms instead of 3.7 ms at level 1 and 5.4 ms at
#: level 3 (best of 30), for 7 % more bytes (415,857 against 389,603 and 388,233), and
#: decompresses faster.  Any level decodes with the same reader and the MCAP tools, to the
#: same samples.
FAST_ZSTD_LEVEL = -3

SAMPLE_CHANNEL_ID = 1
TIMING_CHANNEL_ID = 2
EVENT_CHANNEL_ID = 3

SAMPLE_RECORD_DTYPE = m.cdr_message_dtype(SAMPLE_DTYPE)
TIMING_RECORD_DTYPE = m.cdr_message_dtype(TIMING_DTYPE)


@lru_cache(maxsize=32)
def _sample_record_dtype(rows: np.dtype) -> np.dtype:
    """The packed message-record dtype of a sample channel with rows of ``rows``."""
    return m.cdr_message_dtype(rows)


def schemas_for(layout: SampleLayout) -> tuple[tuple[int, str, str, str], ...]:
    """(schema id, name, encoding, text) written into a file of ``layout``, in file order."""
    return (
        (1, layout.schema_name, "ros2msg", layout.text),
        (2, schemas.TIMING_SCHEMA_NAME, "ros2msg", schemas.LOOP_TIMING_MSG),
        (3, schemas.EVENT_SCHEMA_NAME, "jsonschema", schemas.EVENT_SCHEMA_JSON),
    )


def channels_for(layout: SampleLayout) -> tuple[tuple[int, str, str, int], ...]:
    """(channel id, topic, message encoding, schema id) written into a file of ``layout``."""
    return (
        (SAMPLE_CHANNEL_ID, layout.topic, "cdr", 1),
        (TIMING_CHANNEL_ID, schemas.TIMING_TOPIC, "cdr", 2),
        (EVENT_CHANNEL_ID, schemas.EVENT_TOPIC, "json", 3),
    )


#: The schemas and channels of a resonance file.
SCHEMAS = schemas_for(schemas.SAMPLE_LAYOUT)
CHANNELS = channels_for(schemas.SAMPLE_LAYOUT)

_MEDIA_TYPES = {
    ".yaml": "application/yaml",
    ".yml": "application/yaml",
    ".json": "application/json",
    ".txt": "text/plain",
    ".csv": "text/csv",
    ".tsv": "text/tab-separated-values",
}


def media_type_for(name: str) -> str:
    """Media type recorded for an attachment, from its file extension."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def _log_times_ns(t_s: np.ndarray, what: str) -> np.ndarray:
    """Seconds -> unsigned nanoseconds, refusing what MCAP log times cannot hold."""
    t_s = np.asarray(t_s, dtype=np.float64)
    if t_s.size == 0:
        return np.zeros(0, dtype=np.uint64)
    if not np.all(np.isfinite(t_s)):
        bad = int(np.flatnonzero(~np.isfinite(t_s))[0])
        raise RecordingError(f"TrialRecord.{what}: t_s[{bad}] is {t_s[bad]}; times must be finite")
    if t_s[0] < 0 or np.any(np.diff(t_s) < 0):
        bad = 0 if t_s[0] < 0 else int(np.flatnonzero(np.diff(t_s) < 0)[0]) + 1
        raise RecordingError(
            f"TrialRecord.{what}: t_s must be >= 0 and non-decreasing; t_s[{bad}] = {t_s[bad]}"
        )
    if t_s[-1] > 1.8e10:  # ~570 years in ns still fits a u64; refuse absurd values anyway.
        raise RecordingError(f"TrialRecord.{what}: t_s[-1] = {t_s[-1]} s is not a trial time")
    return np.rint(t_s * 1e9).astype(np.uint64)


def _metadata_entries(metadata: Mapping) -> dict[str, str]:
    """record.metadata -> the MCAP str -> str map, with ``_json_keys`` naming JSON values."""
    entries: dict[str, str] = {}
    json_keys = []
    for key, value in metadata.items():
        if not isinstance(key, str) or not key:
            raise RecordingError(f"TrialRecord.metadata: keys must be non-empty str, got {key!r}")
        if key in RESERVED_METADATA_KEYS:
            raise RecordingError(f"TrialRecord.metadata: key {key!r} is reserved by the format")
        if isinstance(value, str):
            entries[key] = value
            continue
        try:
            entries[key] = to_json(value)
        except (TypeError, ValueError) as exc:
            raise RecordingError(
                f"TrialRecord.metadata[{key!r}]: not JSON-serialisable ({exc})"
            ) from None
        json_keys.append(key)
    entries["_json_keys"] = to_json(sorted(json_keys))
    return dict(sorted(entries.items()))


def _fixed_chunk_records(
    rows: np.ndarray, record_dtype: np.dtype, channel_id: int, log_ns: np.ndarray, first: int
) -> np.ndarray:
    """Message records of one chunk as a packed structured array (one row per message)."""
    n = rows.shape[0]
    out = np.zeros(n, dtype=record_dtype)
    if n == 0:
        return out
    out["opcode"] = m.OP_MESSAGE
    out["length"] = record_dtype.itemsize - m.RECORD_PREFIX
    out["channel_id"] = channel_id
    out["sequence"] = np.arange(first, first + n, dtype=np.uint32)
    out["log_time"] = log_ns
    out["publish_time"] = log_ns
    out["cdr_kind"] = m.CDR_LE
    tail = _payload_offset(rows.dtype, record_dtype)
    if tail is not None and rows.flags.c_contiguous:
        # The rows are the payload byte for byte: one copy of the block, not one per field.
        out.view(np.uint8).reshape(n, -1)[:, tail:] = rows.view(np.uint8).reshape(n, -1)
    else:
        for name in rows.dtype.names:
            out[name] = rows[name]
    return out


@lru_cache(maxsize=32)
def _payload_offset(rows: np.dtype, record_dtype: np.dtype) -> int | None:
    """Where the payload starts in a record, if a row's bytes are exactly the payload's (packed
    little-endian fields in the record's order, ending the record); else None."""
    names = rows.names
    if not names or record_dtype.names[-len(names) :] != names:
        return None
    payload = np.dtype([(name, record_dtype.fields[name][0]) for name in names])
    start = record_dtype.fields[names[0]][1]
    if rows != payload or start + payload.itemsize != record_dtype.itemsize:
        return None
    return start


#: The chunks' compression, as the MCAP string field it is written as.
_ZSTD = m.string("zstd")
#: A Chunk body's bytes besides the compressed records: message start and end times,
#: uncompressed size and CRC, the compression string, the compressed size.
_CHUNK_FIXED = 8 + 8 + 8 + 4 + len(_ZSTD) + 8


_LOCAL = threading.local()


def _compressor(zstd_level: int) -> zstandard.ZstdCompressor:
    """This thread's zstd compressor of ``zstd_level``, made once.

    A new compressor allocates its context on its first chunk (about 0.7 ms at level -3, as
    long as a trial's compression), and each ``compress`` is a whole frame that does not
    depend on the ones before, so a kept compressor gives the same bytes.  Per thread: a
    compressor is not safe to share between threads.
    """
    kept = getattr(_LOCAL, "compressors", None)
    if kept is None:
        kept = _LOCAL.compressors = {}
    compressor = kept.get(zstd_level)
    if compressor is None:
        compressor = kept[zstd_level] = zstandard.ZstdCompressor(
            level=zstd_level, write_checksum=False, write_content_size=True, threads=0
        )
    return compressor


class _FileBuilder:
    """Accumulates the data section and the summary's indexes."""

    def __init__(self, zstd_level: int = ZSTD_LEVEL) -> None:
        self.parts: list[bytes] = [m.MAGIC]
        self.size = len(m.MAGIC)
        self.chunk_indexes: list[bytes] = []
        self.attachment_indexes: list[bytes] = []
        self.metadata_indexes: list[bytes] = []
        self.counts: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.compressor = _compressor(zstd_level)

    def add(self, data: bytes) -> int:
        offset = self.size
        self.parts.append(data)
        self.size += len(data)
        return offset

    def add_chunk(self, channel_id: int, content, log_ns: np.ndarray) -> None:
        """One zstd Chunk of a single channel's messages, its MessageIndex and ChunkIndex.

        ``content`` is the chunk's uncompressed records, as bytes or a C-contiguous ``uint8``
        array: zstd and the CRC read it where it lies, and the chunk's head and its compressed
        bytes go into the file as two parts, never joined into one record first.
        """
        n = int(log_ns.size)
        size = len(content)
        start_ns, end_ns = int(log_ns.min()), int(log_ns.max())
        compressed = self.compressor.compress(content)
        head = (
            struct.pack(
                "<BQQQQI",
                m.OP_CHUNK,
                _CHUNK_FIXED + len(compressed),
                start_ns,
                end_ns,
                size,
                zlib.crc32(content),
            )
            + _ZSTD
            + struct.pack("<Q", len(compressed))
        )
        chunk_offset = self.add(head)
        self.add(compressed)
        chunk_length = self.size - chunk_offset
        index_offset = self.size
        self.add(
            m.record(m.OP_MESSAGE_INDEX, self._message_index_body(channel_id, content, log_ns))
        )
        message_index_length = self.size - index_offset
        self.chunk_indexes.append(
            m.record(
                m.OP_CHUNK_INDEX,
                struct.pack("<QQQQ", start_ns, end_ns, chunk_offset, chunk_length)
                + m.u16_u64_map({channel_id: index_offset})
                + struct.pack("<Q", message_index_length)
                + _ZSTD
                + struct.pack("<QQ", len(compressed), size),
            )
        )
        self.counts[channel_id] = self.counts.get(channel_id, 0) + n
        self.start_ns = start_ns if self.start_ns is None else min(self.start_ns, start_ns)
        self.end_ns = max(self.end_ns, end_ns)

    def _message_index_body(self, channel_id: int, content: bytes, log_ns: np.ndarray) -> bytes:
        entries = np.empty(log_ns.size, dtype=[("log_time", "<u8"), ("offset", "<u8")])
        entries["log_time"] = log_ns
        entries["offset"] = self._record_offsets(content, log_ns.size)
        raw = entries.tobytes()
        return struct.pack("<HI", channel_id, len(raw)) + raw

    def _record_offsets(self, content: bytes, n: int) -> np.ndarray:
        """Byte offsets of the ``n`` message records inside a chunk's uncompressed content."""
        if n and len(content) % n == 0:
            size = len(content) // n
            first_length = struct.unpack_from("<Q", content, 1)[0]
            if first_length + m.RECORD_PREFIX == size:
                return np.arange(n, dtype=np.uint64) * np.uint64(size)
        offsets, pos = [], 0
        while pos < len(content):
            offsets.append(pos)
            pos += m.RECORD_PREFIX + struct.unpack_from("<Q", content, pos + 1)[0]
        return np.asarray(offsets, dtype=np.uint64)


def _check_level(zstd_level: int) -> int:
    low, high = -(2**17), zstandard.MAX_COMPRESSION_LEVEL  # zstd's fastest negative level
    if isinstance(zstd_level, bool) or not isinstance(zstd_level, int):
        raise RecordingError(f"zstd_level: expected an integer, found {zstd_level!r}")
    if not low <= zstd_level <= high:
        raise RecordingError(f"zstd_level: expected {low} to {high}, found {zstd_level}")
    return zstd_level


def encode_trial(
    record: TrialRecord, *, chunk_ticks: int = DEFAULT_CHUNK_TICKS, zstd_level: int = ZSTD_LEVEL
) -> bytes:
    """Return the bytes of the MCAP trial file for ``record`` (what :func:`write_trial` writes).

    Parameters
    ----------
    record : TrialRecord
        Samples and timing need finite, non-negative, non-decreasing ``t_s``; events need
        ``t_s`` and ``type``; metadata values must be JSON-able.
    chunk_ticks : int, keyword-only
        Ticks per chunk window (default 1000: 2 s at 500 Hz).
    zstd_level : int, keyword-only
        The chunks' zstd level (:data:`ZSTD_LEVEL`; :data:`FAST_ZSTD_LEVEL` for simulated
        studies).  Only the compressed bytes depend on it, never what a reader decodes.

    Returns
    -------
    bytes
        The same bytes for the same record, ``chunk_ticks`` and ``zstd_level``, on any machine
        with the same zstd version.

    Raises
    ------
    RecordingError
        A field of the record cannot be written (the message names it).
    """
    return b"".join(_encode_parts(record, chunk_ticks=chunk_ticks, zstd_level=zstd_level))


def _encode_parts(record: TrialRecord, *, chunk_ticks: int, zstd_level: int) -> list[bytes]:
    """The bytes of :func:`encode_trial` as the parts they are made in, in file order (joined,
    they are the file): :func:`write_trial` writes and hashes them where they lie, without the
    copy of the whole file that joining them makes."""
    if not isinstance(record, TrialRecord):
        raise RecordingError(f"expected a TrialRecord, found {type(record).__name__}")
    if int(chunk_ticks) < 1:
        raise RecordingError(f"chunk_ticks must be >= 1, found {chunk_ticks}")
    chunk_ticks = int(chunk_ticks)
    zstd_level = _check_level(zstd_level)
    samples, timing = record.samples, record.timing
    layout = record.layout
    file_schemas, file_channels = schemas_for(layout), channels_for(layout)
    sample_record_dtype = _sample_record_dtype(samples.dtype)
    sample_ns = _log_times_ns(samples["t_s"], "samples")
    timing_ns = _log_times_ns(timing["t_s"], "timing")
    for i, event in enumerate(record.events):
        check_event(event, i)
    events = sorted(enumerate(record.events), key=lambda ie: (float(ie[1]["t_s"]), ie[0]))
    event_ns = np.asarray(
        [round(float(e["t_s"]) * 1e9) for _, e in events], dtype=np.uint64
    ).reshape(-1)
    metadata = _metadata_entries(record.metadata)
    for name, blob in record.attachments.items():
        if not isinstance(name, str) or not name:
            raise RecordingError(f"TrialRecord.attachments: names must be non-empty str: {name!r}")
        if not isinstance(blob, bytes | bytearray | memoryview):
            raise RecordingError(
                f"TrialRecord.attachments[{name!r}]: expected bytes, found {type(blob).__name__}"
            )

    fb = _FileBuilder(zstd_level)
    fb.add(m.record(m.OP_HEADER, m.string(schemas.PROFILE) + m.string(schemas.LIBRARY)))
    schema_records = [
        m.record(
            m.OP_SCHEMA,
            struct.pack("<H", sid) + m.string(name) + m.string(enc) + m.byte_array(text.encode()),
        )
        for sid, name, enc, text in file_schemas
    ]
    channel_records = [
        m.record(
            m.OP_CHANNEL,
            struct.pack("<HH", cid, sid) + m.string(topic) + m.string(enc) + m.string_map({}),
        )
        for cid, topic, enc, sid in file_channels
    ]
    for rec in schema_records + channel_records:
        fb.add(rec)

    meta_record = m.record(m.OP_METADATA, m.string("trial") + m.string_map(metadata))
    meta_offset = fb.add(meta_record)
    fb.metadata_indexes.append(
        m.record(
            m.OP_METADATA_INDEX,
            struct.pack("<QQ", meta_offset, len(meta_record)) + m.string("trial"),
        )
    )

    for name in sorted(record.attachments):
        blob = bytes(record.attachments[name])
        media = media_type_for(name)
        body = struct.pack("<QQ", 0, 0) + m.string(name) + m.string(media)
        body += struct.pack("<Q", len(blob)) + blob
        attachment = m.record(m.OP_ATTACHMENT, body + struct.pack("<I", zlib.crc32(body)))
        offset = fb.add(attachment)
        fb.attachment_indexes.append(
            m.record(
                m.OP_ATTACHMENT_INDEX,
                struct.pack("<QQQQQ", offset, len(attachment), 0, 0, len(blob))
                + m.string(name)
                + m.string(media),
            )
        )

    # Windows cut on sample ticks; timing rows and events go with the window of their time so
    # a truncated file loses one tail, not a channel.
    n = samples.shape[0]
    bounds_ns = [int(sample_ns[i]) for i in range(chunk_ticks, n, chunk_ticks)]
    n_windows = len(bounds_ns) + 1
    timing_cut = np.searchsorted(timing_ns, np.asarray(bounds_ns, dtype=np.uint64), side="left")
    event_cut = np.searchsorted(event_ns, np.asarray(bounds_ns, dtype=np.uint64), side="left")
    sample_cut = [min(i * chunk_ticks, n) for i in range(1, n_windows)]
    edges = {
        "s": [0, *sample_cut, n],
        "t": [0, *timing_cut.tolist(), timing.shape[0]],
        "e": [0, *event_cut.tolist(), len(events)],
    }
    for w in range(n_windows):
        a, b = edges["s"][w], edges["s"][w + 1]
        if b > a:
            recs = _fixed_chunk_records(
                samples[a:b], sample_record_dtype, SAMPLE_CHANNEL_ID, sample_ns[a:b], a
            )
            fb.add_chunk(SAMPLE_CHANNEL_ID, recs.view(np.uint8), sample_ns[a:b])
        a, b = edges["t"][w], edges["t"][w + 1]
        if b > a:
            recs = _fixed_chunk_records(
                timing[a:b], TIMING_RECORD_DTYPE, TIMING_CHANNEL_ID, timing_ns[a:b], a
            )
            fb.add_chunk(TIMING_CHANNEL_ID, recs.view(np.uint8), timing_ns[a:b])
        a, b = edges["e"][w], edges["e"][w + 1]
        if b > a:
            content = b"".join(
                m.record(
                    m.OP_MESSAGE,
                    struct.pack(
                        "<HIQQ", EVENT_CHANNEL_ID, seq, int(event_ns[seq]), int(event_ns[seq])
                    )
                    + to_json(events[seq][1]).encode("utf-8"),
                )
                for seq in range(a, b)
            )
            fb.add_chunk(EVENT_CHANNEL_ID, content, event_ns[a:b])

    data_crc = 0
    for part in fb.parts:  # the CRC of their concatenation, without making it
        data_crc = zlib.crc32(part, data_crc)
    fb.add(m.record(m.OP_DATA_END, struct.pack("<I", data_crc)))

    summary_start = fb.size
    groups: list[tuple[int, list[bytes]]] = [
        (m.OP_SCHEMA, schema_records),
        (m.OP_CHANNEL, channel_records),
        (
            m.OP_STATISTICS,
            [_statistics(fb, len(file_schemas), len(file_channels), len(record.attachments))],
        ),
        (m.OP_CHUNK_INDEX, fb.chunk_indexes),
        (m.OP_ATTACHMENT_INDEX, fb.attachment_indexes),
        (m.OP_METADATA_INDEX, fb.metadata_indexes),
    ]
    summary = bytearray()
    offsets = bytearray()
    for opcode, recs in groups:
        if not recs:
            continue
        group = b"".join(recs)
        offsets += m.record(
            m.OP_SUMMARY_OFFSET,
            struct.pack("<BQQ", opcode, summary_start + len(summary), len(group)),
        )
        summary += group
    summary_offset_start = summary_start + len(summary)
    summary += offsets
    footer_fields = struct.pack("<BQQQ", m.OP_FOOTER, 20, summary_start, summary_offset_start)
    summary_crc = zlib.crc32(footer_fields, zlib.crc32(summary))
    fb.add(bytes(summary))
    fb.add(footer_fields + struct.pack("<I", summary_crc))
    fb.add(m.MAGIC)
    return fb.parts


def _statistics(fb: _FileBuilder, n_schemas: int, n_channels: int, n_attachments: int) -> bytes:
    counts = dict(sorted(fb.counts.items()))
    return m.record(
        m.OP_STATISTICS,
        struct.pack(
            "<QHIIIIQQ",
            sum(counts.values()),
            n_schemas,
            n_channels,
            n_attachments,
            1,
            len(fb.chunk_indexes),
            fb.start_ns or 0,
            fb.end_ns,
        )
        + m.u16_u64_map(counts),
    )


def write_trial(
    path: str | Path,
    record: TrialRecord,
    *,
    overwrite: bool = False,
    chunk_ticks: int = DEFAULT_CHUNK_TICKS,
    zstd_level: int = ZSTD_LEVEL,
) -> str:
    """Write one trial to ``path`` as an MCAP file, crash-safely and without overwriting.

    The bytes of :func:`encode_trial` (written part by part as they were made, never joined
    into one copy of the file) go to ``.<name>.<random>.tmp`` in the target folder,
    are fsynced, hard-linked to ``path`` (which fails rather than replace a file), the
    temporary name is removed and the folder fsynced.  A crash leaves at most a hidden
    ``.tmp`` file that study scans ignore.

    Parameters
    ----------
    path : path-like
        Target file; missing parent folders are created.
    record : TrialRecord
        The trial.
    overwrite : bool, keyword-only
        Replace an existing file (atomically).  Off by default: participant data is never
        replaced by accident.
    chunk_ticks : int, keyword-only
        Ticks per chunk window.
    zstd_level : int, keyword-only
        As in :func:`encode_trial`.

    Returns
    -------
    str
        Hex SHA-256 of the bytes written (for the session manifest).

    Raises
    ------
    DataExistsError
        ``path`` exists and ``overwrite`` is False.
    RecordingError
        The record cannot be encoded, or the folder cannot be written.
    """
    parts = _encode_parts(record, chunk_ticks=chunk_ticks, zstd_level=zstd_level)
    write_new_file(path, parts, overwrite=overwrite)
    digest = hashlib.sha256()
    for part in parts:
        digest.update(part)
    return digest.hexdigest()
