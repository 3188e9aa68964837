"""Simulate a reaching study: one session per simulated participant, one MCAP per reach.

The files are those a real reaching study would hold, plus ``truth.csv``::

    STUDY/participants.tsv
    STUDY/truth.csv                                   the learner's state on every trial
    STUDY/sub-<id>/ses-reach/session.json             MANIFEST_FORMAT
    STUDY/sub-<id>/ses-reach/sub-<id>_ses-reach_run-<nnnn>_reach.mcap

Each participant is a :class:`~motorlab.tasks.reaching.learner.ReachingLearner` seeded by
the user's seed and the participant id; its schedule is
:func:`~motorlab.protocol.compile_reaching_schedule` with the same seed.  Every random draw
depends only on (seed, participant, trial), so the files do not depend on how many workers
ran, and a trial file carries no wall-clock time: the same command writes the same bytes.

A trial's timeline: the hand rests on the start for the protocol's ``hold_s`` plus the go
delay (``go_delay_s``, or a uniform draw from ``go_delay_range_s`` keyed by participant and
run), then the learner's reach starts at the go cue.  Phase codes are HOLD before the go cue
and MOVEMENT from it (the learner makes no return movement, so RETURN and RAMP_DOWN do not
occur); state codes are WAITING before the go cue, GO until the cursor leaves the start
circle, then MOVING or IN_TARGET (cursor within the target circle) per sample, and TIMEOUT
for samples later than ``max_movement_s`` after the go cue with the cursor outside the target.

Ctrl-C or SIGTERM stops between trials as in :mod:`motorlab.session.simulate`: finished trials
are kept, their sessions are marked ``interrupted``, and ``resume=True`` completes them (the
learner replays the recorded trials without writing, so its state is the one it had).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np

from motorlab import __version__
from motorlab.devices.simbase import stream_rng
from motorlab.errors import DataExistsError, SessionError
from motorlab.recording import (
    StudyLayout,
    TrialRecord,
    encode_trial,
    update_participant,
)
from motorlab.recording.size import human_bytes
from motorlab.session.recorder import SessionRecorder, set_aside_session
from motorlab.session.signals import Interrupted

# The worker plumbing of the resonance simulation: its pool, whose workers ignore the
# signals the parent answers and see its stop event, and the in-process stand-in.
from motorlab.session.simulate import participant_ids, session_results
from motorlab.session.simulate import stopping as _stopping
from motorlab.session.simulate import write_truth as _write_truth
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.layout import LAYOUT, REACH_SAMPLE_DTYPE, ReachPhase, ReachState
from motorlab.tasks.reaching.learner import (
    ReachingLearner,
    ReachingLearnerParams,
    ReachResult,
    exposure_perturbation,
    scripted_outcome,
    target_position_m,
)
from motorlab.tasks.reaching.protocol import ReachingProtocol
from motorlab.tasks.reaching.schedule import ReachingPlan, ReachTrial, compile_reaching_schedule

MANIFEST_FORMAT = "motorlab-reach-session/1"
#: The session label of every reaching session (``ses-reach``) and the trial files' kind.
SESSION = "reach"
KIND = "reach"
DEVICE = "sim:reaching"
#: Columns of ``truth.csv``, in order: one row per trial.  ``run`` is the trial file's run
#: number and ``trial`` the learner's trial count (equal here: both 1-based over the session);
#: ``perturbation`` is ``f`` in units of the exposure, ``catch`` is empty on ordinary trials.
TRUTH_COLUMNS = (
    "participant",
    "run",
    "trial",
    "phase",
    "phase_kind",
    "index_in_phase",
    "direction_deg",
    "rendered",
    "catch",
    "perturbation",
    "clamped",
    "error",
    "x_fast",
    "x_slow",
    "x",
)
#: Bytes of a reaching trial file besides its attachments (13 sample fields in compressed
#: chunks, no timing channel), fitted on simulated trials of the shipped curl (1 kHz) and
#: rotation (500 Hz) protocols: the reach's noisy ticks hardly compress, the hold's ticks at
#: rest do, and each file has its metadata, index and summary.  The attachments come on top
#: (their own length: the schedule is about half of a file).
#: ``tests/reaching/test_simulate_reaching.py`` holds the estimate against written files.
BYTES_PER_MOVING_TICK = 92
BYTES_PER_RESTING_TICK = 20
BYTES_PER_FILE = 6000


@dataclass(frozen=True)
class ReachSessionResult:
    """One simulated reaching session.

    ``status`` is ``complete``, ``interrupted`` (resumable) or ``skipped`` (already complete on
    disk, untouched); ``trials``, ``ticks`` and ``simulated_s`` count the trials written by this
    run; ``truth`` holds the truth rows of every trial the session has on disk.
    """

    participant: str
    trials: int
    ticks: int
    simulated_s: float
    truth: tuple[dict, ...]
    status: str = "complete"


@dataclass(frozen=True)
class ReachStudyPlan:
    """What :func:`simulate_reaching_study` is about to write: sessions (participant ids),
    trials, ticks and the expected size of the trial files in bytes."""

    sessions: tuple[str, ...]
    trials: int
    ticks: int
    bytes: int

    def describe(self) -> str:
        """``3 sessions, 1296 trials, about 52 MB``."""
        return (
            f"{len(self.sessions)} sessions, {self.trials} trials, about {human_bytes(self.bytes)}"
        )


# ------------------------------------------------------------------------------ one trial


def go_delay_s(protocol: ReachingProtocol, participant: str, seed: int, run: int) -> float:
    low, high = protocol.timing.go_delay_bounds_s
    if low == high:
        return float(low)
    return float(stream_rng(seed, participant, "go-delay", run).uniform(low, high))


def _hold_ticks(protocol: ReachingProtocol, go_delay_s: float) -> int:
    return round((protocol.timing.hold_s + go_delay_s) * protocol.rates.haptic_hz)


def reach_samples(
    protocol: ReachingProtocol, result: ReachResult, *, go_delay_s: float
) -> tuple[np.ndarray, list[dict]]:
    """The :data:`REACH_SAMPLE_DTYPE` rows and the events of one simulated trial.

    The hold before the go cue has the hand at rest on the start (zero velocity, so zero field
    and channel force); the learner's samples follow unchanged.  ``force_*`` (commanded) and
    ``field_*`` (formula) are both the learner's force: a simulated device applies no limits.
    A reach whose cursor is not in the target ``max_movement_s`` after the go cue times out as
    a live one does: a ``timeout`` event at the first late tick, where the samples end.
    """
    rate = float(protocol.rates.haptic_hz)
    n_hold = _hold_ticks(protocol, go_delay_s)
    n = n_hold + len(result.t_s)
    s = np.zeros(n, dtype=REACH_SAMPLE_DTYPE)
    s["t_s"] = np.arange(n) / rate
    hand = np.vstack([np.broadcast_to(result.start_m, (n_hold, 2)), result.hand_m])
    cursor = np.vstack([np.broadcast_to(result.start_m, (n_hold, 2)), result.cursor_m])
    s["x_m"][:], s["y_m"][:] = hand.T
    s["vx_m_s"][n_hold:], s["vy_m_s"][n_hold:] = result.velocity_m_s.T
    s["cursor_x_m"][:], s["cursor_y_m"][:] = cursor.T
    s["force_x_n"][n_hold:], s["force_y_n"][n_hold:] = result.force_n.T
    s["field_x_n"][n_hold:], s["field_y_n"][n_hold:] = result.force_n.T
    s["envelope"] = np.nan  # no safety guard acts on a simulated learner: not recorded
    s["phase"][:n_hold] = ReachPhase.HOLD
    s["phase"][n_hold:] = ReachPhase.MOVEMENT

    targets = protocol.targets
    from_start = np.hypot(*(cursor - result.start_m).T)
    from_target = np.hypot(*(cursor - result.target_m).T)
    after_go = np.arange(n) >= n_hold
    left = after_go & (from_start > targets.start_radius_m)
    left_at = int(np.argmax(left)) if left.any() else n
    moved = np.arange(n) >= left_at
    inside = moved & (from_target <= targets.target_radius_m)
    late = s["t_s"] - n_hold / rate > protocol.timing.max_movement_s
    state = np.full(n, ReachState.WAITING, dtype=np.uint8)
    state[after_go] = ReachState.GO
    state[moved] = ReachState.MOVING
    state[inside] = ReachState.IN_TARGET
    state[moved & late & ~inside] = ReachState.TIMEOUT
    s["state"] = state

    t_go = float(s["t_s"][n_hold]) if n_hold < n else float(s["t_s"][-1])
    events: list[dict] = [
        {"t_s": 0.0, "type": "start"},
        {"t_s": t_go, "type": "go", "target_m": [float(v) for v in result.target_m]},
    ]
    late_at = n_hold + round(protocol.timing.max_movement_s * rate) + 1
    if late_at < n and not inside[:late_at].any():
        # the live loop's timeout: TIMEOUT from the first late tick, and the trial ends there
        s, inside = s[: late_at + 1], inside[: late_at + 1]
        s["state"][late_at] = ReachState.TIMEOUT
        events.append({"t_s": float(s["t_s"][late_at]), "type": "timeout"})
    end: dict = {"t_s": float(s["t_s"][-1]), "type": "end"}
    if inside.any():
        first = int(np.argmax(inside))
        end["in_target_s"] = float(s["t_s"][first])
        end["movement_s"] = float(s["t_s"][first]) - t_go
    events.append(end)
    return s, events


def _perturbation_json(trial: ReachTrial) -> dict:
    p = trial.perturbation
    out: dict = {"kind": p.kind}
    if p.kind == "curl":
        out["B_n_s_per_m"] = [list(row) for row in p.B_n_s_per_m]  # type: ignore[union-attr]
    elif p.kind == "rotation":
        out["angle_deg"] = p.angle_deg
    return out


def trial_metadata(
    protocol: ReachingProtocol,
    plan: ReachingPlan,
    trial: ReachTrial,
    *,
    start_m,
    target_m,
    run: int,
    go_delay_s: float,
    device: str = DEVICE,
) -> dict:
    """The metadata of one reaching trial file, simulated or live (keys: docs/reaching.md,
    "Simulated studies"); ``start_m`` and ``target_m`` are the reach's ends, m."""
    exposure = exposure_perturbation(plan.trials)
    channel = None
    if trial.channel is not None:
        channel = {
            "stiffness_n_per_m": trial.channel.stiffness_n_per_m,
            "damping_n_s_per_m": trial.channel.damping_n_s_per_m,
        }
    return {
        "task": "reaching",
        "participant": plan.participant,
        "session": SESSION,
        "kind": KIND,
        "run": run,
        "phase": trial.phase,
        "phase_kind": trial.phase_kind,
        "index_in_phase": trial.index_in_phase,
        "direction_deg": trial.direction_deg,
        "start_m": [float(v) for v in start_m],
        "target_m": [float(v) for v in target_m],
        "perturbation": _perturbation_json(trial),
        "rendered": trial.rendered,
        "catch": trial.catch,
        "channel": channel,
        "exposure_B_n_s_per_m": (
            [list(r) for r in exposure.B_n_s_per_m]  # type: ignore[union-attr]
            if exposure is not None and exposure.kind == "curl"
            else None
        ),
        "exposure_angle_deg": (
            exposure.angle_deg if exposure is not None and exposure.kind == "rotation" else None
        ),
        "go_delay_s": go_delay_s,
        "rate_hz": float(protocol.rates.haptic_hz),
        "device": device,
        "seed": plan.seed,
        "protocol": protocol.name,
        "protocol_sha256": protocol.sha256,
        "software_version": __version__,
    }


