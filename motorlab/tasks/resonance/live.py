"""``motorlab run``: one seating, live, with a paced real-time loop, a display and an operator line.

:func:`run_live_session` walks the :class:`~motorlab.session.machine.SessionMachine` of an opened
:class:`~motorlab.session.seating.SeatingRecorder`: instructions, learning trials with feedback,
catch blocks with wash-outs, a closing screen.  Each trial runs in the real-time loop
(:class:`~motorlab.session.rtloop.LoopProcess`, a separate process owning the device; for the
mouse, which belongs to the window, the same loop runs in this process).  This process draws the
participant's window at the display rate from the loop's shared-memory ring, polls the keys,
prints the operator line, and records each completed trial (the disk never touches the loop).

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
and checked) by the caller, and :meth:`SeatingRecorder.begin` runs here once the device, the
loop and the window are up, so a start that fails leaves no trace.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from motorlab.protocol import Protocol
from motorlab.session.live import (
    MAX_UNATTENDED_DROPS,
    PAUSE_TITLES,
    LiveOptions,
    OperatorLine,
    Screens,
    SessionAbort,
    StopFlag,
    check_options,
    dropped_event,
    dropped_line,
    loop_gone_event,
    loop_gone_line,
    loop_ready_line,
    timing_summary,
)
from motorlab.session.machine import SessionMachine, verdict_message
from motorlab.session.recorder import utc_now
from motorlab.session.rtloop import (
    STOP_ABORT,
    STOP_INTERRUPT,
    STOP_PAUSE,
    LoopConfig,
    LoopGone,
    LoopProcess,
    LoopResult,
    run_paced_trial,
)
from motorlab.session.seating import SeatingRecorder
from motorlab.session.signals import Interrupted, StopSignals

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
    """Runs the remaining trials of one opened session; see :func:`run_live_session`."""

    def __init__(
        self,
        protocol: Protocol,
        recorder: SeatingRecorder,
        options: LiveOptions,
        *,
        out: TextIO | None = None,
    ) -> None:
        check_options(options)
        self.protocol = protocol
        self.recorder = recorder
        self.options = options
        self.machine = SessionMachine(
            protocol, recorder.plan, completed=recorder.completed_trials()
        )
        self.settings = self.machine.seating.settings
        self.rate_hz = self.machine.rate_hz
        self.display_hz = float(self.settings.rates.display_hz)
        from motorlab.devices.registry import capabilities_of

        self.capabilities = capabilities_of(options.device)
        simulated = self.capabilities.simulated
        attended = options.attended
        if attended is None:
            attended = not (simulated or options.headless)
        self.attended = attended
        self.line = OperatorLine(out if out is not None else sys.stdout)
        self.recorded = 0
        self.dropped = 0
        self._snapshot_done = options.snapshot is None
        self.freq = FrequencyEstimate()
        self.signals = StopSignals()  # replaced by the active one in run()
        self.lsl = None

    # -- the whole session -------------------------------------------------------------------

    def run(self) -> LiveOutcome:
        with StopSignals() as signals:
            self.signals = signals
            return self._run(signals)

    def _run(self, signals: StopSignals) -> LiveOutcome:
        # The start: window, then the device (the loop process, or the mouse in this process);
        # only once they are up is the session written (recorder.begin), so a start that fails
        # leaves nothing behind.
        screens = None
        loop = None
        device = None
        try:
            screens = Screens(
                self.settings.display,
                headless=self.options.headless,
                attended=self.attended,
                display_hz=self.display_hz,
                signals=signals,
            )
            if screens.display.start_note:
                self.line.say(screens.display.start_note)
            if self.options.lsl:
                self.lsl = self._open_lsl()
            if self.options.fast or self.capabilities.needs_window:
                # Simulated participants back to back, or the mouse, which lives with the
                # window: the device is opened in this process.
                from motorlab.devices.registry import open_device

                device = open_device(
                    self.options.device,
                    participant=self.recorder.plan.participant,
                    seed=self.options.seed,
                    display=self.settings.display,
                )
            else:
                loop = LoopProcess(
                    LoopConfig(
                        device=self.options.device,
                        participant=self.recorder.plan.participant,
                        seed=self.options.seed,
                        rate_hz=self.rate_hz,
                        safety=self.settings.safety,
                        y_constraint=self.settings.y_constraint,
                        method=self.options.method,
                        token=self.options.token,
                        connect_timeout_s=self.options.connect_timeout_s,
                        ring_capacity=self._ring_capacity(),
                        device_config=self.options.device_config,
                    ),
                    signals=signals,
                )
            signals.check()
            self.recorder.begin()
            if loop is not None:
                self.line.say(loop_ready_line(loop.info))
            try:
                if self.options.fast:
                    return self._run_fast(screens, device)
                return self._run_paced(screens, loop, device)
            except SessionAbort as exc:
                self.line.say(f"session aborted ({exc}); continue it later with --resume")
                self._session_event({"type": "session_aborted", "reason": str(exc)})
                self.recorder.finish(self.machine.criterion_outcome, status="aborted")
                return self._outcome("aborted")
            except LoopGone as exc:
                self.line.say(loop_gone_line(exc))
                self._session_event(loop_gone_event(exc, signals.received))
                self.recorder.finish(self.machine.criterion_outcome, status="interrupted")
                signals.check()
                return self._outcome("interrupted")
            except Interrupted:
                self.line.say(
                    f"session interrupted ({signals.received}); continue it later with --resume"
                )
                self._session_event({"type": "interrupted", "signal": signals.received})
                self.recorder.finish(self.machine.criterion_outcome, status="interrupted")
                raise
        finally:
            if loop is not None:
                loop.close()
            if device is not None:
                device.close()
            if self.lsl is not None:
                self.lsl.close()
            if screens is not None:
                screens.close()

    def _session_event(self, event: dict) -> None:
        """A session-level event: into the manifest, and onto the LSL marker stream if any."""
        self.recorder.note(event)
        if self.lsl is not None:
            self.lsl.marker(event)

    def _open_lsl(self):
        from motorlab.session.lsl import LslStreams

        plan = self.recorder.plan
        lsl = LslStreams(
            participant=plan.participant, seating=plan.seating, protocol=plan.protocol,
            protocol_sha256=plan.protocol_sha256, rate_hz=self.rate_hz,
        )  # fmt: skip
        self.line.say(f"lsl: streams {', '.join(lsl.source_ids.values())}; waiting for a consumer")
        if not lsl.wait_for_consumers(self.options.lsl_wait_s, check=self.signals.check):
            self.line.say(f"lsl: no consumer after {self.options.lsl_wait_s:g} s; going on")
        return lsl

    def _ring_capacity(self) -> int:
        """0 (the loop's default, a few seconds) unless LSL needs every row: a whole trial."""
        if self.lsl is None:
            return 0
        plan = self.recorder.plan
        longest = max(t.duration_s for t in (*plan.learning, *plan.catch))
        return int(self.rate_hz * (longest + 2.0))

    def _outcome(self, status: str) -> LiveOutcome:
        return LiveOutcome(status, self.recorded, self.dropped, self.machine.criterion_outcome)

    def _finish(self, screens: Screens) -> LiveOutcome:
        self.recorder.finish(self.machine.criterion_outcome)
        screens.display.screen("Thank you!", ["The session is complete."])
        self.line.say(
            f"session complete: {len(self.machine.completed)} trials "
            f"({self.recorded} this run, {self.dropped} dropped)"
        )
        return self._outcome("complete")

    # -- --fast: simulated participants back to back -----------------------------------------

    def _run_fast(self, screens: Screens, device) -> LiveOutcome:
        from motorlab.session.display import ABORT
        from motorlab.session.simulate import run_session

        def on_trial(machine: SessionMachine, data) -> None:
            self.machine = machine
            done = machine.completed[-1]
            self.recorded += 1
            self._say_done(done, len(data.samples))
            screens.display.screen(
                f"Trial {done.run} of {machine.total_planned}", [self._feedback(done) or ""]
            )
            self.signals.check()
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
        return self._outcome("complete")

    # -- real time ------------------------------------------------------------------------------

    def _run_paced(self, screens: Screens, loop: LoopProcess | None, mouse) -> LiveOutcome:
        machine = self.machine
        if machine.next_trial() is None:
            return self._finish(screens)
        first = not machine.completed
        screens.wait_next(
            "Instructions" if first else "Welcome back",
            INSTRUCTIONS if first else ("The session continues where it stopped.",
                                        "Press SPACE to start."),
        )  # fmt: skip
        drops_in_a_row = 0
        while (spec := machine.next_trial()) is not None:
            started = utc_now()
            self.freq.reset()
            if loop is not None:
                if self.lsl is not None:
                    self.lsl.begin_trial(spec)
                loop.start_trial(spec, paced=True)
                result = self._follow(spec, loop, screens)
            else:
                result = self._run_in_process(spec, mouse, screens)
            streamed = None
            if self.lsl is not None:
                streamed = self.lsl.end_trial(result.data.events, len(result.data.samples))
            if not result.stop:
                drops_in_a_row = 0
                done = machine.complete(spec, result.data.samples["x1_m"])
                loop_timing = timing_summary(
                    result.data.timing, spec.rate_hz, clock_start_s=result.clock_start_s
                )
                extra = {**result.extra, "loop": loop_timing}
                if streamed is not None:
                    extra["lsl"] = streamed
                self.recorder.record(
                    spec, result.data, done, device=self.options.device, started_utc=started,
                    paced=True, extra=extra,
                )  # fmt: skip
                self.recorded += 1
                self._say_done(done, len(result.data.samples), result.data.timing)
                if streamed is not None:
                    from motorlab.session.lsl import check_complete

                    check_complete(streamed)  # after the trial is safely on disk
                    if self._feedback(done) is not None:
                        self.lsl.marker({"type": "feedback", "run": done.run,
                                         "verdict": done.verdict})  # fmt: skip
                if machine.next_trial() is not None:
                    feedback = self._feedback(done)
                    screens.wait_next(
                        feedback or f"Trial {done.run} of {machine.total_planned} done",
                        ["Press SPACE to start the next trial."],
                    )
                continue
            # The trial stopped early: it is dropped (never written) and noted.
            self.dropped += 1
            drops_in_a_row += 1
            self.recorder.note(dropped_event(spec.run, result.stop, result.data, kind=spec.kind))
            self.line.say(dropped_line(spec.run, result.stop, result.data, spec.rate_hz,
                                       force_end=result.force_end))  # fmt: skip
            self.signals.check()
            if result.stop == "abort":
                raise SessionAbort("operator abort during a trial")
            if not self.attended and drops_in_a_row >= MAX_UNATTENDED_DROPS:
                raise SessionAbort(
                    f"{drops_in_a_row} trials in a row stopped early ({result.stop})"
                )
            reason = PAUSE_TITLES.get(result.stop, "Paused")
            screens.wait_next(reason, ["The last trial will be repeated.",
                                       "Press SPACE to continue."])  # fmt: skip
        return self._finish(screens)

    def _follow(self, spec, loop: LoopProcess, screens: Screens) -> LoopResult:
        """Draw the trial from the ring and poll keys until the loop hands the trial back."""
        state = _FollowState(spec)
        # A signal stops the trial from the handler itself: the ramp starts at once.
        interrupt = self.signals.on_signal(lambda: loop.stop(STOP_INTERRUPT))
        try:
            while True:
                result = loop.poll_result(screens.frame_s)
                rows = loop.ring.pop_available()
                if self.lsl is not None:
                    self.lsl.push_rows(rows)
                self._consume(state, rows, spec, machine=self.machine)
                lost = loop.ring.lost
                if result is not None:
                    return result
                self._keys_to_loop(screens, loop)
                self._draw(state, spec, screens, lost)
        finally:
            self.signals.forget(interrupt)

    @staticmethod
    def _keys_to_loop(screens: Screens, loop: LoopProcess) -> None:
        from motorlab.session.display import ABORT, PAUSE

        keys = screens.keys()
        if ABORT in keys:
            loop.stop(STOP_ABORT)
        elif PAUSE in keys:
            loop.stop(STOP_PAUSE)

    def _run_in_process(self, spec, mouse, screens: Screens) -> LoopResult:
        """The mouse lives with the window: the paced loop runs here and draws every frame."""
        from motorlab.session.constraint import YConstraint
        from motorlab.session.display import ABORT, PAUSE
        from motorlab.session.safety import SafetyGuard

        guard = SafetyGuard(self.settings.safety, self.rate_hz)
        constraint = YConstraint(self.settings.y_constraint)
        flag = StopFlag()
        every = max(1, round(self.rate_hz / self.display_hz))
        state = _FollowState(spec)

        def on_tick(i: int, samples: np.ndarray) -> None:
            if i % every:
                return
            rows = samples[max(0, i - every + 1) : i + 1]
            state.x1, state.x2, state.t = float(rows[-1]["x1_m"]), float(rows[-1]["x2_m"]), i
            self.freq.update(rows["t_s"], rows["x1_m"])
            keys = screens.keys()
            if self.signals.received is not None:
                flag.value = STOP_INTERRUPT
            elif ABORT in keys:
                flag.value = STOP_ABORT
            elif PAUSE in keys:
                flag.value = STOP_PAUSE
            self._draw(state, spec, screens, 0)

        return run_paced_trial(
            spec, mouse, guard=guard, constraint=constraint, method=self.options.method,
            paced=True, stop_flag=flag, on_tick=on_tick,
        )  # fmt: skip

    # -- drawing and the operator line ------------------------------------------------------

    def _consume(self, state, rows: np.ndarray, spec, *, machine) -> None:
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
                total=machine.total_planned,
                phase=_phase_name(spec.kind, state.phase),
                t_s=state.t / spec.rate_hz,
                duration_s=spec.duration_s,
                frequency_hz=state.frequency_hz,
                period_median_ms=med,
                period_max_ms=top,
                overruns=state.overruns,
            )
        )

    def _draw(self, state, spec, screens: Screens, lost: int) -> None:
        status = f"trial {spec.run} of {self.machine.total_planned}"
        screens.display.frame(x1_m=state.x1, x2_m=state.x2, status=status)
        if not self._snapshot_done and state.t / spec.rate_hz >= 0.5 * spec.duration_s:
            screens.display.save_png(self.options.snapshot)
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
    def __init__(self, spec) -> None:
        self.x1 = 0.0
        self.x2 = 0.0
        self.t = 0
        self.phase = 0
        self.periods: list[np.ndarray] = []
        self.busy_max_s = 0.0
        self.overruns = 0
        self.frequency_hz = math.nan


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
