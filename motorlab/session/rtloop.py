"""The real-time loop: one trial at the haptic rate, paced by deadline, in its own process.

:class:`LoopProcess` starts a child process (``multiprocessing`` *spawn* context) that owns the
device and runs each trial's :class:`~motorlab.session.trial.TickLoop`.  The main process keeps
the display, the keys, the operator line and the disk; the two talk through

- a pipe: ``("trial", spec, paced)`` in, ``("done", LoopResult)`` or ``("error", ...)`` out (the
  trial's arrays travel back once, at its end, and the main process records them);
- a :class:`~motorlab.session.ring.SharedRing` that the loop fills with one :data:`RING_DTYPE`
  row per tick (the display and the operator line read it; a slow reader never blocks the
  loop: rows it cannot take are counted as lost);
- a shared integer, the *stop flag*: the main process sets it to :data:`STOP_ABORT`,
  :data:`STOP_PAUSE` or :data:`STOP_INTERRUPT` and the loop trips the safety guard on its next
  tick, so the force ramps to zero within ``ramp_down_s`` (<= 100 ms), then ends the trial as
  aborted.

The loop process is started with SIGINT and SIGTERM ignored and keeps them ignored: a terminal's
Ctrl-C reaches the whole process group, and it is the main process that answers it, through the
stop flag (see :mod:`motorlab.session.signals`).

:func:`run_paced_trial` is the loop itself; it also runs in-process (the mouse device must live
with the window, and the tests drive it directly).  Per tick it sleeps until about 1 ms before
the deadline, spins to it, reads the stop flag, runs the tick, records the tick's actual period
and busy time into the preallocated ``timing`` array, feeds the watchdog and pushes one ring
row.  Garbage collection is off for the length of a trial.
"""

from __future__ import annotations

import gc
import math
import multiprocessing as mp
import os
import signal
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from motorlab.devices.registry import is_udp, parse_udp
from motorlab.errors import DeviceError, SessionError
from motorlab.session.constraint import YConstraint
from motorlab.session.ring import SharedRing
from motorlab.session.safety import SafetyGuard
from motorlab.session.signals import StopSignals, ignoring_signals
from motorlab.session.trial import TickLoop, TrialData, TrialSpec

#: One row per tick for the display, the operator line and the LSL outlets (not the record:
#: that is ``TickLoop.samples``).  ``frequency_hz`` is the device's own excitation frequency
#: when it has one (the adaptive participant), NaN otherwise; ``clock_s`` is the tick's start
#: on ``time.perf_counter`` (the system's monotonic clock, the same in every process).
RING_DTYPE = np.dtype(
    [
        ("run", "<i8"),
        ("tick", "<i8"),
        ("t_s", "<f8"),
        ("x1_m", "<f8"),
        ("x2_m", "<f8"),
        ("force_cmd_n", "<f8"),
        ("period_s", "<f8"),
        ("busy_s", "<f8"),
        ("frequency_hz", "<f8"),
        ("phase", "<i8"),
        ("overrun", "<i8"),
        ("v1_m_s", "<f8"),
        ("y_m", "<f8"),
        ("force_n", "<f8"),
        ("system", "<i8"),
        ("clock_s", "<f8"),
    ]
)

#: Values of the stop flag.
STOP_NONE = 0
STOP_ABORT = 1
STOP_PAUSE = 2
STOP_INTERRUPT = 3
#: Stop flag value -> (the trial's ``stop`` reason, the guard's abort reason).
STOP_REASONS = {
    STOP_ABORT: ("abort", "operator abort"),
    STOP_PAUSE: ("pause", "operator pause"),
    STOP_INTERRUPT: ("interrupted", "interrupted (SIGINT or SIGTERM)"),
}

#: Sleep until this long before a deadline, then spin (sleep overshoots by ~0.1 ms on Linux).
SPIN_S = 0.001
#: Real-time priority asked for the loop process (SCHED_FIFO, where the system allows it).
RT_PRIORITY = 10

#: Check every this many ticks that the main process is still alive (a killed session must
#: not leave the device commanding force).
PARENT_CHECK_TICKS = 16


