"""A simulated hold study: one session per participant, written by motorlab's one recorder.

Each participant is a :class:`~motorlab_hold.hand.HandParams` hand with its own learning rate,
seeded by the protocol's seed, the participant id and the user's seed.  Sessions are claimed,
locked, resumed (with every recorded file's SHA-256 checked, and a file linked just before a
crash adopted) and listed in ``participants.tsv`` by :class:`motorlab.session.recorder.
SessionRecorder`; this module says what a hold session's manifest holds (:class:`HoldSessionKind`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from motorlab.errors import SessionError
from motorlab_hold.hand import HandParams, hold_trial, learn, participant_rate
from motorlab_hold.layout import LAYOUT

MANIFEST_FORMAT = "motorlab-hold-session/1"
SESSION = "hold"
KIND = "hold"
DEVICE = "sim:hold"


@dataclass(frozen=True)
class HoldTrial:
    phase: str
    index_in_phase: int
    bias_force_n: float


@dataclass(frozen=True)
class HoldPlan:
    """One participant's trials, in order (the same for every participant)."""

    participant: str
    seed: int
    trials: tuple[HoldTrial, ...]
    task: ClassVar[str] = "hold"

    def to_dict(self) -> dict:
        return {"participant": self.participant, "seed": self.seed,
                "trials": [dataclasses.asdict(t) for t in self.trials]}  # fmt: skip


def plan_session(protocol, participant: str, *, seed: int = 0) -> HoldPlan:
    trials = tuple(
        HoldTrial(phase.name, k, phase.bias_force_n)
        for phase in protocol.phases
        for k in range(1, phase.trials + 1)
    )
    return HoldPlan(participant, seed, trials)


@dataclass(frozen=True)
class HoldSessionKind:
    """A hold session for :class:`motorlab.session.recorder.SessionRecorder`."""

    params: HandParams

    manifest_format: ClassVar[str] = MANIFEST_FORMAT
    manifest_title: ClassVar[str] = "hold session manifest"
    entry_shape: ClassVar[Mapping[str, type]] = {"phase": str, "bias_force_n": float}

    def session_label(self, plan: HoldPlan) -> str:
        return SESSION

    def describe(self, plan: HoldPlan) -> str:
        return f"participant {plan.participant}, hold session"

    def new_manifest(self, protocol, plan: HoldPlan, *, device: str, now: str) -> dict:
        from motorlab import __version__

        return {
            "format": MANIFEST_FORMAT,
            "software_version": __version__,
            "task": "hold",
            "protocol": {"name": protocol.name, "sha256": protocol.sha256},
            "participant": plan.participant,
            "session": SESSION,
            "device": device,
            "seed": plan.seed,
            "model_params": dataclasses.asdict(self.params),
            "created_utc": now,
            "updated_utc": now,
            "status": "in_progress",
            "schedule": plan.to_dict(),
            "trials": [],
            "events": [{"utc": now, "type": "created"}],
        }

    def check_plan(self, manifest: dict, protocol, plan: HoldPlan, where: Path) -> None:
        if manifest.get("seed") != plan.seed or manifest.get("schedule") != plan.to_dict():
            raise SessionError(f"{where}: recorded with another seed or schedule; resume with "
                               "the options the session was started with")  # fmt: skip
        if manifest.get("model_params") != dataclasses.asdict(self.params):
            raise SessionError(f"{where}: simulated with other hand parameters")

    def trial_kind(self, entry: Mapping) -> str:
        return KIND

    def entry(self, metadata: Mapping, *, file: str, sha256: str, ticks: int,
              finished_utc: str) -> dict:  # fmt: skip
        return {"run": int(metadata["run"]), "file": file, "sha256": sha256,
                "phase": str(metadata["phase"]), "bias_force_n": float(metadata["bias_force_n"]),
                "ticks": ticks, "finished_utc": finished_utc}  # fmt: skip

    def participant_columns(self, protocol, plan: HoldPlan, manifest: dict) -> dict:
        return {"session": SESSION, "device": manifest["device"], "protocol": protocol.name}