def truth_row(trial: ReachTrial, result: ReachResult, *, run: int) -> dict:
    """One ``truth.csv`` row (:data:`TRUTH_COLUMNS`): the learner's truth and the trial."""
    return {
        **result.truth_row(),
        "run": run,
        "phase_kind": trial.phase_kind,
        "index_in_phase": trial.index_in_phase,
        "direction_deg": trial.direction_deg,
        "rendered": trial.rendered,
        "catch": trial.catch or "",
        "perturbation": result.perturbation,
        "clamped": result.clamped,
        "error": result.error,
    }


# -------------------------------------------------------------------------- one session


@dataclass(frozen=True)
class ReachSessionKind:
    """A reaching session, simulated or live, for :class:`~motorlab.session.recorder.SessionRecorder`.

    ``params`` is the simulated learner's (None for a live session, whose manifest has no
    ``model_params``); a resume refuses a session simulated with other parameters.
    """

    params: ReachingLearnerParams | None = None

    manifest_format: ClassVar[str] = MANIFEST_FORMAT
    manifest_title: ClassVar[str] = "reaching session manifest"
    entry_shape: ClassVar[Mapping[str, type]] = {}

    def session_label(self, plan: ReachingPlan) -> str:
        return SESSION

    def describe(self, plan: ReachingPlan) -> str:
        return f"participant {plan.participant}, reaching session"

    def new_manifest(self, protocol, plan: ReachingPlan, *, device: str, now: str) -> dict:
        exposure = exposure_perturbation(plan.trials)
        manifest = {
            "format": MANIFEST_FORMAT,
            "software_version": __version__,
            "task": "reaching",
            "protocol": {"name": protocol.name, "sha256": protocol.sha256},
            "participant": plan.participant,
            "session": SESSION,
            "device": device,
            "seed": plan.seed,
            "rate_hz": float(protocol.rates.haptic_hz),
            "model_params": None if self.params is None else dataclasses.asdict(self.params),
            "exposure": None if exposure is None else dataclasses.asdict(exposure),
            "created_utc": now,
            "updated_utc": now,
            "status": "in_progress",
            "n_trials": len(plan.trials),
            "schedule": plan.to_dict(),
            "trials": [],
            "events": [{"utc": now, "type": "created"}],
        }
        if self.params is None:
            del manifest["model_params"]
        return manifest

    def check_plan(self, manifest: dict, protocol, plan: ReachingPlan, where: Path) -> None:
        """Refuse a session recorded for another participant, seed, learner or schedule."""
        if manifest.get("participant") != plan.participant:
            raise SessionError(
                f"{where}: participant {manifest.get('participant')!r}, expected "
                f"{plan.participant!r}"
            )
        if manifest.get("seed") != plan.seed:
            raise SessionError(
                f"{where}: recorded with seed {manifest.get('seed')!r}, not {plan.seed}; resume "
                "with the seed the session was started with"
            )
        if self.params is not None and manifest.get("model_params") != json.loads(
            json.dumps(dataclasses.asdict(self.params))
        ):
            raise SessionError(
                f"{where}: simulated with other participant-model parameters; resume with the "
                "parameters the simulation was started with"
            )
        trials = manifest["trials"]
        if len(trials) > len(plan.trials):
            raise SessionError(
                f"{where}: trials: expected a list of at most {len(plan.trials)} entries"
            )
        for i, (entry, trial) in enumerate(zip(trials, plan.trials, strict=False)):
            if _planned_fields(entry) != _planned_fields(trial_entry(trial, i + 1)):
                raise SessionError(
                    f"{where}: trials[{i}]: not run {i + 1} of this schedule ({trial.phase} "
                    f"#{trial.index_in_phase} at {trial.direction_deg:g} deg); resume with the "
                    "options the session was started with"
                )

    def trial_kind(self, entry: Mapping) -> str:
        return KIND

    def entry(
        self, metadata: Mapping, *, file: str, sha256: str, ticks: int, finished_utc: str
    ) -> dict:
        return {**{k: metadata.get(k) for k in _PLANNED}, "file": file, "sha256": sha256,
                "ticks": ticks}  # fmt: skip

    def participant_columns(self, protocol, plan: ReachingPlan, manifest: dict) -> dict:
        return {"session": SESSION, "device": manifest["device"], "protocol": protocol.name}


