"""Where a study's files live, and the study-wide ``participants.tsv``.

::

    STUDY/participants.tsv
    STUDY/sub-<id>/ses-<seating>/session.json
    STUDY/sub-<id>/ses-<seating>/sub-<id>_ses-<seating>_run-<nnnn>_<kind>.mcap
    STUDY/sub-<id>/ses-reach/sub-<id>_ses-reach_run-<nnnn>_reach.mcap   (a reaching session)

``<kind>`` is the trial kind, a lower-case word the task declares.

Run numbers have four digits (``run-0001`` ... ``run-9999``, :data:`motorlab.limits.MAX_RUN`);
studies recorded with three-digit names (``run-045``) read as before.  Every label that becomes part of a path goes through :func:`validate_label` first, so no id can
name a file outside the study folder.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from motorlab import limits
from motorlab._util import read_regular_file
from motorlab.errors import RecordingError
from motorlab.recording.atomic import ExclusiveLock, is_temp_name, replace_file_atomic

#: A trial kind, as it ends a trial file's name: a lower-case word a task declares (the
#: resonance task's ``learning``, ``catch``, ``washout``; ``reach``; a lab task's own).
KIND_PATTERN = r"[a-z][a-z0-9]{0,31}"
MAX_LABEL_LENGTH = 64
MAX_RUN = limits.MAX_RUN
MANIFEST_NAME = "session.json"
PARTICIPANTS_NAME = "participants.tsv"
#: What participants.tsv holds in a cell with no value (the BIDS convention).
MISSING = "n/a"

# ASCII only, explicitly: str.isalnum() accepts other scripts' letters and digits, which look
# alike on screen and can differ byte-wise ('ａ' vs 'a').  No leading dash: '-x' reads as an
# option on a command line.
_LABEL = re.compile(r"[A-Za-z0-9][A-Za-z0-9-]*", re.ASCII)
_TRIAL_NAME = re.compile(
    r"sub-(?P<participant>[A-Za-z0-9][A-Za-z0-9-]*)_ses-(?P<seating>[A-Za-z0-9][A-Za-z0-9-]*)"
    # Three digits: studies recorded before run numbers were widened to four.
    rf"_run-(?P<run>[0-9]{{3,4}})_(?P<kind>{KIND_PATTERN})\.mcap",
    re.ASCII,
)


def validate_label(value: Any, what: str) -> str:
    """Return ``value`` if it is a safe id: ASCII letters, digits and dashes, 1-64 characters.

    Parameters
    ----------
    value : str
        A participant id, seating label, ...
    what : str
        What the value is, for the error message (e.g. ``"participant id"``).

    Raises
    ------
    RecordingError
        Naming ``what``, the value found and the rule it breaks.
    """
    if not isinstance(value, str):
        raise RecordingError(f"{what}: expected a string, found {type(value).__name__} {value!r}")
    if not value:
        raise RecordingError(f"{what}: must not be empty")
    if len(value) > MAX_LABEL_LENGTH:
        raise RecordingError(f"{what}: at most {MAX_LABEL_LENGTH} characters, found {len(value)}")
    if not _LABEL.fullmatch(value):
        bad = next((c for c in value if not (c.isascii() and (c.isalnum() or c == "-"))), None)
        detail = (
            f"character {bad!r} (U+{ord(bad):04X}) is not allowed"
            if bad is not None
            else "it must not start with a dash"
        )
        raise RecordingError(
            f"{what} {value!r}: only ASCII letters, digits and dashes are allowed; {detail}"
        )
    return value


def validate_kind(kind: Any) -> str:
    """Return ``kind`` if it is a trial kind (:data:`KIND_PATTERN`); RecordingError otherwise.

    Which kinds a task has is the task's declaration (``Task.trial_kinds``), not this room's.
    """
    if not isinstance(kind, str) or not re.fullmatch(KIND_PATTERN, kind, re.ASCII):
        raise RecordingError(
            f"trial kind: expected a lower-case word of letters and digits (at most 32), "
            f"found {kind!r:.80}"
        )
    return kind


def validate_run(run: Any) -> int:
    """Return ``run`` if it is an int in 0..MAX_RUN (four digits in the file name)."""
    if isinstance(run, bool) or not isinstance(run, int) or not 0 <= run <= MAX_RUN:
        raise RecordingError(f"run: expected an integer from 0 to {MAX_RUN}, found {run!r}")
    return run


def format_run(run: int) -> str:
    """``"0045"``: the run number as it appears in new trial file names."""
    return f"{validate_run(run):0{limits.RUN_DIGITS}d}"


def run_files(folder: str | Path, run: int) -> list[Path]:
    """The trial files of ``run`` in a session folder, sorted, whichever width their names use."""
    validate_run(run)
    return sorted(
        entry
        for entry in Path(folder).iterdir()
        if (parsed := parse_trial_name(entry.name)) is not None and parsed[2] == run
    )


@dataclass(frozen=True, order=True)
class TrialFile:
    """A trial file found in a study, with the labels its name carries."""

    participant: str
    seating: str
    run: int
    kind: str
    path: Path


@dataclass(frozen=True, order=True)
class SessionRef:
    """A ``sub-<id>/ses-<seating>`` folder of a study."""

    participant: str
    seating: str
    path: Path

    @property
    def manifest_path(self) -> Path:
        """The session's ``session.json`` (which may not exist yet)."""
        return self.path / MANIFEST_NAME


