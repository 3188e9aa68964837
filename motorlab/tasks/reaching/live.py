"""``motorlab run`` for a reaching protocol: one participant's reaches, live, one file per reach.

The session has the same layout, manifest format and trial files as a simulated reaching
study (:mod:`motorlab.tasks.reaching.simulate`), so ``motorlab analyze`` reads both alike::

    STUDY/participants.tsv
    STUDY/sub-<id>/ses-reach/session.json                   motorlab-reach-session/1
    STUDY/sub-<id>/ses-reach/sub-<id>_ses-reach_run-<nnnn>_reach.mcap

Each reach runs in the real-time loop (:func:`~motorlab.session.rtloop.run_paced_trial` with a
:class:`~motorlab.tasks.reaching.trial.ReachTickLoop`): in the loop process for devices with
motors (udp, Force Dimension, OpenHaptics), in this process for the mouse, which belongs to the
window.  The same guard, limits, stop flag and ramp as the resonance task apply; a reach that
stops early (ESC, P, Ctrl-C, a safety limit, a lost link, a vendor error) is dropped, noted in
the manifest and run again; a reach whose hand never held still in the start is dropped too.

Before anything is written, the session refuses a protocol its device cannot render (a curl
field or a force channel on a device without motors) and force channels that are not passive
at the protocol's rate with the device's own damping (Colgate and Schenkel:
``b_device > K T / 2 + |B|``, :func:`~motorlab.tasks.reaching.engine.channel_passivity`).

Data safety is the resonance session's: the manifest is rewritten atomically after every
reach, an existing session is refused unless resumed (``--resume``) or replaced (``--force``,
the old one moved aside), and a start that fails leaves nothing behind.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from motorlab.errors import SessionError
from motorlab.recording import TrialRecord
from motorlab.session.live import (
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
from motorlab.session.recorder import SessionRecorder, utc_now
from motorlab.session.rtloop import (
    STOP_ABORT,
    STOP_INTERRUPT,
    STOP_PAUSE,
    LoopConfig,
    LoopGone,
    LoopProcess,
    LoopResult,
    loop_guard,
    run_paced_trial,
)
from motorlab.session.signals import Interrupted, StopSignals
from motorlab.tasks.reaching.layout import LAYOUT
from motorlab.tasks.reaching.protocol import ReachingProtocol
from motorlab.tasks.reaching.schedule import ReachingPlan, ReachTrial
from motorlab.tasks.reaching.simulate import (
    ReachSessionKind,
    attachments,
    go_delay_s,
    trial_metadata,
)
from motorlab.tasks.reaching.trial import (
    KIND,
    ReachTrialSpec,
    movement_time_s,
    went,
)

#: Consecutive dropped reaches after which an unattended session gives up (status "aborted").
MAX_UNATTENDED_DROPS = 3

INSTRUCTIONS = (
    "Move the cursor into the grey circle and hold it still.",
    "When the target turns green, move the cursor straight into it.",
    "P pauses, ESC stops.  Press SPACE to start.",
)


# --------------------------------------------------------------------------- the checks


def _force_trials(protocol: ReachingProtocol) -> str | None:
    """What in the protocol renders a force (for the refusal line), or None."""
    for phase in protocol.phases:
        if phase.perturbation.kind == "curl":
            return f"a curl field (phase '{phase.name}')"
        if (phase.clamp is not None and phase.clamp.type == "channel") or any(
            c.type == "channel" for c in phase.catch
        ):
            return f"force channels (phase '{phase.name}')"
    return None


def _channels(plan: ReachingPlan) -> list[tuple[float, float]]:
    """The distinct (stiffness, damping) of the plan's force channels."""
    seen = {
        (t.channel.stiffness_n_per_m, t.channel.damping_n_s_per_m)
        for t in plan.trials
        if t.rendered == "channel" and t.channel is not None
    }
    return sorted(seen)


