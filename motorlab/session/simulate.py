"""Run whole sessions with simulated participants as fast as the machine allows.

Produces exactly the files a real study would (one MCAP per trial, manifests,
``participants.tsv``), plus ``truth.csv`` for the phenomenological participant: the true L0,
Linf and tau of every trial, which the analysis must recover.

Ctrl-C or SIGTERM stops a simulation between trials: the worker processes ignore both signals
and are told through a shared event; every session they had started is left ``interrupted``
(its finished trials kept), ``participants.tsv`` lists every participant with a session on disk,
and :class:`~motorlab.session.signals.Interrupted` is raised.  ``resume=True`` then completes
the sessions that are not complete and leaves complete ones untouched.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
import shutil
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from motorlab._util import exit_with_parent
from motorlab.devices.registry import open_device
from motorlab.errors import SessionError
from motorlab.protocol import Protocol, SessionPlan, compile_schedule, load_protocol, seating_order
from motorlab.recording import StudyLayout, read_manifest, update_participant
from motorlab.recording.atomic import replace_file_atomic
from motorlab.recording.size import estimate_trial_bytes, human_bytes
from motorlab.recording.writer import FAST_ZSTD_LEVEL
from motorlab.session.constraint import YConstraint
from motorlab.session.machine import SessionMachine
from motorlab.session.recorder import LOCK_NAME, utc_now
from motorlab.session.safety import SafetyGuard
from motorlab.session.seating import SeatingRecorder, recorded_plan
from motorlab.session.signals import Interrupted, StopSignals, ignoring_signals
from motorlab.session.trial import run_trial

MODELS = {"phenomenological": "sim:phenomenological", "adaptive": "sim:adaptive"}
TRUTH_COLUMNS = ("participant", "seating", "run", "kind", "system", "l0_hz", "linf_hz", "tau_per_s")


@dataclass(frozen=True)
class SessionResult:
    """One simulated session: ``status`` is ``complete``, ``interrupted`` (resumable) or
    ``skipped`` (already complete on disk, left untouched by a resume); ``trials``, ``ticks``
    and ``truth`` count this run's trials only."""

    participant: str
    seating: str
    trials: int
    ticks: int
    simulated_s: float
    truth: tuple[dict, ...]
    criterion: dict
    status: str = "complete"


#: Set in each worker process by :func:`_init_worker`: the parent's "stop now" event.
_STOP = None


def _init_worker(stop, *, worker: bool = False) -> None:
    global _STOP
    _STOP = stop
    if worker:  # only the parent decides how to stop (started with both ignored, too)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


def _init_pool_worker(stop, parent_pid: int) -> None:
    exit_with_parent(parent_pid)
    _init_worker(stop, worker=True)


def stopping() -> bool:
    """True once the parent asked this worker (or the in-process run) to stop."""
    return _STOP is not None and _STOP.is_set()


class _SignalsStop:
    """The in-process stand-in for the shared event (jobs=1)."""

    def __init__(self, signals: StopSignals) -> None:
        self.signals = signals

    def is_set(self) -> bool:
        return self.signals.received is not None


@contextlib.contextmanager
def session_results(worker: Callable, tasks: Sequence, jobs: int) -> Iterator[tuple]:
    """``(results, signals)``: ``worker`` over ``tasks``, in order, while SIGINT and SIGTERM
    only ask it to stop.

    One job (or one task) runs in this process; more run in a process pool whose workers ignore
    both signals and see the parent's stop event (:func:`stopping`).  A worker that stopped
    before it began yields None.  The pool is shut down when the block ends; the caller reads
    ``signals.received`` and raises :class:`~motorlab.session.signals.Interrupted` after it.
    """
    pool = None
    with StopSignals() as signals:
        if jobs == 1 or len(tasks) <= 1:
            _init_worker(_SignalsStop(signals))
            mapped = map(worker, tasks)
        else:
            import multiprocessing as mp

            ctx = mp.get_context()
            stop = ctx.Event()
            signals.on_signal(stop.set)
            with ignoring_signals():  # the workers leave signals to this process
                pool = ProcessPoolExecutor(
                    max_workers=min(jobs, len(tasks)), mp_context=ctx,
                    initializer=_init_pool_worker, initargs=(stop, os.getpid()),
                )  # fmt: skip
                mapped = pool.map(worker, tasks)
        try:
            yield mapped, signals
        finally:
            _init_worker(None)
            if pool is not None:
                pool.shutdown(cancel_futures=True)


