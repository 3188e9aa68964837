"""Read trial files back: vectorised, strict about damage, and able to salvage what is intact.

:func:`read_trial` validates the file end to end (magic, footer, summary CRC, every chunk's
CRC, the data-section CRC, the statistics' message counts) and decodes each chunk with one
``np.frombuffer``.  Chunks that are not runs of one fixed-size channel (files re-chunked by
other MCAP tools) fall back to a per-record parse, still correct, only slower.

A damaged file raises :class:`~motorlab.errors.CorruptFileError` naming the file, what is wrong
and whether salvage can help; ``read_trial(path, salvage=True)`` then walks the data section
from the start and keeps every complete record before the first damage.
"""

from __future__ import annotations

import json
import re
import struct
import threading
import zlib
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zstandard

from motorlab import limits
from motorlab._util import read_regular_file
from motorlab.errors import CorruptFileError, MissingFileError, RecordingError
from motorlab.recording import _mcap as m
from motorlab.recording import schemas
from motorlab.recording.model import (
    FORMAT_2_SAMPLE_FIELDS,
    SAMPLE_DTYPE,
    TIMING_DTYPE,
    TrialRecord,
    check_event,
    empty_timing,
)
from motorlab.recording.samples import MAX_ROW_BYTES, SampleLayout, layout_from_file


def _payload_dtype(rows: np.dtype) -> np.dtype:
    """Payload dtype (CDR header + fields) of a fixed-size channel with ``rows``."""
    return np.dtype([("cdr_kind", ">u2"), ("cdr_options", "<u2"), *rows.descr])


# What a trial can hold, from the protocol bounds (motorlab.limits): every declared size is
# checked against these before anything is allocated.  A message record is the record prefix,
# the message head, the CDR header and the packed row.
SAMPLE_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + SAMPLE_DTYPE.itemsize
#: The largest sample record of any layout (a layout's row is at most ``MAX_ROW_BYTES``).
MAX_SAMPLE_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + MAX_ROW_BYTES
TIMING_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + TIMING_DTYPE.itemsize
#: One event message (JSON) and one metadata value (JSON text) at most.
MAX_EVENT_BYTES = 64 * 1024
MAX_METADATA_VALUE_BYTES = 1 << 20
#: Objects and arrays nested deeper than this in event or metadata JSON mean a damaged file.
MAX_JSON_DEPTH = 32
#: Attachments of one trial (the protocol, the schedule of up to MAX_RUN trials, ...).
MAX_ATTACHMENT_BYTES = 16 << 20
#: Uncompressed chunk contents of one file: every tick's sample record (of the widest row a
#: layout may have) and timing record, every event, and 1 MiB for schema and channel records.
MAX_CONTENT_BYTES = (
    limits.MAX_TICKS_PER_TRIAL * (MAX_SAMPLE_RECORD_BYTES + TIMING_RECORD_BYTES)
    + limits.MAX_EVENTS_PER_TRIAL * 1024
    + (1 << 20)
)
#: A whole trial file: uncompressed contents, a 16-byte message index entry per message, the
#: attachments and the metadata (chunk compression only ever makes a file smaller).
MAX_FILE_BYTES = (
    MAX_CONTENT_BYTES
    + 16 * (2 * limits.MAX_TICKS_PER_TRIAL + limits.MAX_EVENTS_PER_TRIAL)
    + MAX_ATTACHMENT_BYTES
    + (4 << 20)
)

#: Messages of one file: a sample and a timing message per tick, and the events.
MAX_MESSAGES = 2 * limits.MAX_TICKS_PER_TRIAL + limits.MAX_EVENTS_PER_TRIAL

_TIMING_TEXT = schemas.LOOP_TIMING_MSG.encode()
_FORMAT = re.compile(r"motorlab-trial/([0-9]{1,6})\Z")


@dataclass
class _Block:
    """A run of one channel's messages: log times plus fixed-size payloads or a byte list."""

    log_ns: np.ndarray
    payload: np.ndarray | None = None  # dtype V<k>, one row per message
    items: list[bytes] | None = None


