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

import struct
import threading
import zlib
from collections import defaultdict
from pathlib import Path

import numpy as np
import zstandard

from motorlab import limits
from motorlab._util import read_regular_file
from motorlab.errors import CorruptFileError, MissingFileError, RecordingError
from motorlab.recording import _mcap as m
from motorlab.recording.decode import (  # noqa: F401  (the MAX_ bounds: their old import path)
    MAX_EVENT_BYTES,
    MAX_JSON_DEPTH,
    MAX_MESSAGES,
    MAX_METADATA_VALUE_BYTES,
    Block,
    Contents,
    sample_channel,
    to_record,
)
from motorlab.recording.model import (
    SAMPLE_DTYPE,
    TIMING_DTYPE,
    TrialRecord,
)
from motorlab.recording.samples import MAX_ROW_BYTES

# What a trial can hold, from the protocol bounds (motorlab.limits): every declared size is
# checked against these before anything is allocated.  A message record is the record prefix,
# the message head, the CDR header and the packed row.
SAMPLE_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + SAMPLE_DTYPE.itemsize
#: The largest sample record of any layout (a layout's row is at most ``MAX_ROW_BYTES``).
MAX_SAMPLE_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + MAX_ROW_BYTES
TIMING_RECORD_BYTES = m.RECORD_PREFIX + m.MESSAGE_HEAD + 4 + TIMING_DTYPE.itemsize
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


def _parse_schema(cur: m.Cursor, out: Contents) -> None:
    sid = cur.u16()
    name = cur.string()
    encoding = cur.string()
    out.schemas[sid] = (name, encoding, cur.byte_array())


def _parse_channel(cur: m.Cursor, out: Contents) -> None:
    cid = cur.u16()
    sid = cur.u16()
    topic = cur.string()
    encoding = cur.string()
    cur.string_map()
    out.channels[cid] = (topic, encoding, sid)


def _parse_attachment(buf, start: int, end: int, out: Contents) -> None:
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


def _parse_metadata(buf, start: int, end: int, out: Contents) -> None:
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


def _parse_chunk(src: _Source, start: int, end: int, out: Contents) -> None:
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
                out.blocks[cid].append(Block(log_ns=recs["log_time"], payload=recs["payload"]))
                return
    _parse_records(content, 0, size, out, where=where)


def _parse_records(buf, pos: int, limit: int, out: Contents, *, where: str) -> None:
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
        out.blocks[cid].append(Block(log_ns=np.asarray(times, dtype=np.uint64), items=items))


def _parse_data_record(src: _Source, opcode: int, start: int, end: int, out: Contents) -> None:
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


def _read_strict(src: _Source) -> Contents:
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

    out = Contents()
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
    out: Contents,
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


def _salvage(src: _Source) -> tuple[Contents, str]:
    """Everything complete before the first damage; raises Damage if not even the header is."""
    if src.buf[: len(m.MAGIC)] != m.MAGIC:
        raise m.Damage("it does not start with the MCAP magic (not an MCAP file?)")
    out = Contents()
    reason = _scan(src, out, len(src.buf), strict=False)
    if out.header is None:
        raise m.Damage(f"no intact MCAP header ({reason or 'the file holds nothing else'})")
    if sample_channel(out) is None:
        raise m.Damage(f"nothing to recover before the channel definitions ({reason})")
    return out, reason or "complete data section, damaged summary"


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


def _salvaged_record(out: Contents, path: Path, reason: str) -> TrialRecord:
    record = to_record(out, path)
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
    return trial_from_bytes(read_trial_bytes(path), path, salvage=salvage)


def trial_from_bytes(data: bytes, path: str | Path, *, salvage: bool = False) -> TrialRecord:
    """:func:`read_trial` of bytes already read (:func:`read_trial_bytes`) from ``path``, which
    only names the file in messages.

    A caller that checksums a trial decodes the very bytes it checksummed, and reads the file
    once: reading it again could decode other bytes than those checked, were the file replaced
    in between.  Raises as :func:`read_trial` does (bytes longer than a trial file can be are
    refused as the file would be).
    """
    path = Path(path)
    if len(data) > MAX_FILE_BYTES:
        raise RecordingError(
            f"{path}: expected a trial file of at most {MAX_FILE_BYTES} bytes, "
            f"found {len(data)} bytes"
        )
    src = _Source(data)
    try:
        return to_record(_read_strict(src), path)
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
