"""A simulated tracking study: one session per participant, written by motorlab's one recorder,
and ``truth.csv``: the simulated tracker's true frequency response at every excited frequency of
every trial.

Each participant is a :class:`~motorlab.tasks.tracking.tracker.Tracker` drawn around the
``simulate --params`` population, seeded by the protocol's seed, the participant id and the
user's seed; each trial's target phases and motor noise have their own streams, so a resumed
session replays what it would have run.  Sessions are claimed, locked, resumed and listed in
``participants.tsv`` by :class:`motorlab.session.recorder.SessionRecorder`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from motorlab.errors import SessionError, UsageError
from motorlab.tasks.tracking.layout import LAYOUT, PHASE_ANALYSED, PHASE_LEAD_IN
from motorlab.tasks.tracking.tracker import TrackerParams

MANIFEST_FORMAT = "motorlab-tracking-session/1"
SESSION = "tracking"
KIND = "track"
DEVICE = "sim:tracker"
#: Columns of ``truth.csv``: one row per trial and excited frequency.  ``axis`` is the target
#: axis the frequency drives; ``true_{re,im}_{x,y}`` the complex response of the hand's x and
#: y to it (one column of the gain matrix); ``true_angle_deg`` the rotation angle of the true
#: gain matrix of the frequency's pair (planar targets).
TRUTH_COLUMNS = ("participant", "run", "phase", "index_in_phase", "plant", "axis", "pair",
                 "frequency_hz", "true_re_x", "true_im_x", "true_re_y", "true_im_y",
                 "true_angle_deg", "crossover_rad_s", "delay_s", "feedforward_gain",
                 "compensation_deg")  # fmt: skip


@dataclass(frozen=True)
class TrackTrial:
    phase: str
    index_in_phase: int
    plant: dict


@dataclass(frozen=True)
class TrackingPlan:
    """One participant's trials, in order (the same for every participant)."""

    participant: str
    seed: int
    trials: tuple[TrackTrial, ...]
    task: ClassVar[str] = "tracking"

    def to_dict(self) -> dict:
        return {"participant": self.participant, "seed": self.seed,
                "trials": [dataclasses.asdict(t) for t in self.trials]}  # fmt: skip


def plan_session(protocol, participant: str, *, seed: int = 0) -> TrackingPlan:
    trials = tuple(
        TrackTrial(phase.name, k, phase.plant.model_dump())
        for phase in protocol.phases
        for k in range(1, phase.trials + 1)
    )
    return TrackingPlan(participant, seed, trials)


@dataclass(frozen=True)
class TrackingSessionKind:
    """A tracking session for :class:`motorlab.session.recorder.SessionRecorder`."""

    params: TrackerParams | None
    manifest_format: ClassVar[str] = MANIFEST_FORMAT
    manifest_title: ClassVar[str] = "tracking session manifest"
    entry_shape: ClassVar[Mapping[str, type]] = {"phase": str, "rms_error_m": float}

    def session_label(self, plan: TrackingPlan) -> str:
        return SESSION

    def describe(self, plan: TrackingPlan) -> str:
        return f"participant {plan.participant}, tracking session"

    def new_manifest(self, protocol, plan: TrackingPlan, *, device: str, now: str) -> dict:
        from motorlab import __version__

        return {
            "format": MANIFEST_FORMAT, "software_version": __version__, "task": "tracking",
            "protocol": {"name": protocol.name, "sha256": protocol.sha256},
            "participant": plan.participant, "session": SESSION, "device": device,
            "seed": plan.seed,
            "model_params": None if self.params is None else dataclasses.asdict(self.params),
            "created_utc": now, "updated_utc": now, "status": "in_progress",
            "schedule": plan.to_dict(), "trials": [], "events": [{"utc": now, "type": "created"}],
        }  # fmt: skip

    def check_plan(self, manifest: dict, protocol, plan: TrackingPlan, where: Path) -> None:
        if manifest.get("seed") != plan.seed or manifest.get("schedule") != plan.to_dict():
            raise SessionError(f"{where}: recorded with another seed or schedule; resume with "
                               "the options the session was started with")  # fmt: skip
        mine = None if self.params is None else dataclasses.asdict(self.params)
        if manifest.get("model_params") != mine:
            raise SessionError(f"{where}: simulated with other tracker parameters")

    def trial_kind(self, entry: Mapping) -> str:
        return KIND

    def entry(self, metadata: Mapping, *, file: str, sha256: str, ticks: int,
              finished_utc: str) -> dict:  # fmt: skip
        return {"run": int(metadata["run"]), "file": file, "sha256": sha256,
                "phase": str(metadata["phase"]), "rms_error_m": float(metadata["rms_error_m"]),
                "ticks": ticks, "finished_utc": finished_utc}  # fmt: skip

    def participant_columns(self, protocol, plan: TrackingPlan, manifest: dict) -> dict:
        return {"session": SESSION, "device": manifest["device"], "protocol": protocol.name}