@dataclass
class _Contents:
    """What a pass over a file found."""

    header: tuple[str, str] | None = None
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)
    blocks: dict[int, list[_Block]] = field(default_factory=lambda: defaultdict(list))
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    statistics: dict[str, Any] | None = None
    chunks: int = 0
    messages: int = 0

    def count_messages(self, n: int, where: str) -> None:
        """Add ``n`` messages; a file holding more than a trial can is damaged."""
        self.messages += n
        if self.messages > MAX_MESSAGES:
            raise m.Damage(
                f"{where}: more than {MAX_MESSAGES} messages, more than a trial can hold "
                f"({limits.MAX_TICKS_PER_TRIAL} ticks)"
            )


class _Source:
    """The bytes of one file being read, and each chunk's contents once decompressed.

    The strict pass and the salvage pass after it see the same chunks; the cache makes each
    chunk decompress at most once per read, and ``content_bytes`` counts what was allocated
    for chunk contents against :data:`MAX_CONTENT_BYTES`.
    """

    __slots__ = ("buf", "chunks", "content_bytes")

    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.chunks: dict[int, tuple[bytes, int] | m.Damage] = {}
        self.content_bytes = 0


# A zstandard decompressor is not thread-safe: keep one per thread (dask runs threaded workers).
_LOCAL = threading.local()


def _decompressor() -> zstandard.ZstdDecompressor:
    d = getattr(_LOCAL, "zstd", None)
    if d is None:
        d = _LOCAL.zstd = zstandard.ZstdDecompressor()
    return d


# -------------------------------------------------------------------------- record parsing


def _parse_schema(cur: m.Cursor, out: _Contents) -> None:
    sid = cur.u16()
    name = cur.string()
    encoding = cur.string()
    out.schemas[sid] = (name, encoding, cur.byte_array())


def _parse_channel(cur: m.Cursor, out: _Contents) -> None:
    cid = cur.u16()
    sid = cur.u16()
    topic = cur.string()
    encoding = cur.string()
    cur.string_map()
    out.channels[cid] = (topic, encoding, sid)


def _parse_attachment(buf, start: int, end: int, out: _Contents) -> None:
    cur = m.Cursor(buf, start, end)
    cur.u64()
    cur.u64()
    name = cur.string()
    cur.string()
    data = cur.raw(cur.u64())
    crc_pos = cur.pos
    crc = cur.u32()
    if crc and zlib.crc32(buf[start:crc_pos]) != crc:
        raise m.Damage(f"attachment {name!r} at byte {start - m.RECORD_PREFIX}: CRC mismatch")
    out.attachments[name] = data


def _parse_metadata(buf, start: int, end: int, out: _Contents) -> None:
    cur = m.Cursor(buf, start, end)
    name = cur.string()
    out.metadata[name] = cur.string_map()


def _decompress_chunk(src: _Source, start: int, end: int, where: str) -> tuple[bytes, int]:
    """The chunk body ``src.buf[start:end]``'s records, CRC-checked, decompressed once."""
    cached = src.chunks.get(start)
    if cached is None:
        try:
            cached = _decompress_new_chunk(src, start, end, where)
        except m.Damage as exc:
            cached = exc
        src.chunks[start] = cached
    if isinstance(cached, m.Damage):
        raise cached
    return cached


def _decompress_new_chunk(src: _Source, start: int, end: int, where: str) -> tuple[bytes, int]:
    buf = src.buf
    cur = m.Cursor(buf, start, end)
    cur.u64()
    cur.u64()
    size = cur.u64()
    crc = cur.u32()
    compression = cur.string()
    n = cur.u64()
    data_start = cur._take(n)
    # Never trust a declared size: check it against what a trial can hold first.
    room = MAX_CONTENT_BYTES - src.content_bytes
    if size > room:
        raise m.Damage(
            f"{where} declares {size} uncompressed bytes, more than a trial can hold "
            f"({MAX_CONTENT_BYTES} bytes in all chunks, {room} left)"
        )
    src.content_bytes += size
    data = memoryview(buf)[data_start : data_start + n]
    if compression == "":
        content = bytes(data)
    elif compression == "zstd":
        content = _bounded_zstd(data, size, where)
    elif compression == "lz4":
        content = _bounded_lz4(data, size, where)
    else:
        raise m.Damage(f"{where}: unknown compression {compression!r}")
    if len(content) != size:
        raise m.Damage(f"{where}: uncompressed size {len(content)}, expected {size}")
    if crc and zlib.crc32(content) != crc:
        raise m.Damage(f"{where}: CRC mismatch (the chunk's data is damaged)")
    return content, size