_PLANNED = ("run", "phase", "phase_kind", "index_in_phase", "direction_deg", "catch")


def _planned_fields(entry: dict) -> tuple:
    return tuple(entry.get(k) for k in _PLANNED)


def trial_entry(trial: ReachTrial, run: int) -> dict:
    """The planned fields of run ``run``'s manifest entry."""
    return {
        "run": run,
        "phase": trial.phase,
        "phase_kind": trial.phase_kind,
        "index_in_phase": trial.index_in_phase,
        "direction_deg": trial.direction_deg,
        "catch": trial.catch,
    }


#: A scripted timeout's reach lasts this many times ``max_movement_s``: its cursor is still
#: outside the target at the time-out (the minimum-jerk path covers half its way by half its
#: duration).
TIMEOUT_DURATION_FACTOR = 3.0


def no_start_event(protocol: ReachingProtocol, trial: ReachTrial, run: int) -> dict:
    """The manifest's ``trial_dropped`` event of a simulated no-start: the live session's
    (:func:`~motorlab.session.live.dropped_event`, with the reach's planned fields), for an
    attempt whose hand never came to the start (the loop gave up at once: no ticks)."""
    from motorlab.recording.model import empty_timing
    from motorlab.session.live import dropped_event
    from motorlab.session.trial import TrialData
    from motorlab.tasks.reaching.layout import empty_reach_samples
    from motorlab.tasks.reaching.trial import MAX_WAIT_S

    data = TrialData(samples=empty_reach_samples(0), timing=empty_timing(0),
                     events=[{"t_s": MAX_WAIT_S, "type": "no_start"}], aborted=False)  # fmt: skip
    fields = {k: v for k, v in trial_entry(trial, run).items() if k != "run"}
    return dropped_event(run, "no_start", data, **fields)