@dataclass
class LoopResult:
    """A finished trial as the loop hands it back.

    Attributes
    ----------
    data : TrialData
        Samples, timing and events (aborted trials included).
    stop : str
        ``""`` for a complete trial, else why it stopped early: ``"abort"``, ``"pause"``,
        ``"interrupted"``, ``"watchdog"``, ``"safety"``, ``"link_lost"``, ``"parent_gone"``.
    extra : dict
        Device information for the trial's metadata (udp counters, simulated truth).
    """

    data: TrialData
    stop: str = ""
    extra: dict = field(default_factory=dict)


def _frequency_reader(device):
    # The adaptive participant knows its own excitation frequency; others get NaN here and a
    # zero-crossing estimate in the main process.
    if hasattr(type(device), "frequency_hz"):
        return lambda: device.frequency_hz
    return lambda: math.nan


def run_paced_trial(
    spec: TrialSpec,
    device,
    *,
    guard: SafetyGuard,
    constraint: YConstraint,
    method: str = "exact",
    paced: bool = True,
    ring: SharedRing | None = None,
    stop_flag=None,
    parent_pid: int | None = None,
    on_tick=None,
) -> LoopResult:
    """Run one trial tick by tick, paced by deadline at ``spec.rate_hz`` (or as fast as possible).

    Parameters
    ----------
    spec : TrialSpec
        The trial.
    device : Device
        The hand; ``start_trial`` / ``end_trial`` are called here.
    guard, constraint
        Safety guard (reset here) and y-axis field.
    paced : bool
        Real-time pacing; False runs back to back (``timing`` still measured).
    ring : SharedRing, optional
        Receives one :data:`RING_DTYPE` row per tick.
    stop_flag : object with an integer ``value``, optional
        :data:`STOP_ABORT`, :data:`STOP_PAUSE` or :data:`STOP_INTERRUPT` stops the trial: the
        guard ramps the force to zero, the loop runs until the ramp has reached zero, then ends.
    parent_pid : int, optional
        Stop (as for an abort) when this process is no longer our parent.
    on_tick : callable, optional
        ``on_tick(i, samples)`` after every tick, with the trial's sample array (the in-process
        mouse loop draws its frames here).

    Returns
    -------
    LoopResult
        The trial's data (``timing`` filled: t_s, actual period s, busy time s, overrun flag)
        and why it stopped.
    """
    guard.reset()
    device.start_trial(spec.info())
    loop = TickLoop(spec, device, guard=guard, constraint=constraint, method=method)
    timing = loop.timing
    n = spec.n_ticks
    period = 1.0 / spec.rate_hz
    dt = period
    perf = time.perf_counter
    sleep = time.sleep
    tick = loop.tick
    freq = _frequency_reader(device)
    push = ring.push_values if ring is not None else None
    samples = loop.samples
    run = spec.run
    has_link = hasattr(device, "link_lost")
    getppid = os.getppid
    stop = ""
    stop_at = n
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        start = perf()
        deadline = start
        prev = start - period
        for i in range(n):
            if paced:
                remaining = deadline - perf()
                if remaining > SPIN_S:
                    sleep(remaining - SPIN_S)
                while perf() < deadline:
                    pass
            start = perf()
            actual = start - prev
            prev = start
            t = i * dt
            late = start - deadline
            overrun = 1 if (paced and late > period) else 0
            if not stop:
                code = stop_flag.value if stop_flag is not None else STOP_NONE
                if code:
                    stop, why = STOP_REASONS.get(code, STOP_REASONS[STOP_ABORT])
                    guard.abort(why, t_s=t)
                elif (
                    parent_pid is not None
                    and i % PARENT_CHECK_TICKS == 0
                    and getppid() != parent_pid
                ):
                    stop = "parent_gone"
                    guard.abort("session process gone", t_s=t)
                elif paced and i and guard.watchdog(actual, t):
                    stop = "watchdog"
                if stop:
                    # Run the ramp to its end (its last tick commands exactly zero), then stop.
                    stop_at = min(n, i + guard.ramp_ticks)
            fx, _fy = tick(i)
            if not stop:
                if has_link and device.link_lost:
                    stop = "link_lost"
                    guard.abort("link lost", t_s=t)
                    # The same ramp as every other end (the controller ramps by itself too
                    # if the commands no longer reach it).
                    stop_at = min(n, i + guard.ramp_ticks + 1)
                elif guard.tripped:
                    stop = "safety"
                    stop_at = min(n, i + guard.ramp_ticks + 1)
            busy = perf() - start
            timing[i] = (t, actual, busy, overrun)
            if push is not None:
                _, x1, v1, x2, _, _, f, _, y, _, system, _ = loop.last_row
                push(run, i, t, x1, x2, fx, actual, busy, freq(), guard.phase_code, overrun,
                     v1, y, f, system, start)  # fmt: skip
            if on_tick is not None:
                on_tick(i, samples)
            if i + 1 >= stop_at:
                break
            deadline += period
            if paced and late > 10 * period:
                # A long stall (the watchdog has tripped): resynchronise instead of bursting.
                deadline = perf() + period
    finally:
        if gc_was_enabled:
            gc.enable()
        device.end_trial()
    aborted = bool(stop)
    data = loop.finish(aborted=aborted, paced=True)
    if stop:
        data.events.append({"t_s": data.events[-1]["t_s"], "type": "stopped", "reason": stop})
    extra = {}
    if hasattr(device, "drain_events"):
        dev_events = device.drain_events()
        if dev_events:
            data.events.extend(dev_events)
            data.events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
    if hasattr(device, "stats"):
        extra["device_stats"] = dict(device.stats)
    truth = getattr(device, "truth", None)
    if truth is not None and hasattr(truth, "as_row"):
        extra["sim_truth"] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in truth.as_row().items()
        }
    return LoopResult(data=data, stop=stop, extra=extra)