def device_damping(options: LiveOptions) -> tuple[float | None, str]:
    """The device's own damping, N s/m, and where it comes from (None: not known)."""
    if options.device_damping_n_s_per_m is not None:
        return float(options.device_damping_n_s_per_m), "--device-damping"
    if options.device_config is not None:
        from motorlab.devices.config import load_device_config

        config = load_device_config(options.device_config)
        if config.damping_n_s_per_m is not None:
            return float(config.damping_n_s_per_m), str(options.device_config)
    return None, ""


def check_reaching_options(
    protocol: ReachingProtocol, plan: ReachingPlan, options: LiveOptions
) -> list[str]:
    """Refuse what cannot run (before any file is touched); return lines for the operator.

    Raises
    ------
    DeviceError, SessionError
        As :func:`~motorlab.session.live.check_options`; a simulated resonance participant,
        ``--fast`` or ``--lsl``; a force-rendering protocol on a device without motors; force
        channels with the device's damping unknown or not passive.
    """
    from motorlab.devices.registry import capabilities_of
    from motorlab.tasks.reaching.engine import channel_passivity

    check_options(options)
    caps = capabilities_of(options.device)
    if caps.simulated:
        raise SessionError(
            f"device {options.device!r}: simulates a resonance-task participant, not a reach; "
            f"simulate a reaching study with 'motorlab simulate {protocol.name}.yaml'"
        )
    if options.lsl:
        raise SessionError("lsl: not available for reaching sessions yet; run without --lsl")
    forces = _force_trials(protocol)
    if forces is not None and not caps.has_motors:
        raise SessionError(
            f"device {options.device!r} renders no force and protocol '{protocol.name}' has "
            f"{forces}; run it on a device with motors, or use a rotation protocol"
        )
    lines = []
    channels = _channels(plan)
    if channels:
        damping, source = device_damping(options)
        if damping is None:
            raise SessionError(
                f"protocol '{protocol.name}' has force channels, whose passivity depends on the "
                f"device's own damping: set damping_n_s_per_m in the device configuration, or "
                f"pass --device-damping N_S_PER_M (measured on the device)"
            )
        rate = float(protocol.rates.haptic_hz)
        for k, b in channels:
            ok, _margin, message = channel_passivity(k, rate, damping, b)
            if not ok:
                raise SessionError(f"{message} (device damping from {source})")
            lines.append(f"{message} (device damping from {source})")
    return lines


# ------------------------------------------------------------------------ the recorder


def claim_session(
    study,
    protocol: ReachingProtocol,
    plan: ReachingPlan,
    *,
    device: str,
    resume=False,
    force=False,
) -> SessionRecorder:
    """Claim (lock and check) one participant's live reaching session: the shared
    :meth:`~motorlab.session.recorder.SessionRecorder.claim` with the reaching session kind.

    Raises
    ------
    DataExistsError
        The session exists and neither ``resume`` nor ``force`` is given.
    LockedError, SessionError
        Locked by another process; resuming a session recorded otherwise or with missing
        or changed files.
    """
    return SessionRecorder.claim(study, protocol, plan, kind=ReachSessionKind(), device=device,
                                 resume=resume, force=force)  # fmt: skip


# ------------------------------------------------------------------------- the session


@dataclass(frozen=True)
class ReachOutcome:
    """How a live reaching session ended: ``complete``, ``aborted`` or ``interrupted`` (its
    real-time loop process died or was ended)."""

    status: str
    trials_recorded: int
    trials_dropped: int


def feedback_message(protocol: ReachingProtocol, samples: np.ndarray, rate_hz: float) -> str:
    """The speed feedback after a reach: ``Good``, ``Too slow``, ``Too fast`` or ``Time out``."""
    timing = protocol.timing
    moving = samples[samples["phase"] == 1]
    mt = movement_time_s(samples, rate_hz)
    if not math.isfinite(mt):
        return "Time out"
    if timing.peak_speed_m_s is not None and moving.size:
        peak = float(np.hypot(moving["vx_m_s"], moving["vy_m_s"]).max())
        low, high = timing.peak_speed_m_s
        return "Too slow" if peak < low else "Too fast" if peak > high else "Good"
    if timing.too_slow_s is not None and mt > timing.too_slow_s:
        return "Too slow"
    if timing.too_fast_s is not None and mt < timing.too_fast_s:
        return "Too fast"
    return "Good"


