"""Where a session's trials go: one MCAP file each, and a manifest replaced after every trial.

One recorder for every task.  The manifest (``session.json``) is written before the first trial
with the full schedule, and replaced atomically after each completed trial with that trial's
file name and SHA-256.  A crash therefore loses at most the trial in progress;
:meth:`SessionRecorder.claim` with ``resume=True`` picks the session up where it stopped,
checking that the protocol and the schedule are the same and that every recorded trial file is
there with its SHA-256, and adopting a trial whose file was linked into place just before the
crash (its manifest entry is rebuilt from the file's own metadata).

A session is locked (``flock`` on ``.session.lock`` in its folder) from :meth:`claim` to
:meth:`close` or the end of the process, so two processes never record the same session.

What differs between tasks (the manifest's format and fields, the session's folder label, the
check that a recorded schedule is this one, the fields of a trial's manifest entry) comes in
through a :class:`SessionKind` the task passes to :meth:`SessionRecorder.claim`; this module
knows no task.
"""

from __future__ import annotations

import copy
import hashlib
import json
import shutil
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from motorlab.errors import DataExistsError, RecordingError, SessionError
from motorlab.recording import (
    StudyLayout,
    TrialRecord,
    is_temp_name,
    parse_trial_name,
    read_manifest,
    read_trial_bytes,
    sha256_file,
    trial_from_bytes,
    update_participant,
    write_trial,
)
from motorlab.recording.atomic import ExclusiveLock, LockedError, replace_file_atomic
from motorlab.recording.layout import run_files
from motorlab.recording.writer import ZSTD_LEVEL

#: The session's lock file (in the session folder; holds the PID of the process recording it).
LOCK_NAME = ".session.lock"


#: The longest operator note kept in a manifest, characters.
NOTE_MAX_CHARS = 2000


class ManifestText:
    """The text :func:`~motorlab.recording.write_manifest_atomic` writes for a manifest, made
    from the texts of its parts, each encoded once.

    ``json.dumps`` with an indent is Python's pure-Python encoder; a session's manifest is
    rewritten after every trial and holds the whole schedule and every trial's entry, so that
    encoding grew with the session.  Here the indented text of each top-level value, and of
    each element of a top-level list (the trials, the events), is kept with a deep copy of
    the value; the next save reuses it for the same object when it still equals (``==``)
    that copy, and encodes it afresh otherwise (an entry changed in place, a new event).
    The result is byte-identical to ``json.dumps(manifest, indent=2, ensure_ascii=False)``
    plus a newline.  (One change it cannot see: a number replaced in place by an equal one
    of another type, ``1`` by ``1.0``; nothing rewrites a manifest's numbers that way.)
    """

    def __init__(self) -> None:
        self._kept: dict[int, tuple[Any, Any, str, str]] = {}

    def __call__(self, manifest: Mapping[str, Any]) -> str:
        if not manifest or not all(isinstance(k, str) for k in manifest):
            return json.dumps(manifest, indent=2, ensure_ascii=False, allow_nan=False) + "\n"
        kept: dict[int, tuple[Any, Any, str, str]] = {}
        parts = []
        for key, value in manifest.items():
            if isinstance(value, list) and value:
                # Each element's text is kept as it stands in the file, two levels deep, so a
                # save re-indents only what it encodes afresh, not the whole list.
                items = (self._text(v, kept, _DEEPER) for v in value)
                text = "[\n    " + ",\n    ".join(items) + "\n  ]"
            else:
                text = self._text(value, kept, _DEEP)
            parts.append(json.dumps(key, ensure_ascii=False) + ": " + text)
        self._kept = kept
        return "{\n  " + ",\n  ".join(parts) + "\n}\n"

    def _text(self, value: Any, kept: dict, newline: str) -> str:
        """``value``'s JSON text with ``newline`` for each of its line breaks (its depth)."""
        old = self._kept.get(id(value))
        if old is not None and old[0] is value and old[3] == newline and value == old[1]:
            text = old[2]
        else:
            text = json.dumps(value, indent=2, ensure_ascii=False, allow_nan=False)
            text = text.replace("\n", newline)  # JSON text has no newline inside a string
            old = None
            if isinstance(value, dict | list):  # scalars are cheap and may share an id
                old = (value, copy.deepcopy(value), text, newline)
        if old is not None:
            kept[id(value)] = old
        return text


