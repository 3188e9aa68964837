"""``motorlab run``: one seating, live, with a paced real-time loop, a display and an operator line.

:func:`run_live_session` walks the :class:`~motorlab.session.machine.SessionMachine` of an opened
:class:`~motorlab.session.seating.SeatingRecorder`: instructions, learning trials with feedback,
catch blocks with wash-outs, a closing screen.  Each trial runs in the real-time loop
(:class:`~motorlab.session.rtloop.LoopProcess`, a separate process owning the device; for the
mouse, which belongs to the window, the same loop runs in this process).  This process draws the
participant's window at the display rate from the loop's shared-memory ring, polls the keys,
prints the operator line, and records each completed trial (the disk never touches the loop).
The flow is the shared :class:`~motorlab.session.runner.LiveRunner`'s; :class:`LiveSession`
gives it the resonance task's trials, frames, records and feedback.

Keys: SPACE (or RETURN) starts the next trial; P pauses (mid-trial: the force ramps to zero, the
trial is dropped and run again after the pause); ESC or Q aborts (mid-trial: the force ramps to
zero and the trial is dropped); the session can be resumed with ``--resume``.  A dropped trial
is noted in the manifest (``trial_dropped`` event) and never written as a trial file.

Unattended mode (simulated devices, or ``--headless``, where there is no window to press keys
in) starts every trial without waiting for SPACE.

Ctrl-C and SIGTERM (:mod:`motorlab.session.signals`) stop the session like an abort: mid-trial
the force ramps to zero through the guard and the trial is dropped; the manifest gets an
``interrupted`` event and status, and :class:`~motorlab.session.signals.Interrupted` is raised
(exit code 130 on the command line).

Nothing of a new session is written before its device answers: the recorder is claimed (locked
and checked) by the caller, and :meth:`SeatingRecorder.begin` runs once the device, the
loop and the window are up, so a start that fails leaves no trace.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, TextIO

import numpy as np

from motorlab.protocol import Protocol
from motorlab.session.live import LiveOptions, SessionAbort, check_options, timing_summary
from motorlab.session.machine import SessionMachine, verdict_message
from motorlab.session.rtloop import LoopConfig, LoopResult
from motorlab.session.runner import LiveRunner
from motorlab.session.seating import SeatingRecorder

INSTRUCTIONS = (
    "Shake the handle so that block 2 moves as much as possible.",
    "After some trials you will be told whether you were too fast, too slow or just right.",
    "P pauses, ESC stops.  Press SPACE to start.",
)


@dataclass(frozen=True)
class LiveOutcome:
    """How a live session ended: ``status`` is ``complete``, ``aborted`` or ``interrupted``
    (its real-time loop process died or was ended; a session stopped by a signal raises
    :class:`~motorlab.session.signals.Interrupted` instead)."""

    status: str
    trials_recorded: int
    trials_dropped: int
    criterion: dict


class FrequencyEstimate:
    """Running excitation frequency from upward zero crossings of x1 (with 1 mm hysteresis).

    ``update(t_s, x_m)`` takes new samples (arrays); ``hz`` is the mean over the last three
    periods, NaN until two crossings were seen.
    """

    def __init__(self, hysteresis_m: float = 0.001) -> None:
        self.h = hysteresis_m
        self.reset()

    def reset(self) -> None:
        self._armed = False
        self._prev_t = math.nan
        self._prev_x = math.nan
        self._crossings: list[float] = []

    def update(self, t_s: np.ndarray, x_m: np.ndarray) -> None:
        for t, x in zip(t_s.tolist(), x_m.tolist(), strict=True):
            if x < -self.h:
                self._armed = True
            elif self._armed and x >= 0.0 and self._prev_x < 0.0:
                dx = x - self._prev_x
                tc = self._prev_t + (t - self._prev_t) * (-self._prev_x / dx if dx else 0.0)
                self._crossings = [*self._crossings[-3:], tc]
                self._armed = False
            self._prev_t, self._prev_x = t, x

    @property
    def hz(self) -> float:
        c = self._crossings
        if len(c) < 2 or c[-1] <= c[0]:
            return math.nan
        return (len(c) - 1) / (c[-1] - c[0])


def status_text(
    *,
    run: int,
    total: int,
    phase: str,
    t_s: float,
    duration_s: float,
    frequency_hz: float,
    period_median_ms: float,
    period_max_ms: float,
    overruns: int,
) -> str:
    """The operator's live line, shorter than :data:`STATUS_WIDTH` characters for runs below
    1000, trials of up to 99 s, excitation below 10 Hz, loop periods under 100 ms and fewer
    than 10,000 overruns (the terminal cuts anything wider, see :class:`OperatorLine`)."""
    f = "--" if math.isnan(frequency_hz) else f"{frequency_hz:.2f}"
    return (
        f"run {run}/{total} {phase} {t_s:5.2f}/{duration_s:g} s | {f} Hz | "
        f"loop {period_median_ms:.2f}/{period_max_ms:.2f} ms, {overruns} overruns"
    )


def _phase_name(kind: str, phase: int) -> str:
    if phase == 2:
        return "ramp-down"
    if kind == "catch":
        return "switched" if phase == 1 else "catch"
    return "wash-out" if kind == "washout" else kind


class LiveSession:
    """The resonance task's hooks of :class:`~motorlab.session.runner.LiveRunner`: runs the
    remaining trials of one opened seating; see :func:`run_live_session`."""

    instructions = INSTRUCTIONS
    trial_word = "trial"
    trials_word = "trials"
    pause_titles: ClassVar[dict[str, str]] = {}

    def __init__(
        self,
        protocol: Protocol,
        recorder: SeatingRecorder,
        options: LiveOptions,
        *,
        out: TextIO | None = None,
    ) -> None:
        from motorlab.devices.registry import capabilities_of

        check_options(options)
        self.protocol = protocol
        self.recorder = recorder
        self.options = options
        self.machine = SessionMachine(
            protocol, recorder.plan, completed=recorder.completed_trials()
        )
        self.settings = self.machine.seating.settings
        self.display_settings = self.settings.display
        self.rate_hz = self.machine.rate_hz
        self.display_hz = float(self.settings.rates.display_hz)
        self.capabilities = capabilities_of(options.device)
        # Simulated participants back to back, or the mouse, which lives with the window: the
        # device is opened in this process.
        self.in_process = options.fast or self.capabilities.needs_window
        attended = options.attended
        if attended is None:
            attended = not (self.capabilities.simulated or options.headless)
        self._snapshot_done = options.snapshot is None
        self.freq = FrequencyEstimate()
        self._state = _FollowState()
        self.runner = LiveRunner(self, recorder, options, attended=attended, out=out,
                                 unpaced=self._run_fast if options.fast else None)  # fmt: skip
        self.line = self.runner.line

    def run(self) -> LiveOutcome:
        return self.runner.run()

    # -- the start and the end ---------------------------------------------------------------

    def open_device(self):
        from motorlab.devices.registry import open_device

        return open_device(self.options.device, participant=self.recorder.plan.participant,
                           seed=self.options.seed, display=self.settings.display)  # fmt: skip

    def loop_config(self, *, streams: bool) -> LoopConfig:
        o = self.options
        return LoopConfig(
            device=o.device, participant=self.recorder.plan.participant, seed=o.seed,
            rate_hz=self.rate_hz, safety=self.settings.safety,
            y_constraint=self.settings.y_constraint, method=o.method, token=o.token,
            connect_timeout_s=o.connect_timeout_s, ring_capacity=self._ring_capacity(streams),
            device_config=o.device_config,
        )  # fmt: skip

    def lsl_streams(self):
        from motorlab.session.lsl import LslStreams

        plan = self.recorder.plan
        return LslStreams(
            participant=plan.participant, seating=plan.seating, protocol=plan.protocol,
            protocol_sha256=plan.protocol_sha256, rate_hz=self.rate_hz,
        )  # fmt: skip

    def _ring_capacity(self, streams: bool) -> int:
        """0 (the loop's default, a few seconds) unless LSL needs every row: a whole trial."""
        if not streams:
            return 0
        plan = self.recorder.plan
        longest = max(t.duration_s for t in (*plan.learning, *plan.catch))
        return int(self.rate_hz * (longest + 2.0))

    def completed_count(self) -> int:
        return len(self.machine.completed)

    def end(self, status: str) -> None:
        self.recorder.finish(self.machine.criterion_outcome, status=status)

    def outcome(self, status: str) -> LiveOutcome:
        r = self.runner
        return LiveOutcome(status, r.recorded, r.dropped, self.machine.criterion_outcome)

    def progress(self) -> dict:
        machine = self.machine
        spec = machine.next_trial()
        left = machine.plan.learning[0].duration_s * max(
            0, machine.tracker.planned - len(machine.tracker.within)
        ) if not machine.learning_done else 0.0  # fmt: skip
        left += sum(t.duration_s for t in machine.plan.catch[machine.catch_index :])
        c = machine.criterion_outcome
        last = machine.completed[-1] if machine.completed else None
        return {
            "planned": machine.total_planned,
            "phase": "done" if spec is None else spec.kind,
            "time_left_s": left,
            "criterion": f"{c['within_last_window']} of the last {c['window']} within "
                         f"(needs {c['required']}); {c['outcome']}",
            "feedback": None if last is None else self._feedback(last),
        }  # fmt: skip

    # -- --fast: simulated participants back to back -----------------------------------------

    def _run_fast(self, device) -> LiveOutcome:
        from motorlab.session.display import ABORT
        from motorlab.session.simulate import run_session

        runner = self.runner
        screens = runner.screens

        def on_trial(machine: SessionMachine, data) -> None:
            self.machine = machine
            done = machine.completed[-1]
            runner.recorded += 1
            self._say_done(done, len(data.samples))
            screens.display.screen(
                f"Trial {done.run} of {machine.total_planned}", [self._feedback(done) or ""]
            )
            runner.signals.check()
            if ABORT in screens.keys():
                raise SessionAbort("operator abort")

        self.machine = run_session(
            self.protocol,
            self.recorder,
            device,
            device_name=self.options.device,
            method=self.options.method,
            on_trial=on_trial,
        )
        # run_session has already written the criterion and the "complete" status.
        screens.display.screen("Thank you!", ["The session is complete."])
        self.line.say(f"session complete: {len(self.machine.completed)} trials")
        return self.outcome("complete")

    # -- the trials -------------------------------------------------------------------------------

    def done(self) -> bool:
        return self.machine.next_trial() is None

    def fresh(self) -> bool:
        return not self.machine.completed

    def next_spec(self):
        return self.machine.next_trial()

    def before_trial(self, spec) -> None:
        self.freq.reset()
        self._state = _FollowState()

    def after_trial(self, spec, result: LoopResult) -> None:
        pass

    def drop_reason(self, result: LoopResult) -> str | None:
        return result.stop or None

    def dropped(self, spec) -> dict:
        return {"kind": spec.kind}

    def record(self, spec, result: LoopResult, started_utc: str, streamed) -> str | None:
        machine = self.machine
        done = machine.complete(spec, result.data.samples["x1_m"])
        loop_timing = timing_summary(
            result.data.timing, spec.rate_hz, clock_start_s=result.clock_start_s
        )
        extra = {**result.extra, "loop": loop_timing}
        if streamed is not None:
            extra["lsl"] = streamed
        self.recorder.record(
            spec, result.data, done, device=self.options.device, started_utc=started_utc,
            paced=True, extra=extra,
        )  # fmt: skip
        self._say_done(done, len(result.data.samples), result.data.timing)
        feedback = self._feedback(done)
        if streamed is not None:
            from motorlab.session.lsl import check_complete

            check_complete(streamed)  # after the trial is safely on disk
            if feedback is not None:
                self.runner.lsl.marker({"type": "feedback", "run": done.run,
                                        "verdict": done.verdict})  # fmt: skip
        if machine.next_trial() is None:
            return None
        return feedback or f"Trial {done.run} of {machine.total_planned} done"

    # -- drawing and the operator line ------------------------------------------------------

    def follow_rows(self, spec, rows: np.ndarray) -> None:
        state = self._state
        rows = rows[rows["run"] == spec.run]
        if not rows.size:
            return
        last = rows[-1]
        state.x1, state.x2, state.t = float(last["x1_m"]), float(last["x2_m"]), int(last["tick"])
        state.phase = int(last["phase"])
        state.periods.append(rows["period_s"][rows["tick"] > 0])
        state.busy_max_s = max(state.busy_max_s, float(rows["busy_s"].max()))
        state.overruns += int(rows["overrun"].sum())
        own = rows["frequency_hz"]
        if np.isfinite(own[-1]):
            state.frequency_hz = float(own[-1])
        else:
            self.freq.update(rows["t_s"], rows["x1_m"])
            state.frequency_hz = self.freq.hz
        periods = np.concatenate(state.periods[-50:]) if state.periods else np.zeros(0)
        med = float(np.median(periods)) * 1e3 if periods.size else math.nan
        top = float(periods.max()) * 1e3 if periods.size else math.nan
        self.line.update(
            status_text(
                run=spec.run,
                total=self.machine.total_planned,
                phase=_phase_name(spec.kind, state.phase),
                t_s=state.t / spec.rate_hz,
                duration_s=spec.duration_s,
                frequency_hz=state.frequency_hz,
                period_median_ms=med,
                period_max_ms=top,
                overruns=state.overruns,
            )
        )

    def follow_frame(self, spec, lost: int) -> None:
        self._draw(spec)

    def in_process_guard(self, device):
        from motorlab.session.constraint import YConstraint
        from motorlab.session.safety import SafetyGuard

        guard = SafetyGuard(self.settings.safety, self.rate_hz)
        return guard, YConstraint(self.settings.y_constraint)

    def tick_frame(self, spec, tick: int, samples: np.ndarray, loop) -> None:
        every = max(1, round(self.rate_hz / self.display_hz))
        rows = samples[max(0, tick - every + 1) : tick + 1]
        state = self._state
        state.x1, state.x2, state.t = float(rows[-1]["x1_m"]), float(rows[-1]["x2_m"]), tick
        self.freq.update(rows["t_s"], rows["x1_m"])
        self._draw(spec)

    def _draw(self, spec) -> None:
        state, display = self._state, self.runner.screens.display
        status = f"trial {spec.run} of {self.machine.total_planned}"
        display.frame(x1_m=state.x1, x2_m=state.x2, status=status)
        if not self._snapshot_done and state.t / spec.rate_hz >= 0.5 * spec.duration_s:
            display.save_png(self.options.snapshot)
            self._snapshot_done = True

    def _feedback(self, done) -> str | None:
        """The verdict line for a learning or wash-out trial whose settings ask for feedback."""
        if done.kind == "catch" or done.verdict is None:
            return None
        settings = self.machine.seating.settings
        wanted = (
            settings.learning.feedback
            if done.kind == "learning"
            else settings.catch.washout.feedback
        )
        return verdict_message(done.verdict, self.machine.tolerance) if wanted else None

    def _say_done(self, done, ticks: int, timing: np.ndarray | None = None) -> None:
        f = "--" if done.frequency_hz is None else f"{done.frequency_hz:.3f} Hz"
        text = (
            f"run {done.run} of {self.machine.total_planned}: {done.kind} "
            f"{'/'.join(done.systems)} recorded ({ticks} ticks), excitation {f}"
        )
        if done.verdict:
            text += f", {done.verdict}"
        if timing is not None and timing.size:
            s = timing_summary(timing, self.rate_hz)
            text += (
                f" | loop period median {s['period_median_s'] * 1e3:.3f} ms, "
                f"max {s['period_max_s'] * 1e3:.3f} ms, overruns {s['overruns']}"
            )
        self.line.say(text)


class _FollowState:
    """What the window and the operator line show of the running trial."""

    def __init__(self) -> None:
        self.x1 = 0.0
        self.x2 = 0.0
        self.t = 0
        self.phase = 0
        self.periods: list[np.ndarray] = []
        self.busy_max_s = 0.0
        self.overruns = 0
        self.frequency_hz = math.nan


def trial_result(record) -> dict[str, float | None]:
    """The console's results of a recorded trial: its excitation frequency (the session's own
    :func:`~motorlab.analysis.learning.excitation_frequency`, kept in the file) and its error
    from the system's natural frequency, Hz (None for a catch trial, which has no verdict)."""
    from motorlab.engine import VirtualSystem
    from motorlab.recording.trialmeta import trial_meta_from_dict

    meta = trial_meta_from_dict(record.metadata)
    f = meta.frequency_hz
    if f is None or not math.isfinite(f) or not meta.systems:
        return {"frequency_hz": None, "error_hz": None}
    s = meta.systems[0]
    fn_hz = VirtualSystem(m=s.m, b=s.b, k=s.k, G=s.G).fn_hz
    return {"frequency_hz": float(f), "error_hz": float(f - fn_hz)}


def planned_trials(manifest) -> int | None:
    """Trials a seating's manifest plans: its learning trials and its catch blocks' trials."""
    schedule = manifest.get("schedule")
    if not isinstance(schedule, dict):
        return None
    learning, catch = schedule.get("learning"), schedule.get("catch")
    if not isinstance(learning, list) or not isinstance(catch, list):
        return None
    return len(learning) + len(catch)


def run_live_session(
    protocol: Protocol,
    recorder: SeatingRecorder,
    options: LiveOptions,
    *,
    out: TextIO | None = None,
) -> LiveOutcome:
    """Run the remaining trials of ``recorder``'s session live.

    Parameters
    ----------
    protocol : Protocol
        The loaded protocol.
    recorder : SeatingRecorder
        The claimed (:meth:`SeatingRecorder.claim`) or opened session, new or resumed; it is
        begun here once the device answers.
    options : LiveOptions
        Device, pacing, window.
    out : text stream, optional
        Where the operator line goes (default stdout).

    Returns
    -------
    LiveOutcome
        ``complete`` or ``aborted`` (resume it with ``--resume``), trials recorded and dropped
        in this run, and the criterion outcome.

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM arrived: the running trial was ramped down and dropped, the manifest
        says ``interrupted`` (or, before the session was begun, nothing was written).
    DeviceError, SessionError
        The device, the loop process or the window could not be started.
    """
    return LiveSession(protocol, recorder, options, out=out).run()
