"""A seating's session record: the :class:`~motorlab.session.recorder.SessionKind` of the
sessions :mod:`motorlab.tasks.resonance.live` and :mod:`motorlab.session.simulate` run, and
the recorder that writes them from the state machine's trials.

Manifest format ``motorlab-session/1`` (docs/recording.md, "Session manifest"): the compiled
:class:`~motorlab.protocol.SessionPlan` as ``schedule``, the learning criterion's outcome as
``criterion``, one entry per trial with its kind, block, position, systems and verdict.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from motorlab import __version__
from motorlab.errors import SessionError
from motorlab.protocol import Protocol, SessionPlan
from motorlab.recording import TrialRecord
from motorlab.recording.trialmeta import (
    SystemParams,
    TrialMeta,
    trial_meta_from_dict,
    trial_meta_to_dict,
)
from motorlab.session.machine import CompletedTrial
from motorlab.session.recorder import SessionRecorder, utc_now
from motorlab.session.trial import TrialData, TrialSpec

MANIFEST_FORMAT = "motorlab-session/1"


def recorded_plan(manifest: Mapping, where) -> SessionPlan:
    """The schedule a seating's session manifest records.

    Raises
    ------
    SessionError
        One line naming ``where``: no schedule, or a malformed one.
    """
    try:
        return SessionPlan.from_dict(manifest["schedule"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SessionError(
            f"{where}: schedule: expected the schedule motorlab compiled, found a malformed "
            f"one ({type(exc).__name__}: {exc})"
        ) from None


@dataclass(frozen=True)
class SeatingKind:
    """A seating's session: ``method`` (the engine's integration method) and ``extra`` (kept
    in the manifest as given) are the session's own options."""

    method: str = "exact"
    extra: Mapping | None = field(default=None, compare=False)

    manifest_format: ClassVar[str] = MANIFEST_FORMAT
    manifest_title: ClassVar[str] = "motorlab session manifest"
    entry_shape: ClassVar[Mapping[str, type]] = {"kind": str, "systems": list}

    def session_label(self, plan: SessionPlan) -> str:
        return plan.seating

    def describe(self, plan: SessionPlan) -> str:
        return f"participant {plan.participant}, seating {plan.seating}"

    def new_manifest(self, protocol: Protocol, plan: SessionPlan, *, device: str, now: str) -> dict:
        return {
            "format": MANIFEST_FORMAT,
            "software_version": __version__,
            "protocol": {"name": protocol.name, "sha256": protocol.sha256},
            "participant": plan.participant,
            "seating": plan.seating,
            "device": device,
            "method": self.method,
            "created_utc": now,
            "updated_utc": now,
            "status": "in_progress",
            "schedule": plan.to_dict(),
            "criterion": None,
            "trials": [],
            "events": [{"utc": now, "type": "created"}],
            **({"extra": dict(self.extra)} if self.extra else {}),
        }

    def check_plan(self, manifest: dict, protocol: Protocol, plan: SessionPlan, where: Path):
        # The trials themselves are held against the schedule when the state machine replays
        # them (SessionMachine(completed=...)).
        recorded = recorded_plan(manifest, where)
        if recorded != plan:
            raise SessionError(
                f"{where}: the recorded schedule differs from this one (another --seed or "
                "participant?); resume with the same options the session was started with"
            )

    def trial_kind(self, entry: Mapping) -> str:
        return entry["kind"]

    def entry(
        self, metadata: Mapping, *, file: str, sha256: str, ticks: int, finished_utc: str
    ) -> dict:
        meta = trial_meta_from_dict(metadata, where=file)
        return {
            "run": meta.run,
            "kind": meta.kind,
            "block": meta.block,
            "position": meta.position,
            "systems": list(meta.system_names),
            "file": file,
            "sha256": sha256,
            "ticks": ticks,
            "frequency_hz": meta.frequency_hz,
            "verdict": meta.verdict,
            "within": meta.within,
            "started_utc": meta.started_utc or None,
            "finished_utc": finished_utc,
        }

    def participant_columns(self, protocol: Protocol, plan: SessionPlan, manifest: dict) -> dict:
        return {
            "seating_order": " ".join(plan.seating_order),
            "order_mode": plan.order_mode,
            "device": manifest["device"],
        }


class SeatingRecorder(SessionRecorder):
    """The :class:`SessionRecorder` of a seating, fed by the state machine's trials."""

    @classmethod
    def claim(  # type: ignore[override]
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
    ) -> SeatingRecorder:
        """:meth:`SessionRecorder.claim` for a seating; ``method`` and ``extra`` go into a new
        session's manifest."""
        return super().claim(
            study, protocol, plan, kind=SeatingKind(method=method, extra=extra), device=device,
            resume=resume, force=force, register_participant=register_participant, clock=clock,
        )  # fmt: skip

    def completed_trials(self) -> list[CompletedTrial]:
        """The trials already recorded, for :class:`~motorlab.session.machine.SessionMachine`."""
        return [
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
            for t in self.manifest["trials"]
        ]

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
                "schedule.json": self._schedule_json,
            },
        )
        return self.record_trial(record, run=spec.run, trial_kind=spec.kind)

    @functools.cached_property
    def _schedule_json(self) -> bytes:
        """Every trial file's ``schedule.json`` attachment: the session's plan, encoded once
        (``json.dumps`` with an indent is the pure-Python encoder, and the plan is fixed)."""
        return json.dumps(self.plan.to_dict(), indent=1).encode("utf-8")

    def finish(self, criterion: dict, *, status: str = "complete") -> None:
        """Write the session's status and the learning criterion's outcome."""
        self.end(status, criterion=criterion)
