"""The in-memory trial record: per-tick samples and loop timing, events, metadata, attachments."""

from __future__ import annotations

import enum
import json
import math
import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorlab.errors import RecordingError
from motorlab.recording.samples import SampleLayout
from motorlab.recording.schemas import SAMPLE_LAYOUT

#: One row per haptic tick of a resonance trial, from ``motorlab_msgs/msg/Sample``'s text
#: (:data:`motorlab.recording.schemas.SAMPLE_LAYOUT`).  ``envelope`` (format 2) is the 0..1
#: fade factor the safety guard applied to the task's force at that tick; files of format 1
#: have none and read back with NaN there.
SAMPLE_DTYPE = SAMPLE_LAYOUT.dtype

#: The sample fields that format 1 files do not have, with the value they read back as (not
#: recorded).  Arrays without them are accepted as well and get the same value.
FORMAT_2_SAMPLE_FIELDS: dict[str, float] = {"envelope": math.nan}

#: One row per haptic tick; field order and types match ``motorlab_msgs/msg/LoopTiming``.
TIMING_DTYPE = np.dtype(
    [
        ("t_s", "<f8"),
        ("period_s", "<f8"),
        ("busy_s", "<f8"),
        ("overrun", "u1"),
    ]
)


class Phase(enum.IntEnum):
    """Values of the ``phase`` sample field."""

    #: Before the catch switch, and every tick of a single-system trial.
    BEFORE_SWITCH = 0
    #: After the catch switch (the trial's second system is active).
    AFTER_SWITCH = 1
    #: Force ramp-down after an abort, a safety trip or a lost link.
    RAMP_DOWN = 2


#: Phase code -> name, e.g. ``PHASES[2] == "ramp_down"``.
PHASES: dict[int, str] = {int(p): p.name.lower() for p in Phase}


#: Values of the ``system`` sample field.
SYSTEM_FIRST = 0
SYSTEM_SECOND = 1

#: Event types the session layer is expected to use; others are allowed if they match
#: :data:`EVENT_TYPE_PATTERN`.
EVENT_TYPES = ("start", "switch", "end", "abort", "safety", "pause", "resume")
EVENT_TYPE_PATTERN = re.compile(r"[a-z][a-z0-9_]*")

#: Metadata keys the file format reserves for itself.
RESERVED_METADATA_KEYS = frozenset({"_json_keys"})


def empty_samples(n: int) -> np.ndarray:
    """Return ``n`` zeroed sample rows (:data:`SAMPLE_DTYPE`) for a loop to fill."""
    return np.zeros(int(n), dtype=SAMPLE_DTYPE)


def empty_timing(n: int) -> np.ndarray:
    """Return ``n`` zeroed loop-timing rows (:data:`TIMING_DTYPE`) for a loop to fill."""
    return np.zeros(int(n), dtype=TIMING_DTYPE)


def _as_rows(value: Any, dtype: np.dtype, what: str) -> np.ndarray:
    """Return ``value`` as a 1-D array of ``dtype``, converting field by field when needed."""
    arr = np.asarray(value)
    if arr.dtype == dtype and arr.ndim == 1:
        return arr
    if arr.dtype.names is None or arr.ndim != 1:
        raise RecordingError(
            f"TrialRecord.{what}: expected a 1-D structured array with fields "
            f"{list(dtype.names)}, found dtype {arr.dtype} with shape {arr.shape}"
        )
    missing = [
        name
        for name in dtype.names
        if name not in arr.dtype.names and name not in FORMAT_2_SAMPLE_FIELDS
    ]
    if missing:
        raise RecordingError(f"TrialRecord.{what}: missing fields {missing}")
    out = np.empty(arr.shape[0], dtype=dtype)
    for name in dtype.names:
        out[name] = arr[name] if name in arr.dtype.names else FORMAT_2_SAMPLE_FIELDS[name]
    return out