def _bounded_zstd(data: memoryview, size: int, where: str) -> bytes:
    """Decompress at most ``size + 1`` bytes (one more shows that the data holds more).

    ``ZstdDecompressor.decompress`` allocates what the frame header claims, whatever
    ``max_output_size`` says; a stream reader allocates only what is asked of it.
    """
    parts, got = [], 0
    try:
        with _decompressor().stream_reader(data, read_across_frames=True) as reader:
            while got <= size:
                part = reader.read(size + 1 - got)
                if not part:
                    break
                parts.append(part)
                got += len(part)
    except zstandard.ZstdError as exc:
        raise m.Damage(f"{where}: zstd data does not decompress ({exc})") from None
    if got > size:
        raise m.Damage(f"{where}: zstd data holds more than the declared {size} bytes")
    return b"".join(parts)


def _bounded_lz4(data: memoryview, size: int, where: str) -> bytes:
    try:
        import lz4.frame
    except ImportError:
        raise RecordingError(f"{where}: lz4-compressed; install the lz4 package") from None
    try:
        content = lz4.frame.LZ4FrameDecompressor().decompress(bytes(data), max_length=size + 1)
    except RuntimeError as exc:
        raise m.Damage(f"{where}: lz4 data does not decompress ({exc})") from None
    if len(content) > size:
        raise m.Damage(f"{where}: lz4 data holds more than the declared {size} bytes")
    return content


def _parse_chunk(src: _Source, start: int, end: int, out: _Contents) -> None:
    where = f"chunk at byte {start - m.RECORD_PREFIX}"
    content, size = _decompress_chunk(src, start, end, where)
    out.chunks += 1
    if size >= m.RECORD_PREFIX + m.MESSAGE_HEAD and content[0] == m.OP_MESSAGE:
        length = struct.unpack_from("<Q", content, 1)[0]
        record_size = m.RECORD_PREFIX + length
        if length >= m.MESSAGE_HEAD and size % record_size == 0:
            dtype = np.dtype([*m.MESSAGE_HEAD_DTYPE.descr, ("payload", f"V{length - 22}")])
            recs = np.frombuffer(content, dtype=dtype)
            cid = int(recs["channel_id"][0])
            if (
                np.all(recs["opcode"] == m.OP_MESSAGE)
                and np.all(recs["length"] == length)
                and np.all(recs["channel_id"] == cid)
            ):
                out.count_messages(recs.shape[0], where)
                out.blocks[cid].append(_Block(log_ns=recs["log_time"], payload=recs["payload"]))
                return
    _parse_records(content, 0, size, out, where=where)


def _parse_records(buf, pos: int, limit: int, out: _Contents, *, where: str) -> None:
    """Per-record parse of a chunk's content (messages of any channels, schemas, channels)."""
    per_channel: dict[int, tuple[list[int], list[bytes]]] = defaultdict(lambda: ([], []))
    while pos < limit:
        try:
            opcode, start, end = m.read_record_at(buf, pos, limit)
        except m.Damage as exc:
            raise m.Damage(f"{where}: {exc}") from None
        if opcode == m.OP_MESSAGE:
            if end - start < m.MESSAGE_HEAD:
                raise m.Damage(f"{where}: message record at byte {pos} is too short")
            out.count_messages(1, where)
            cid, _seq, log_ns, _pub = struct.unpack_from("<HIQQ", buf, start)
            times, items = per_channel[cid]
            times.append(log_ns)
            items.append(bytes(buf[start + m.MESSAGE_HEAD : end]))
        elif opcode == m.OP_SCHEMA:
            _parse_schema(m.Cursor(buf, start, end), out)
        elif opcode == m.OP_CHANNEL:
            _parse_channel(m.Cursor(buf, start, end), out)
        pos = end
    for cid, (times, items) in per_channel.items():
        out.blocks[cid].append(_Block(log_ns=np.asarray(times, dtype=np.uint64), items=items))


