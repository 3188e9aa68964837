"""Where a session's trials go: one MCAP file each, and a manifest replaced after every trial.

The manifest (``session.json``) is written before the first trial with the full schedule, and
replaced atomically after each completed trial with that trial's file name and SHA-256.  A
crash therefore loses at most the trial in progress; :meth:`SessionRecorder.open` with
``resume=True`` picks the session up where it stopped, checking that the protocol and the
schedule are the same, and adopting a trial whose file was linked into place just before the
crash (its manifest entry is rebuilt from the file's own metadata).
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
    read_manifest,
    read_trial,
    sha256_file,
    update_participant,
    write_manifest_atomic,
    write_trial,
)
from motorlab.recording.trialmeta import (
    SystemParams,
    TrialMeta,
    trial_meta_from_dict,
    trial_meta_to_dict,
)
from motorlab.session.machine import CompletedTrial
from motorlab.session.trial import TrialData, TrialSpec

MANIFEST_FORMAT = "motorlab-session/1"


def utc_now() -> str:
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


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

    # -- opening -------------------------------------------------------------------------

    @classmethod
    def open(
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
        """Create the session folder, or resume / replace an existing one.

        Raises
        ------
        DataExistsError
            The session exists and neither ``resume`` nor ``force`` was asked for.
        SessionError
            Resuming a session recorded under another protocol file or another schedule.
        """
        if resume and force:
            raise SessionError("--resume and --force exclude each other")
        layout = StudyLayout(Path(study))
        session_dir = layout.session_dir(plan.participant, plan.seating)
        manifest_path = layout.manifest_path(plan.participant, plan.seating)
        exists = manifest_path.exists() or (session_dir.exists() and any(session_dir.iterdir()))
        if exists and not (resume or force):
            raise DataExistsError(
                f"{session_dir}: participant {plan.participant} already has data for seating "
                f"{plan.seating}; use --resume to continue it or --force to replace it"
            )
        if exists and force:
            cls._set_aside(layout, plan)
            exists = False
        if exists:
            if not manifest_path.exists():
                raise SessionError(
                    f"{session_dir}: has files but no session.json; move them away to start again"
                )
            recorder = cls(layout, protocol, plan, read_manifest(manifest_path), clock=clock)
            recorder._check_resumable()
            recorder._clean_temp_files()
            recorder._adopt_orphans()
            recorder.manifest["events"].append({"utc": clock(), "type": "resume"})
            recorder._save()
            return recorder
        manifest = {
            "format": MANIFEST_FORMAT,
            "software_version": __version__,
            "protocol": {"name": protocol.name, "sha256": protocol.sha256},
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
        recorder = cls(layout, protocol, plan, manifest, clock=clock)
        session_dir.mkdir(parents=True, exist_ok=True)
        recorder._save()
        if register_participant:
            update_participant(
                layout.participants_path,
                plan.participant,
                {
                    "seating_order": " ".join(plan.seating_order),
                    "order_mode": plan.order_mode,
                    "device": device,
                },
            )
        return recorder

    @staticmethod
    def _set_aside(layout: StudyLayout, plan: SessionPlan) -> None:
        # --force never deletes: the old session moves to a hidden folder of the participant.
        session_dir = layout.session_dir(plan.participant, plan.seating)
        stamp = time.strftime("%Y%m%dT%H%M%S")
        target = (
            layout.participant_dir(plan.participant) / ".replaced" / f"ses-{plan.seating}-{stamp}"
        )
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(str(session_dir), str(target))

    def _check_resumable(self) -> None:
        m = self.manifest
        where = self.manifest_path
        if m.get("format") != MANIFEST_FORMAT:
            raise SessionError(f"{where}: not a motorlab session manifest")
        if m["protocol"]["sha256"] != self.protocol.sha256:
            raise SessionError(
                f"{where}: recorded with another version of protocol '{m['protocol']['name']}' "
                f"(sha256 {m['protocol']['sha256'][:12]}, this file {self.protocol.sha256[:12]}); "
                "resume with the protocol file it was started with"
            )
        if SessionPlan.from_dict(m["schedule"]) != self.plan:
            raise SessionError(
                f"{where}: the recorded schedule differs from this one (another --seed or "
                "participant?); resume with the same options the session was started with"
            )

    def _clean_temp_files(self) -> None:
        from motorlab.recording.atomic import is_temp_name

        for path in self.session_dir.iterdir():
            if is_temp_name(path.name):
                path.unlink()

    def _adopt_orphans(self) -> None:
        """Register trial files that were written just before a crash but not in the manifest."""
        known = {t["file"] for t in self.manifest["trials"]}
        run = len(self.manifest["trials"])
        while True:
            run += 1
            found = [
                p for p in self.session_dir.glob(f"*_run-{run:03d}_*.mcap") if p.name not in known
            ]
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