# -- the loop process ---------------------------------------------------------------------------


@dataclass(frozen=True)
class LoopConfig:
    """What the loop process needs to open its device and build its guard (picklable).

    ``device`` is a device name as on the command line (``sim:adaptive``, ``udp:HOST:PORT``...);
    ``token``, ``connect_timeout_s`` and ``link_timeout_s`` (no valid packet for this long is a
    lost link) apply to udp only.  ``safety`` and ``y_constraint`` are
    the seating's settings.  ``realtime_priority`` asks for SCHED_FIFO (else nice -10) for the
    loop process, best effort.
    """

    device: str
    participant: str
    seed: int
    rate_hz: float
    safety: object
    y_constraint: object
    method: str = "exact"
    token: int | None = None
    connect_timeout_s: float = 2.0
    link_timeout_s: float = 0.05
    ring_capacity: int = 0
    realtime_priority: bool = True


def open_loop_device(config: LoopConfig):
    """Open the device named by ``config`` (udp: with its token, connected before returning)."""
    spec = config.device
    if is_udp(spec):
        from motorlab.devices.udp import UdpDevice

        host, port = parse_udp(spec)
        device = UdpDevice(
            host=host, port=port, token=config.token, timeout_s=config.link_timeout_s
        )
        device.connect(config.connect_timeout_s, rate_hz=config.rate_hz)
        return device
    from motorlab.devices.registry import open_device

    return open_device(spec, participant=config.participant, seed=config.seed)


def raise_priority() -> str:
    """Best effort: SCHED_FIFO for this process, else a lower nice value; returns which."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        return f"SCHED_FIFO {RT_PRIORITY}"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal"


def _loop_main(conn, config: LoopConfig, ring_name: str, stop_flag, parent_pid: int) -> None:
    """Entry point of the loop process: open the device, then serve trials until told to stop.

    SIGINT and SIGTERM are ignored here (they were already ignored when the process started):
    the session process hears them and stops the trial through the stop flag, so every end of
    a trial goes through the guard's ramp.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    ring = None
    device = None
    try:
        ring = SharedRing.attach(ring_name)
        scheduling = raise_priority() if config.realtime_priority else "normal"
        device = open_loop_device(config)
        guard = SafetyGuard(config.safety, config.rate_hz)
        constraint = YConstraint(config.y_constraint)
        conn.send(
            (
                "ready",
                {
                    "token": getattr(device, "token", None),
                    "local_address": getattr(device, "local_address", None),
                    "scheduling": scheduling,
                },
            )
        )
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                return  # the session process is gone
            if message[0] == "close":
                return
            if message[0] == "trial":
                _, spec, paced = message
                result = run_paced_trial(
                    spec, device, guard=guard, constraint=constraint, method=config.method,
                    paced=paced, ring=ring, stop_flag=stop_flag, parent_pid=parent_pid,
                )  # fmt: skip
                conn.send(("done", result))
    except (EOFError, BrokenPipeError):
        return
    except Exception as exc:  # report anything to the session process, which decides
        try:
            conn.send(("error", type(exc).__name__, str(exc), traceback.format_exc()))
        except OSError:
            pass
    finally:
        if device is not None:
            device.close()
        if ring is not None:
            ring.close()