def run_session(
    protocol: Protocol,
    recorder: SeatingRecorder,
    device,
    *,
    device_name: str,
    method: str = "exact",
    on_trial: Callable[[SessionMachine, object], None] | None = None,
) -> SessionMachine:
    """Run a session's remaining trials back to back, recording each as it completes."""
    plan = recorder.plan
    machine = SessionMachine(protocol, plan, completed=recorder.completed_trials())
    settings = machine.seating.settings
    guard = SafetyGuard(settings.safety, machine.rate_hz)
    constraint = YConstraint(settings.y_constraint)
    while (spec := machine.next_trial()) is not None:
        started = utc_now()
        data = run_trial(spec, device, guard=guard, constraint=constraint, method=method)
        done = machine.complete(spec, data.samples["x1_m"])
        truth = device.truth if device.capabilities.has_truth else None
        extra = None
        if truth is not None:
            extra = {"sim_truth": {k: _json_safe(v) for k, v in truth.as_row().items()}}
        recorder.record(spec, data, done, device=device_name, started_utc=started, extra=extra)
        if on_trial is not None:
            on_trial(machine, data)
    recorder.finish(machine.criterion_outcome)
    return machine


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def participant_ids(n: int) -> list[str]:
    """``P01``, ``P02``, ... (enough digits for ``n``)."""
    width = max(2, len(str(n)))
    return [f"P{i:0{width}d}" for i in range(1, n + 1)]


def _simulate_session(args: tuple) -> SessionResult | None:
    """Run (or resume) one session; None when a stop was asked for before it began."""
    (protocol, study, participant, seating, model, seed, blocks, method, params, resume,
     recorded_params) = args  # fmt: skip
    if stopping():
        return None
    plan = compile_schedule(protocol, participant, seating, seed=seed, blocks=blocks)
    device_name = MODELS[model]
    device = open_device(device_name, participant=participant, seed=seed, params=params)
    # Sessions run in parallel, each with a fresh simulated participant: the learning trials of
    # the participant's earlier days count as practice for the phenomenological learning curve.
    if plan.day > 1 and device.capabilities.has_practice:
        learning = protocol.seating(seating).settings.learning
        device.learning_trials_done = (
            learning.trials_first_day + (plan.day - 2) * learning.trials_later_days
        )
    recorder = SeatingRecorder.open(
        study, protocol, plan, device=device_name, method=method, resume=resume,
        register_participant=False,
        extra=None if recorded_params is None else {"model_params": recorded_params},
    )  # fmt: skip
    recorder.zstd_level = FAST_ZSTD_LEVEL  # the same samples, half the time of level 3
    truth: list[dict] = []
    trials = 0
    ticks = 0
    simulated = 0.0

    def collect(machine, data):
        nonlocal trials, ticks, simulated
        trials += 1
        ticks += len(data.samples)
        simulated += len(data.samples) / machine.rate_hz
        t = device.truth if device.capabilities.has_truth else None
        if t is not None:
            spec = machine.completed[-1]
            truth.append(
                {**t.as_row(), "run": spec.run, "kind": spec.kind, "system": spec.systems[-1]}
            )
        if stopping():
            raise Interrupted("interrupted")

    status = "complete"
    with recorder:
        try:
            machine = run_session(
                protocol, recorder, device, device_name=device_name, method=method,
                on_trial=collect,
            )  # fmt: skip
            criterion = machine.criterion_outcome
        except Interrupted:
            status = "interrupted"
            criterion = recorder.manifest.get("criterion") or {}
            recorder.note({"type": "interrupted"})
            recorder.finish(criterion, status="interrupted")
        finally:
            device.close()
    return SessionResult(
        participant, seating, trials, ticks, simulated, tuple(truth), criterion, status
    )


@dataclass(frozen=True)
class StudyPlan:
    """What :func:`simulate_study` is about to write.

    ``sessions`` are (participant, seating) pairs; ``trials`` and ``ticks`` count the planned
    trials (learning extensions that the criterion may add are not known in advance);
    ``bytes`` is the expected size of the trial files.
    """

    sessions: tuple[tuple[str, str], ...]
    trials: int
    ticks: int
    bytes: int

    def describe(self) -> str:
        """``42 sessions, 4158 trials, about 2.0 GB``."""
        return (
            f"{len(self.sessions)} sessions, {self.trials} trials, about {human_bytes(self.bytes)}"
        )


