"""The contents of a trial file, as a pass over it found them, decoded into a
:class:`~motorlab.recording.TrialRecord`.

:mod:`motorlab.recording.reader` walks the file's records and checks them; this module turns
what it found into samples and timing (each fixed-size channel's blocks joined with one
``np.frombuffer``), events and metadata (JSON bounded in size and depth before it is parsed)
and the sample layout the file's own schema declares.  Anything a file holds that a trial
cannot raises ``Damage``, which the reader turns into a one-line error or a salvage.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab import limits
from motorlab.errors import RecordingError
from motorlab.recording import _mcap as m
from motorlab.recording import schemas
from motorlab.recording.model import (
    FORMAT_2_SAMPLE_FIELDS,
    TIMING_DTYPE,
    TrialRecord,
    check_event,
    empty_timing,
)
from motorlab.recording.samples import SampleLayout, layout_from_file

#: One event message (JSON) and one metadata value (JSON text) at most.
MAX_EVENT_BYTES = 64 * 1024
MAX_METADATA_VALUE_BYTES = 1 << 20
#: Objects and arrays nested deeper than this in event or metadata JSON mean a damaged file.
MAX_JSON_DEPTH = 32
#: Messages of one file: a sample and a timing message per tick, and the events.
MAX_MESSAGES = 2 * limits.MAX_TICKS_PER_TRIAL + limits.MAX_EVENTS_PER_TRIAL

_TIMING_TEXT = schemas.LOOP_TIMING_MSG.encode()
_FORMAT = re.compile(r"motorlab-trial/([0-9]{1,6})\Z")


@dataclass
class Block:
    """A run of one channel's messages: log times plus fixed-size payloads or a byte list."""

    log_ns: np.ndarray
    payload: np.ndarray | None = None  # dtype V<k>, one row per message
    items: list[bytes] | None = None


@dataclass
class Contents:
    """What a pass over a file found."""

    header: tuple[str, str] | None = None
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)
    blocks: dict[int, list[Block]] = field(default_factory=lambda: defaultdict(list))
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


def _payload_dtype(rows: np.dtype) -> np.dtype:
    """Payload dtype (CDR header + fields) of a fixed-size channel with ``rows``."""
    return np.dtype([("cdr_kind", ">u2"), ("cdr_options", "<u2"), *rows.descr])


def _fixed_channel(
    out: Contents, cid: int, schema_name: str, where: str, file_rows: np.dtype, rows: np.dtype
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


def _events(out: Contents, cid: int | None) -> list[dict]:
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


def _find_channel(out: Contents, schema_name: str) -> int | None:
    for cid, (_topic, _encoding, sid) in sorted(out.channels.items()):
        if sid in out.schemas and out.schemas[sid][0] == schema_name:
            return cid
    return None


def sample_channel(out: Contents) -> tuple[int, str] | None:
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


def _format_of(out: Contents, path: Path) -> int | None:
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
    out: Contents, cid: int, path: Path, file_format: int | None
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


def to_record(out: Contents, path: Path) -> TrialRecord:
    where = str(path)
    sample = sample_channel(out)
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