@dataclass(frozen=True)
class TrackingSessionResult:
    participant: str
    status: str
    trials: int
    simulated_s: float


@dataclass(frozen=True)
class TrackingStudyPlan:
    participants: tuple[str, ...]
    trials: int

    def describe(self) -> str:
        return f"{len(self.participants)} participants x {self.trials} tracking trials"


def trial_metadata(protocol, *, participant: str, run: int, trial: TrackTrial, comps,
                   device: str, paced: bool) -> dict:  # fmt: skip
    """What every tracking trial file's metadata holds (simulated or live)."""
    return {
        "participant": participant, "session": SESSION, "run": run, "kind": KIND,
        "rate_hz": protocol.rates.haptic_hz, "protocol": protocol.name,
        "protocol_sha256": protocol.sha256, "device": device, "paced": paced,
        "phase": trial.phase, "index_in_phase": trial.index_in_phase, "plant": trial.plant,
        "lead_in_s": protocol.target.lead_in_s, "period_s": protocol.target.period_s,
        "x_frequencies_hz": comps.x_hz.tolist(), "x_amplitudes_m": comps.x_m.tolist(),
        "x_phases_rad": comps.x_rad.tolist(), "y_frequencies_hz": comps.y_hz.tolist(),
        "y_amplitudes_m": comps.y_m.tolist(), "y_phases_rad": comps.y_rad.tolist(),
    }  # fmt: skip


def trial_rows(protocol, target_x, target_y, out: Mapping[str, np.ndarray]) -> np.ndarray:
    """The rows of the task's sample layout from a trial's signals."""
    n = len(target_x)
    rows = np.zeros(n, dtype=LAYOUT.dtype)
    rate = protocol.rates.haptic_hz
    rows["t_s"] = np.arange(n) / rate
    rows["target_x_m"], rows["target_y_m"] = target_x, target_y
    for axis in ("x", "y"):
        rows[f"hand_{axis}_m"] = out[f"hand_{axis}"]
        rows[f"hand_v{axis}_m_s"] = np.diff(out[f"hand_{axis}"], prepend=0.0) * rate
        rows[f"cursor_{axis}_m"] = out[f"cursor_{axis}"]
        rows[f"render_{axis}_n"] = out[f"render_{axis}"]
        rows[f"force_{axis}_n"] = out[f"force_{axis}"]
    rows["envelope"] = out["envelope"]
    lead = round(protocol.target.lead_in_s * protocol.rates.haptic_hz)
    rows["phase"] = np.where(np.arange(n) < lead, PHASE_LEAD_IN, PHASE_ANALYSED)
    return rows


def rms_error_m(protocol, rows: np.ndarray) -> float:
    """RMS distance of cursor from target over the analysed part (the feedback after a trial)."""
    a = rows[rows["phase"] == PHASE_ANALYSED]
    return float(np.sqrt(np.mean((a["target_x_m"] - a["cursor_x_m"]) ** 2
                                 + (a["target_y_m"] - a["cursor_y_m"]) ** 2)))  # fmt: skip


def truth_rows(tracker, protocol, plant, compensation_deg: float, comps, base: dict) -> list[dict]:
    """``truth.csv`` rows of one trial: the true response at each excited frequency."""
    from motorlab.tasks.tracking.measures import matrix_angle_deg
    from motorlab.tasks.tracking.tracker import true_response

    rows = []
    hx = true_response(tracker, plant, compensation_deg, comps.x_hz)
    hy = true_response(tracker, plant, compensation_deg, comps.y_hz) if comps.y_hz.size else None
    for axis, freqs, h, col in (("x", comps.x_hz, hx, 0), ("y", comps.y_hz, hy, 1)):
        for k, f in enumerate(freqs):
            angle = math.nan
            if hy is not None:
                angle = matrix_angle_deg(np.column_stack([hx[k][:, 0], hy[k][:, 1]]))
            rows.append({**base, "axis": axis, "pair": k + 1, "frequency_hz": float(f),
                         "true_re_x": h[k][0, col].real, "true_im_x": h[k][0, col].imag,
                         "true_re_y": h[k][1, col].real, "true_im_y": h[k][1, col].imag,
                         "true_angle_deg": angle, "crossover_rad_s": tracker.crossover_rad_s,
                         "delay_s": tracker.delay_s, "feedforward_gain": tracker.feedforward_gain,
                         "compensation_deg": compensation_deg})  # fmt: skip
    return rows