def _parse_data_record(src: _Source, opcode: int, start: int, end: int, out: _Contents) -> None:
    """Handle one top-level data-section record (shared by the strict and salvage passes)."""
    buf = src.buf
    if opcode == m.OP_HEADER:
        cur = m.Cursor(buf, start, end)
        out.header = (cur.string(), cur.string())
    elif opcode == m.OP_SCHEMA:
        _parse_schema(m.Cursor(buf, start, end), out)
    elif opcode == m.OP_CHANNEL:
        _parse_channel(m.Cursor(buf, start, end), out)
    elif opcode == m.OP_CHUNK:
        _parse_chunk(src, start, end, out)
    elif opcode == m.OP_MESSAGE:
        _parse_records(buf, start - m.RECORD_PREFIX, end, out, where=f"byte {start}")
    elif opcode == m.OP_METADATA:
        _parse_metadata(buf, start, end, out)
    elif opcode == m.OP_ATTACHMENT:
        _parse_attachment(buf, start, end, out)


# ------------------------------------------------------------------------------- passes


def _read_strict(src: _Source) -> _Contents:
    """Index-driven read that checks every CRC; raises Damage on the first problem."""
    buf = src.buf
    size = len(buf)
    if size < 2 * len(m.MAGIC) + m.FOOTER_SIZE:
        raise m.Damage(f"only {size} bytes, too short for a complete MCAP file (cut short?)")
    if buf[-8:] != m.MAGIC:
        raise m.Damage("the end magic is missing (file cut short or its end damaged)")
    footer_pos = size - len(m.MAGIC) - m.FOOTER_SIZE
    opcode, length = struct.unpack_from("<BQ", buf, footer_pos)
    if opcode != m.OP_FOOTER or length != 20:
        raise m.Damage("no valid footer before the end magic")
    summary_start, _summary_offset_start, summary_crc = struct.unpack_from(
        "<QQI", buf, footer_pos + m.RECORD_PREFIX
    )
    if summary_start == 0:
        raise m.Damage("missing summary section (no indexes)")
    if not len(m.MAGIC) < summary_start <= footer_pos:
        raise m.Damage(f"footer points the summary at byte {summary_start}, outside the file")
    if summary_crc and zlib.crc32(buf[summary_start : footer_pos + 25]) != summary_crc:
        raise m.Damage("summary section CRC mismatch (indexes damaged)")

    out = _Contents()
    chunk_spans: list[tuple[int, int]] = []
    meta_spans: list[tuple[int, int]] = []
    attachment_spans: list[tuple[int, int]] = []
    pos = summary_start
    while pos < footer_pos:
        opcode, start, end = m.read_record_at(buf, pos, footer_pos)
        cur = m.Cursor(buf, start, end)
        if opcode == m.OP_SCHEMA:
            _parse_schema(cur, out)
        elif opcode == m.OP_CHANNEL:
            _parse_channel(cur, out)
        elif opcode == m.OP_STATISTICS:
            message_count = cur.u64()
            cur.u16()  # schema count
            cur.raw(4 * 4 + 8 + 8)  # channel/attachment/metadata/chunk counts, time range
            out.statistics = {"message_count": message_count, "counts": cur.u16_u64_map()}
        elif opcode == m.OP_CHUNK_INDEX:
            cur.u64()
            cur.u64()
            chunk_spans.append((cur.u64(), cur.u64()))
        elif opcode == m.OP_METADATA_INDEX:
            meta_spans.append((cur.u64(), cur.u64()))
        elif opcode == m.OP_ATTACHMENT_INDEX:
            attachment_spans.append((cur.u64(), cur.u64()))
        pos = end

    data_end = summary_start - m.RECORD_PREFIX - 4
    opcode, length = struct.unpack_from("<BQ", buf, data_end)
    if opcode != m.OP_DATA_END or length != 4:
        raise m.Damage("no DataEnd record before the summary section")
    header_op, _, header_end = m.read_record_at(buf, len(m.MAGIC), data_end)
    if header_op != m.OP_HEADER:
        raise m.Damage("the first record is not an MCAP Header")
    _parse_data_record(src, header_op, len(m.MAGIC) + m.RECORD_PREFIX, header_end, out)

    expected = {"chunk": m.OP_CHUNK, "metadata": m.OP_METADATA, "attachment": m.OP_ATTACHMENT}
    spans = [("chunk", s) for s in chunk_spans] + [("metadata", s) for s in meta_spans]
    spans += [("attachment", s) for s in attachment_spans]
    for what, (offset, total) in sorted(spans, key=lambda ws: ws[1][0]):
        if offset < len(m.MAGIC) or offset + total > data_end:
            raise m.Damage(f"the index points a {what} at byte {offset}, outside the data section")
        opcode, start, end = m.read_record_at(buf, offset, data_end)
        if opcode != expected[what] or end - offset != total:
            raise m.Damage(f"the index points a {what} at byte {offset}, but none is there")
        _parse_data_record(src, opcode, start, end, out)
    if not chunk_spans and out.statistics and out.statistics["message_count"]:
        # Unchunked file: messages sit directly in the data section.
        _scan(src, out, data_end, strict=True, only_messages=True)

    (data_crc,) = struct.unpack_from("<I", buf, data_end + m.RECORD_PREFIX)
    if data_crc and zlib.crc32(memoryview(buf)[:data_end]) != data_crc:
        raise m.Damage("data section CRC mismatch (a record outside the chunks is damaged)")
    if out.statistics is not None:
        found = {cid: sum(b.log_ns.size for b in bl) for cid, bl in out.blocks.items() if bl}
        stated = {cid: n for cid, n in out.statistics["counts"].items() if n}
        if found != stated:
            raise m.Damage(f"the statistics list {stated} messages per channel, found {found}")
    return out