def parse_trial_name(name: str) -> tuple[str, str, int, str] | None:
    """``(participant, seating, run, kind)`` from a trial file name, or None if it is not one."""
    match = _TRIAL_NAME.fullmatch(name)
    if match is None:
        return None
    return (match["participant"], match["seating"], int(match["run"]), match["kind"])


@dataclass(frozen=True)
class StudyLayout:
    """Paths of one study folder.  Methods only compute paths; nothing is created."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def participants_path(self) -> Path:
        """``STUDY/participants.tsv``."""
        return self.root / PARTICIPANTS_NAME

    def participant_dir(self, participant: str) -> Path:
        """``STUDY/sub-<participant>``."""
        return self.root / f"sub-{validate_label(participant, 'participant id')}"

    def session_dir(self, participant: str, seating: str) -> Path:
        """``STUDY/sub-<participant>/ses-<seating>``."""
        seating = validate_label(seating, "seating label")
        return self.participant_dir(participant) / f"ses-{seating}"

    def manifest_path(self, participant: str, seating: str) -> Path:
        """``STUDY/sub-<participant>/ses-<seating>/session.json``."""
        return self.session_dir(participant, seating) / MANIFEST_NAME

    def trial_name(self, participant: str, seating: str, run: int, kind: str) -> str:
        """``sub-<participant>_ses-<seating>_run-<nnnn>_<kind>.mcap``."""
        validate_label(participant, "participant id")
        validate_label(seating, "seating label")
        return f"sub-{participant}_ses-{seating}_run-{format_run(run)}_{validate_kind(kind)}.mcap"

    def trial_path(self, participant: str, seating: str, run: int, kind: str) -> Path:
        """Full path of a trial file (see the module docstring for the pattern)."""
        return self.session_dir(participant, seating) / self.trial_name(
            participant, seating, run, kind
        )

    def find_sessions(self) -> list[SessionRef]:
        """Every ``sub-*/ses-*`` folder whose labels are valid, sorted by participant, seating."""
        found = []
        for sub in _subdirs(self.root, "sub-"):
            for ses in _subdirs(sub, "ses-"):
                found.append(SessionRef(sub.name[4:], ses.name[4:], ses))
        return sorted(found)

    def iter_trial_files(
        self, participant: str | None = None, seating: str | None = None
    ) -> Iterator[TrialFile]:
        """Yield the study's trial files, sorted by participant, seating, run and kind.

        Only names that match the pattern and agree with their folder count: temporary files
        (``.…tmp``) of an interrupted write, stray copies and misplaced files are skipped.
        ``participant`` / ``seating`` restrict the scan.
        """
        files = []
        for session in self.find_sessions():
            if participant is not None and session.participant != participant:
                continue
            if seating is not None and session.seating != seating:
                continue
            for entry in session.path.iterdir():
                parsed = parse_trial_name(entry.name)
                if parsed is None or not entry.is_file():
                    continue
                if parsed[:2] != (session.participant, session.seating):
                    continue
                files.append(TrialFile(*parsed, entry))
        yield from sorted(files)

    def iter_temp_files(self) -> Iterator[Path]:
        """Leftover temporary files of interrupted writes (safe to delete once nothing runs)."""
        for path in sorted(self.root.rglob(".*.tmp")):
            if path.is_file() and is_temp_name(path.name):
                yield path


def _subdirs(folder: Path, prefix: str) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(
        p
        for p in folder.iterdir()
        if p.name.startswith(prefix) and p.is_dir() and _LABEL.fullmatch(p.name[len(prefix) :])
    )


# ------------------------------------------------------------------------ participants.tsv


def _cell(value: Any, where: str) -> str:
    text = MISSING if value is None else str(value)
    if any(c in text for c in "\t\r\n"):
        raise RecordingError(f"{where}: tabs and line breaks cannot go in a TSV cell: {text!r}")
    return text


#: A participants.tsv has a row of a few cells per participant; a larger one is not read.
MAX_PARTICIPANTS_BYTES = 16 << 20


def _participants_lines(path: Path) -> list[str] | None:
    """The lines of ``participants.tsv``, or None when there is none.

    Only a regular file of at most :data:`MAX_PARTICIPANTS_BYTES` is read
    (:func:`motorlab._util.read_regular_file`): a FIFO would block the reader, a device never
    ends; either is refused without being opened for reading.
    """
    if not path.exists():
        return None
    try:
        raw = read_regular_file(path, max_bytes=MAX_PARTICIPANTS_BYTES, what="participants table")
    except ValueError as exc:  # not a regular file, or too large
        raise RecordingError(f"{path}: {exc}") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read ({exc})") from exc
    try:
        return raw.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: cannot read ({exc})") from exc


def read_participants(path: str | Path) -> dict[str, dict[str, str]]:
    """Read ``participants.tsv``: participant id (without ``sub-``) -> {column: text}.

    Returns an empty dict when the file does not exist.  Cells are text as written; missing
    values are ``"n/a"``.

    Raises
    ------
    RecordingError
        The table is not a regular file (a FIFO, a device: never opened for reading), is larger
        than :data:`MAX_PARTICIPANTS_BYTES` or cannot be read; the header does not start with
        ``participant_id``, a row has the wrong number of cells, or an id is not
        ``sub-<valid label>``; the message gives the line.
    """
    path = Path(path)
    return _participant_rows(path, _participants_lines(path))


def _participant_rows(path: Path, lines: list[str] | None) -> dict[str, dict[str, str]]:
    """:func:`read_participants` of the table's ``lines`` (None: no table)."""
    if lines is None:
        return {}
    if not lines or lines[0].split("\t")[0] != "participant_id":
        raise RecordingError(f"{path}:1: expected a header starting with 'participant_id'")
    columns = lines[0].split("\t")
    rows: dict[str, dict[str, str]] = {}
    for number, line in enumerate(lines[1:], start=2):
        if not line:
            continue
        cells = line.split("\t")
        if len(cells) != len(columns):
            raise RecordingError(
                f"{path}:{number}: expected {len(columns)} tab-separated cells, found {len(cells)}"
            )
        pid = cells[0]
        if not pid.startswith("sub-"):
            raise RecordingError(
                f"{path}:{number}: participant_id must be 'sub-<id>', found {pid!r}"
            )
        label = validate_label(pid[4:], f"{path}:{number}: participant id")
        rows[label] = dict(zip(columns[1:], cells[1:], strict=True))
    return rows