class LoopProcess:
    """The real-time loop in a child process; see the module docstring.

    Parameters
    ----------
    config : LoopConfig
        Device and safety settings.
    ready_timeout_s : float
        How long to wait for the child to open its device, s.
    signals : StopSignals, optional
        Stop waiting for the device (raising :class:`~motorlab.session.signals.Interrupted`)
        when a signal arrives.
    """

    def __init__(
        self,
        config: LoopConfig,
        *,
        ready_timeout_s: float = 60.0,
        signals: StopSignals | None = None,
    ) -> None:
        self._signals = signals
        ctx = mp.get_context("spawn")
        capacity = config.ring_capacity or int(4 * config.rate_hz)
        self.ring = SharedRing.create(RING_DTYPE, capacity)
        self.stop_flag = ctx.RawValue("i", STOP_NONE)
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_loop_main,
            args=(child, config, self.ring.name, self.stop_flag, os.getpid()),
            name="motorlab-loop",
            daemon=True,
        )
        with ignoring_signals():
            self.process.start()
        child.close()
        self.busy = False
        self.info: dict = {}
        try:
            message = self._wait(ready_timeout_s)
        except BaseException:
            self.close()
            raise
        if message[0] != "ready":
            self.close()
            self._raise(message)
        self.info = message[1]

    def _wait(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._signals is not None:
                self._signals.check()
            if self._conn.poll(0.05):
                return self._conn.recv()
            if not self.process.is_alive():
                if self._conn.poll(0):
                    return self._conn.recv()
                raise SessionError(
                    f"real-time loop process ended unexpectedly (exit code {self.process.exitcode})"
                )
        raise SessionError(f"real-time loop process: no answer within {timeout_s:g} s")

    @staticmethod
    def _raise(message) -> None:
        if message[0] == "error":
            _, kind, text, _tb = message
            if kind == "DeviceError":
                raise DeviceError(text)
            raise SessionError(f"real-time loop: {kind}: {text}")
        raise SessionError(f"real-time loop: unexpected message {message[0]!r}")

    def start_trial(self, spec: TrialSpec, *, paced: bool = True) -> None:
        """Clear the stop flag and start ``spec`` in the loop process (returns at once)."""
        if self.busy:
            raise SessionError("real-time loop: a trial is already running")
        self.stop_flag.value = STOP_NONE
        self._conn.send(("trial", spec, paced))
        self.busy = True

    def stop(self, code: int = STOP_ABORT) -> None:
        """Ask the running trial to stop (force ramps to zero, the trial ends as aborted)."""
        self.stop_flag.value = code

    def poll_result(self, timeout_s: float = 0.0) -> LoopResult | None:
        """The finished trial if it is back, else None (waits at most ``timeout_s``)."""
        if not self.busy:
            return None
        if not self._conn.poll(timeout_s):
            if not self.process.is_alive() and not self._conn.poll(0):
                self.busy = False
                raise SessionError(
                    f"real-time loop process died during a trial (exit code "
                    f"{self.process.exitcode})"
                )
            return None
        message = self._conn.recv()
        self.busy = False
        if message[0] != "done":
            self._raise(message)
        return message[1]

    def close(self) -> None:
        """Stop the loop process and release the ring (safe to call twice)."""
        if self.process.is_alive():
            if self.busy:
                self.stop_flag.value = STOP_ABORT
            try:
                self._conn.send(("close",))
            except OSError:
                pass
            self.process.join(5.0)
            if self.process.is_alive():
                self.process.kill()  # it ignores SIGTERM
                self.process.join(2.0)
        self._conn.close()
        self.ring.close()
        self.ring.unlink()
