"""``motorlab run`` for a tracking protocol: one participant's trials, live, one file per trial.

The session has the layout, manifest format and trial files of a simulated tracking study
(:mod:`motorlab.tasks.tracking.simulate`), so ``motorlab analyze`` reads both alike.  Each trial
runs in the real-time loop (:func:`~motorlab.session.rtloop.run_paced_trial` with a
:class:`TrackTickLoop`): in the loop process for devices with motors (udp, Force Dimension,
OpenHaptics), in this process for the mouse, which belongs to the window.  Per tick the loop
reads the hand, computes the cursor through the phase's plant (the hand; rotated; mirrored; or
x2 of the resonance engine driven by the hand, block 2 starting at rest where the hand's
spring holds it, x2 = G x1), and commands the engine's force through the
session's safety guard: faded in from the trial's start, out to exactly zero at its end, and
ramped to zero on an abort, a trip, a lost device or a NaN, as in every motorlab loop.  The
target and cursor are drawn at the display rate; the tracking error is shown after each trial.
The mouse runs ``direct``, ``rotation`` and ``mirror`` plants; a ``system`` plant needs a
device with motors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from motorlab.devices.base import Device, TrialInfo
from motorlab.errors import SessionError
from motorlab.recording import TrialRecord
from motorlab.recording.model import empty_timing
from motorlab.session.live import LiveOptions, PlannedSession, check_options, timing_summary
from motorlab.session.recorder import SessionRecorder
from motorlab.session.rtloop import LoopResult, loop_guard
from motorlab.session.runner import LiveRunner
from motorlab.session.safety import SafetyGuard
from motorlab.session.trial import TrialData
from motorlab.tasks.tracking.layout import LAYOUT, PHASE_ANALYSED, PHASE_LEAD_IN
from motorlab.tasks.tracking.simulate import (
    KIND,
    SESSION,
    TrackingPlan,
    TrackingSessionKind,
    TrackTrial,
    plan_session,
    rms_error_m,
    trial_metadata,
)

INSTRUCTIONS = (
    "Keep the white dot (your cursor) inside the moving ring.",
    "Follow it as closely as you can; your tracking error is shown after each trial.",
    "P pauses, ESC stops.  Press SPACE to start.",
)


def check_tracking_options(protocol, options: LiveOptions) -> list[str]:
    """Refuse what cannot run, before any file is touched.

    Raises
    ------
    DeviceError, SessionError
        As :func:`~motorlab.session.live.check_options`; a simulated participant of another
        task, ``--lsl``; a ``system`` plant on a device without motors (the mouse).
    """
    from motorlab.devices.registry import capabilities_of

    check_options(options)
    caps = capabilities_of(options.device)
    if caps.simulated:
        raise SessionError(
            f"device {options.device!r}: simulates a resonance-task participant, not a "
            f"tracker; simulate a tracking study with 'motorlab simulate {protocol.name}.yaml'"
        )
    if options.lsl:
        raise SessionError("lsl: not available for tracking sessions yet; run without --lsl")
    for phase in protocol.phases:
        if phase.plant.kind == "system" and not caps.has_motors:
            raise SessionError(
                f"device {options.device!r} renders no force and phase '{phase.name}' of "
                f"protocol '{protocol.name}' has a system plant, whose force the hand feels; "
                "run it on a device with motors"
            )
    return []


def plan_live(protocol, participant: str, *, seed: int, options: LiveOptions):
    """The session's plan and the lines for the operator (the checks first)."""
    lines = check_tracking_options(protocol, options)
    return plan_session(protocol, participant, seed=seed), tuple(lines)


def claim_session(study, protocol, plan: TrackingPlan, *, device: str, resume=False,
                  force=False) -> SessionRecorder:  # fmt: skip
    """Claim (lock and check) one participant's live tracking session."""
    return SessionRecorder.claim(study, protocol, plan, kind=TrackingSessionKind(None),
                                 device=device, resume=resume, force=force)  # fmt: skip


