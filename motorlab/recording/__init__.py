"""Trial files (MCAP), the study folder layout and the session manifest's atomic I/O.

A task declares its per-tick sample message as a :class:`SampleLayout` and records with it;
the reader rebuilds the layout from each file's own schema, so this room names no task.

This room imports nothing of motorlab but :mod:`motorlab.errors`.  See ``docs/recording.md``.
"""

from motorlab.recording.atomic import (
    is_temp_name,
    read_manifest,
    sha256_file,
    write_manifest_atomic,
)
from motorlab.recording.layout import (
    KIND_PATTERN,
    SessionRef,
    StudyLayout,
    TrialFile,
    parse_trial_name,
    read_participants,
    update_participant,
    validate_label,
)
from motorlab.recording.model import (
    EVENT_TYPES,
    PHASES,
    SAMPLE_DTYPE,
    SYSTEM_FIRST,
    SYSTEM_SECOND,
    TIMING_DTYPE,
    Phase,
    TrialRecord,
    empty_samples,
    empty_timing,
)
from motorlab.recording.reader import (
    read_trial,
    read_trial_bytes,
    salvage_trial,
    trial_from_bytes,
)
from motorlab.recording.samples import SampleLayout, parse_ros2msg
from motorlab.recording.schemas import FORMAT_VERSION, SAMPLE_LAYOUT
from motorlab.recording.summary import TrialSummary, summarize_trial
from motorlab.recording.writer import encode_trial, write_trial

__all__ = [
    "EVENT_TYPES",
    "FORMAT_VERSION",
    "KIND_PATTERN",
    "PHASES",
    "SAMPLE_DTYPE",
    "SAMPLE_LAYOUT",
    "SYSTEM_FIRST",
    "SYSTEM_SECOND",
    "TIMING_DTYPE",
    "Phase",
    "SampleLayout",
    "SessionRef",
    "StudyLayout",
    "TrialFile",
    "TrialRecord",
    "TrialSummary",
    "empty_samples",
    "empty_timing",
    "encode_trial",
    "is_temp_name",
    "parse_ros2msg",
    "parse_trial_name",
    "read_manifest",
    "read_participants",
    "read_trial",
    "read_trial_bytes",
    "salvage_trial",
    "sha256_file",
    "summarize_trial",
    "trial_from_bytes",
    "update_participant",
    "validate_label",
    "write_manifest_atomic",
    "write_trial",
]