def _scan(
    src: _Source,
    out: _Contents,
    limit: int,
    *,
    strict: bool,
    only_messages: bool = False,
) -> str | None:
    """Walk the data section record by record; return why it stopped early (None at the end)."""
    pos = len(m.MAGIC)
    while pos < limit:
        try:
            opcode, start, end = m.read_record_at(src.buf, pos, limit)
            if opcode in (m.OP_DATA_END, m.OP_FOOTER):
                return None
            if not only_messages or opcode == m.OP_MESSAGE:
                _parse_data_record(src, opcode, start, end, out)
        except m.Damage as exc:
            if strict:
                raise
            return str(exc)
        pos = end
    return None if pos == limit else f"record at byte {pos} is cut off"


def _salvage(src: _Source) -> tuple[_Contents, str]:
    """Everything complete before the first damage; raises Damage if not even the header is."""
    if src.buf[: len(m.MAGIC)] != m.MAGIC:
        raise m.Damage("it does not start with the MCAP magic (not an MCAP file?)")
    out = _Contents()
    reason = _scan(src, out, len(src.buf), strict=False)
    if out.header is None:
        raise m.Damage(f"no intact MCAP header ({reason or 'the file holds nothing else'})")
    if _sample_channel(out) is None:
        raise m.Damage(f"nothing to recover before the channel definitions ({reason})")
    return out, reason or "complete data section, damaged summary"


# ------------------------------------------------------------------------------ decoding


def _fixed_channel(
    out: _Contents, cid: int, schema_name: str, where: str, file_rows: np.dtype, rows: np.dtype
) -> np.ndarray:
    """Concatenate a fixed-size channel's blocks into its rows (sorted by log time).

    ``file_rows`` is the row the file's schema declares, ``rows`` the row returned: a field of
    ``rows`` the file lacks (the envelope of a format 1 file) gets its not-recorded value.
    """
    payload_dtype = _payload_dtype(file_rows)
    parts, times = [], []
    for block in out.blocks.get(cid, []):
        if block.payload is not None:
            payload = block.payload
            if payload.dtype.itemsize != payload_dtype.itemsize:
                raise m.Damage(
                    f"{where}: {schema_name} messages of {payload.dtype.itemsize} bytes, "
                    f"expected {payload_dtype.itemsize}"
                )
            parts.append(payload.view(np.dtype((np.void, payload_dtype.itemsize))))
        else:
            bad = [len(x) for x in block.items if len(x) != payload_dtype.itemsize]
            if bad:
                raise m.Damage(
                    f"{where}: {schema_name} message of {bad[0]} bytes, expected "
                    f"{payload_dtype.itemsize}"
                )
            raw = b"".join(block.items)
            parts.append(np.frombuffer(raw, dtype=np.dtype((np.void, payload_dtype.itemsize))))
        times.append(block.log_ns)
    if not parts:
        return np.zeros(0, dtype=rows)
    payload = np.concatenate(parts).view(payload_dtype)
    log_ns = np.concatenate(times)
    if np.any(payload["cdr_kind"] != m.CDR_LE):
        raise RecordingError(f"{where}: {schema_name} messages are not little-endian CDR")
    if log_ns.size > 1 and np.any(log_ns[1:] < log_ns[:-1]):
        payload = payload[np.argsort(log_ns, kind="stable")]
    out_rows = np.empty(payload.shape[0], dtype=rows)
    for name in rows.names:
        out_rows[name] = payload[name] if name in file_rows.names else FORMAT_2_SAMPLE_FIELDS[name]
    return out_rows