def plan_study(
    protocol: Protocol,
    *,
    participants: int,
    seatings: Sequence[str] | None = None,
    seed: int = 0,
    blocks: int | None = None,
) -> StudyPlan:
    """The sessions, trials and expected size of a simulated study, before anything is written.

    Raises
    ------
    ProtocolError
        An unknown seating or an impossible schedule (e.g. ``blocks`` below 1).
    """
    wanted = list(seatings) if seatings else list(protocol.seating_ids)
    sessions, trials, ticks, size = [], 0, 0, 0
    for pid in participant_ids(participants):
        for seating in (s for s in seating_order(protocol, pid) if s in wanted):
            plan = compile_schedule(protocol, pid, seating, seed=seed, blocks=blocks)
            rate_hz = protocol.seating(seating).settings.rates.haptic_hz
            for spec in (*plan.learning, *plan.catch):
                n = round(spec.duration_s * rate_hz)
                trials, ticks, size = trials + 1, ticks + n, size + estimate_trial_bytes(n)
            sessions.append((pid, seating))
    return StudyPlan(tuple(sessions), trials, ticks, size)


def _free_bytes(folder: Path) -> int:
    probe = folder.absolute()
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    return shutil.disk_usage(probe).free


def simulate_study(
    protocol_path: str | Path,
    out: str | Path,
    *,
    participants: int,
    seatings: Sequence[str] | None = None,
    model: str = "phenomenological",
    seed: int = 0,
    blocks: int | None = None,
    method: str = "exact",
    jobs: int | None = None,
    params=None,
    resume: bool = False,
    progress: Callable[[SessionResult, int, int], None] | None = None,
    on_plan: Callable[[StudyPlan], None] | None = None,
) -> list[SessionResult]:
    """Simulate every session of ``participants`` simulated participants into study ``out``.

    Parameters
    ----------
    protocol_path
        Protocol file.
    out
        Study folder (created; existing sessions are never overwritten).
    participants
        How many participants (ids P01, P02, ...).
    seatings
        Seating ids (default: all).
    model
        ``phenomenological`` (known frequency path; writes ``truth.csv``) or ``adaptive``.
    seed
        User seed (schedules and participants).
    blocks
        Catch blocks per session, overriding the protocol (shorter demos).
    jobs
        Worker processes (default: one per core).
    params
        Parameters of the simulated participant model (``PhenomenologicalParams`` or
        ``AdaptiveParams``); the model's defaults otherwise.
    on_plan
        Called with the :class:`StudyPlan` once the study is checked, before anything is
        written (e.g. to tell the user how big it will be).
    resume
        Complete a simulation that was interrupted: sessions already complete are skipped
        (their files untouched), the others are resumed or started.  Every session on disk
        must have been simulated under the same protocol file, model, seed, catch blocks and
        (where its manifest records them) model parameters
        (:func:`check_recorded_session`); this is checked before anything is written.
        Without it, an existing session is an error.

    Returns
    -------
    list of SessionResult
        One per session, in (participant, seating order) order.

    Raises
    ------
    SessionError
        ``jobs`` below 1, ``out`` not a folder, an existing session in ``out`` (without
        ``resume``; with it, one of another protocol or settings, or a session folder without
        its manifest), or less free disk space than the study needs; in every case nothing is
        written.
    Interrupted
        SIGINT or SIGTERM arrived; the message says how many sessions are complete.
    """
    if model not in MODELS:
        raise SessionError(f"model: expected phenomenological or adaptive, found {model!r}")
    if participants < 1:
        raise SessionError(f"participants: expected at least 1, found {participants}")
    if jobs is not None and jobs < 1:
        raise SessionError(f"jobs: expected at least 1, found {jobs}")
    protocol = load_protocol(protocol_path)
    wanted = list(seatings) if seatings else list(protocol.seating_ids)
    for s in wanted:
        protocol.seating(s)  # a clear error for an unknown id, before any work
    study = Path(out)
    if study.exists() and not study.is_dir():
        raise SessionError(f"{study}: exists and is not a folder; simulate into a folder")
    layout = StudyLayout(study)
    recorded_params = _params_record(model, params)
    tasks = []
    skipped: dict[int, SessionResult] = {}
    for pid in participant_ids(participants):
        order = [s for s in seating_order(protocol, pid) if s in wanted]
        for seating in order:
            manifest = layout.manifest_path(pid, seating)
            if manifest.exists() or _has_files(manifest.parent):
                if not resume:
                    raise SessionError(
                        f"{manifest.parent}: already exists; simulate into a new folder "
                        "(existing data is never overwritten) or resume the simulation"
                    )
                if not manifest.exists():
                    raise SessionError(
                        f"{manifest.parent}: has files but no session.json; move them away to "
                        "simulate it again, or simulate into another folder"
                    )
                # Every session on disk is checked before anything is written: a complete one
                # is reported as kept only when it is the one this command would simulate.
                plan = compile_schedule(protocol, pid, seating, seed=seed, blocks=blocks)
                status = check_recorded_session(
                    read_manifest(manifest), manifest.parent, protocol, plan,
                    model=model, method=method, params=recorded_params,
                )  # fmt: skip
                if status == "complete":
                    skipped[len(tasks)] = SessionResult(pid, seating, 0, 0, 0.0, (), {}, "skipped")
            # The protocol checked here, not its file read again by every session (parsing
            # the YAML cost a simulated session about 5 % of its CPU).
            tasks.append(
                (protocol, str(study), pid, seating, model, seed, blocks, method, params, resume,
                 recorded_params)
            )  # fmt: skip
    planned = plan_study(
        protocol, participants=participants, seatings=wanted, seed=seed, blocks=blocks
    )
    free = _free_bytes(study)
    # A resumed simulation needs less than the whole study; only a new one is measured.
    if not resume and free < planned.bytes:
        raise SessionError(
            f"{study}: the simulated study needs about {human_bytes(planned.bytes)} "
            f"({planned.describe()}) and its disk has {human_bytes(free)} free; free some space "
            "or simulate fewer participants, seatings or blocks"
        )
    if on_plan is not None:
        on_plan(planned)
    study.mkdir(parents=True, exist_ok=True)
    truth_path = study / "truth.csv"
    truth = _read_truth(truth_path) if resume and model == "phenomenological" else {}
    todo = [t for i, t in enumerate(tasks) if i not in skipped]
    results: list[SessionResult] = []
    jobs = jobs or os.cpu_count() or 1
    with session_results(_simulate_session, todo, jobs) as (mapped, signals):
        ran = iter(mapped)
        for i, _task in enumerate(tasks):
            result = skipped.get(i) or next(ran)
            if result is None:  # stopped before it began: nothing of it on disk
                continue
            results.append(result)
            _register(layout, protocol, result, seed=seed, blocks=blocks, model=model)
            if model == "phenomenological" and result.status != "skipped":
                for row in result.truth:
                    truth[(row["participant"], row["seating"], int(row["run"]))] = row
                write_truth(truth_path, _ordered_truth(truth, tasks))
            if progress is not None:
                progress(result, len(results), len(tasks))
    if signals.received is not None:
        done = sum(r.status in ("complete", "skipped") for r in results)
        raise Interrupted(
            f"interrupted by {signals.received}: {done} of {len(tasks)} sessions complete"
        )
    return results