@dataclass(frozen=True)
class HoldSessionResult:
    participant: str
    status: str
    trials: int
    simulated_s: float


@dataclass(frozen=True)
class HoldStudyPlan:
    participants: tuple[str, ...]
    trials: int

    def describe(self) -> str:
        return f"{len(self.participants)} participants x {self.trials} hold trials"


def simulate_hold_study(protocol_path, out, *, participants: int, seed: int = 0,
                        params: HandParams | None = None, resume: bool = False,
                        force: bool = False, progress=None, on_plan=None,
                        jobs=None) -> list[HoldSessionResult]:  # fmt: skip
    """Simulate ``participants`` hold sessions into the study folder ``out``.

    One process (``jobs`` is accepted and unused: a hold study is small).  Ctrl-C stops between
    trials; every finished trial is on disk and ``resume`` completes the study.
    """
    import numpy as np

    from motorlab.devices.simbase import stream_rng
    from motorlab.recording import TrialRecord
    from motorlab.session.recorder import SessionRecorder
    from motorlab.session.signals import Interrupted, StopSignals
    from motorlab.session.simulate import participant_ids
    from motorlab.tasks import load_protocol

    protocol = load_protocol(protocol_path, task="hold")
    params = params or HandParams()
    pids = participant_ids(participants)
    if on_plan is not None:
        on_plan(HoldStudyPlan(tuple(pids), protocol.n_trials))
    rate = protocol.rates.haptic_hz
    results, done, total = [], 0, len(pids) * protocol.n_trials
    with StopSignals() as signals:
        for pid in pids:
            plan = plan_session(protocol, pid, seed=seed)
            recorder = SessionRecorder.claim(out, protocol, plan, kind=HoldSessionKind(params),
                                             device=DEVICE, resume=resume, force=force)  # fmt: skip
            with recorder:
                recorder.begin()
                rng = stream_rng(protocol.seed, pid, seed, "hold")
                rate_k = participant_rate(params, rng)
                compensation = 0.0
                for run, trial in enumerate(plan.trials, 1):
                    trial_rng = stream_rng(protocol.seed, pid, seed, "trial", run)
                    samples = hold_trial(protocol, trial.bias_force_n, compensation, params,
                                         trial_rng)  # fmt: skip
                    half = samples["x_m"][len(samples) // 2 :] - protocol.target.x_m
                    compensation = learn(compensation, float(np.mean(half)), rate_k, params)
                    done += 1
                    if run <= recorder.recorded:
                        continue  # recorded before an interruption: replayed, not rewritten
                    if signals.received is not None:
                        recorder.end("interrupted")
                        raise Interrupted(f"interrupted by {signals.received}: {len(results)} "
                                          f"of {len(pids)} sessions complete")  # fmt: skip
                    meta = {"participant": pid, "session": SESSION, "run": run,
                            "kind": KIND, "rate_hz": rate, "protocol": protocol.name,
                            "protocol_sha256": protocol.sha256, "device": DEVICE,
                            "paced": False, "phase": trial.phase,
                            "index_in_phase": trial.index_in_phase,
                            "bias_force_n": trial.bias_force_n,
                            "target_x_m": protocol.target.x_m}  # fmt: skip
                    end_s = float(samples["t_s"][-1])
                    record = TrialRecord(
                        samples=samples,
                        events=[{"t_s": 0.0, "type": "start"}, {"t_s": end_s, "type": "end"}],
                        metadata=meta,
                        attachments={"protocol.yaml": protocol.source_text.encode()},
                        layout=LAYOUT,
                    )
                    recorder.record_trial(record, run=run, trial_kind=KIND)
                    if progress is not None:
                        progress(done, total)
                recorder.end("complete")
            results.append(HoldSessionResult(pid, "complete", protocol.n_trials,
                                              protocol.n_trials * protocol.trial_duration_s))  # fmt: skip
    return results
