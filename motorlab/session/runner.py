"""One live session flow for every task: :class:`LiveRunner`, driven through :class:`LiveHooks`.

The runner owns what every live session does the same way: the stop signals, the participant's
window, the LSL outlet if asked for, the device (the real-time loop process, or in this process
for a device that lives with the window), nothing written until they are all up
(:meth:`~motorlab.session.recorder.SessionRecorder.begin`), the instructions, each trial followed
on the loop process (or run here) with the operator's keys, a dropped trial noted and run again,
an operator abort, a lost loop process or a signal ending the session with its status, and the
closing screen.  A task says what is its own through the hooks: the next trial's spec, what to
draw per frame, what to record and the feedback after a trial, when the session is done.

Keys: SPACE (or RETURN) starts the next trial; P pauses (mid-trial: the force ramps to zero, the
trial is dropped and run again after the pause); ESC or Q aborts (mid-trial: the force ramps to
zero and the trial is dropped).  Unattended, an attempt that stops early
:data:`~motorlab.session.live.MAX_UNATTENDED_DROPS` times in a row aborts the session.

An observer (``options.monitor``, a :class:`SessionObserver` such as the operator console) is
told what the runner knows, on the runner's own thread: the session at its start, each trial's
start and end, and the loop's ring rows as they are taken (never the loop's own state; a trial
run in this process pushes its rows into a ring of this process while an observer watches, and
the observer is handed them at every frame, between ticks).  Its controls come back the same
way: an abort stops the running trial through the same stop flag and ramp as ESC, a pause waits
after the trial, and notes go into the manifest between frames; a screen waiting for SPACE acts
on an abort or a pause at once.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any, Protocol, TextIO

import numpy as np

from motorlab.errors import SessionError
from motorlab.session.live import (
    MAX_UNATTENDED_DROPS,
    PAUSE_TITLES,
    LiveOptions,
    OperatorLine,
    Screens,
    SessionAbort,
    StopFlag,
    dropped_event,
    dropped_line,
    loop_gone_event,
    loop_gone_line,
    loop_ready_line,
)
from motorlab.session.recorder import SessionRecorder, utc_now
from motorlab.session.ring import SharedRing
from motorlab.session.rtloop import (
    STOP_ABORT,
    STOP_INTERRUPT,
    STOP_PAUSE,
    LoopConfig,
    LoopGone,
    LoopProcess,
    LoopResult,
    ring_dtype,
    run_paced_trial,
)
from motorlab.session.signals import Interrupted, StopSignals

#: Events of the manifest's log an observer is given at each trial's end (the newest).
LOG_EVENTS = 50

#: The screen of a resumed session, before its first trial of this run.
RESUMED = ("The session continues where it stopped.", "Press SPACE to start.")


class LiveHooks(Protocol):
    """What a task's live session tells :class:`LiveRunner` (its session object implements it).

    Attributes
    ----------
    rate_hz, display_hz : float
        The loop's and the window's rates, Hz.
    display_settings
        The window's settings (the protocol's ``display``).
    in_process : bool
        The device is opened in this process (the mouse, which lives with the window; or
        simulated participants back to back) rather than in the loop process.
    instructions : tuple of str
        The first screen of a new session.
    trial_word, trials_word : str
        What one attempt is called on the screens and the operator line (``trial``/``trials``).
    pause_titles : dict
        The task's own pause-screen titles by drop reason (over :data:`PAUSE_TITLES`).
    """

    rate_hz: float
    display_hz: float
    display_settings: Any
    in_process: bool
    instructions: tuple[str, ...]
    trial_word: str
    trials_word: str
    pause_titles: dict[str, str]

    # -- the start ----------------------------------------------------------------------------
    def open_device(self) -> Any:
        """The device, opened in this process (``in_process``)."""

    def loop_config(self, *, streams: bool) -> LoopConfig:
        """The loop process's configuration (``streams``: an LSL outlet takes every row); of an
        in-process session watched by an observer, only its ``ring_fields`` are used."""

    def lsl_streams(self) -> Any:
        """The session's :class:`~motorlab.session.lsl.LslStreams` (with ``--lsl``)."""

    # -- the trials -----------------------------------------------------------------------------
    def done(self) -> bool:
        """Whether no trial is left to run."""

    def fresh(self) -> bool:
        """Whether nothing of the session was recorded yet (instructions, not a welcome back)."""

    def next_spec(self) -> Any:
        """The next trial's :class:`~motorlab.session.rtloop.LoopTrial`."""

    def before_trial(self, spec) -> None:
        """Reset the per-trial state; draw the screen the trial starts from."""

    def follow_rows(self, spec, rows: np.ndarray) -> None:
        """New rows of the loop's ring (any run's) while the trial runs in the loop process."""

    def follow_frame(self, spec, lost: int) -> None:
        """Draw one frame of the trial followed on the loop process (``lost``: ring rows lost)."""

    def in_process_guard(self, device) -> tuple[Any, Any]:
        """The safety guard and the y constraint of a trial run in this process."""

    def tick_frame(self, spec, tick: int, samples: np.ndarray, loop) -> None:
        """Draw one frame of a trial run in this process (``loop``: the trial's tick loop)."""

    def after_trial(self, spec, result: LoopResult) -> None:
        """Whatever waits for the trial's end (a snapshot's PNG, say)."""

    def drop_reason(self, result: LoopResult) -> str | None:
        """Why the trial is dropped (its stop, or the task's own reason), None to record it."""

    def record(self, spec, result: LoopResult, started_utc: str, streamed) -> str | None:
        """Record the trial, tell the operator; the title of the screen before the next trial,
        or None to go straight on (``streamed``: the LSL summary of the trial, if any)."""

    def dropped(self, spec) -> dict:
        """The task's fields of the trial's ``trial_dropped`` event (and forget its feedback)."""

    # -- the end ------------------------------------------------------------------------------
    def completed_count(self) -> int:
        """Trials the session has recorded in all its runs."""

    def end(self, status: str) -> None:
        """Write the session's status (and the task's closing fields) into its manifest."""

    def outcome(self, status: str) -> Any:
        """The task's outcome of a session that ended with ``status``."""

    # -- the observer -------------------------------------------------------------------------
    def progress(self) -> dict:
        """The session's progress for an observer: ``planned`` (trials in all, as planned
        now), ``phase`` (the next or running trial's part of the session), ``time_left_s`` (of
        the trials still to run), ``criterion`` and ``feedback`` (texts, or None)."""