def update_participant(
    path: str | Path, participant: str, columns: Mapping[str, Any] | None = None
) -> Path:
    """Add or update one participant's row of ``participants.tsv``, atomically and under a lock.

    The read-modify-write runs under an exclusive lock on the study folder (``flock``, waited
    for), so concurrent sessions of one study never lose each other's rows, and the new table
    replaces the old one atomically (temporary file, fsync, rename), so a crash leaves the old
    or the new table.

    Parameters
    ----------
    path : path-like
        The study's ``participants.tsv`` (``StudyLayout.participants_path``); created if needed.
    participant : str
        Participant id (validated; stored as ``sub-<id>`` in the ``participant_id`` column).
    columns : mapping, optional
        Column -> value for this participant (``str(value)``; None -> ``"n/a"``).  Given
        columns overwrite this row's cells; the row's other cells and every other row are kept.
        New columns are appended, with ``"n/a"`` in the other rows.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    validate_label(participant, "participant id")
    columns = dict(columns or {})
    for name in columns:
        if not isinstance(name, str) or not name or name == "participant_id":
            raise RecordingError(f"{path}: invalid column name {name!r}")
        _cell(name, f"{path}: column name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecordingError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    with ExclusiveLock.acquire(path.parent, blocking=True):
        _update_locked(path, participant, columns)
    return path


def _update_locked(path: Path, participant: str, columns: dict[str, Any]) -> None:
    lines = _participants_lines(path)  # one read: the rows and the header are of one version
    rows = _participant_rows(path, lines)
    header: list[str] = lines[0].split("\t")[1:] if lines else []
    header += [name for name in columns if name not in header]
    row = rows.setdefault(participant, {})
    for name, value in columns.items():
        row[name] = _cell(value, f"{path}: {participant}.{name}")
    lines = ["\t".join(["participant_id", *header])]
    for pid, cells in rows.items():
        lines.append("\t".join([f"sub-{pid}", *(cells.get(c, MISSING) for c in header)]))
    replace_file_atomic(path, ("\n".join(lines) + "\n").encode("utf-8"))


# ------------------------------------------------------------------------ subject columns

#: ``participants.tsv`` columns a lab fills in about a person (BIDS names), and what each holds.
SUBJECT_COLUMNS = {
    "species": "the Latin binomial, e.g. homo sapiens",
    "sex": "M, F, O (other) or n/a",
    "age": "years (a number from 0 to 150; 89+ for 89 or older, as BIDS de-identifies) or n/a",
    "handedness": "R, L, A (ambidextrous) or n/a",
}
_SEX = {"m": "M", "male": "M", "f": "F", "female": "F", "o": "O", "other": "O", "n/a": MISSING}
_HANDEDNESS = {"r": "R", "right": "R", "l": "L", "left": "L", "a": "A",
               "ambidextrous": "A", "n/a": MISSING}  # fmt: skip
_SPECIES = re.compile(r"[A-Za-z][A-Za-z .()-]{0,99}")


def subject_cell(column: str, value: str) -> str:
    """``value`` of the subject ``column`` (:data:`SUBJECT_COLUMNS`) as ``participants.tsv``
    holds it: the BIDS spelling (``M``, ``89+``, ``homo sapiens``), or ``n/a``.

    Raises
    ------
    RecordingError
        An unknown column, or a value that is not one the column holds (the message names what
        it holds).
    """
    if column not in SUBJECT_COLUMNS:
        raise RecordingError(
            f"participants.tsv: {column!r} is not a subject column "
            f"(one of {', '.join(SUBJECT_COLUMNS)})"
        )
    text = value.strip() if isinstance(value, str) else ""
    low = text.lower()
    cell: str | None
    if column == "sex":
        cell = _SEX.get(low)
    elif column == "handedness":
        cell = _HANDEDNESS.get(low)
    elif column == "species":
        cell = MISSING if low == MISSING else (low if _SPECIES.fullmatch(text) else None)
    else:
        cell = _age_cell(text)
    if cell is None:
        shown = text if len(text) <= 40 else text[:40] + "..."
        raise RecordingError(
            f"participants.tsv: {column} {shown!r} is not {SUBJECT_COLUMNS[column]}"
        )
    return cell


def _age_cell(text: str) -> str | None:
    if text.lower() == MISSING or text == "89+":
        return text.lower()
    if not re.fullmatch(r"\d{1,3}(\.\d{1,2})?", text):
        return None
    years = float(text)
    if years > 150:
        return None
    return "89+" if years >= 89 else f"{years:g}"