class ReachSession:
    """Runs the remaining reaches of one claimed session; see :func:`run_reaching_session`."""

    def __init__(self, protocol, recorder: SessionRecorder, options: LiveOptions, *, out=None):
        from motorlab.devices.registry import capabilities_of

        self.protocol = protocol
        self.recorder = recorder
        self.plan = recorder.plan
        self.options = options
        self.rate_hz = float(protocol.rates.haptic_hz)
        self.display_hz = float(protocol.rates.display_hz)
        self.capabilities = capabilities_of(options.device)
        attended = options.attended
        self.attended = (not options.headless) if attended is None else attended
        self.line = OperatorLine(out if out is not None else sys.stdout)
        self.recorded = 0
        self.dropped = 0
        self.signals = StopSignals()
        self._snapshot_done = options.snapshot is None
        self._snapshot = None
        self._screens = None
        self._display = None
        self._attachments = attachments(protocol, recorder.plan)

    def spec(self, run: int, trial: ReachTrial) -> ReachTrialSpec:
        from motorlab.tasks.reaching.learner import target_position_m

        p = self.protocol
        target = target_position_m(trial.direction_deg, p.targets.distance_m)
        return ReachTrialSpec(
            participant=self.plan.participant, run=run, trial=trial, start_m=(0.0, 0.0),
            target_m=(float(target[0]), float(target[1])), rate_hz=self.rate_hz,
            hold_s=p.timing.hold_s, go_delay_s=go_delay_s(p, self.plan.participant,
                                                          self.plan.seed, run),
            max_movement_s=p.timing.max_movement_s, start_radius_m=p.targets.start_radius_m,
            target_radius_m=p.targets.target_radius_m,
        )  # fmt: skip

    def run(self, passivity_lines=()) -> ReachOutcome:
        with StopSignals() as signals:
            self.signals = signals
            return self._run(signals, passivity_lines)

    def _run(self, signals: StopSignals, passivity_lines) -> ReachOutcome:
        from motorlab.devices.registry import open_device

        loop = device = None
        screens = None
        try:
            screens = self._screens = Screens(self.protocol.display, headless=self.options.headless,
                                              attended=self.attended, display_hz=self.display_hz,
                                              signals=signals)  # fmt: skip
            display = self._display = screens.display
            if display.start_note:
                self.line.say(display.start_note)
            if self.capabilities.needs_window:
                device = open_device(self.options.device, participant=self.plan.participant,
                                     display=self.protocol.display, planar=True)  # fmt: skip
            else:
                loop = LoopProcess(
                    LoopConfig(
                        device=self.options.device, participant=self.plan.participant,
                        seed=self.options.seed, rate_hz=self.rate_hz,
                        safety=self.protocol.safety, y_constraint=None, token=self.options.token,
                        connect_timeout_s=self.options.connect_timeout_s,
                        device_config=self.options.device_config, ring_fields=LAYOUT.ring_fields,
                    ),
                    signals=signals,
                )  # fmt: skip
            signals.check()
            self.recorder.begin()
            for text in passivity_lines:
                self.line.say(text)
            if loop is not None:
                self.line.say(loop_ready_line(loop.info))
            try:
                return self._run_reaches(display, loop, device)
            except SessionAbort as exc:
                self.line.say(f"session aborted ({exc}); continue it later with --resume")
                self.recorder.note({"type": "session_aborted", "reason": str(exc)})
                self.recorder.end("aborted")
                return ReachOutcome("aborted", self.recorded, self.dropped)
            except LoopGone as exc:
                self.line.say(loop_gone_line(exc))
                self.recorder.note(loop_gone_event(exc, signals.received))
                self.recorder.end("interrupted")
                signals.check()
                return ReachOutcome("interrupted", self.recorded, self.dropped)
            except Interrupted:
                self.line.say(
                    f"session interrupted ({signals.received}); continue it later with --resume"
                )
                self.recorder.note({"type": "interrupted", "signal": signals.received})
                self.recorder.end("interrupted")
                raise
        finally:
            if loop is not None:
                loop.close()
            if device is not None:
                device.close()
            if screens is not None:
                screens.close()

    # -- between reaches ----------------------------------------------------------------------

    def _run_reaches(self, display, loop, mouse) -> ReachOutcome:
        trials = self.plan.trials
        total = len(trials)
        first = self.recorder.recorded + 1
        if first > total:
            return self._finish()
        self._screens.wait_next(
            "Instructions" if first == 1 else "Welcome back",
            INSTRUCTIONS if first == 1 else ("The session continues where it stopped.",
                                             "Press SPACE to start."),
        )  # fmt: skip
        drops = 0
        run = first
        message = None
        while run <= total:
            self.signals.check()  # a signal between reaches: stop before the next one
            trial = trials[run - 1]
            spec = self.spec(run, trial)
            started = utc_now()
            # The start circle (and the last feedback) before the loop runs: the frame's fonts
            # are loaded now, not in the loop's first tick.
            self._draw(spec, None, 0, False, 0.0, message)
            if loop is not None:
                loop.start_trial(spec, paced=True)
                result = self._follow(spec, loop, message)
            else:
                result = self._in_process(spec, mouse, message)
            data = result.data
            self._save_snapshot()
            if not result.stop and went(data):
                drops = 0
                message = feedback_message(self.protocol, data.samples, self.rate_hz)
                meta = trial_metadata(
                    self.protocol, self.plan, trial, start_m=spec.start_m, target_m=spec.target_m,
                    run=run, go_delay_s=spec.go_delay_s, device=self.options.device,
                )  # fmt: skip
                meta.update(
                    started_utc=started,
                    feedback=message,
                    loop=timing_summary(data.timing, self.rate_hz,
                                        clock_start_s=result.clock_start_s),
                    **result.extra,
                )  # fmt: skip
                record = TrialRecord(samples=data.samples, timing=data.timing, events=data.events,
                                     metadata=meta, attachments=self._attachments,
                                     layout=LAYOUT)  # fmt: skip
                self.recorder.record_trial(record, run=run, trial_kind=KIND)
                self.recorded += 1
                self.line.say(
                    f"run {run} of {total}: {trial.phase} {trial.rendered} "
                    f"{trial.direction_deg:g} deg recorded ({len(data.samples)} ticks), {message}"
                )
                run += 1
                continue
            reason = result.stop or "no_start"
            self.dropped += 1
            drops += 1
            self.recorder.note(dropped_event(run, reason, data))
            self.line.say(dropped_line(run, reason, data, self.rate_hz,
                                       force_end=result.force_end))  # fmt: skip
            self.signals.check()
            if reason == "abort":
                raise SessionAbort("operator abort during a trial")
            if not self.attended and drops >= MAX_UNATTENDED_DROPS:
                raise SessionAbort(f"{drops} trials in a row stopped early ({reason})")
            title = {**PAUSE_TITLES, "no_start": "Hold the cursor still in the grey circle"}.get(
                reason, "Paused"
            )
            self._screens.wait_next(title, ["The last reach will be repeated.",
                                    "Press SPACE to continue."])  # fmt: skip
            message = None
        return self._finish()

    def _finish(self) -> ReachOutcome:
        self.recorder.end("complete")
        self._display.screen("Thank you!", ["The session is complete."])
        self.line.say(
            f"session complete: {self.recorder.recorded} reaches ({self.recorded} this run, "
            f"{self.dropped} dropped)"
        )
        return ReachOutcome("complete", self.recorded, self.dropped)

    # -- during a reach -----------------------------------------------------------------------

    def _draw(self, spec: ReachTrialSpec, cursor, state: int, shown: bool, t_s: float,
              message) -> None:  # fmt: skip
        from motorlab.tasks.reaching.layout import ReachState

        go = state != ReachState.WAITING
        self._display.reach_frame(
            start_m=spec.start_m, target_m=spec.target_m if shown else None, cursor_m=cursor,
            start_radius_m=spec.start_radius_m, target_radius_m=spec.target_radius_m, go=go,
            message=message if not go else None,
            status=f"reach {spec.run} of {len(self.plan.trials)}",
        )  # fmt: skip
        if not self._snapshot_done and go and self._snapshot is None:
            # A copy now (about a millisecond), the PNG written after the reach: encoding it
            # here would stall the in-process loop past its watchdog.
            self._snapshot = self._display.surface.copy()
        self.line.update(f"run {spec.run}/{len(self.plan.trials)} {t_s:6.2f} s")

    def _save_snapshot(self) -> None:
        if self._snapshot is not None and not self._snapshot_done:
            import pygame

            pygame.image.save(self._snapshot, str(self.options.snapshot))
            self._snapshot_done = True

    def _keys(self, flag) -> None:
        from motorlab.session.display import ABORT, PAUSE

        keys = self._display.poll_keys()
        if self.signals.received is not None:
            flag(STOP_INTERRUPT)
        elif ABORT in keys:
            flag(STOP_ABORT)
        elif PAUSE in keys:
            flag(STOP_PAUSE)

    def _follow(self, spec: ReachTrialSpec, loop: LoopProcess, message) -> LoopResult:
        """Draw the reach from the ring and poll keys until the loop hands it back."""
        interrupt = self.signals.on_signal(lambda: loop.stop(STOP_INTERRUPT))
        frame_s = 1.0 / self.display_hz
        try:
            while True:
                result = loop.poll_result(frame_s)
                rows = loop.ring.pop_available()
                rows = rows[rows["run"] == spec.run]
                if result is not None:
                    return result
                if rows.size:
                    last = rows[-1]
                    self._draw(spec, (float(last["cursor_x_m"]), float(last["cursor_y_m"])),
                               int(last["state"]), bool(last["target_shown"]),
                               float(last["t_s"]), message)  # fmt: skip
                self._keys(loop.stop)
        finally:
            self.signals.forget(interrupt)

    def _in_process(self, spec: ReachTrialSpec, mouse, message) -> LoopResult:
        """The mouse lives with the window: the paced loop runs here and draws every frame."""
        guard = loop_guard(self.protocol.safety, self.rate_hz, mouse)
        flag = StopFlag()
        every = max(1, round(self.rate_hz / self.display_hz))

        def stop(code: int) -> None:
            flag.value = code

        loops = []

        def on_tick(i: int, samples: np.ndarray) -> None:
            if i % every:
                return
            _x, _y, cx, cy, _fy, state, shown = loops[0].ring_tail
            self._draw(spec, (cx, cy), state, bool(shown), i / self.rate_hz, message)
            self._keys(stop)

        return run_paced_trial(spec, mouse, guard=guard, constraint=None, paced=True,
                               stop_flag=flag, on_tick=on_tick, on_start=loops.append)  # fmt: skip


def run_reaching_session(
    protocol: ReachingProtocol,
    recorder: SessionRecorder,
    options: LiveOptions,
    *,
    passivity_lines=(),
    out: TextIO | None = None,
) -> ReachOutcome:
    """Run the remaining reaches of ``recorder``'s session live.

    Returns
    -------
    ReachOutcome
        ``complete`` or ``aborted`` (resume it with ``--resume``).

    Raises
    ------
    Interrupted
        SIGINT or SIGTERM: the running reach was ramped down and dropped, the manifest says
        ``interrupted``.
    DeviceError, SessionError
        The device, the loop process or the window could not be started.
    """
    return ReachSession(protocol, recorder, options, out=out).run(passivity_lines)