def _has_files(folder: Path) -> bool:
    """``folder`` exists and holds something besides a session lock."""
    try:
        return any(p.name != LOCK_NAME for p in folder.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return False


def _params_record(model: str, params) -> dict | None:
    """The model parameters as a new session's manifest records them (``extra.model_params``):
    ``params`` or the model's defaults, as JSON gives them back; None if not a dataclass
    (the device refuses it)."""
    from motorlab.devices.params import model_params_class

    if params is None:
        params = model_params_class(model)()
    if not dataclasses.is_dataclass(params) or isinstance(params, type):
        return None
    return json.loads(json.dumps(dataclasses.asdict(params)))


def check_recorded_session(
    manifest: dict,
    where: Path,
    protocol: Protocol,
    plan: SessionPlan,
    *,
    model: str,
    method: str = "exact",
    params: dict | None = None,
) -> str | None:
    """The recorded ``status`` of a session on disk that a resume may keep or continue.

    The session must have been recorded under ``protocol`` (name and SHA-256), by simulated
    participant ``model`` with ``method``, with the schedule ``plan`` (the same seed and catch
    blocks) and, where its manifest records them (``extra.model_params``, sessions simulated
    since this was recorded), the same participant-model ``params``.

    Raises
    ------
    SessionError
        One line naming the session (``where``) and what differs.
    """
    advice = "; resume with the same protocol and options, or simulate into another folder"
    recorded = manifest.get("protocol")
    name = recorded.get("name") if isinstance(recorded, dict) else None
    sha = recorded.get("sha256") if isinstance(recorded, dict) else None
    if not isinstance(name, str) or not isinstance(sha, str):
        raise SessionError(
            f"{where}: session.json: protocol: expected its name and sha256, found {recorded!r:.60}"
        )
    if sha != protocol.sha256:
        if name == protocol.name:
            raise SessionError(
                f"{where}: recorded under another version of protocol {name!r} (SHA-256 "
                f"{sha[:12]}..., this file {protocol.sha256[:12]}...); resume with the "
                "protocol file it was simulated with, or simulate into another folder"
            )
        raise SessionError(
            f"{where}: recorded under protocol {name!r} (SHA-256 {sha[:12]}...), not "
            f"{protocol.name!r} (SHA-256 {protocol.sha256[:12]}...); resume with the same "
            "protocol, or simulate into another folder"
        )
    differs = []
    device = manifest.get("device")
    if device != MODELS[model]:
        by_device = {v: k for k, v in MODELS.items()}
        was = f"--model {by_device[device]}" if device in by_device else f"device {device!r}"
        differs.append(f"{was}, not --model {model}")
    if manifest.get("method", "exact") != method:
        differs.append(f"method {manifest.get('method')!r}, not {method!r}")
    schedule = recorded_plan(manifest, f"{where}: session.json")
    if schedule.seed != plan.seed:
        differs.append(f"--seed {schedule.seed!r}, not {plan.seed}")
    if len(schedule.block_orders) != len(plan.block_orders):
        differs.append(
            f"{len(schedule.block_orders)} catch blocks (--blocks), not {len(plan.block_orders)}"
        )
    if not differs and schedule != plan:
        differs.append("another schedule than this one")
    extra = manifest.get("extra")
    if params is not None and isinstance(extra, dict) and "model_params" in extra:
        was = extra["model_params"]
        if was != params:
            names = sorted(
                k
                for k in set(params) | set(was if isinstance(was, dict) else {})
                if not isinstance(was, dict) or was.get(k, None) != params.get(k, None)
            )
            shown = ", ".join(names[:3]) + (", ..." if len(names) > 3 else "")
            differs.append(f"other participant-model parameters (--params: {shown})")
    if differs:
        raise SessionError(f"{where}: simulated with " + "; ".join(differs) + advice)
    return manifest.get("status")


def _register(layout: StudyLayout, protocol: Protocol, result: SessionResult, **kw) -> None:
    """The participant's participants.tsv row, once a session of theirs is on disk."""
    plan = compile_schedule(
        protocol, result.participant, result.seating, seed=kw["seed"], blocks=kw["blocks"]
    )
    update_participant(
        layout.participants_path,
        result.participant,
        {
            "seating_order": " ".join(plan.seating_order),
            "order_mode": plan.order_mode,
            "device": MODELS[kw["model"]],
        },
    )


def _read_truth(path: Path) -> dict[tuple, dict]:
    """The rows of an existing truth.csv, by (participant, seating, run)."""
    if not path.exists():
        return {}
    with path.open(encoding="utf-8", newline="") as fh:
        return {(r["participant"], r["seating"], int(r["run"])): r for r in csv.DictReader(fh)}


def _ordered_truth(truth: dict[tuple, dict], tasks: list[tuple]) -> list[dict]:
    rank = {(t[2], t[3]): i for i, t in enumerate(tasks)}
    return [
        truth[k] for k in sorted(truth, key=lambda k: (rank.get(k[:2], len(rank)), k[:2], k[2]))
    ]


def write_truth(path: Path, rows: Sequence[dict], columns: Sequence[str] = TRUTH_COLUMNS) -> None:
    """``truth.csv``: one row per simulated trial (replaced atomically as sessions finish)."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row)
    replace_file_atomic(path, buf.getvalue().encode("utf-8"))