#: The line break of a top-level value's text (one level deep), and of a top-level list's
#: element (two levels).
_DEEP = "\n  "
_DEEPER = "\n    "


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class SessionKind(Protocol):
    """What a task declares about its sessions to :class:`SessionRecorder`.

    A frozen dataclass usually; an instance may carry the session's own options (the
    integration method, a simulated participant's parameters) that its manifest records.

    Attributes
    ----------
    manifest_format : str
        The manifest's ``format`` stamp (``motorlab-session/1``); a resume refuses any other.
    manifest_title : str
        What the manifest is called in that refusal ("motorlab session manifest").
    entry_shape : Mapping of str to type
        JSON types a ``trials`` entry must hold besides ``run``, ``file`` and ``sha256``,
        checked in this order before a resume.
    """

    manifest_format: str
    manifest_title: str
    entry_shape: Mapping[str, type]

    def session_label(self, plan: Any) -> str:
        """The ``ses-`` label of ``plan``'s session folder."""
        ...

    def describe(self, plan: Any) -> str:
        """The session in messages: ``participant P01, seating S1``."""
        ...

    def new_manifest(self, protocol: Any, plan: Any, *, device: str, now: str) -> dict:
        """A new session's manifest: the format stamp, ``protocol`` (name, sha256),
        ``participant``, ``device``, ``status``, ``schedule``, empty ``trials`` and the
        ``created`` event, with the task's own fields."""
        ...

    def check_plan(self, manifest: dict, protocol: Any, plan: Any, where: Path) -> None:
        """Refuse (:class:`SessionError`) a manifest whose schedule or recorded trials are not
        ``plan``'s.  The format, shape, protocol SHA-256 and files are checked already."""
        ...

    def trial_kind(self, entry: Mapping) -> str:
        """The trial kind a ``trials`` entry's file name carries (``learning``, ``reach``...)."""
        ...

    def entry(
        self, metadata: Mapping, *, file: str, sha256: str, ticks: int, finished_utc: str
    ) -> dict:
        """The ``trials`` entry of a trial file, from the metadata written in it (for a trial
        just recorded and for one adopted after a crash alike)."""
        ...

    def participant_columns(self, protocol: Any, plan: Any, manifest: dict) -> dict:
        """The ``participants.tsv`` columns a new session writes for its participant."""
        ...


def set_aside_session(layout: StudyLayout, participant: str, seating: str) -> Path:
    """Move a session folder to ``sub-<id>/.replaced/ses-<seating>-<stamp>``; return the target.

    What "replace" means for recorded data: never deleted, only moved out of the study's
    scans (hidden folder) so that a new session can take its place.
    """
    session_dir = layout.session_dir(participant, seating)
    stamp = time.strftime("%Y%m%dT%H%M%S")
    target = layout.participant_dir(participant) / ".replaced" / f"ses-{seating}-{stamp}"
    n = 1
    while target.exists():  # two replacements within a second: shutil.move would nest them
        n += 1
        target = target.with_name(f"ses-{seating}-{stamp}-{n}")
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.move(str(session_dir), str(target))
    return target


def lock_session(session_dir: Path, what: str) -> ExclusiveLock:
    """Create ``session_dir`` and lock it (``flock`` on its lock file, not waited for).

    ``what`` names the session in the refusal (``participant P01, seating S1``).
    """
    try:
        session_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SessionError(f"{session_dir}: cannot create ({exc.strerror or exc})") from exc
    try:
        return ExclusiveLock.acquire(session_dir / LOCK_NAME)
    except LockedError as exc:
        who = f"process {exc.holder_pid}" if exc.holder_pid else "another process"
        raise LockedError(
            f"{session_dir}: {what} is being recorded by {who} (a run or --resume in "
            "progress); wait for it to end",
            holder_pid=exc.holder_pid,
        ) from None


def release_claim(lock: ExclusiveLock | None, *, begun: bool, created: list[Path]) -> None:
    """Release a session's lock; before its start was written, also remove the lock file and
    the folders the claim created (innermost first), when nothing else was put in them."""
    if lock is None:
        return
    discard = not begun and bool(created)
    lock.release(remove=discard)
    if discard:
        for folder in created:
            try:
                folder.rmdir()
            except OSError:
                break  # not empty (or gone): keep it and everything above it


#: What a manifest must hold for a resume: key -> the JSON type(s) of its value.
_MANIFEST_SHAPE = {"protocol": dict, "schedule": dict, "trials": list, "events": list}
_PROTOCOL_SHAPE = {"name": str, "sha256": str}
_JSON_NAMES = {dict: "an object", list: "a list", str: "a string", int: "an integer"}


