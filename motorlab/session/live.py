"""The shared toolkit of a live session (``motorlab run``), whatever the task.

Options and their checks (:class:`LiveOptions`, :func:`check_options`), the operator's line
(:class:`OperatorLine`), the participant's window and keys (:class:`Screens`), the in-process
stop flag (:class:`StopFlag`), and the texts and manifest events of a dropped trial or a lost
loop process.  Each task's session (``motorlab.tasks.<name>.live``) is built from them.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from motorlab.devices.registry import is_udp, kind_of, parse_udp
from motorlab.errors import DeviceError, SessionError
from motorlab.session.rtloop import (
    STOP_NONE,
    LoopConfig,
)
from motorlab.session.signals import StopSignals

#: Consecutive dropped trials after which an unattended session gives up (status "aborted").
MAX_UNATTENDED_DROPS = 3


@dataclass(frozen=True)
class LiveOptions:
    """How to run a live session.

    Attributes
    ----------
    device : str
        Device name (``sim:adaptive``, ``sim:phenomenological``, ``mouse``, ``udp``,
        ``udp:HOST:PORT``).
    seed : int
        Seed of the simulated participants.
    fast : bool
        No real-time pacing (simulated devices only).
    headless : bool
        No window (``SDL_VIDEODRIVER=dummy``); implies unattended.
    attended : bool or None
        Wait for SPACE between trials; None: only for real devices with a window.
    token : int or None
        udp session token (None: a random one).
    connect_timeout_s : float
        udp: how long to wait for the controller at the start, s.
    device_config : Path or None
        The device configuration file (``forcedimension``, ``openhaptics``).
    snapshot : Path or None
        Save one mid-trial frame of the participant's window as a PNG here.
    method : str
        Engine discretisation (``exact`` or ``euler``).
    lsl : bool
        Stream every tick and every trial event to Lab Streaming Layer (``docs/lsl.md``).
    lsl_wait_s : float
        With ``lsl``: how long to wait for a consumer of both streams before the first trial.
    device_damping_n_s_per_m : float or None
        The device's own physical damping, N s/m, for a reaching protocol's channel passivity
        check (otherwise the device configuration's ``damping_n_s_per_m``).
    monitor : object or None
        What watches the session (:class:`~motorlab.session.runner.SessionObserver`, the
        operator console of ``--monitor``), or None.
    """

    device: str
    seed: int = 0
    fast: bool = False
    headless: bool = False
    attended: bool | None = None
    token: int | None = None
    connect_timeout_s: float = 30.0
    device_config: Path | None = None
    snapshot: Path | None = None
    method: str = "exact"
    lsl: bool = False
    lsl_wait_s: float = 30.0
    device_damping_n_s_per_m: float | None = None
    monitor: object | None = None


class SessionAbort(Exception):
    """The operator asked to stop the session."""


def check_device_name(name: str) -> None:
    """Refuse a device name that is not one of :data:`~motorlab.devices.registry.KINDS`
    (``udp:HOST:PORT``, ``forcedimension:INDEX``, ``openhaptics:NAME`` included), with the
    nearest name.

    Raises
    ------
    DeviceError
        Unknown name, or a ``udp:`` address without a valid port.
    """
    if is_udp(name):
        _, port = parse_udp(name)
        if not 0 < port < 65536:
            raise DeviceError(f"device {name!r}: expected a port from 1 to 65535, found {port}")
        return
    kind_of(name)  # an unknown kind, with the nearest name
    if kind_of(name) == "forcedimension":
        from motorlab.devices.forcedimension import parse_index

        parse_index(name)


def _check_device_config(device: str, device_config) -> None:
    """A device driven through a configuration file has one that is valid, and its binding."""
    from motorlab.devices.config import load_device_config
    from motorlab.devices.registry import CONFIGURED, EXAMPLE_CONFIG, kind_of, require_binding

    kind = kind_of(device)
    if kind not in CONFIGURED:
        return
    if device_config is None:
        example = EXAMPLE_CONFIG[kind]
        raise SessionError(
            f"device_config: --device {device} needs a device configuration FILE (a shipped "
            f"example: devices/{example}.yaml)"
        )
    load_device_config(device_config, kind=kind)
    require_binding(kind)


def display_available(environ=os.environ, platform: str = sys.platform) -> bool:
    """Whether a window can be shown: an X11 or Wayland display, or an SDL driver chosen.

    Only X11/Wayland systems are checked (macOS and Windows always have their own display).
    """
    if platform.startswith(("win", "darwin")):
        return True
    return any(environ.get(name) for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"))


def check_options(options: LiveOptions) -> None:
    """Refuse option combinations that cannot work (before any file is touched).

    Raises
    ------
    DeviceError
        An unknown or mistyped device name.
    SessionError
        ``--fast`` with a device that needs real-time pacing; a window is needed (not
        ``headless``) but there is no display to show it on.
    """
    from motorlab.devices.registry import SIMULATED, capabilities_of

    check_device_name(options.device)
    caps = capabilities_of(options.device)
    _check_device_config(options.device, options.device_config)
    if not (options.fast or options.headless) and not display_available():
        raise SessionError(
            f"device {options.device!r}: the participant's window needs a display, found none "
            "(DISPLAY and WAYLAND_DISPLAY are unset); run it from the lab PC's desktop, or "
            "headless (no window)"
        )
    if options.fast and not caps.simulated:
        raise SessionError(
            f"--fast: expected a simulated device ({', '.join(SIMULATED)}), found "
            f"{options.device!r}; a person or a real device must run in real time"
        )
    if options.lsl and (options.fast or caps.needs_window):
        raise SessionError(
            "lsl: streams come from the real-time loop process, which neither the mouse "
            "(its loop runs with the window) nor a fast run has; use another device"
        )
    if options.lsl:
        from motorlab.session.lsl import require_pylsl

        require_pylsl()  # before the session folder is touched


#: The widest the operator's live line is by design (an 80-column terminal).
STATUS_WIDTH = 80


class OperatorLine:
    """The operator's live status line: rewritten in place on a terminal, else one per trial.

    A line wider than the terminal would wrap, and ``\\r`` would then rewrite only its last
    row; so the live line is cut to the terminal's width, and redraws in place.
    """

    def __init__(self, stream: TextIO, *, interval_s: float = 0.2) -> None:
        self.stream = stream
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.interval_s = interval_s
        self._last = 0.0
        self._text = ""

    def width(self) -> int:
        """Columns of the terminal (``COLUMNS``, else the stream's terminal), at most 80."""
        try:
            # COLUMNS unset (a shell's variable, seldom exported): ask the terminal (int("")
            # would raise, and the except below would skip the terminal)
            columns = (
                int(os.environ.get("COLUMNS") or 0)
                or os.get_terminal_size(self.stream.fileno()).columns
            )
        except (ValueError, OSError, AttributeError):
            columns = STATUS_WIDTH
        return max(20, min(columns, STATUS_WIDTH))

    def update(self, text: str) -> None:
        self._text = text
        now = time.monotonic()
        if self.tty and now - self._last >= self.interval_s:
            self._last = now
            # one column spare: some terminals wrap when the last column is written
            self.stream.write("\r\x1b[2K" + text[: self.width() - 1])
            self.stream.flush()

    def say(self, text: str) -> None:
        """A line that stays (trial done, dropped, paused...)."""
        prefix = "\r\x1b[2K" if self.tty else ""
        self.stream.write(prefix + text + "\n")
        self.stream.flush()


class Screens:
    """The participant's window and the keys, for the session flow."""

    def __init__(
        self, settings, *, headless: bool, attended: bool, display_hz: float, signals: StopSignals
    ) -> None:
        from motorlab.session.display import Display

        self.display = Display(settings, headless=headless, title="motorlab")
        self.attended = attended
        self.frame_s = 1.0 / display_hz
        self.pause_requested = False
        self.signals = signals
        #: An observer's requests, looked at on every poll of a waiting screen: raises
        #: :class:`SessionAbort` for an abort, returns True once a pause it waited through is
        #: lifted (None: no observer).
        self.requests: Callable[[], bool] | None = None

    def keys(self) -> set[str]:
        return self.display.poll_keys()

    def wait_next(self, title: str, lines=()) -> None:
        """Show a screen; wait for SPACE (attended) or go on at once; ESC/Q aborts, as does an
        observer's abort; an observer's pause waits here, then the screen is shown again."""
        from motorlab.session.display import ABORT, NEXT

        self.display.screen(title, lines)
        while True:
            self.signals.check()
            keys = self.keys()
            if ABORT in keys:
                raise SessionAbort("operator abort between trials")
            if not self.attended or NEXT in keys:
                return
            if self.requests is not None and self.requests():
                self.display.screen(title, lines)
            time.sleep(self.frame_s)

    def close(self) -> None:
        self.display.close()


class StopFlag:
    """A stop flag for the in-process loop (same interface as the shared ``RawValue``)."""

    def __init__(self) -> None:
        self.value = STOP_NONE


#: The pause screen's title after a trial that stopped early, by why it stopped.
PAUSE_TITLES = {
    "pause": "Paused",
    "link_lost": "Connection to the device lost",
    "watchdog": "Paused: the loop missed its deadline",
    "safety": "Paused: a safety limit was reached",
    "device_error": "Paused: the device reported an error",
}


def dropped_event(run: int, reason: str, data, **extra) -> dict:
    """The manifest's ``trial_dropped`` event of a trial that stopped early (never written)."""
    events = [e for e in data.events if e["type"] not in ("start", "end")]
    error = device_error_text(events)
    return {"type": "trial_dropped", "run": run, **extra, "reason": reason,
            "ticks": len(data.samples), "events": json_events(events),
            **({"error": error} if error else {})}  # fmt: skip


#: What the operator line says of the force of a dropped trial, by ``LoopResult.force_end``.
FORCE_END_TEXT = {
    "ramped": "force ramped to zero",
    "zeroed": "force zeroed at once (the device could not be driven through a ramp)",
    "none": "no force was applied",
}


def dropped_line(run: int, reason: str, data, rate_hz: float, *, force_end: str = "ramped") -> str:
    """The operator's line for a dropped trial: when it stopped, and how its force ended."""
    return (
        f"run {run}: dropped ({reason}) after {len(data.samples) / rate_hz:.2f} s; "
        f"{FORCE_END_TEXT.get(force_end, FORCE_END_TEXT['zeroed'])}"
    )


def loop_ready_line(info: dict) -> str:
    """The session's line once the loop process is up: its scheduling, the device's watchdog."""
    parts = [info.get("scheduling") or "?", info.get("device_watchdog") or ""]
    return f"real-time loop process: {', '.join(p for p in parts if p)}"


def loop_gone_line(exc: Exception) -> str:
    """The one operator line of a session whose real-time loop process died or was ended."""
    return f"session interrupted: {exc}; continue it later with --resume"


def loop_gone_event(exc: Exception, signal_name: str | None) -> dict:
    """The manifest's event for the same."""
    event = {"type": "interrupted", "reason": "loop_gone", "detail": str(exc)}
    if signal_name:
        event["signal"] = signal_name
    return event


def device_error_text(events: list[dict]) -> str:
    """The device's own error text of a trial that a vendor error stopped, else ''."""
    return next((e["reason"] for e in events if e["type"] == "device_error"), "")


def json_events(events: list[dict]) -> list[dict]:
    """Events with non-finite floats as None (the manifest is strict JSON)."""
    out = []
    for e in events:
        out.append(
            {
                k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in e.items()
            }
        )
    return out


def timing_summary(timing: np.ndarray, rate_hz: float, *, clock_start_s: float = math.nan) -> dict:
    """Loop timing of one trial: median, p99 and max period (s), max busy time (s), overruns.

    The first tick has no previous tick and is left out of the period statistics.
    ``clock_start_s`` (the monotonic clock at tick 0, see
    :class:`~motorlab.session.rtloop.LoopResult`) is kept when finite, so the trial's ticks
    can be placed next to other logs of the same machine.
    """
    start = {"clock_start_s": clock_start_s} if math.isfinite(clock_start_s) else {}
    if timing.size < 2:
        return {"period_median_s": None, "period_p99_s": None, "period_max_s": None,
                "busy_max_s": None, "overruns": int(timing["overrun"].sum()), **start}  # fmt: skip
    p = timing["period_s"][1:]
    return {
        **start,
        "nominal_period_s": 1.0 / rate_hz,
        "period_median_s": float(np.median(p)),
        "period_p99_s": float(np.percentile(p, 99)),
        "period_max_s": float(p.max()),
        "busy_max_s": float(timing["busy_s"].max()),
        "overruns": int(timing["overrun"].sum()),
    }


class PlannedSession:
    """The :class:`~motorlab.session.runner.LiveHooks` a task's live session shares when it runs
    a fixed plan of trials on a planar device (reaching, tracking): the device opened planar in
    the protocol's display, the loop configured from the options and the task's ring fields,
    and the trial count, end and outcome kept by the recorder.

    A subclass sets ``task_word`` (``"reaching"``), ``layout`` (its
    :class:`~motorlab.recording.samples.SampleLayout`) and ``outcome_class`` (built from the
    status and the runner's recorded and dropped counts), and in ``__init__`` the attributes
    ``protocol``, ``recorder``, ``plan``, ``options``, ``rate_hz`` and ``runner``.
    """

    task_word: str
    layout: object
    outcome_class: type

    def run(self):
        return self.runner.run()

    def open_device(self):
        from motorlab.devices.registry import open_device

        return open_device(self.options.device, participant=self.plan.participant,
                           display=self.protocol.display, planar=True)  # fmt: skip

    def loop_config(self, *, streams: bool) -> LoopConfig:
        o = self.options
        return LoopConfig(
            device=o.device, participant=self.plan.participant, seed=o.seed,
            rate_hz=self.rate_hz, safety=self.protocol.safety, y_constraint=None, token=o.token,
            connect_timeout_s=o.connect_timeout_s, device_config=o.device_config,
            ring_fields=self.layout.ring_fields,
        )  # fmt: skip

    def lsl_streams(self):
        raise SessionError(
            f"lsl: not available for {self.task_word} sessions yet; run without --lsl"
        )

    def completed_count(self) -> int:
        return self.recorder.recorded

    def end(self, status: str) -> None:
        self.recorder.end(status)

    def outcome(self, status: str):
        return self.outcome_class(status, self.runner.recorded, self.runner.dropped)

    def done(self) -> bool:
        return self.recorder.recorded >= len(self.plan.trials)

    def fresh(self) -> bool:
        return self.recorder.recorded == 0