def json_default(obj: Any) -> Any:
    """``json.dumps`` hook: numpy scalars and 0-d arrays become Python numbers."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray) and obj.ndim == 0:
        return obj.item()
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def to_json(value: Any) -> str:
    """Deterministic compact JSON (sorted keys, no NaN) as used inside trial files."""
    return json.dumps(
        value,
        sort_keys=True,
        separators=(",", ":"),
        allow_nan=False,
        ensure_ascii=False,
        default=json_default,
    )


def check_event(event: Any, index: int) -> None:
    """Raise :class:`RecordingError` unless ``event`` is a JSON-able dict with t_s and type."""
    where = f"TrialRecord.events[{index}]"
    if not isinstance(event, dict):
        raise RecordingError(f"{where}: expected a dict, found {type(event).__name__}")
    t_s = event.get("t_s")
    if isinstance(t_s, bool) or not isinstance(t_s, int | float | np.number):
        raise RecordingError(f"{where}: 't_s' must be a number of seconds, found {t_s!r}")
    if not math.isfinite(float(t_s)) or float(t_s) < 0:
        raise RecordingError(f"{where}: 't_s' must be finite and >= 0, found {t_s!r}")
    kind = event.get("type")
    if not isinstance(kind, str) or not EVENT_TYPE_PATTERN.fullmatch(kind):
        raise RecordingError(
            f"{where}: 'type' must be a lower-case word such as {', '.join(EVENT_TYPES)}; "
            f"found {kind!r}"
        )
    for key in event:
        if not isinstance(key, str):
            raise RecordingError(f"{where}: keys must be strings, found {key!r}")
    try:
        to_json(event)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{where}: not JSON-serialisable ({exc})") from None


@dataclass(frozen=True, eq=False)
class TrialRecord:
    """Everything recorded for one trial.

    Parameters
    ----------
    samples : numpy.ndarray
        One row per haptic tick, dtype ``layout.dtype`` (other structured arrays with at least
        its fields are converted; a missing ``envelope`` reads as NaN, not recorded).  Times
        ``t_s`` in seconds since the trial start, finite, >= 0 and non-decreasing.
    timing : numpy.ndarray
        One row per haptic tick, dtype :data:`TIMING_DTYPE` (may be empty for runs that were not
        paced in real time).
    events : list of dict
        Each with at least ``t_s`` (s) and ``type`` (``start``, ``switch``, ``end``, ``abort``,
        ``safety``, ``pause``, ...), plus any JSON-able fields.  Tuples come back as lists.
    metadata : dict
        str -> JSON-able value: participant, seating, run, kind, systems, switch time...
        Strings are stored as they are, other values as JSON text.
    attachments : dict
        name -> bytes, e.g. the protocol YAML and the schedule JSON.
    layout : SampleLayout, keyword-only
        The task's sample message, which the file's sample channel is written with (default
        :data:`~motorlab.recording.schemas.SAMPLE_LAYOUT`, the resonance ``Sample``).  A record
        read from a file has the layout the file declares.

    Records are compared field by field (``eq=False``: numpy arrays have no single truth
    value); a record read from a damaged file has ``metadata["salvaged"] = True``.
    """

    samples: np.ndarray
    timing: np.ndarray = field(default_factory=lambda: empty_timing(0))
    events: list = field(default_factory=list)
    metadata: dict = field(default_factory=dict)
    attachments: dict = field(default_factory=dict)
    layout: SampleLayout = field(default=SAMPLE_LAYOUT, kw_only=True)

    def __post_init__(self) -> None:
        if not isinstance(self.layout, SampleLayout):
            raise RecordingError(
                f"TrialRecord.layout: expected a SampleLayout, found {type(self.layout).__name__}"
            )
        object.__setattr__(self, "samples", _as_rows(self.samples, self.layout.dtype, "samples"))
        object.__setattr__(self, "timing", _as_rows(self.timing, TIMING_DTYPE, "timing"))
        object.__setattr__(self, "events", list(self.events))
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "attachments", dict(self.attachments))

    @property
    def n_ticks(self) -> int:
        """Number of sample rows."""
        return int(self.samples.shape[0])

    @property
    def schema_name(self) -> str:
        """The sample message's schema name: what tells a file's task (the CLI maps it)."""
        return self.layout.schema_name

    @property
    def salvaged(self) -> bool:
        """True when the record was recovered from a damaged file."""
        return bool(self.metadata.get("salvaged", False))