_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_JSON_BRACKET = re.compile(r"[\[\]{}]")


def _bounded_json(raw: bytes | str, max_bytes: int, what: str) -> Any:
    """``json.loads`` after checking the size and the nesting depth (Damage when beyond)."""
    if len(raw) > max_bytes:
        raise m.Damage(f"{what} is {len(raw)} bytes of JSON, more than the {max_bytes} allowed")
    try:
        text = raw.decode("utf-8") if isinstance(raw, bytes) else raw
    except UnicodeDecodeError as exc:
        raise m.Damage(f"{what} is not UTF-8 text ({exc})") from None
    depth = 0
    for bracket in _JSON_BRACKET.findall(_JSON_STRING.sub("", text)):
        depth += 1 if bracket in "[{" else -1
        if depth > MAX_JSON_DEPTH:
            raise m.Damage(f"{what} is JSON nested more than {MAX_JSON_DEPTH} deep")
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise m.Damage(f"{what} is not JSON ({exc})") from None


def _events(out: _Contents, cid: int | None) -> list[dict]:
    if cid is None:
        return []
    items, times = [], []
    for block in out.blocks.get(cid, []):
        if block.items is None:
            items += [bytes(p) for p in block.payload]
        else:
            items += block.items
        times.append(block.log_ns)
    if len(items) > limits.MAX_EVENTS_PER_TRIAL:
        raise m.Damage(
            f"{len(items)} events, more than a trial can hold ({limits.MAX_EVENTS_PER_TRIAL})"
        )
    order = np.argsort(np.concatenate(times), kind="stable") if times else []
    events = []
    for k, i in enumerate(order):
        event = _bounded_json(items[i], MAX_EVENT_BYTES, f"event message {k}")
        try:
            check_event(event, k)
        except RecordingError as exc:
            reason = str(exc).partition(": ")[2]
            raise m.Damage(f"event message {k} is not a trial event ({reason})") from None
        events.append(event)
    return events


def _metadata(entries: dict[str, str]) -> dict[str, Any]:
    json_keys = _bounded_json(
        entries.get("_json_keys", "[]"), MAX_METADATA_VALUE_BYTES, "the trial metadata's _json_keys"
    )
    if not isinstance(json_keys, list) or not all(isinstance(k, str) for k in json_keys):
        raise m.Damage("the trial metadata's _json_keys is not a list of names")
    out: dict[str, Any] = {}
    for key, text in entries.items():
        if key == "_json_keys":
            continue
        if key in json_keys:
            out[key] = _bounded_json(text, MAX_METADATA_VALUE_BYTES, f"trial metadata {key!r}")
        else:
            out[key] = text
    return out


def _find_channel(out: _Contents, schema_name: str) -> int | None:
    for cid, (_topic, _encoding, sid) in sorted(out.channels.items()):
        if sid in out.schemas and out.schemas[sid][0] == schema_name:
            return cid
    return None


def _sample_channel(out: _Contents) -> tuple[int, str] | None:
    """(channel id, schema name) of the file's sample channel, whichever task it records.

    The sample channel is the one ros2msg channel that is not the loop timing.  Raises Damage
    for a file with two of them: a trial records one task.
    """
    found = []
    for cid, (_topic, _encoding, sid) in sorted(out.channels.items()):
        if sid not in out.schemas:
            continue
        name, schema_encoding, _text = out.schemas[sid]
        if schema_encoding == "ros2msg" and name != schemas.TIMING_SCHEMA_NAME:
            found.append((cid, name))
    if len(found) > 1:
        raise m.Damage(
            f"sample channels of two tasks ({found[0][1]} and {found[1][1]}); a trial records one"
        )
    return found[0] if found else None