class SessionObserver(Protocol):
    """What watches a live session (the operator console); every call is on the runner's thread.

    The runner never waits for it: each method returns at once (the observer hands the work to
    its own thread).
    """

    def begun(self, info: dict) -> None:
        """The session is written: participant, session, protocol, device, rates, the ring's
        field names and dtype, the study folder, the progress, the trials already recorded
        (``completed``, a resumed session's; ``recorded``: their run, kind and file) and the
        manifest's log."""

    def trial_started(self, spec, progress: dict) -> None:
        """A trial starts (``progress``: :meth:`LiveHooks.progress`)."""

    def rows(self, rows: np.ndarray, lost: int) -> None:
        """Ring rows just taken (``lost``: the ring's lost count)."""

    def trial_ended(self, spec, summary: dict) -> None:
        """A trial ended: ``recorded`` (its file, or None), ``reason`` (a drop's), ``timing``,
        ``events`` (the loop's), ``progress``, ``completed`` (trials the session has recorded in
        all its runs) and the manifest's last ``log`` events."""

    def ended(self, status: str) -> None:
        """The session ended with ``status``."""

    def paused(self, on: bool, log: list[dict]) -> None:
        """The session waits between trials for the operator (``on``), or goes on again
        (``log``: the manifest's last events)."""

    def wanted(self) -> str | None:
        """The operator's standing request: ``"abort"``, ``"pause"`` or None."""

    def take_notes(self) -> list[tuple[str, str]]:
        """Notes written since the last call: (UTC time written, text)."""