def _check_shape(manifest: dict, where: Path, entry_shape: Mapping[str, type]) -> None:
    """One clear line for a manifest that is JSON but not of the shape this version writes."""

    def check(obj: object, shape: Mapping[str, type], path: str) -> None:
        if not isinstance(obj, dict):
            raise SessionError(
                f"{where}: {path or 'manifest'}: expected a JSON object, found {type(obj).__name__}"
            )
        for key, kind in shape.items():
            value = obj.get(key)
            if not isinstance(value, kind) or isinstance(value, bool):
                found = "nothing" if key not in obj else f"{type(value).__name__} {value!r:.40}"
                raise SessionError(
                    f"{where}: {path}{key}: expected {_JSON_NAMES[kind]}, found {found}"
                )

    check(manifest, _MANIFEST_SHAPE, "")
    check(manifest["protocol"], _PROTOCOL_SHAPE, "protocol.")
    entry = {"run": int, **entry_shape, "file": str, "sha256": str}
    for i, trial in enumerate(manifest["trials"]):
        check(trial, entry, f"trials[{i}].")


class SessionRecorder:
    """Writes one participant's session of any task into a study folder.

    :meth:`claim` locks and checks the session and writes nothing but the lock; :meth:`begin`
    writes the manifest (once the device answers); :meth:`record_trial` writes a trial's file,
    then the manifest listing it; :meth:`end` writes the final status.
    """

    def __init__(
        self,
        layout: StudyLayout,
        protocol: Any,
        plan: Any,
        manifest: dict,
        *,
        kind: SessionKind,
        clock=utc_now,
    ) -> None:
        self.layout = layout
        self.protocol = protocol
        self.plan = plan
        self.manifest = manifest
        self.kind = kind
        self.clock = clock
        self.label = kind.session_label(plan)
        self.session_dir = layout.session_dir(plan.participant, self.label)
        self.manifest_path = layout.manifest_path(plan.participant, self.label)
        self.resuming = False
        #: The runs a resume adopted (files linked just before a crash, not in the manifest).
        self.adopted: list[int] = []
        self._lock: ExclusiveLock | None = None
        self._created: list[Path] = []
        self._register = False
        self._begun = True  # a recorder built directly (not claimed) owns no folders
        self._manifest_text = ManifestText()
        #: The trial files' zstd level (``motorlab simulate`` sets a faster one).
        self.zstd_level = ZSTD_LEVEL

    # -- opening -------------------------------------------------------------------------

    @classmethod
    def open(cls, study: str | Path, protocol: Any, plan: Any, **options) -> SessionRecorder:
        """Create the session folder, or resume / replace an existing one: :meth:`claim` (same
        parameters), then :meth:`begin`.  The session stays locked until :meth:`close` or the
        end of the process."""
        recorder = cls.claim(study, protocol, plan, **options)
        try:
            recorder.begin()
        except BaseException:
            recorder.close()
            raise
        return recorder

    @classmethod
    def claim(
        cls,
        study: str | Path,
        protocol: Any,
        plan: Any,
        *,
        kind: SessionKind,
        device: str,
        resume: bool = False,
        force: bool = False,
        register_participant: bool = True,
        clock=utc_now,
    ) -> SessionRecorder:
        """Lock the session and check that it can start or resume; write no data yet.

        The lock (``flock`` on ``.session.lock`` in the session folder, not waited for) is held
        until :meth:`close` or the end of the process.  A resumed session's manifest must have
        ``kind``'s format and shape, the same protocol and schedule, and every trial it lists
        must be present with its recorded SHA-256; a trial file it does not list yet, of the
        next run (linked into place just before a crash), is adopted.  Nothing is written but
        the lock file (and the folders holding it) until :meth:`begin`; :meth:`close` before
        :meth:`begin` removes them again, so a start that fails leaves nothing behind.

        Raises
        ------
        LockedError
            Another process holds the session (its PID is in the message).
        DataExistsError
            The session exists and neither ``resume`` nor ``force`` was asked for.
        SessionError
            Resuming a session whose manifest is malformed, recorded under another protocol
            file or schedule, or whose trial files are missing or changed.
        """
        if resume and force:
            raise SessionError("resume and force exclude each other")
        layout = StudyLayout(Path(study))
        recorder = cls(layout, protocol, plan, {}, kind=kind, clock=clock)
        session_dir = recorder.session_dir
        recorder._created = [
            d for d in (session_dir, session_dir.parent, layout.root) if not d.exists()
        ]
        recorder._register = register_participant
        recorder._begun = False
        try:
            recorder._lock = lock_session(session_dir, kind.describe(plan))
            recorder._claim(device, resume, force)
        except BaseException:
            recorder.close()
            raise
        return recorder

    def _claim(self, device: str, resume: bool, force: bool) -> None:
        session_dir, manifest_path = self.session_dir, self.manifest_path
        what = self.kind.describe(self.plan)
        exists = manifest_path.exists() or any(p.name != LOCK_NAME for p in session_dir.iterdir())
        if exists and not (resume or force):
            raise DataExistsError(
                f"{session_dir}: {what} already has data; use --resume to continue it or "
                "--force to replace it"
            )
        if exists and force:
            old = self._lock
            set_aside_session(self.layout, self.plan.participant, self.label)
            self._lock = lock_session(session_dir, what)
            old.release()
            self._created.insert(0, session_dir)  # the new one goes again if the start fails
            exists = False
        if exists:
            if not manifest_path.exists():
                raise SessionError(
                    f"{session_dir}: has files but no session.json; move them away to start again"
                )
            self.manifest = read_manifest(manifest_path)
            self._check_resumable()
            self._verify_trials()
            self._adopt_orphans()
            self.kind.check_plan(self.manifest, self.protocol, self.plan, manifest_path)
            self.resuming = True
            return
        self.manifest = self.kind.new_manifest(
            self.protocol, self.plan, device=device, now=self.clock()
        )

    def begin(self) -> None:
        """Write the new session's manifest and participants.tsv row, or note the resume."""
        if self.resuming:
            self._clean_temp_files()
            self.manifest["events"].append({"utc": self.clock(), "type": "resume"})
            self.manifest["status"] = "in_progress"
            self._save()
        else:
            self._save()
            if self._register:
                update_participant(
                    self.layout.participants_path,
                    self.plan.participant,
                    self.kind.participant_columns(self.protocol, self.plan, self.manifest),
                )
        self._begun = True

    @property
    def begun(self) -> bool:
        """Whether :meth:`begin` has written the session's start (or the recorder was built
        directly, not claimed)."""
        return self._begun

    def close(self) -> None:
        """Release the session lock (safe to call twice).

        Before :meth:`begin` this also removes the lock file and the folders :meth:`claim`
        created, when nothing else was put in them.
        """
        lock, self._lock = self._lock, None
        release_claim(lock, begun=self._begun, created=self._created)

    def __enter__(self) -> SessionRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the checks of a resume --------------------------------------------------------------

    def _check_resumable(self) -> None:
        m = self.manifest
        where = self.manifest_path
        fmt = self.kind.manifest_format
        if m.get("format") != fmt:
            raise SessionError(
                f"{where}: expected a {self.kind.manifest_title} ({fmt}), found format "
                f"{m.get('format')!r}"
            )
        _check_shape(m, where, self.kind.entry_shape)
        if m["protocol"]["sha256"] != self.protocol.sha256:
            raise SessionError(
                f"{where}: recorded with another version of protocol '{m['protocol']['name']}' "
                f"(sha256 {m['protocol']['sha256'][:12]}, this file {self.protocol.sha256[:12]}); "
                "resume with the protocol file it was started with"
            )

    def _expected_name(self, run: int, entry: Mapping) -> str:
        return self.layout.trial_name(
            self.plan.participant, self.label, run, self.kind.trial_kind(entry)
        )

    def _is_trial_file(self, name: str, run: int, entry: Mapping) -> bool:
        """``name`` is the file of ``run`` of this session (three- or four-digit run), as the
        entry's kind says: never follow a path a manifest (or a stray file) makes up."""
        parsed = parse_trial_name(name)
        ours = (self.plan.participant, self.label, run, self.kind.trial_kind(entry))
        return parsed is not None and parsed == ours

    def _verify_trials(self) -> None:
        """Every trial the manifest lists is its run's file, there, with the SHA-256 it was
        recorded with."""
        for i, entry in enumerate(self.manifest["trials"]):
            run = i + 1
            if entry["run"] != run:
                raise SessionError(
                    f"{self.manifest_path}: trials[{i}].run: expected {run}, found {entry['run']}"
                )
            name = entry["file"]
            if not self._is_trial_file(name, run, entry):
                raise SessionError(
                    f"{self.manifest_path}: trials[{i}].file: expected "
                    f"{self._expected_name(run, entry)!r}, found {name!r}"
                )
            path = self.session_dir / name
            if not path.is_file():
                raise SessionError(
                    f"{path}: recorded trial {run} is missing (session.json lists it "
                    "with its SHA-256); restore the file before resuming"
                )
            digest = sha256_file(path)
            if digest != entry["sha256"]:
                raise SessionError(
                    f"{path}: changed since it was recorded (SHA-256 expected "
                    f"{entry['sha256'][:16]}..., found {digest[:16]}...); restore the original "
                    "file before resuming"
                )

    def _clean_temp_files(self) -> None:
        for path in self.session_dir.iterdir():
            if is_temp_name(path.name):
                path.unlink()

    def _adopt_orphans(self) -> None:
        """Register the trial files linked just before a crash but not in the manifest.

        A trial's file is linked into place complete (written under a temporary name and
        fsynced first), then the manifest is replaced: a crash between the two leaves the file
        of the next run unlisted.  Its entry is rebuilt from its own metadata, which must be
        this session's and this protocol's; the task's plan check then holds it against the
        schedule like every other entry.
        """
        known = {t["file"] for t in self.manifest["trials"]}
        run = len(self.manifest["trials"])
        while True:
            run += 1
            found = [p for p in run_files(self.session_dir, run) if p.name not in known]
            if not found:
                return
            path = found[0]
            data = read_trial_bytes(path)  # one read: the entry's digest is of the bytes decoded
            record = trial_from_bytes(data, path)
            meta = record.metadata
            entry = self.kind.entry(
                meta, file=path.name, sha256=hashlib.sha256(data).hexdigest(), ticks=record.n_ticks,
                finished_utc=self.clock(),
            )  # fmt: skip
            if (
                not self._is_trial_file(path.name, run, entry)
                or meta.get("participant") != self.plan.participant
                or meta.get("run") != run
                or meta.get("protocol_sha256") != self.protocol.sha256
            ):
                raise SessionError(
                    f"{path}: a trial file session.json does not list, and not run {run} of "
                    f"{self.kind.describe(self.plan)} under this protocol; move it away before "
                    "resuming"
                )
            entry["adopted_after_crash"] = True
            self.manifest["trials"].append(entry)
            self.adopted.append(run)
            self.manifest["events"].append(
                {"utc": self.clock(), "type": "adopted", "file": path.name}
            )

    # -- writing ---------------------------------------------------------------------------

    @property
    def recorded(self) -> int:
        """How many trials the session has on disk (listed in the manifest)."""
        return len(self.manifest["trials"])

    def record_trial(self, record: TrialRecord, *, run: int, trial_kind: str) -> Path:
        """Write a completed trial's file, then the manifest that lists it; return the file.

        ``run`` must be the session's next (:attr:`recorded` + 1); the manifest entry is the
        kind's, from ``record.metadata``.
        """
        if run != self.recorded + 1:
            raise SessionError(
                f"{self.session_dir}: run {run} recorded after {self.recorded} trials; expected "
                f"run {self.recorded + 1}"
            )
        path = self.layout.trial_path(self.plan.participant, self.label, run, trial_kind)
        digest = write_trial(path, record, zstd_level=self.zstd_level)
        self.manifest["trials"].append(
            self.kind.entry(record.metadata, file=path.name, sha256=digest,
                            ticks=record.n_ticks, finished_utc=self.clock())
        )  # fmt: skip
        self._save()
        return path

    def note(self, event: dict) -> None:
        """Add a session-level event (abort, pause, safety) and save the manifest."""
        self.manifest["events"].append({"utc": self.clock(), **event})
        self._save()

    def add_note(self, text: str, *, noted_utc: str) -> None:
        """Add the operator's note (written at ``noted_utc``, UTC) to the session's events.

        The text is kept as given, cut to :data:`NOTE_MAX_CHARS` characters; it is data, never
        markup (whoever shows it escapes it).
        """
        self.note({"type": "note", "noted_utc": str(noted_utc), "text": str(text)[:NOTE_MAX_CHARS]})

    def end(self, status: str = "complete", **fields: Any) -> None:
        """Write the session's status (``complete``, ``aborted``, ``interrupted``) and the
        task's closing ``fields`` (the learning criterion's outcome, say) into the manifest."""
        self.manifest.update(fields)
        self.manifest["status"] = status
        self._save()

    def _save(self) -> None:
        """Replace the manifest file atomically (as
        :func:`~motorlab.recording.write_manifest_atomic`, with the same bytes)."""
        self.manifest["updated_utc"] = self.clock()
        try:
            text = self._manifest_text(self.manifest)
        except (TypeError, ValueError) as exc:
            raise RecordingError(
                f"{self.manifest_path}: manifest is not JSON-serialisable ({exc})"
            ) from None
        replace_file_atomic(self.manifest_path, text.encode("utf-8"))