def _format_of(out: _Contents, path: Path) -> int | None:
    """The file's format number from its header (None: not written by motorlab)."""
    library = out.header[1] if out.header else ""
    match = _FORMAT.match(library)
    if match is None:
        return None
    number = int(match[1])
    if number > schemas.FORMAT_VERSION:
        raise RecordingError(
            f"{path}: written by a newer motorlab ({library}); this version reads up to "
            f"{schemas.LIBRARY} files"
        )
    return number


def _with_envelope(layout: SampleLayout) -> SampleLayout:
    """A format 1 layout as format 2 has it: ``envelope`` after the last float64 field."""
    lines = layout.text.splitlines(keepends=True)
    last = max(
        i for i, line in enumerate(lines) if line.split("#", 1)[0].split()[:1] == ["float64"]
        and "=" not in line.split("#", 1)[0]
    )
    lines.insert(last + 1, "float64 envelope     # not recorded (a format 1 file): NaN\n")
    return layout_from_file(layout.schema_name, layout.topic, "".join(lines))


def _file_layout(
    out: _Contents, cid: int, path: Path, file_format: int | None
) -> tuple[SampleLayout, SampleLayout]:
    """(the layout the file declares, the layout its record gets) of the sample channel."""
    topic, encoding, sid = out.channels[cid]
    name, _schema_encoding, text = out.schemas[sid]
    if encoding != "cdr":
        raise RecordingError(
            f"{path}: channel {topic} ({name}) is {encoding!r}-encoded; motorlab reads CDR"
        )
    try:
        declared = layout_from_file(name, topic, text.decode("utf-8"))
    except (RecordingError, UnicodeDecodeError) as exc:
        raise RecordingError(
            f"{path}: channel {topic} uses a {name} schema this version of motorlab does not read ({exc})"
        ) from None
    envelope = set(FORMAT_2_SAMPLE_FIELDS) - set(declared.dtype.names)
    if envelope and (file_format or 1) < 2:
        return declared, _with_envelope(declared)
    return declared, declared


def _to_record(out: _Contents, path: Path) -> TrialRecord:
    where = str(path)
    sample = _sample_channel(out)
    if sample is None:
        raise RecordingError(
            f"{path}: not a motorlab trial file (no ros2msg sample channel besides "
            f"{schemas.TIMING_SCHEMA_NAME})"
        )
    file_format = _format_of(out, path)
    sample_cid, sample_schema = sample
    declared, layout = _file_layout(out, sample_cid, path, file_format)
    timing_cid = _find_channel(out, schemas.TIMING_SCHEMA_NAME)
    if timing_cid is not None:
        topic, encoding, sid = out.channels[timing_cid]
        _name, schema_encoding, text = out.schemas[sid]
        if encoding != "cdr" or schema_encoding != "ros2msg" or text != _TIMING_TEXT:
            raise RecordingError(
                f"{path}: channel {topic} uses a {schemas.TIMING_SCHEMA_NAME} schema this "
                f"version of motorlab does not read (it reads {schemas.LIBRARY} files)"
            )
    samples = _fixed_channel(out, sample_cid, sample_schema, where, declared.dtype, layout.dtype)
    if samples.shape[0] > limits.MAX_TICKS_PER_TRIAL:
        raise m.Damage(
            f"{samples.shape[0]} ticks, more than a trial can hold ({limits.MAX_TICKS_PER_TRIAL})"
        )
    timing = (
        empty_timing(0)
        if timing_cid is None
        else _fixed_channel(
            out, timing_cid, schemas.TIMING_SCHEMA_NAME, where, TIMING_DTYPE, TIMING_DTYPE
        )
    )
    events = _events(out, _find_channel(out, schemas.EVENT_SCHEMA_NAME))
    metadata = _metadata(out.metadata["trial"]) if "trial" in out.metadata else {}
    return TrialRecord(
        samples=samples,
        timing=timing,
        events=events,
        metadata=metadata,
        attachments=dict(out.attachments),
        layout=layout,
    )


