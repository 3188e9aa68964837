"""What every export format shares: the study scan and its verification against the session
manifests, one checked trial read and the parallel map with progress (the staged output folder
is :mod:`motorlab.export.outdir`'s).

An export certifies only what it can verify.  A trial goes out only if its session manifest
lists it with a SHA-256 and the file has that SHA-256; a trial that cannot be verified (no
manifest, a manifest that cannot be read, a file it does not list or lists without a checksum)
is left out, or exported and marked unverified when the caller allows it.  A trial that is
refuted (damaged, changed since it was recorded, metadata that does not match its name, a link
leading out of the study, values that cannot go into a table cell) is always left out.
Neither ever stops an export: each becomes a :class:`Problem` and the export goes on.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import re
import stat
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab._util import exit_with_parent, read_regular_file
from motorlab.errors import ExportError, MotorlabError, RecordingError
from motorlab.export.outdir import (  # noqa: F401  (the old import path of the output folder)
    MARKER_NAME,
    check_out,
    staged_out,
)
from motorlab.export.view import ExportView, Views, view_of
from motorlab.protocol.validity import dropped_events
from motorlab.recording import (
    StudyLayout,
    TrialRecord,
    parse_trial_name,
    read_participants,
    read_trial_bytes,
    trial_from_bytes,
)
from motorlab.recording.layout import MAX_PARTICIPANTS_BYTES

#: ``progress(stage, done, total)``, as the CLI's progress bar takes it.
Progress = Callable[[str, int, int], None]

#: A session manifest lists at most :data:`motorlab.limits.MAX_TRIALS_PER_SESSION` trials,
#: with a reaching schedule of as many reaches: a few MB.  Larger ones are refused unread.
MAX_MANIFEST_BYTES = 64 << 20
_SHA256 = re.compile(r"[0-9a-f]{64}")


@dataclass(frozen=True, order=True)
class TrialSource:
    """One trial file of the study, with the checksum its session manifest lists.

    ``expected_sha256`` is None only for a trial exported unverified, and then
    ``unverified`` says why it could not be verified.
    """

    participant: str
    seating: str
    run: int
    kind: str
    path: str
    #: Path relative to the study folder, as problems and index tables name it.
    name: str
    expected_sha256: str | None = None
    unverified: str | None = None


@dataclass(frozen=True)
class Problem:
    """A file left out of an export (or exported unverified), and why."""

    file: str
    problem: str


@dataclass(frozen=True)
class LoadedTrial:
    """A trial read and checked: the record, its metadata as its task's view reads it
    (``view.read_info``: what every export reads from it, checked), its SHA-256."""

    source: TrialSource
    record: TrialRecord
    info: Any
    sha256: str
    #: The view of the task that recorded it (found by the file's sample schema).
    view: ExportView
    #: Its validity status and the reason, in words (``view.status``; "" when the task
    #: declares none).
    status: str = ""
    status_reason: str = ""

    @property
    def task(self) -> str:
        """The name of the task that recorded the trial (its view's)."""
        return self.view.task

    @property
    def verified(self) -> bool:
        """Whether the session manifest lists this trial with the file's SHA-256."""
        return self.source.unverified is None


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    ``trials`` counts the trials exported, ``files`` the files written (every format's own
    index files included), ``problems`` lists every file left out and why, ``unverified``
    every trial exported although it could not be verified against its session manifest
    (only when unverified trials were allowed).
    """

    format: str
    out: Path
    trials: int
    files: int
    problems: tuple[Problem, ...]
    unverified: tuple[Problem, ...] = field(default=())

    @property
    def complete(self) -> bool:
        """True when every trial of the study went out verified."""
        return not self.problems and not self.unverified


# ------------------------------------------------------------------------------ the study


@dataclass(frozen=True)
class StudyScan:
    """The trials of a study to export, its session manifests (raw bytes), the files left out
    and the trials that go out unverified."""

    trials: tuple[TrialSource, ...]
    manifests: dict[tuple[str, str], bytes]
    problems: tuple[Problem, ...]
    unverified: tuple[Problem, ...] = ()
    #: Sample schema name -> the view of the task recording it (what the caller passed).
    views: Views = field(default_factory=dict)


def _inside(path: Path, root: Path) -> bool:
    """Whether ``path``, links resolved, lies inside the folder ``root`` (already resolved)."""
    try:
        resolved = path.resolve()
    except (OSError, RuntimeError):  # a link loop
        return False
    return resolved == root or root in resolved.parents


def _manifest_checksums(raw: bytes) -> tuple[dict[str, str | None], str | None]:
    """File name -> SHA-256 (None: listed without a usable one) from a manifest's bytes, or
    why the manifest cannot be used."""
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        return {}, f"not UTF-8 text (byte {exc.start})"
    except json.JSONDecodeError as exc:
        return {}, f"malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
    except RecursionError:
        return {}, "JSON nested too deeply"
    if not isinstance(data, dict):
        return {}, f"expected a JSON object, found {type(data).__name__}"
    entries = data.get("trials", [])
    if not isinstance(entries, list):
        return {}, f"'trials': expected a list, found {type(entries).__name__}"
    listed: dict[str, str | None] = {}
    for entry in entries:
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
            continue
        sha = entry.get("sha256")
        sha = sha if isinstance(sha, str) and _SHA256.fullmatch(sha) else None
        name = entry["file"]
        # Listed twice with two checksums: neither can be trusted.
        listed[name] = sha if listed.get(name, sha) == sha else None
    return listed, None


def scan_study(
    study: str | Path, *, views: Views, allow_unverified: bool = False
) -> StudyScan:
    """Find every trial file of ``study`` and verify it can be checked against its session
    manifest.

    A trial whose session manifest lists it with a SHA-256 gets that checksum (compared with
    the file's by :func:`load_trial`).  A trial that cannot be verified (its session has no
    ``session.json``, the manifest cannot be read, or does not list the file, or lists it
    without a SHA-256) is left out as a problem, or kept with ``unverified`` set when
    ``allow_unverified``.  A file or session folder that is a link leading out of the study is
    always left out, and so is every file a manifest lists that is not there.

    Raises
    ------
    ExportError
        ``study`` is not a folder, or holds no trial file at all.
    """
    root = Path(study)
    if not root.is_dir():
        raise ExportError(f"{root}: expected a study folder, found no folder there")
    real_root = root.resolve()
    layout = StudyLayout(root)
    manifests: dict[tuple[str, str], bytes] = {}
    problems: list[Problem] = []
    unverified: list[Problem] = []
    trials: list[TrialSource] = []
    for session in layout.find_sessions():
        folder = session.path.relative_to(root).as_posix()
        if not _inside(session.path, real_root) or not _inside(session.path.parent, real_root):
            problems.append(Problem(folder, "a link leading out of the study; left out"))
            continue
        files = list(layout.iter_trial_files(session.participant, session.seating))
        manifest, why = _read_session_manifest(session.manifest_path, real_root)
        manifest_name = session.manifest_path.relative_to(root).as_posix()
        checksums: dict[str, str | None] = {}
        if manifest is not None:
            checksums, manifests[(session.participant, session.seating)] = manifest
        elif why != "no session.json":
            problems.append(Problem(manifest_name, f"session manifest not usable ({why})"))
        present = {f.path.name for f in files}
        for name in sorted(set(checksums) - present):
            if parse_trial_name(name) is not None and "/" not in name:
                problems.append(
                    Problem(f"{folder}/{name}", "listed in the session manifest but not there")
                )
        for f in files:
            name = f.path.relative_to(root).as_posix()
            if not _inside(f.path, real_root):
                problems.append(Problem(name, "a link leading out of the study; left out"))
                continue
            if why is not None:
                reason = (
                    "its session has no session manifest (session.json) to verify it against"
                    if why == "no session.json"
                    else "its session manifest is not usable"
                )
            elif f.path.name not in checksums:
                reason = "not listed in its session manifest"
            elif checksums[f.path.name] is None:
                reason = "its session manifest entry has no usable SHA-256"
            else:
                reason = None
            source = TrialSource(
                f.participant, f.seating, f.run, f.kind, str(f.path), name,
                checksums.get(f.path.name), reason,
            )  # fmt: skip
            if reason is None:
                trials.append(source)
            elif allow_unverified:
                trials.append(source)
                unverified.append(Problem(name, reason))
            else:
                problems.append(Problem(name, f"unverified: {reason}"))
    if not trials and not problems:
        raise ExportError(f"{root}: expected a study folder with trial files, found none")
    return StudyScan(tuple(trials), manifests, tuple(problems), tuple(unverified), dict(views))


@dataclass(frozen=True)
class DroppedAttempt:
    """A trial its session dropped live (the manifest's ``trial_dropped`` event): there is no
    trial file, so no data in any export, but the indexes and events list it with status
    ``dropped`` and the session's reason, as the analysis counts it."""

    participant: str
    seating: str
    run: int
    kind: str
    #: The task its session manifest names (its view exports it).
    task: str
    #: The session's own word for why (``no_start``, ``stopped``, ...).
    cause: str
    ticks: int = 0
    protocol: str = ""
    protocol_sha256: str = ""
    #: Its number among the dropped attempts of that run (a run's attempt is retried).
    attempt: int = 1
    status: str = "dropped"
    #: When the session noted the drop, as its manifest writes it ("" when it has none).
    utc: str = ""
    #: The event's other fields as recorded (the task's: phase, index in it, ...; the
    #: dropped trial's own ``events``), unchecked: each format takes what it can hold.
    fields: dict[str, Any] = field(default_factory=dict, compare=False, hash=False)

    @property
    def reason(self) -> str:
        """The status's reason, in words."""
        return f"dropped by the session ({self.cause}): no trial file"


#: The ``trial_dropped`` event's fields :class:`DroppedAttempt` reads into its own.
_DROPPED_READ = frozenset({"type", "utc", "run", "kind", "reason", "ticks"})


def dropped_attempts(scan: StudyScan) -> tuple[DroppedAttempt, ...]:
    """Every attempt the study's session manifests record as dropped (``trial_dropped``
    events with an integer run), in study order; an event that is not well formed is
    skipped.  ``kind`` is the event's, else that of the session's trial files."""
    kinds = {}
    for t in scan.trials:
        kinds.setdefault((t.participant, t.seating), t.kind)
    out = []
    for (participant, seating), raw in sorted(scan.manifests.items()):
        try:
            data = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):
            continue
        if not isinstance(data, dict):
            continue
        protocol = data.get("protocol") if isinstance(data.get("protocol"), dict) else {}
        for e in dropped_events(data.get("events")):
            run = e["run"]
            kind = e.get("kind") if isinstance(e.get("kind"), str) else None
            ticks = e.get("ticks") if type(e.get("ticks")) is int else 0
            utc = e.get("utc") if isinstance(e.get("utc"), str) else ""
            rest = {k: v for k, v in e.items() if k not in _DROPPED_READ}
            out.append(DroppedAttempt(
                participant, seating, run, kind or kinds.get((participant, seating), ""),
                str(data.get("task") or ""), _cause(e.get("reason")),
                ticks, str(protocol.get("name") or ""), str(protocol.get("sha256") or ""),
                utc=utc, fields=rest,
            ))  # fmt: skip
    out.sort(key=lambda d: (d.participant, d.seating, d.run))
    seen: dict[tuple, int] = {}
    for i, d in enumerate(out):
        key = (d.participant, d.seating, d.run)
        seen[key] = seen.get(key, 0) + 1
        out[i] = dataclasses.replace(d, attempt=seen[key])
    return tuple(out)


def _cause(reason: Any) -> str:
    """The session's word for why it dropped an attempt, as one line of text (every format's
    cell can hold it: a TSV cell no tab or line break)."""
    if isinstance(reason, str | int | float) and not isinstance(reason, bool):
        text = " ".join(str(reason).split())
        return text or "no reason recorded"
    if reason is None:
        return "no reason recorded"
    return f"a reason that is not a text ({type(reason).__name__})"


def dropped_by_session(scan: StudyScan) -> dict[tuple[str, str], list[DroppedAttempt]]:
    """(participant, seating) -> that session's dropped attempts, in run order."""
    out: dict[tuple[str, str], list[DroppedAttempt]] = {}
    for d in dropped_attempts(scan):
        out.setdefault((d.participant, d.seating), []).append(d)
    return out


def view_of_task(views: Views, task: str) -> tuple[str, ExportView] | None:
    """(schema name, view) of the task named ``task`` (None: no view exports it)."""
    by_task = {view.task: (schema, view) for schema, view in reversed(list(views.items()))}
    return by_task.get(task)


def _read_session_manifest(
    path: Path, real_root: Path
) -> tuple[tuple[dict[str, str | None], bytes] | None, str | None]:
    """((file -> SHA-256, raw bytes), None), or (None, why the manifest cannot be used)."""
    if not path.exists() and not path.is_symlink():
        return None, "no session.json"
    if not _inside(path, real_root):
        return None, "a link leading out of the study"
    try:
        raw = read_regular_file(path, max_bytes=MAX_MANIFEST_BYTES, what="session manifest")
    except ValueError as exc:
        return None, str(exc)
    except OSError as exc:
        return None, f"cannot read it: {exc.strerror or exc}"
    checksums, why = _manifest_checksums(raw)
    if why is not None:
        return None, why
    return (checksums, raw), None


def load_trial(source: TrialSource, views: Views) -> LoadedTrial:
    """Read one trial and check it against its manifest entry and its file name.

    ``views`` maps a sample schema name to the view of the task recording it; a trial of a
    schema it lacks is refused.

    Raises
    ------
    MotorlabError
        Damaged file, checksum differing from the manifest's, metadata that does not match
        the file name or lacks what an export needs.
    """
    # Read first: a damaged file is reported as damaged, which says more than its checksum.
    data = read_trial_bytes(source.path)
    record = trial_from_bytes(data, source.path)
    sha256 = hashlib.sha256(data).hexdigest()  # of the bytes decoded: the file is read once
    if source.expected_sha256 is not None and sha256 != source.expected_sha256:
        raise RecordingError(
            f"SHA-256 {sha256[:12]} differs from the session manifest's "
            f"{source.expected_sha256[:12]} (the file was changed or replaced after recording)"
        )
    if source.expected_sha256 is None and source.unverified is None:
        raise RecordingError("no SHA-256 to verify it against")  # a caller's mistake
    view = view_of(views, record.schema_name)
    meta = record.metadata
    # The task's metadata key of the ses- label ("seating", "session").
    label = view.session_key
    found = (meta.get("participant"), meta.get(label), meta.get("run"), meta.get("kind"))
    if found != (source.participant, source.seating, source.run, source.kind):
        raise ExportError(
            f"the file's metadata (participant, {label}, run, kind) "
            f"{found!r} does not match its name (moved or renamed?)"
        )
    info = view.read_info(meta)
    status = reason = ""
    if view.status is not None:
        try:
            decided = view.status(record)
            status, reason = str(decided.status), str(decided.reason)
        except (ValueError, TypeError, KeyError, AttributeError) as exc:
            raise ExportError(f"its validity status cannot be decided ({exc})") from None
    return LoadedTrial(source, record, info, sha256, view, status, reason)


def positive_rate(value: Any) -> float:
    """A trial's ``rate_hz`` metadata, refused (naming it) unless a positive number."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ExportError(f"metadata 'rate_hz': expected a positive number, found {value!r}")
    if not (math.isfinite(value) and value > 0):
        raise ExportError(f"metadata 'rate_hz': expected a positive number, found {value!r}")
    return float(value)



def study_participants(
    study: str | Path, fallback: str
) -> tuple[dict[str, dict[str, str]], Problem | None]:
    """The study's ``participants.tsv`` (participant id -> {column: text}), or no rows and a
    :class:`Problem` saying why it is not used (``fallback`` says what the export does then).

    A table that is not a regular file (a FIFO would block), larger than
    :data:`MAX_PARTICIPANTS_BYTES` or malformed is not used; a study without one has no rows.
    """
    path = Path(study) / "participants.tsv"
    try:
        if path.exists():
            info = path.stat()
            if not stat.S_ISREG(info.st_mode):
                raise ExportError("not a regular file")
            if info.st_size > MAX_PARTICIPANTS_BYTES:
                raise ExportError(
                    f"expected at most {MAX_PARTICIPANTS_BYTES} bytes, found {info.st_size}"
                )
        return read_participants(path), None
    except MotorlabError as exc:
        why = f"not used, {fallback} ({exc})".replace(f"{path}", "the file")
        return {}, Problem("participants.tsv", why)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def problem_text(exc: BaseException, source: TrialSource) -> str:
    """One line for a problem listing, without the file's full path (the listing names it)."""
    return _first_line(exc).replace(f"{source.path}: ", "").replace(source.path, "the file")


# --------------------------------------------------------------------- workers


def parallel_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    jobs: int | None,
    progress: Progress | None,
    stage: str,
) -> list[Any]:
    """``[fn(item) for item in items]`` on ``jobs`` worker processes, in input order.

    ``fn`` must be a module-level function; ``jobs`` 1 runs in this process.  ``progress``
    is called as items finish.  On any exception (Ctrl-C included) the items not started are
    cancelled and the workers waited for, so nothing writes after this returns.
    """
    n = jobs or os.cpu_count() or 1
    if n < 1:
        raise ExportError(f"jobs: expected at least 1, found {jobs}")
    total = len(items)
    if progress is not None:
        progress(stage, 0, total)
    if n == 1 or total <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(fn(item))
            if progress is not None:
                progress(stage, i + 1, total)
        return out
    results: list[Any] = [None] * total
    pool = ProcessPoolExecutor(
        max_workers=min(n, total), initializer=exit_with_parent, initargs=(os.getpid(),)
    )
    try:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        for done, future in enumerate(as_completed(futures), start=1):
            results[futures[future]] = future.result()
            if progress is not None:
                progress(stage, done, total)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return results


