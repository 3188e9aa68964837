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
from dataclasses import dataclass
from typing import ClassVar, TextIO

import numpy as np

from motorlab.errors import SessionError
from motorlab.recording import TrialRecord
from motorlab.session.live import LiveOptions, PlannedSession, check_options, timing_summary
from motorlab.session.recorder import SessionRecorder
from motorlab.session.rtloop import LoopResult, loop_guard
from motorlab.session.runner import LiveRunner
from motorlab.tasks.reaching.layout import LAYOUT
from motorlab.tasks.reaching.protocol import ReachingProtocol
from motorlab.tasks.reaching.schedule import ReachingPlan, ReachTrial
from motorlab.tasks.reaching.simulate import (
    ReachSessionKind,
    attachments,
    go_delay_s,
    trial_metadata,
)
from motorlab.tasks.reaching.trial import KIND, ReachTrialSpec, movement_time_s, went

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
    """The speed feedback after a reach: ``Good``, ``Too slow``, ``Too fast`` or ``Time out``
    (the analysis's ``too_slow`` and ``too_fast`` statuses are the same verdict:
    :func:`~motorlab.tasks.reaching.validity.speed_verdict`)."""
    from motorlab.tasks.reaching.validity import speed_verdict

    if not math.isfinite(movement_time_s(samples, rate_hz)):
        return "Time out"
    verdict = speed_verdict(protocol.timing, samples, rate_hz)
    return {"too_slow": "Too slow", "too_fast": "Too fast"}.get(verdict or "", "Good")