class LiveRunner:
    """Runs the remaining trials of one claimed session live, for any task.

    Parameters
    ----------
    hooks : LiveHooks
        The task's session.
    recorder : SessionRecorder
        The claimed session, new or resumed; begun once the device and the window are up.
    options : LiveOptions
        Device, pacing, window.
    attended : bool
        Wait for SPACE between trials.
    notes : sequence of str
        Lines for the operator once the session is begun.
    unpaced : callable, optional
        ``unpaced(device)``: the whole session without real-time pacing (``--fast``), instead
        of the trial flow; returns the outcome.
    out : text stream, optional
        Where the operator line goes (default stdout).
    """

    def __init__(
        self,
        hooks: LiveHooks,
        recorder: SessionRecorder,
        options: LiveOptions,
        *,
        attended: bool,
        notes=(),
        unpaced: Callable[[Any], Any] | None = None,
        out: TextIO | None = None,
    ) -> None:
        self.hooks = hooks
        self.recorder = recorder
        self.options = options
        self.attended = attended
        self.notes = tuple(notes)
        self.unpaced = unpaced
        self.line = OperatorLine(out if out is not None else sys.stdout)
        self.recorded = 0
        self.dropped = 0
        self.signals = StopSignals()  # replaced by the active one in run()
        self.screens: Screens | None = None
        self.lsl = None
        self.observer: SessionObserver | None = options.monitor
        self._ring_dtype: np.dtype | None = None  # the rows an observer is given

    # -- the whole session -------------------------------------------------------------------

    def run(self):
        """Run the session; the hooks' outcome (``complete``, ``aborted``, ``interrupted``).

        Raises
        ------
        Interrupted
            SIGINT or SIGTERM: the running trial was ramped down and dropped, the manifest says
            ``interrupted`` (or, before the session was begun, nothing was written).
        DeviceError, SessionError
            The device, the loop process or the window could not be started.
        """
        with StopSignals() as signals:
            self.signals = signals
            return self._run(signals)

    def _run(self, signals: StopSignals):
        # The start: window, then the device (the loop process, or in this process); only once
        # they are up is the session written (recorder.begin), so a start that fails leaves
        # nothing behind.
        hooks, options = self.hooks, self.options
        if self.observer is not None and not callable(getattr(hooks, "progress", None)):
            # A task written before the console: refused before anything starts or is written.
            raise SessionError(
                f"monitor: the {type(hooks).__name__} session does not report its progress "
                "(LiveHooks.progress), which a monitor needs; run it without one"
            )
        loop = device = None
        try:
            self.screens = Screens(hooks.display_settings, headless=options.headless,
                                   attended=self.attended, display_hz=hooks.display_hz,
                                   signals=signals)  # fmt: skip
            if self.observer is not None:
                # A screen waiting for SPACE between trials acts on the console's requests too.
                self.screens.requests = self._between_trials
            if self.screens.display.start_note:
                self.line.say(self.screens.display.start_note)
            if options.lsl:
                self.lsl = self._open_lsl()
            if hooks.in_process:
                device = hooks.open_device()
            else:
                loop = LoopProcess(hooks.loop_config(streams=self.lsl is not None), signals=signals)
            signals.check()
            self.recorder.begin()
            self._tell_begun(loop)
            for text in self.notes:
                self.line.say(text)
            if loop is not None:
                self.line.say(loop_ready_line(loop.info))
            try:
                if self.unpaced is not None:
                    return self.unpaced(device)
                return self._run_trials(loop, device)
            except SessionAbort as exc:
                self.line.say(f"session aborted ({exc}); continue it later with --resume")
                self.event({"type": "session_aborted", "reason": str(exc)})
                hooks.end("aborted")
                self._tell_ended("aborted")
                return hooks.outcome("aborted")
            except LoopGone as exc:
                self.line.say(loop_gone_line(exc))
                self.event(loop_gone_event(exc, signals.received))
                hooks.end("interrupted")
                self._tell_ended("interrupted")
                signals.check()
                return hooks.outcome("interrupted")
            except Interrupted:
                self.line.say(
                    f"session interrupted ({signals.received}); continue it later with --resume"
                )
                self.event({"type": "interrupted", "signal": signals.received})
                hooks.end("interrupted")
                self._tell_ended("interrupted")
                raise
        finally:
            if loop is not None:
                loop.close()
            if device is not None:
                device.close()
            if self.lsl is not None:
                self.lsl.close()
            if self.screens is not None:
                self.screens.close()

    def event(self, event: dict) -> None:
        """A session-level event: into the manifest, and onto the LSL marker stream if any."""
        self.recorder.note(event)
        if self.lsl is not None:
            self.lsl.marker(event)

    def _open_lsl(self):
        lsl = self.hooks.lsl_streams()
        self.line.say(f"lsl: streams {', '.join(lsl.source_ids.values())}; waiting for a consumer")
        if not lsl.wait_for_consumers(self.options.lsl_wait_s, check=self.signals.check):
            self.line.say(f"lsl: no consumer after {self.options.lsl_wait_s:g} s; going on")
        return lsl

    def finish(self):
        """End a complete session: its status, the closing screen, the operator's line."""
        hooks = self.hooks
        hooks.end("complete")
        self._tell_ended("complete")
        self.screens.display.screen("Thank you!", ["The session is complete."])
        self.line.say(
            f"session complete: {hooks.completed_count()} {hooks.trials_word} "
            f"({self.recorded} this run, {self.dropped} dropped)"
        )
        return hooks.outcome("complete")

    # -- between trials -----------------------------------------------------------------------

    def _run_trials(self, loop: LoopProcess | None, device):
        hooks, screens = self.hooks, self.screens
        if hooks.done():
            return self.finish()
        fresh = hooks.fresh()
        screens.wait_next("Instructions" if fresh else "Welcome back",
                          hooks.instructions if fresh else RESUMED)  # fmt: skip
        drops = 0
        while not hooks.done():
            self.signals.check()  # a signal between trials: stop before the next one
            self._between_trials()
            spec = hooks.next_spec()
            started = utc_now()
            hooks.before_trial(spec)
            if self.observer is not None:
                self.observer.trial_started(spec, hooks.progress())
            if loop is not None:
                if self.lsl is not None:
                    self.lsl.begin_trial(spec)
                loop.start_trial(spec, paced=True)
                result = self._follow(spec, loop)
            else:
                result = self._in_process(spec, device)
            hooks.after_trial(spec, result)
            streamed = None
            if self.lsl is not None:
                streamed = self.lsl.end_trial(result.data.events, len(result.data.samples))
            reason = hooks.drop_reason(result)
            if reason is None:
                drops = 0
                title = hooks.record(spec, result, started, streamed)
                self.recorded += 1
                self._tell_trial_ended(spec, result, None)
                if title is not None:
                    screens.wait_next(title, ["Press SPACE to start the next trial."])
                continue
            # The trial stopped early: it is dropped (never written) and noted.
            self.dropped += 1
            drops += 1
            data = result.data
            self.recorder.note(dropped_event(spec.run, reason, data, **hooks.dropped(spec)))
            self.line.say(dropped_line(spec.run, reason, data, hooks.rate_hz,
                                       force_end=result.force_end))  # fmt: skip
            self._tell_trial_ended(spec, result, reason)
            self.signals.check()
            if reason == "abort":
                raise SessionAbort("operator abort during a trial")
            if not self.attended and drops >= MAX_UNATTENDED_DROPS:
                raise SessionAbort(f"{drops} trials in a row stopped early ({reason})")
            title = {**PAUSE_TITLES, **hooks.pause_titles}.get(reason, "Paused")
            screens.wait_next(title, [f"The last {hooks.trial_word} will be repeated.",
                                      "Press SPACE to continue."])  # fmt: skip
        return self.finish()

    # -- the observer ---------------------------------------------------------------------------

    def _tell_begun(self, loop: LoopProcess | None) -> None:
        if self.observer is None:
            return
        manifest = self.recorder.manifest
        if loop is not None:
            self._ring_dtype = loop.ring.dtype
        else:  # the in-process loop's rows (see _in_process), with the loop process's fields
            self._ring_dtype = ring_dtype(self.hooks.loop_config(streams=False).ring_fields)
        self.observer.begun({
            "participant": self.recorder.plan.participant, "session": self.recorder.label,
            "protocol": manifest.get("protocol"),
            "device": manifest.get("device"), "rate_hz": self.hooks.rate_hz,
            "ring_fields": list(self._ring_dtype.names), "ring_dtype": self._ring_dtype,
            "study": str(self.recorder.layout.root), "progress": self.hooks.progress(),
            "completed": self.hooks.completed_count(), "log": self._log(),
            "recorded": [(e["run"], self.recorder.kind.trial_kind(e),
                          str(self.recorder.session_dir / e["file"])) for e in manifest["trials"]],
        })  # fmt: skip

    def _tell_trial_ended(self, spec, result: LoopResult, reason: str | None) -> None:
        if self.observer is None:
            return
        from motorlab.session.live import timing_summary

        manifest = self.recorder.manifest
        recorded = None
        if reason is None and manifest["trials"]:
            recorded = str(self.recorder.session_dir / manifest["trials"][-1]["file"])
        self.observer.trial_ended(spec, {
            "run": spec.run, "recorded": recorded, "reason": reason,
            "ticks": len(result.data.samples), "force_end": result.force_end,
            "timing": timing_summary(result.data.timing, self.hooks.rate_hz),
            "events": [dict(e) for e in result.data.events], "progress": self.hooks.progress(),
            "completed": self.hooks.completed_count(), "log": self._log(),
        })  # fmt: skip

    def _log(self) -> list[dict]:
        return [dict(e) for e in self.recorder.manifest["events"][-LOG_EVENTS:]]

    def _tell_ended(self, status: str) -> None:
        if self.observer is not None:
            self.observer.ended(status)

    def _take_notes(self) -> int:
        """Write the observer's notes into the manifest (here: the recorder is this thread's);
        how many there were."""
        if self.observer is None:
            return 0
        notes = self.observer.take_notes()
        for noted_utc, text in notes:
            self.recorder.add_note(text, noted_utc=noted_utc)
        return len(notes)

    def _between_trials(self) -> bool:
        """The observer's requests before a trial, or while a screen waits for SPACE: an abort
        (:class:`SessionAbort`), or a pause until it is lifted (then True)."""
        if self.observer is None:
            return False
        self._take_notes()
        wanted = self.observer.wanted()
        paused = wanted == "pause"
        if paused:
            from motorlab.session.display import ABORT

            self.line.say("paused from the console; continue there")
            self.event({"type": "console_pause"})
            self.observer.paused(True, self._log())
            self.screens.display.screen("Paused", ["The session will continue shortly."])
            while (wanted := self.observer.wanted()) == "pause":
                self.signals.check()
                if self._take_notes():
                    self.observer.paused(True, self._log())  # the notes show in its log
                if ABORT in self.screens.keys():  # ESC still aborts, as on every screen
                    raise SessionAbort("operator abort between trials")
                time.sleep(self.screens.frame_s)
            if wanted is None:
                self.event({"type": "console_continue"})
            self.observer.paused(False, self._log())
        if wanted == "abort":
            raise SessionAbort("operator abort from the console")
        return paused

    # -- during a trial -----------------------------------------------------------------------

    def stop_on_keys(self, stop: Callable[[int], None]) -> None:
        """Poll the keys; a signal, ESC/Q or P stops the running trial through ``stop``."""
        from motorlab.session.display import ABORT, PAUSE

        keys = self.screens.keys()
        if self.signals.received is not None:
            stop(STOP_INTERRUPT)
        elif ABORT in keys:
            stop(STOP_ABORT)
        elif PAUSE in keys:
            stop(STOP_PAUSE)

    def _follow(self, spec, loop: LoopProcess) -> LoopResult:
        """Draw the trial from the ring and poll keys until the loop hands the trial back."""
        # A signal stops the trial from the handler itself: the ramp starts at once.
        interrupt = self.signals.on_signal(lambda: loop.stop(STOP_INTERRUPT))
        try:
            while True:
                result = loop.poll_result(self.screens.frame_s)
                rows = loop.ring.pop_available()
                if self.lsl is not None:
                    self.lsl.push_rows(rows)
                self.hooks.follow_rows(spec, rows)
                lost = loop.ring.lost
                if self.observer is not None:
                    self.observer.rows(rows, lost)
                if result is not None:
                    return result
                self.hooks.follow_frame(spec, lost)
                self.stop_on_keys(loop.stop)
                if self.observer is not None:
                    self._take_notes()
                    if self.observer.wanted() == "abort":
                        loop.stop(STOP_ABORT)
        finally:
            self.signals.forget(interrupt)

    def _in_process(self, spec, device) -> LoopResult:
        """The device lives with the window: the paced loop runs here and draws every frame."""
        hooks = self.hooks
        guard, constraint = hooks.in_process_guard(device)
        flag = StopFlag()
        every = max(1, round(hooks.rate_hz / hooks.display_hz))
        loops: list = []

        def stop(code: int) -> None:
            flag.value = code

        # Watched, the loop pushes its rows into a ring of this process, as the loop process
        # does into the shared one; the observer is handed copies of them at every frame, here
        # on the loop's own thread between its ticks, and the last ones at the trial's end.
        ring = self._watch_ring()
        observer = self.observer

        def on_tick(i: int, samples: np.ndarray) -> None:
            if i % every:
                return
            hooks.tick_frame(spec, i, samples, loops[0])
            self.stop_on_keys(stop)
            if observer is not None:
                observer.rows(ring.pop_available(), ring.lost)
                if observer.wanted() == "abort":  # the ESC key's stop, and its ramp
                    stop(STOP_ABORT)

        try:
            result = run_paced_trial(
                spec, device, guard=guard, constraint=constraint, method=self.options.method,
                paced=True, stop_flag=flag, on_tick=on_tick, on_start=loops.append, ring=ring,
            )  # fmt: skip
            if observer is not None:
                observer.rows(ring.pop_available(), ring.lost)
            return result
        finally:
            if ring is not None:
                ring.close()
                ring.unlink()

    def _watch_ring(self) -> SharedRing | None:
        """The ring an in-process trial pushes its rows into for the observer (None unwatched:
        the loop then pushes nothing)."""
        if self.observer is None:
            return None
        return SharedRing.create(self._ring_dtype, max(1024, int(4 * self.hooks.rate_hz)))