def _simulate_session(args: tuple) -> ReachSessionResult | None:
    """Run (or resume, or only replay when complete) one participant's session."""
    protocol_path, study, participant, seed, params, on_trial = args
    if _stopping():
        return None
    protocol = load_protocol(protocol_path, task="reaching")
    plan = compile_reaching_schedule(protocol, participant, seed=seed)
    # The study's own resume or force was decided above: a session on disk is continued.
    recorder = SessionRecorder.claim(
        study, protocol, plan, kind=ReachSessionKind(params), device=DEVICE, resume=True,
        register_participant=False,
    )  # fmt: skip
    with recorder:
        complete = recorder.resuming and recorder.manifest.get("status") == "complete"
        return _run(protocol, plan, params, recorder, complete, on_trial)


def _run(protocol, plan, params, recorder: SessionRecorder, complete, on_trial):
    """The session's trials; a complete session is only replayed (nothing written).  The
    claimed session is begun (its manifest written) once the trials adopted after a crash
    are known to be this simulation's."""
    participant = plan.participant
    learner = ReachingLearner(
        params, participant=participant, seed=plan.seed, exposure=exposure_perturbation(plan.trials)
    )
    rate = float(protocol.rates.haptic_hz)
    distance = protocol.targets.distance_m
    recorded = recorder.recorded
    adopted = set(recorder.adopted)
    attached = attachments(protocol, plan)
    truth: list[dict] = []
    written = ticks = 0
    status = "complete"
    noted = {e.get("run") for e in recorder.manifest.get("events", ())
             if e.get("type") == "trial_dropped"}  # fmt: skip
    for run, trial in enumerate(plan.trials, start=1):
        if run > recorded and not complete and _stopping():
            status = "interrupted"
            break
        start = np.zeros(2)
        target = target_position_m(trial.direction_deg, distance, start)
        scripted = scripted_outcome(params, plan.seed, participant, run)
        if scripted == "no_start" and run > recorded and not complete and run not in noted:
            # A live no-start's path: the session drops the attempt, notes it, runs it again.
            if not recorder.begun:
                recorder.begin()
            recorder.note(no_start_event(protocol, trial, run))
        duration = None
        if scripted == "timeout":
            duration = TIMEOUT_DURATION_FACTOR * protocol.timing.max_movement_s
        # Every trial is reached, recorded or not: the learner's state must be the one it had.
        result = learner.reach(trial, start_m=start, target_m=target, rate_hz=rate,
                               duration_s=duration)  # fmt: skip
        truth.append(truth_row(trial, result, run=run))
        if on_trial is not None:
            on_trial()
        if (run <= recorded and run not in adopted) or complete:
            continue
        go_delay = go_delay_s(protocol, participant, plan.seed, run)
        samples, events = reach_samples(protocol, result, go_delay_s=go_delay)
        record = TrialRecord(
            samples=samples,
            events=events,
            metadata=trial_metadata(
                protocol,
                plan,
                trial,
                start_m=result.start_m,
                target_m=result.target_m,
                run=run,
                go_delay_s=go_delay,
            ),
            attachments=attached,
            layout=LAYOUT,
        )
        if run in adopted:
            # Linked into place just before a crash and adopted: the same inputs give the same
            # bytes, so it must be this trial's file.
            entry = recorder.manifest["trials"][run - 1]
            if hashlib.sha256(encode_trial(record)).hexdigest() != entry["sha256"]:
                raise SessionError(
                    f"{recorder.session_dir / entry['file']}: a trial file the manifest did not "
                    "list, and not the one this simulation writes; move it away before resuming"
                )
            continue
        if not recorder.begun:
            recorder.begin()
        recorder.record_trial(record, run=run, trial_kind=KIND)
        written += 1
        ticks += len(samples)
    if complete:
        return ReachSessionResult(participant, 0, 0, 0.0, tuple(truth), "skipped")
    if not recorder.begun:
        recorder.begin()
    if status == "interrupted":
        recorder.note({"type": "interrupted"})
    recorder.end(status)
    return ReachSessionResult(participant, written, ticks, ticks / rate, tuple(truth), status)