class ReachSession(PlannedSession):
    """The reaching task's hooks of :class:`~motorlab.session.runner.LiveRunner`: runs the
    remaining reaches of one claimed session; see :func:`run_reaching_session`."""

    instructions = INSTRUCTIONS
    task_word = "reaching"
    layout = LAYOUT
    outcome_class = ReachOutcome
    trial_word = "reach"
    trials_word = "reaches"
    pause_titles: ClassVar[dict[str, str]] = {
        "no_start": "Hold the cursor still in the grey circle"
    }

    def __init__(self, protocol, recorder: SessionRecorder, options: LiveOptions, *, out=None,
                 passivity_lines=()):  # fmt: skip
        from motorlab.devices.registry import capabilities_of

        self.protocol = protocol
        self.recorder = recorder
        self.plan = recorder.plan
        self.options = options
        self.rate_hz = float(protocol.rates.haptic_hz)
        self.display_hz = float(protocol.rates.display_hz)
        self.display_settings = protocol.display
        self.capabilities = capabilities_of(options.device)
        self.in_process = self.capabilities.needs_window
        attended = options.attended
        attended = (not options.headless) if attended is None else attended
        self._snapshot_done = options.snapshot is None
        self._snapshot = None
        self._message = None  # the last reach's feedback, shown in the next start circle
        self._last = None  # the last ring row of the followed reach
        self._attachments = attachments(protocol, recorder.plan)
        self.runner = LiveRunner(self, recorder, options, attended=attended, notes=passivity_lines,
                                 out=out)  # fmt: skip
        self.line = self.runner.line

    @property
    def signals(self):
        """The running session's stop signals."""
        return self.runner.signals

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

    # -- the start and the end ----------------------------------------------------------------

    def progress(self) -> dict:
        run = self.recorder.recorded + 1
        trials = self.plan.trials
        return {
            "planned": len(trials),
            "phase": trials[run - 1].phase if run <= len(trials) else "done",
            "time_left_s": None,  # a reach lasts as long as the hand takes
            "criterion": None,
            "feedback": self._message,
        }

    # -- the reaches ----------------------------------------------------------------------------

    def next_spec(self) -> ReachTrialSpec:
        run = self.recorder.recorded + 1
        return self.spec(run, self.plan.trials[run - 1])

    def before_trial(self, spec: ReachTrialSpec) -> None:
        # The start circle (and the last feedback) before the loop runs: the frame's fonts
        # are loaded now, not in the loop's first tick.
        self._last = None
        self._draw(spec, None, 0, False, 0.0)

    def after_trial(self, spec, result: LoopResult) -> None:
        if self._snapshot is not None and not self._snapshot_done:
            import pygame

            pygame.image.save(self._snapshot, str(self.options.snapshot))
            self._snapshot_done = True

    def drop_reason(self, result: LoopResult) -> str | None:
        if not result.stop and went(result.data):
            return None
        return result.stop or "no_start"

    def dropped(self, spec) -> dict:
        # the reach's planned fields: the analysis counts the attempt in its phase
        from motorlab.tasks.reaching.simulate import trial_entry

        self._message = None
        return {k: v for k, v in trial_entry(spec.trial, spec.run).items() if k != "run"}

    def record(self, spec: ReachTrialSpec, result: LoopResult, started_utc: str, streamed):
        data, trial, run = result.data, spec.trial, spec.run
        message = self._message = feedback_message(self.protocol, data.samples, self.rate_hz)
        meta = trial_metadata(
            self.protocol, self.plan, trial, start_m=spec.start_m, target_m=spec.target_m,
            run=run, go_delay_s=spec.go_delay_s, device=self.options.device,
        )  # fmt: skip
        meta.update(
            started_utc=started_utc,
            feedback=message,
            loop=timing_summary(data.timing, self.rate_hz, clock_start_s=result.clock_start_s),
            **result.extra,
        )
        record = TrialRecord(samples=data.samples, timing=data.timing, events=data.events,
                             metadata=meta, attachments=self._attachments,
                             layout=LAYOUT)  # fmt: skip
        self.recorder.record_trial(record, run=run, trial_kind=KIND)
        self.line.say(
            f"run {run} of {len(self.plan.trials)}: {trial.phase} {trial.rendered} "
            f"{trial.direction_deg:g} deg recorded ({len(data.samples)} ticks), {message}"
        )
        return None  # the feedback shows in the next start circle

    # -- during a reach -----------------------------------------------------------------------

    def follow_rows(self, spec: ReachTrialSpec, rows: np.ndarray) -> None:
        rows = rows[rows["run"] == spec.run]
        self._last = rows[-1] if rows.size else None

    def follow_frame(self, spec: ReachTrialSpec, lost: int) -> None:
        last = self._last
        if last is not None:
            cursor = (float(last["cursor_x_m"]), float(last["cursor_y_m"]))
            self._draw(spec, cursor, int(last["state"]), bool(last["target_shown"]),
                       float(last["t_s"]))  # fmt: skip

    def in_process_guard(self, device):
        return loop_guard(self.protocol.safety, self.rate_hz, device), None

    def tick_frame(self, spec: ReachTrialSpec, tick: int, samples: np.ndarray, loop) -> None:
        _x, _y, cx, cy, _fy, state, shown = loop.ring_tail
        self._draw(spec, (cx, cy), state, bool(shown), tick / self.rate_hz)

    def _draw(self, spec: ReachTrialSpec, cursor, state: int, shown: bool, t_s: float) -> None:
        from motorlab.tasks.reaching.layout import ReachState

        display = self.runner.screens.display
        go = state != ReachState.WAITING
        display.reach_frame(
            start_m=spec.start_m, target_m=spec.target_m if shown else None, cursor_m=cursor,
            start_radius_m=spec.start_radius_m, target_radius_m=spec.target_radius_m, go=go,
            message=self._message if not go else None,
            status=f"reach {spec.run} of {len(self.plan.trials)}",
        )  # fmt: skip
        if not self._snapshot_done and go and self._snapshot is None:
            # A copy now (about a millisecond), the PNG written after the reach: encoding it
            # here would stall the in-process loop past its watchdog.
            self._snapshot = display.surface.copy()
        self.line.update(f"run {spec.run}/{len(self.plan.trials)} {t_s:6.2f} s")


def trial_result(record) -> dict[str, float | None]:
    """The console's results of a recorded reach: its largest perpendicular error, m, and on a
    channel trial its adaptation index (the analysis's own
    :func:`~motorlab.tasks.reaching.study.trial_row`)."""
    from motorlab.tasks.reaching.study import trial_row

    row = trial_row(record.samples, record.metadata)

    def finite(v) -> float | None:
        return float(v) if v is not None and math.isfinite(v) else None

    return {"reach_error_m": finite(row["max_perpendicular_error_m"]),
            "adaptation_index": finite(row["adaptation_index"])}  # fmt: skip


def planned_trials(manifest) -> int | None:
    """Reaches a session's manifest plans."""
    schedule = manifest.get("schedule")
    trials = schedule.get("trials") if isinstance(schedule, dict) else None
    return len(trials) if isinstance(trials, list) else None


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
    return ReachSession(protocol, recorder, options, out=out, passivity_lines=passivity_lines).run()