def simulate_tracking_study(protocol_path, out, *, participants: int, seed: int = 0,
                            params: TrackerParams | None = None, resume: bool = False,
                            force: bool = False, progress=None, on_plan=None,
                            jobs=None) -> list[TrackingSessionResult]:  # fmt: skip
    """Simulate ``participants`` tracking sessions into the study folder ``out``.

    One process (``jobs`` is accepted and unused).  Ctrl-C stops between trials; every
    finished trial is on disk and ``resume`` completes the study.  A protocol with a mirror
    plant is refused: the simulated tracker adapts an existing controller (a rotation of it),
    and has no model of learning a new one de novo.
    """
    from motorlab.devices.simbase import stream_rng
    from motorlab.recording import TrialRecord
    from motorlab.session.recorder import SessionRecorder
    from motorlab.session.safety import SafetyGuard
    from motorlab.session.signals import Interrupted, StopSignals
    from motorlab.session.simulate import participant_ids, write_truth
    from motorlab.tasks import load_protocol
    from motorlab.tasks.tracking.signals import (
        components,
        plant_rotation_deg,
        target_path,
        trial_phases,
    )  # fmt: skip
    from motorlab.tasks.tracking.tracker import participant_tracker, track

    protocol = load_protocol(protocol_path, task="tracking")
    for phase in protocol.phases:
        if phase.plant.kind == "mirror":
            raise UsageError(f"simulate: phase '{phase.name}' has a mirror plant; the simulated "
                             "tracker adapts a rotation of its controller and does not learn "
                             "a mirrored one (run the protocol live)")  # fmt: skip
    kind_params = params
    params = params or TrackerParams()
    pids = participant_ids(participants)
    if on_plan is not None:
        on_plan(TrackingStudyPlan(tuple(pids), protocol.n_trials))
    rate = protocol.rates.haptic_hz
    plants = {p.name: p.plant for p in protocol.phases}
    results, truth, done, total = [], [], 0, len(pids) * protocol.n_trials
    out = Path(out)
    with StopSignals() as signals:
        for pid in pids:
            plan = plan_session(protocol, pid, seed=seed)
            recorder = SessionRecorder.claim(out, protocol, plan,
                                             kind=TrackingSessionKind(kind_params),
                                             device=DEVICE, resume=resume, force=force)  # fmt: skip
            with recorder:
                recorder.begin()
                tracker = participant_tracker(params, rate, stream_rng(protocol.seed, pid, seed,
                                                                       "tracker"))  # fmt: skip
                psi = 0.0
                guard = SafetyGuard(protocol.safety, rate) if protocol.uses_force else None
                for run, trial in enumerate(plan.trials, 1):
                    plant = plants[trial.phase]
                    trial_rng = stream_rng(protocol.seed, pid, seed, "trial", run)
                    comps = components(protocol, *trial_phases(protocol, trial_rng))
                    base = {"participant": pid, "run": run, "phase": trial.phase,
                            "index_in_phase": trial.index_in_phase, "plant": plant.kind}  # fmt: skip
                    truth += truth_rows(tracker, protocol, plant, psi, comps, base)
                    if run <= recorder.recorded:
                        psi = tracker.adapt(psi, plant_rotation_deg(plant))
                        done += 1
                        continue  # recorded before an interruption: its truth is replayed
                    if signals.received is not None:
                        recorder.end("interrupted")
                        write_truth(out / "truth.csv", truth, TRUTH_COLUMNS)
                        raise Interrupted(f"interrupted by {signals.received}: {len(results)} "
                                          f"of {len(pids)} sessions complete")  # fmt: skip
                    tx, ty = target_path(protocol, comps)
                    sig = track(tracker, protocol, plant, psi, tx, ty, trial_rng, guard=guard)
                    psi = tracker.adapt(psi, plant_rotation_deg(plant))
                    rows = trial_rows(protocol, tx, ty, sig)
                    meta = trial_metadata(protocol, participant=pid, run=run, trial=trial,
                                          comps=comps, device=DEVICE, paced=False)  # fmt: skip
                    meta["rms_error_m"] = rms_error_m(protocol, rows)
                    end_s = float(rows["t_s"][-1])
                    record = TrialRecord(
                        samples=rows,
                        events=[
                            {"t_s": 0.0, "type": "start"},
                            {"t_s": protocol.target.lead_in_s, "type": "analysed"},
                            {"t_s": end_s, "type": "end"},
                        ],
                        metadata=meta,
                        attachments={"protocol.yaml": protocol.source_text.encode()},
                        layout=LAYOUT,
                    )
                    recorder.record_trial(record, run=run, trial_kind=KIND)
                    done += 1
                    if progress is not None:
                        progress(done, total)
                recorder.end("complete")
            write_truth(out / "truth.csv", truth, TRUTH_COLUMNS)
            results.append(TrackingSessionResult(pid, "complete", protocol.n_trials,
                                                 protocol.n_trials * protocol.trial_s))  # fmt: skip
    return results