# -------------------------------------------------------------------------------- public


def read_trial_bytes(path: str | Path) -> bytes:
    """The bytes of a trial file, refused as :func:`read_trial` refuses them, unparsed.

    Only a regular file of at most :data:`MAX_FILE_BYTES` is read: a FIFO, a device or a
    folder is never opened for reading (symbolic links are followed; whether a link may leave
    a study folder is the study scan's decision).

    Raises
    ------
    MissingFileError
        Nothing there (also a :class:`RecordingError` and a :class:`FileNotFoundError`).
    RecordingError
        Not a regular file, larger than a trial can be, or unreadable.
    """
    path = Path(path)
    try:
        return read_regular_file(path, max_bytes=MAX_FILE_BYTES, what="trial file")
    except FileNotFoundError:
        raise MissingFileError(f"{path}: no such trial file") from None
    except ValueError as exc:
        raise RecordingError(f"{path}: {exc}") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc.strerror or exc})") from exc


#: What malformed bytes can make the parsing code raise besides Damage; a file that does any
#: of this is damaged, like one that fails a check.
_MALFORMED = (
    ValueError,
    TypeError,
    KeyError,
    IndexError,
    OverflowError,
    RecursionError,
    struct.error,
)


def _salvaged_record(out: _Contents, path: Path, reason: str) -> TrialRecord:
    record = _to_record(out, path)
    record.metadata.update(salvaged=True, salvaged_ticks=record.n_ticks, salvage_reason=reason)
    return record


def read_trial(path: str | Path, *, salvage: bool = False) -> TrialRecord:
    """Read a trial file written by :func:`~motorlab.recording.write_trial`.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    salvage : bool, keyword-only
        If the file is damaged, return what is intact instead of raising: every complete chunk
        and record before the first damage, with ``metadata["salvaged"] = True``,
        ``metadata["salvaged_ticks"]`` (sample rows recovered) and
        ``metadata["salvage_reason"]``.  An intact file reads as without ``salvage``.

    Returns
    -------
    TrialRecord
        Samples and timing in log-time order, the samples' row and ``record.layout`` from the
        file's own sample schema (``record.schema_name`` tells its task); events in
        time order; metadata with JSON values decoded; attachments by name.

    Raises
    ------
    CorruptFileError
        The file is truncated or damaged (bad magic, CRC mismatch, missing summary, cut in the
        middle...).  The one-line message names the file and the damage and says how many
        ticks salvage would recover; ``exc.salvageable`` tells whether it would recover any.
    RecordingError
        The file is missing, not a regular file (a FIFO, a device: never opened for reading),
        larger than a trial can be, or an MCAP file but not a motorlab trial.

    Notes
    -----
    Nothing a file declares is trusted: each chunk's uncompressed size is checked against what
    the longest trial at the highest rate can hold (``motorlab.limits``) before it is
    decompressed, decompression stops one byte past the declared size, every chunk is
    decompressed at most once (the salvage pass reuses the strict pass's work), and event and
    metadata JSON is checked for size and nesting depth before it is parsed.
    """
    path = Path(path)
    src = _Source(read_trial_bytes(path))
    try:
        return _to_record(_read_strict(src), path)
    except m.Damage as exc:
        damage = str(exc)
    except _MALFORMED as exc:
        damage = f"unreadable ({type(exc).__name__}: {exc})"
    try:
        contents, reason = _salvage(src)
        record = _salvaged_record(contents, path, f"{damage}; stopped at: {reason}")
    except (m.Damage, RecordingError, *_MALFORMED) as exc:
        raise CorruptFileError(
            f"{path}: damaged trial file: {damage}; cannot be salvaged ({exc})",
            salvageable=False,
        ) from None
    if salvage:
        return record
    useful = record.n_ticks > 0 or len(record.metadata) > 3
    raise CorruptFileError(
        f"{path}: damaged trial file: {damage}; salvage can recover {record.n_ticks} ticks "
        f"and {len(record.events)} events (everything complete before the damage)",
        salvageable=useful,
    )


def salvage_trial(path: str | Path) -> TrialRecord:
    """``read_trial(path, salvage=True)``: the intact part of a possibly damaged trial file."""
    return read_trial(path, salvage=True)