@dataclass(frozen=True)
class TrackSpec:
    """Everything the loop needs for one live trial (picklable: it goes to the loop process)."""

    participant: str
    run: int
    trial: TrackTrial
    rate_hz: float
    n_ticks: int
    lead_in_ticks: int
    target_x: np.ndarray
    target_y: np.ndarray
    comps: Any
    kind: str = KIND
    seating: str = SESSION
    extra: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return self.n_ticks / self.rate_hz

    def info(self) -> TrialInfo:
        return TrialInfo.of(self, extra={"task": "tracking", "plant": self.trial.plant["kind"]})

    def make_loop(self, device: Device, *, guard: SafetyGuard, constraint=None,
                  method: str = "exact") -> TrackTickLoop:  # fmt: skip
        """This trial's :class:`TrackTickLoop` (the plane is the task: no ``constraint``)."""
        return TrackTickLoop(self, device, guard=guard)


_INF = math.inf


class TrackTickLoop:
    """The per-tick work of one live tracking trial; the interface of
    :class:`~motorlab.session.trial.TickLoop` (:meth:`tick`, :meth:`ramp_tick`,
    :meth:`finish`, ``samples``, ``timing``, ``ticks_done``, ``ring_tail``, ``done``)."""

    def __init__(self, spec: TrackSpec, device: Device, *, guard: SafetyGuard) -> None:
        from motorlab.tasks.tracking.fit import plant_model
        from motorlab.tasks.tracking.signals import plant_matrix, plant_system

        self.spec, self.device, self.guard = spec, device, guard
        n = spec.n_ticks
        self.samples = np.zeros(n, dtype=LAYOUT.dtype)
        self.timing = empty_timing(n)
        self.ticks_done = 0
        self.done = False
        self._dt = 1.0 / spec.rate_hz
        plant = plant_model(spec.trial.plant)
        (self._p11, self._p12), (self._p21, self._p22) = (
            (float(v) for v in row) for row in plant_matrix(plant)
        )
        system = plant_system(plant)
        self._sims = None
        self._started = False
        self._gain = system.G if system is not None else 1.0
        if system is not None:
            from motorlab.engine.simulate import Simulator

            self._sims = (Simulator(system, spec.rate_hz), Simulator(system, spec.rate_hz))
        self._tx = [float(v) for v in spec.target_x]
        self._ty = [float(v) for v in spec.target_y]
        guard.schedule(onset_tick=0, end_tick=n - 1)
        self._finite = (0.0, 0.0, 0.0, 0.0)
        self.ring_tail: tuple = (self._tx[0], self._ty[0], 0.0, 0.0, 0.0, 0.0)

    def _cursor(self, x: float, y: float, vx: float, vy: float) -> tuple[float, ...]:
        """Cursor (x, y) and the force the plant asks for (fx, fy)."""
        if self._sims is None:
            return (self._p11 * x + self._p12 * y, self._p21 * x + self._p22 * y, 0.0, 0.0)
        if not self._started:
            # block 2 starts at rest on the hand's spring (x2 = G x1): no force jumps at tick 0
            self._started = True
            g = self._gain
            self._sims[0].reset(g * x, g * vx, x, vx)
            self._sims[1].reset(g * y, g * vy, y, vy)
        cx, _, _, fx = self._sims[0].step(x, vx)
        cy, _, _, fy = self._sims[1].step(y, vy)
        return cx, cy, fx, fy

    def tick(self, i: int) -> tuple[float, float]:
        """Run tick ``i`` and return the commanded (fx, fy) in N."""
        t = i * self._dt
        hand = self.device.read(t)
        x, y, vx, vy = hand.x_m, hand.y_m, hand.v_m_s, hand.vy_m_s
        if -_INF < x < _INF and -_INF < y < _INF and -_INF < vx < _INF and -_INF < vy < _INF:
            self._finite = (x, y, vx, vy)
        ex, ey, evx, evy = self._finite  # the guard trips on the raw values below
        cx, cy, rx, ry = self._cursor(ex, ey, evx, evy)
        guard = self.guard
        fx, fy = guard.apply(t, x, vx, rx, ry, y_m=y, vy_m_s=vy)
        self.device.write(fx, fy)
        tx, ty = self._tx[i], self._ty[i]
        phase = PHASE_LEAD_IN if i < self.spec.lead_in_ticks else PHASE_ANALYSED
        self.samples[i] = (t, tx, ty, ex, ey, evx, evy, cx, cy, rx, ry, fx, fy, guard.envelope,
                           phase)  # fmt: skip
        self.ring_tail = (tx, ty, cx, cy, ex, ey)
        self.ticks_done = i + 1
        return fx, fy

    def ramp_tick(self, i: int) -> tuple[float, float]:
        """Tick ``i`` after the device failed to report the hand: the guard's ramp only."""
        t = i * self._dt
        fx, fy = self.guard.apply(t, math.nan, math.nan, 0.0, 0.0)
        self.device.write(fx, fy)
        ex, ey, evx, evy = self._finite
        prev = self.samples[i - 1] if i else self.samples[0]
        self.samples[i] = (t, self._tx[i], self._ty[i], ex, ey, evx, evy, prev["cursor_x_m"],
                           prev["cursor_y_m"], 0.0, 0.0, fx, fy, self.guard.envelope,
                           prev["phase"])  # fmt: skip
        self.ticks_done = i + 1
        return fx, fy

    def finish(self, *, aborted: bool = False, paced: bool = False) -> TrialData:
        n = self.ticks_done
        t_end = (n - 1) * self._dt if n else 0.0
        events = [{"t_s": 0.0, "type": "start"}, *self.guard.drain_events()]
        if n > self.spec.lead_in_ticks:
            events.append({"t_s": self.spec.lead_in_ticks * self._dt, "type": "analysed"})
        events.append({"t_s": t_end, "type": "abort" if aborted else "end", "ticks": n})
        events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
        return TrialData(samples=self.samples[:n].copy(),
                         timing=self.timing[:n].copy() if paced else empty_timing(0),
                         events=events, aborted=aborted)  # fmt: skip