def guarded(fn: Callable[[LoadedTrial], Any], views: Views, source: TrialSource) -> Any:
    """``fn(load_trial(source, views))``, or a :class:`Problem` if the trial cannot be exported."""
    try:
        return fn(load_trial(source, views))
    except MotorlabError as exc:
        return Problem(source.name, problem_text(exc, source))


def export_trials(
    scan: StudyScan,
    write: Callable[[LoadedTrial], Any],
    *,
    jobs: int | None,
    progress: Progress | None,
) -> tuple[list[Any], list[Problem]]:
    """Run ``write`` on every trial of ``scan`` in parallel.

    Returns ``write``'s results of the trials exported (in study order) and the problems (the
    scan's, then each trial left out).
    """
    results = parallel_map(
        functools.partial(guarded, write, scan.views), scan.trials, jobs=jobs, progress=progress,
        stage="trials",
    )  # fmt: skip
    problems = list(scan.problems) + [r for r in results if isinstance(r, Problem)]
    return [r for r in results if not isinstance(r, Problem)], problems


def unverified_of(scan: StudyScan, problems: Sequence[Problem]) -> tuple[Problem, ...]:
    """The scan's unverified trials that were exported (not left out for another reason)."""
    left_out = {p.file for p in problems}
    return tuple(p for p in scan.unverified if p.file not in left_out)


