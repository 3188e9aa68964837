"""Where a session's trials go: one MCAP file each, and a manifest replaced after every trial.

The manifest (``session.json``) is written before the first trial with the full schedule, and
replaced atomically after each completed trial with that trial's file name and SHA-256.  A
crash therefore loses at most the trial in progress; :meth:`SessionRecorder.open` with
``resume=True`` picks the session up where it stopped, checking that the protocol and the
schedule are the same and that every recorded trial file is there with its SHA-256, and
adopting a trial whose file was linked into place just before the crash (its manifest entry is
rebuilt from the file's own metadata).

A session is locked (``flock`` on ``.session.lock`` in its folder) from :meth:`claim` to
:meth:`close` or the end of the process, so two processes never record the same session.
"""

from __future__ import annotations

import json
import shutil
import time
from datetime import UTC, datetime
from pathlib import Path

from motorlab import __version__
from motorlab.errors import DataExistsError, SessionError
from motorlab.protocol import Protocol, SessionPlan
from motorlab.recording import (
    StudyLayout,
    TrialRecord,
    parse_trial_name,
    read_manifest,
    read_trial,
    sha256_file,
    update_participant,
    write_manifest_atomic,
    write_trial,
)
from motorlab.recording.atomic import ExclusiveLock, LockedError
from motorlab.recording.trialmeta import (
    SystemParams,
    TrialMeta,
    trial_meta_from_dict,
    trial_meta_to_dict,
)
from motorlab.session.machine import CompletedTrial
from motorlab.session.trial import TrialData, TrialSpec

MANIFEST_FORMAT = "motorlab-session/1"
#: The session's lock file (in the session folder; holds the PID of the process recording it).
LOCK_NAME = ".session.lock"


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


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


def _lock_session(session_dir: Path, plan: SessionPlan) -> ExclusiveLock:
    return lock_session(session_dir, f"participant {plan.participant}, seating {plan.seating}")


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
_TRIAL_SHAPE = {"run": int, "kind": str, "file": str, "sha256": str, "systems": list}
_JSON_NAMES = {dict: "an object", list: "a list", str: "a string", int: "an integer"}


def _check_shape(manifest: dict, where: Path) -> None:
    """One clear line for a manifest that is JSON but not of the shape this version writes."""

    def check(obj: object, shape: dict, path: str) -> None:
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
    for i, trial in enumerate(manifest["trials"]):
        check(trial, _TRIAL_SHAPE, f"trials[{i}].")