@dataclass(frozen=True)
class TrackingOutcome:
    """How a live tracking session ended: ``complete``, ``aborted`` or ``interrupted``."""

    status: str
    trials_recorded: int
    trials_dropped: int


class TrackingSession(PlannedSession):
    """The tracking task's hooks of :class:`~motorlab.session.runner.LiveRunner`."""

    instructions = INSTRUCTIONS
    task_word = "tracking"
    layout = LAYOUT
    outcome_class = TrackingOutcome
    trial_word = "trial"
    trials_word = "trials"
    pause_titles: ClassVar[dict[str, str]] = {}

    def __init__(self, protocol, recorder: SessionRecorder, options: LiveOptions, *, out=None,
                 notes=()):  # fmt: skip
        from motorlab.devices.registry import capabilities_of

        self.protocol, self.recorder, self.plan = protocol, recorder, recorder.plan
        self.options = options
        self.rate_hz = float(protocol.rates.haptic_hz)
        self.display_hz = float(protocol.rates.display_hz)
        self.display_settings = protocol.display
        self.in_process = capabilities_of(options.device).needs_window
        attended = (not options.headless) if options.attended is None else options.attended
        self._snapshot_done = options.snapshot is None
        self._snapshot = None
        self._message = None  # the last trial's error, shown before the next
        self._last = None
        self.runner = LiveRunner(self, recorder, options, attended=attended, notes=notes,
                                 out=out)  # fmt: skip
        self.line = self.runner.line

    @property
    def signals(self):
        return self.runner.signals

    def spec(self, run: int, trial: TrackTrial) -> TrackSpec:
        from motorlab.devices.simbase import stream_rng
        from motorlab.tasks.tracking.signals import (
            components,
            lead_in_ticks,
            n_ticks,
            target_path,
            trial_phases,
        )  # fmt: skip

        p = self.protocol
        rng = stream_rng(p.seed, self.plan.participant, self.plan.seed, "trial", run)
        comps = components(p, *trial_phases(p, rng))
        tx, ty = target_path(p, comps)
        return TrackSpec(self.plan.participant, run, trial, self.rate_hz, n_ticks(p),
                         lead_in_ticks(p), tx, ty, comps)  # fmt: skip

    def progress(self) -> dict:
        from motorlab.tasks.tracking.signals import n_ticks

        run = self.recorder.recorded + 1
        trials = self.plan.trials
        left = max(0, len(trials) - run + 1) * n_ticks(self.protocol) / self.rate_hz
        return {
            "planned": len(trials),
            "phase": trials[run - 1].phase if run <= len(trials) else "done",
            "time_left_s": left,  # every tracking trial lasts the protocol's trial length
            "criterion": None,
            "feedback": self._message,
        }

    def next_spec(self) -> TrackSpec:
        run = self.recorder.recorded + 1
        return self.spec(run, self.plan.trials[run - 1])

    def before_trial(self, spec: TrackSpec) -> None:
        self._last = None
        self._draw(spec, (spec.target_x[0], spec.target_y[0]), None, 0.0)

    def after_trial(self, spec, result: LoopResult) -> None:
        if self._snapshot is not None and not self._snapshot_done:
            import pygame

            pygame.image.save(self._snapshot, str(self.options.snapshot))
            self._snapshot_done = True

    def drop_reason(self, result: LoopResult) -> str | None:
        return result.stop or None

    def dropped(self, spec) -> dict:
        self._message = None
        return {}

    def record(self, spec: TrackSpec, result: LoopResult, started_utc: str, streamed):
        data, trial, run = result.data, spec.trial, spec.run
        meta = trial_metadata(self.protocol, participant=self.plan.participant, run=run,
                              trial=trial, comps=spec.comps, device=self.options.device,
                              paced=True)  # fmt: skip
        error = rms_error_m(self.protocol, data.samples)
        meta.update(rms_error_m=error, started_utc=started_utc,
                    loop=timing_summary(data.timing, self.rate_hz,
                                        clock_start_s=result.clock_start_s),
                    **result.extra)  # fmt: skip
        record = TrialRecord(samples=data.samples, timing=data.timing, events=data.events,
                             metadata=meta,
                             attachments={"protocol.yaml": self.protocol.source_text.encode()},
                             layout=LAYOUT)  # fmt: skip
        self.recorder.record_trial(record, run=run, trial_kind=KIND)
        self._message = f"Tracking error {error * 1e3:.1f} mm"
        self.line.say(f"run {run} of {len(self.plan.trials)}: {trial.phase} "
                      f"{trial.plant['kind']} recorded ({len(data.samples)} ticks), "
                      f"error {error * 1e3:.1f} mm")  # fmt: skip
        return None  # the error shows on the next trial's first frame

    def follow_rows(self, spec: TrackSpec, rows: np.ndarray) -> None:
        rows = rows[rows["run"] == spec.run]
        self._last = rows[-1] if rows.size else None

    def follow_frame(self, spec: TrackSpec, lost: int) -> None:
        last = self._last
        if last is not None:
            self._draw(spec, (float(last["target_x_m"]), float(last["target_y_m"])),
                       (float(last["cursor_x_m"]), float(last["cursor_y_m"])),
                       float(last["t_s"]))  # fmt: skip

    def in_process_guard(self, device):
        return loop_guard(self.protocol.safety, self.rate_hz, device), None

    def tick_frame(self, spec: TrackSpec, tick: int, samples: np.ndarray, loop) -> None:
        tx, ty, cx, cy, _x, _y = loop.ring_tail
        self._draw(spec, (tx, ty), (cx, cy), tick / self.rate_hz)

    def _draw(self, spec: TrackSpec, target, cursor, t_s: float) -> None:
        display = self.runner.screens.display
        d = self.protocol.display
        display.reach_frame(
            start_m=target, target_m=None, cursor_m=cursor, start_radius_m=d.target_radius_m,
            target_radius_m=d.target_radius_m, go=False,
            message=self._message if cursor is None else None,
            status=f"trial {spec.run} of {len(self.plan.trials)}",
        )  # fmt: skip
        if not self._snapshot_done and cursor is not None and self._snapshot is None:
            self._snapshot = display.surface.copy()
        self.line.update(f"run {spec.run}/{len(self.plan.trials)} {t_s:6.2f} s")


def run_tracking_session(protocol, recorder: SessionRecorder, options: LiveOptions, *,
                         notes=(), out=None) -> TrackingOutcome:  # fmt: skip
    """Run the remaining trials of ``recorder``'s session live (``complete`` or ``aborted``;
    :class:`~motorlab.session.signals.Interrupted` on SIGINT or SIGTERM)."""
    return TrackingSession(protocol, recorder, options, out=out, notes=notes).run()