def problem_rows(problems: Sequence[Problem], unverified: Sequence[Problem]) -> list[tuple]:
    """Rows (file, problem, exported) of an export's problems file: every file left out
    (``no``), then every trial exported unverified (``unverified``)."""
    return [(p.file, " ".join(p.problem.split()), "no") for p in problems] + [
        (p.file, " ".join(p.problem.split()), "unverified") for p in unverified
    ]


def column_texts(samples: np.ndarray, *, microseconds: tuple[str, ...] = ()) -> list[list[str]]:
    """Each field of ``samples`` as text: floats as the shortest text that reads back as the
    same float64 (so a reader gets every sample exactly), integers as they are, the fields in
    ``microseconds`` with six decimals."""
    columns = []
    for name in samples.dtype.names:
        values = samples[name].tolist()
        if name in microseconds:
            columns.append([f"{v:.6f}" for v in values])
        elif samples[name].dtype.kind == "f":
            columns.append([repr(v) for v in values])
        else:
            columns.append([str(v) for v in values])
    return columns


def tsv_cell(value: Any, where: str) -> str:
    """Text of one TSV cell (None -> ``n/a``); tabs and line breaks are refused."""
    text = "n/a" if value is None else str(value)
    if any(c in text for c in "\t\r\n"):
        raise ExportError(f"{where}: tabs and line breaks cannot go in a TSV cell, found {text!r}")
    return text