class SessionRecorder:
    """Writes one participant's seating into a study folder."""

    def __init__(
        self,
        layout: StudyLayout,
        protocol: Protocol,
        plan: SessionPlan,
        manifest: dict,
        *,
        clock=utc_now,
    ) -> None:
        self.layout = layout
        self.protocol = protocol
        self.plan = plan
        self.manifest = manifest
        self.clock = clock
        self.session_dir = layout.session_dir(plan.participant, plan.seating)
        self.manifest_path = layout.manifest_path(plan.participant, plan.seating)
        self.resuming = False
        self._lock: ExclusiveLock | None = None
        self._created: list[Path] = []
        self._register = False
        self._begun = True  # a recorder built directly (not claimed) owns no folders

    # -- opening -------------------------------------------------------------------------

    @classmethod
    def open(
        cls, study: str | Path, protocol: Protocol, plan: SessionPlan, **options
    ) -> SessionRecorder:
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
        protocol: Protocol,
        plan: SessionPlan,
        *,
        device: str,
        method: str = "exact",
        resume: bool = False,
        force: bool = False,
        extra: dict | None = None,
        register_participant: bool = True,
        clock=utc_now,
    ) -> SessionRecorder:
        """Lock the session and check that it can start or resume; write no data yet.

        The lock (``flock`` on ``.session.lock`` in the session folder, not waited for) is held
        until :meth:`close` or the end of the process.  A resumed session's manifest must have
        the expected shape, the same protocol and schedule, and every trial it lists must be
        present with its recorded SHA-256.  Nothing is written but the lock file (and the
        folders holding it) until :meth:`begin`; :meth:`close` before :meth:`begin` removes
        them again, so a start that fails leaves nothing behind.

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
        session_dir = layout.session_dir(plan.participant, plan.seating)
        created = [d for d in (session_dir, session_dir.parent, layout.root) if not d.exists()]
        lock = _lock_session(session_dir, plan)
        recorder = cls(layout, protocol, plan, {}, clock=clock)
        recorder._lock = lock
        recorder._created = created
        recorder._register = register_participant
        recorder._begun = False
        try:
            recorder._claim(device, method, resume, force, extra)
        except BaseException:
            recorder.close()
            raise
        return recorder

    def _claim(self, device: str, method: str, resume: bool, force: bool, extra) -> None:
        layout, plan, clock = self.layout, self.plan, self.clock
        session_dir, manifest_path = self.session_dir, self.manifest_path
        exists = manifest_path.exists() or any(p.name != LOCK_NAME for p in session_dir.iterdir())
        if exists and not (resume or force):
            raise DataExistsError(
                f"{session_dir}: participant {plan.participant} already has data for seating "
                f"{plan.seating}; use --resume to continue it or --force to replace it"
            )
        if exists and force:
            old = self._lock
            self._set_aside(layout, plan)
            self._lock = _lock_session(session_dir, plan)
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
            self.resuming = True
            return
        self.manifest = {
            "format": MANIFEST_FORMAT,
            "software_version": __version__,
            "protocol": {"name": self.protocol.name, "sha256": self.protocol.sha256},
            "participant": plan.participant,
            "seating": plan.seating,
            "device": device,
            "method": method,
            "created_utc": clock(),
            "updated_utc": clock(),
            "status": "in_progress",
            "schedule": plan.to_dict(),
            "criterion": None,
            "trials": [],
            "events": [{"utc": clock(), "type": "created"}],
            **({"extra": extra} if extra else {}),
        }

    def begin(self) -> None:
        """Write the new session's manifest and participants.tsv row, or note the resume."""
        if self.resuming:
            self._clean_temp_files()
            self.manifest["events"].append({"utc": self.clock(), "type": "resume"})
            self._save()
        else:
            self._save()
            if self._register:
                plan = self.plan
                update_participant(
                    self.layout.participants_path,
                    plan.participant,
                    {
                        "seating_order": " ".join(plan.seating_order),
                        "order_mode": plan.order_mode,
                        "device": self.manifest["device"],
                    },
                )
        self._begun = True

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

    @staticmethod
    def _set_aside(layout: StudyLayout, plan: SessionPlan) -> None:
        set_aside_session(layout, plan.participant, plan.seating)

    def _check_resumable(self) -> None:
        m = self.manifest
        where = self.manifest_path
        if m.get("format") != MANIFEST_FORMAT:
            raise SessionError(
                f"{where}: expected a motorlab session manifest ({MANIFEST_FORMAT}), found "
                f"format {m.get('format')!r}"
            )
        _check_shape(m, where)
        if m["protocol"]["sha256"] != self.protocol.sha256:
            raise SessionError(
                f"{where}: recorded with another version of protocol '{m['protocol']['name']}' "
                f"(sha256 {m['protocol']['sha256'][:12]}, this file {self.protocol.sha256[:12]}); "
                "resume with the protocol file it was started with"
            )
        try:
            recorded = SessionPlan.from_dict(m["schedule"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise SessionError(
                f"{where}: schedule: expected the schedule motorlab compiled, found a malformed "
                f"one ({type(exc).__name__}: {exc})"
            ) from None
        if recorded != self.plan:
            raise SessionError(
                f"{where}: the recorded schedule differs from this one (another --seed or "
                "participant?); resume with the same options the session was started with"
            )

    def _verify_trials(self) -> None:
        """Every trial the manifest lists is there, with the SHA-256 it was recorded with."""
        for i, entry in enumerate(self.manifest["trials"]):
            name = entry["file"]
            if parse_trial_name(name) is None:
                raise SessionError(
                    f"{self.manifest_path}: trials[{i}].file: expected a trial file name, "
                    f"found {name!r}"
                )
            path = self.session_dir / name
            if not path.is_file():
                raise SessionError(
                    f"{path}: recorded trial {entry['run']} is missing (session.json lists it "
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
        from motorlab.recording.atomic import is_temp_name

        for path in self.session_dir.iterdir():
            if is_temp_name(path.name):
                path.unlink()

    def _adopt_orphans(self) -> None:
        """Register trial files that were written just before a crash but not in the manifest."""
        from motorlab.recording.layout import run_files

        known = {t["file"] for t in self.manifest["trials"]}
        run = len(self.manifest["trials"])
        while True:
            run += 1
            found = [p for p in run_files(self.session_dir, run) if p.name not in known]
            if not found:
                return
            path = found[0]
            record = read_trial(path)
            meta = trial_meta_from_dict(record.metadata, where=path.name)
            self.manifest["trials"].append(
                self._entry(path, sha256_file(path), meta, record.n_ticks, adopted=True)
            )
            self.manifest["events"].append(
                {"utc": self.clock(), "type": "adopted", "file": path.name}
            )

    # -- state -----------------------------------------------------------------------------

    def completed_trials(self) -> list[CompletedTrial]:
        """The trials already recorded, for :class:`~motorlab.session.machine.SessionMachine`."""
        out = []
        for t in self.manifest["trials"]:
            out.append(
                CompletedTrial(
                    run=t["run"],
                    kind=t["kind"],
                    block=t.get("block"),
                    position=t.get("position"),
                    systems=tuple(t["systems"]),
                    frequency_hz=t.get("frequency_hz"),
                    verdict=t.get("verdict"),
                    within=t.get("within"),
                )
            )
        return out

    # -- writing ---------------------------------------------------------------------------

    def trial_metadata(
        self,
        spec: TrialSpec,
        done: CompletedTrial,
        *,
        device: str,
        started_utc: str,
        paced: bool,
        extra: dict | None = None,
    ) -> TrialMeta:
        systems = tuple(
            SystemParams(name=name, m=s.m, b=s.b, k=s.k, G=s.G, label=s.label)
            for name, s in zip(spec.system_names, spec.systems, strict=True)
        )
        return TrialMeta(
            participant=spec.participant,
            seating=spec.seating,
            run=spec.run,
            kind=spec.kind,
            block=spec.block,
            position=spec.position,
            level=spec.system_names[-1] if spec.kind == "catch" else None,
            systems=systems,
            switch_time_s=spec.switch_time_s if spec.switch_tick is not None else None,
            duration_s=spec.duration_s,
            rate_hz=spec.rate_hz,
            feedback=spec.feedback,
            frequency_hz=done.frequency_hz,
            verdict=done.verdict,
            within=done.within,
            device=device,
            paced=paced,
            method=self.manifest.get("method", "exact"),
            protocol=self.protocol.name,
            protocol_sha256=self.protocol.sha256,
            software_version=__version__,
            started_utc=started_utc,
            extra=dict(extra or {}),
        )

    def record(
        self,
        spec: TrialSpec,
        data: TrialData,
        done: CompletedTrial,
        *,
        device: str,
        started_utc: str,
        paced: bool = False,
        extra: dict | None = None,
    ) -> Path:
        """Write a completed trial's file, then the manifest that lists it."""
        meta = self.trial_metadata(
            spec, done, device=device, started_utc=started_utc, paced=paced, extra=extra
        )
        record = TrialRecord(
            samples=data.samples,
            timing=data.timing,
            events=data.events,
            metadata=trial_meta_to_dict(meta),
            attachments={
                "protocol.yaml": self.protocol.source_text.encode("utf-8"),
                "schedule.json": json.dumps(self.plan.to_dict(), indent=1).encode("utf-8"),
            },
        )
        path = self.layout.trial_path(spec.participant, spec.seating, spec.run, spec.kind)
        digest = write_trial(path, record)
        self.manifest["trials"].append(self._entry(path, digest, meta, record.n_ticks))
        self._save()
        return path

    def _entry(
        self, path: Path, digest: str, meta: TrialMeta, ticks: int, *, adopted: bool = False
    ) -> dict:
        entry = {
            "run": meta.run,
            "kind": meta.kind,
            "block": meta.block,
            "position": meta.position,
            "systems": list(meta.system_names),
            "file": path.name,
            "sha256": digest,
            "ticks": ticks,
            "frequency_hz": meta.frequency_hz,
            "verdict": meta.verdict,
            "within": meta.within,
            "started_utc": meta.started_utc or None,
            "finished_utc": self.clock(),
        }
        if adopted:
            entry["adopted_after_crash"] = True
        return entry

    def note(self, event: dict) -> None:
        """Add a session-level event (abort, pause, safety) and save the manifest."""
        self.manifest["events"].append({"utc": self.clock(), **event})
        self._save()

    def finish(self, criterion: dict, *, status: str = "complete") -> None:
        self.manifest["criterion"] = criterion
        self.manifest["status"] = status
        self._save()

    def _save(self) -> None:
        self.manifest["updated_utc"] = self.clock()
        write_manifest_atomic(self.manifest_path, self.manifest)