# ---------------------------------------------------------------------------- the study


def plan_reaching_study(
    protocol: ReachingProtocol,
    *,
    participants: int,
    seed: int = 0,
    params: ReachingLearnerParams | None = None,
) -> ReachStudyPlan:
    """The sessions, trials, ticks and expected bytes of a simulated reaching study."""
    params = params if params is not None else ReachingLearnerParams()
    ids = participant_ids(participants)
    moving = round((params.reach_duration_s + params.end_hold_s) * protocol.rates.haptic_hz) + 1
    trials = ticks = size = 0
    for pid in ids:
        plan = compile_reaching_schedule(protocol, pid, seed=seed)
        attached = sum(len(v) for v in attachments(protocol, plan).values())
        for run in range(1, len(plan.trials) + 1):
            resting = _hold_ticks(protocol, go_delay_s(protocol, pid, seed, run))
            ticks += resting + moving
            size += (
                attached
                + BYTES_PER_FILE
                + moving * BYTES_PER_MOVING_TICK
                + resting * BYTES_PER_RESTING_TICK
            )
        trials += len(plan.trials)
    return ReachStudyPlan(tuple(ids), trials, ticks, size)


def attachments(protocol: ReachingProtocol, plan: ReachingPlan) -> dict[str, bytes]:
    """The attachments of every trial file: the protocol as read.

    Not the schedule: it lists every reach (hundreds), and it would be half of each file.  The
    session's manifest holds it once (``schedule``), and the protocol with the trial's
    ``participant`` and ``seed`` rebuilds it (``compile_reaching_schedule``).
    """
    return {"protocol.yaml": protocol.source_text.encode("utf-8")}


def _has_content(study: Path) -> bool:
    return study.is_dir() and any(study.iterdir())


def simulate_reaching_study(
    protocol_path: str | Path,
    out: str | Path,
    *,
    participants: int,
    seed: int = 0,
    params: ReachingLearnerParams | None = None,
    jobs: int | None = None,
    resume: bool = False,
    force: bool = False,
    progress: Callable[[int, int], None] | None = None,
    on_plan: Callable[[ReachStudyPlan], None] | None = None,
) -> list[ReachSessionResult]:
    """Simulate ``participants`` reaching participants of a ``task: reaching`` protocol.

    Parameters
    ----------
    protocol_path
        A reaching protocol file.
    out
        Study folder.  An existing, non-empty one is refused unless ``resume`` or ``force``.
    participants
        How many participants (ids P01, P02, ...), one session ``ses-reach`` each.
    seed
        User seed (schedules, go delays and learners).
    params
        :class:`ReachingLearnerParams` (the defaults otherwise).
    jobs
        Worker processes across participants (default: one per core); the files do not
        depend on it.
    resume
        Complete interrupted sessions; complete ones are left untouched.
    force
        Replace the study's reaching sessions: every existing ``ses-reach`` folder moves to
        ``sub-<id>/.replaced/`` and ``truth.csv`` to ``.replaced/``; nothing is deleted.
    progress
        Called with (trials done, trials planned) as trials (one worker) or sessions (several
        workers) finish; trials already on disk count as done.
    on_plan
        Called with the :class:`ReachStudyPlan` once the inputs are checked, before writing.

    Returns
    -------
    list of ReachSessionResult
        One per participant, in participant order (those stopped before they began omitted).

    Raises
    ------
    DataExistsError
        ``out`` is not empty and neither ``resume`` nor ``force`` is given.
    SessionError
        Bad arguments, too little disk space, or a session that cannot be resumed.
    Interrupted
        SIGINT or SIGTERM arrived; finished trials are kept.
    """
    from motorlab.session.simulate import _free_bytes

    if resume and force:
        raise SessionError("resume and force exclude each other")
    if isinstance(participants, bool) or not isinstance(participants, int) or participants < 1:
        raise SessionError(f"participants: expected at least 1, found {participants!r}")
    params = params if params is not None else ReachingLearnerParams()
    protocol = load_protocol(protocol_path, task="reaching")
    study = Path(out)
    if study.exists() and not study.is_dir():
        raise SessionError(f"{study}: exists and is not a folder")
    if _has_content(study) and not (resume or force):
        raise DataExistsError(
            f"{study}: already holds files; simulate into a new folder (existing data is never "
            "overwritten), resume the simulation, or force a replacement (the old sessions are "
            "moved aside, not deleted)"
        )
    planned = plan_reaching_study(protocol, participants=participants, seed=seed, params=params)
    if not resume and _free_bytes(study) < planned.bytes:
        raise SessionError(
            f"{study}: the simulated study needs about {human_bytes(planned.bytes)} "
            f"({planned.describe()}) and its disk has {human_bytes(_free_bytes(study))} free"
        )
    layout = StudyLayout(study)
    if on_plan is not None:
        on_plan(planned)
    truth_path = study / "truth.csv"
    if force:
        for ref in layout.find_sessions():
            if ref.seating == SESSION:
                set_aside_session(layout, ref.participant, SESSION)
        if truth_path.exists():
            import time

            aside = study / ".replaced" / f"truth-{time.strftime('%Y%m%dT%H%M%S')}.csv"
            aside.parent.mkdir(parents=True, exist_ok=True)
            os.replace(truth_path, aside)
    study.mkdir(parents=True, exist_ok=True)
    truth = _read_truth(truth_path) if resume else {}
    ids = list(planned.sessions)
    jobs = max(1, jobs or os.cpu_count() or 1)
    in_process = jobs == 1 or len(ids) == 1
    done_trials = 0

    def one_trial() -> None:
        nonlocal done_trials
        done_trials += 1
        if progress is not None:
            progress(done_trials, planned.trials)

    tasks = [
        (str(protocol_path), str(study), pid, seed, params, one_trial if in_process else None)
        for pid in ids
    ]
    results: list[ReachSessionResult] = []
    with session_results(_simulate_session, tasks, 1 if in_process else jobs) as (
        mapped,
        signals,
    ):
        for result in mapped:
            if result is None:
                continue
            results.append(result)
            update_participant(
                layout.participants_path,
                result.participant,
                {"session": SESSION, "device": DEVICE, "protocol": protocol.name},
            )
            for row in result.truth:
                truth[(row["participant"], int(row["run"]))] = row
            write_truth(truth_path, [truth[k] for k in sorted(truth)])
            if not in_process:
                done_trials += len(result.truth)
                if progress is not None:
                    progress(min(done_trials, planned.trials), planned.trials)
    if signals.received is not None:
        done = sum(r.status in ("complete", "skipped") for r in results)
        raise Interrupted(
            f"interrupted by {signals.received}: {done} of {len(ids)} sessions complete"
        )
    return results


def _read_truth(path: Path) -> dict[tuple, dict]:
    if not path.exists():
        return {}
    with path.open(encoding="utf-8", newline="") as fh:
        return {(r["participant"], int(r["run"])): r for r in csv.DictReader(fh)}


def write_truth(path: Path, rows: Sequence[dict]) -> None:
    """``truth.csv`` (:data:`TRUTH_COLUMNS`), replaced atomically as sessions finish."""
    _write_truth(path, rows, TRUTH_COLUMNS)
