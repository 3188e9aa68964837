"""The paced loop: one trial at the haptic rate, by deadline, with the ring row it pushes.

:func:`run_paced_trial` is the loop itself; :mod:`motorlab.session.rtloop` runs it in the loop
process, and it also runs in-process (the mouse device must live with the window, and the tests
drive it directly).  Per tick it waits for the deadline (:func:`wait_until`: sleep to within
:data:`SPIN_S` of it, spin the rest), reads the stop flag, runs the tick, records the tick's
actual period and busy time into the preallocated ``timing`` array, feeds the watchdog and
pushes one :func:`ring_dtype` row.  Garbage collection is off for the length of a trial.  Why
the loop never spins a whole period is told in :mod:`motorlab.session.rtloop`.
"""

from __future__ import annotations

import gc
import math
import os
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from motorlab.devices.base import PACING_CALLBACK, TrialInfo
from motorlab.errors import DeviceError
from motorlab.session.constraint import YConstraint
from motorlab.session.ring import SharedRing
from motorlab.session.safety import SafetyGuard
from motorlab.session.trial import TrialData

#: The fields every ring row starts with, whatever the task.  ``frequency_hz`` is the device's
#: own excitation frequency when it has one (the adaptive participant), NaN otherwise;
#: ``clock_s`` is the tick's start on ``time.perf_counter`` (the system's monotonic clock, the
#: same in every process).
_RING_HEAD = [
    ("run", "<i8"),
    ("tick", "<i8"),
    ("t_s", "<f8"),
    ("force_cmd_n", "<f8"),
    ("period_s", "<f8"),
    ("busy_s", "<f8"),
    ("frequency_hz", "<f8"),
    ("phase", "<i8"),
    ("overrun", "<i8"),
    ("clock_s", "<f8"),
]
#: The loop's own fields after the head, for a resonance trial: block 1 and 2, the hand's
#: velocity and cross-axis position, the virtual force and the active system.
RESONANCE_RING_FIELDS = (
    ("x1_m", "<f8"),
    ("x2_m", "<f8"),
    ("v1_m_s", "<f8"),
    ("y_m", "<f8"),
    ("force_n", "<f8"),
    ("system", "<i8"),
)


def ring_dtype(fields=None) -> np.dtype:
    """The ring's row: the common head, then a task's ``fields`` (its sample layout's
    ``ring_fields``, in the order of its loop's ``ring_tail``; None: the resonance loop's)."""
    return np.dtype([*_RING_HEAD, *(RESONANCE_RING_FIELDS if fields is None else fields)])


#: One row per tick of a resonance trial for the display, the operator line and the LSL outlets
#: (not the record: that is ``TickLoop.samples``): the head, then the loop's ``ring_tail``.
RING_DTYPE = ring_dtype()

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

#: Sleep until this long before a deadline, then spin.  A real-time task (SCHED_FIFO, no timer
#: slack) wakes within a few tens of microseconds of a timer on Linux; an ordinary one is
#: given a 1 ns timer slack by :func:`~motorlab.session.rtloop.raise_priority` for the same reason.
SPIN_S = 0.0001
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
    clock_start_s : float
        ``time.perf_counter()`` (CLOCK_MONOTONIC on Linux, shared by every process) at the
        start of tick 0: tick ``i`` started ``sum(timing["period_s"][1 : i + 1])`` later.
    force_end : str
        How the force ended: ``"ramped"`` (through the guard's ramp, the last command exactly
        zero), ``"zeroed"`` (the device could not be driven through a ramp: the adapter zeroed
        or switched off force output at once, as far as the device still answered) or
        ``"none"`` (the trial never started: no force was commanded).
    """

    data: TrialData
    stop: str = ""
    extra: dict = field(default_factory=dict)
    clock_start_s: float = math.nan
    force_end: str = "ramped"


def wait_until(deadline: float, perf=time.perf_counter, sleep=time.sleep) -> None:
    """Return at ``deadline`` (a ``perf`` time, s): sleep to within :data:`SPIN_S`, spin the rest.

    Spinning is bounded by :data:`SPIN_S` plus the sleep's early wake-up, never a whole period
    (see :mod:`motorlab.session.rtloop`); a deadline already past returns at once.
    """
    remaining = deadline - perf()
    if remaining > SPIN_S:
        sleep(remaining - SPIN_S)
    while perf() < deadline:
        pass


class TrialLoop(Protocol):
    """One trial's per-tick work, as :func:`run_paced_trial` drives it (the time budget of
    :meth:`tick` is one period of ``rate_hz``, the pacing and the watchdog included).

    ``samples`` and ``timing`` are preallocated (``timing`` is filled here); ``ticks_done`` is
    how many ticks ran; ``ring_tail`` is the task's display fields of the last tick (the
    ring's last columns); ``done`` turns True when the trial ended itself (its own fade-out
    reached zero), else the loop runs ``n_ticks`` ticks.
    """

    samples: np.ndarray
    timing: np.ndarray
    ticks_done: int
    done: bool
    ring_tail: tuple

    def tick(self, i: int) -> tuple[float, float]:
        """Run tick ``i`` (read the hand, compute, command through the guard); return the
        commanded force, N."""
        ...

    def ramp_tick(self, i: int) -> tuple[float, float]:
        """Tick ``i`` after the device failed: the guard's ramp, written without a read."""
        ...

    def finish(self, *, aborted: bool = False, paced: bool = False) -> TrialData:
        """The trial's samples, timing and events once it is over."""
        ...


class LoopTrial(Protocol):
    """A trial the real-time loop can run: the resonance task's
    :class:`~motorlab.session.trial.TrialSpec`, a reach's spec, a lab's own task's.  Picklable:
    it goes to the loop process."""

    run: int
    rate_hz: float

    @property
    def n_ticks(self) -> int:
        """Ticks preallocated (the longest the trial can last)."""
        ...

    def info(self) -> TrialInfo:
        """What the device may know of the trial (``Device.start_trial``)."""
        ...

    def make_loop(
        self, device, *, guard: SafetyGuard, constraint: YConstraint | None, method: str
    ) -> TrialLoop:
        """The trial's tick loop on ``device``, commanding every force through ``guard`` (reset,
        its envelope not yet declared); ``constraint`` is the y-axis field (None: the plane is
        the task) and ``method`` the engine's integration method."""
        ...


def _frequency_reader(device):
    # A device that knows its own excitation frequency (the adaptive participant) streams it;
    # others get NaN here and a zero-crossing estimate in the main process.
    if device.capabilities.reports_frequency:
        return lambda: device.frequency_hz
    return lambda: math.nan


def run_paced_trial(
    spec: LoopTrial,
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
    on_start=None,
    heartbeat=None,
) -> LoopResult:
    """Run one trial tick by tick, paced by deadline at ``spec.rate_hz`` (or as fast as possible).

    Parameters
    ----------
    spec : LoopTrial
        The trial; its :meth:`~LoopTrial.make_loop` gives the per-tick work.
    device : Device
        The hand; ``start_trial`` / ``end_trial`` are called here, and its optional members
        as its :class:`~motorlab.devices.base.Capabilities` declare them.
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
    on_start : callable, optional
        ``on_start(loop)`` once, with the trial's tick loop, before its first tick (the
        in-process reaching loop reads the tick's display fields, ``loop.ring_tail``).
    heartbeat : object with an integer ``value``, optional
        Set to the number of ticks run so far (+1), every tick: the session process ends a
        loop whose heartbeat stops (see :class:`~motorlab.session.rtloop.LoopProcess`).

    Returns
    -------
    LoopResult
        The trial's data (``timing`` filled: t_s, actual period s, busy time s, overrun flag)
        and why it stopped.
    """
    guard.reset()
    loop = spec.make_loop(device, guard=guard, constraint=constraint, method=method)
    caps = device.capabilities
    if on_start is not None:
        on_start(loop)
    try:
        device.start_trial(spec.info())
    except DeviceError as exc:
        # A device that fails before the first tick (a fault still latched): a dropped trial.
        data = loop.finish(aborted=True, paced=True)
        data.events.append({"t_s": 0.0, "type": "device_error", "reason": str(exc)})
        return LoopResult(data=data, stop="device_error", force_end="none")
    timing = loop.timing
    n = spec.n_ticks
    period = 1.0 / spec.rate_hz
    dt = period
    perf = time.perf_counter
    sleep = time.sleep
    tick = loop.tick
    ramp_tick = loop.ramp_tick
    freq = _frequency_reader(device)
    push = ring.push_values if ring is not None else None
    samples = loop.samples
    run = spec.run
    has_link = caps.has_link
    getppid = os.getppid
    callback = paced and caps.pacing == PACING_CALLBACK
    state = {"i": 0, "stop": "", "stop_at": n, "deadline": 0.0, "prev": 0.0, "error": "",
             "zeroed": False}  # fmt: skip
    clock = [math.nan]
    beat = heartbeat

    def step(start: float) -> bool:
        """One tick at time ``start`` (s, ``perf_counter``); False when the trial is over."""
        i = state["i"]
        stop = state["stop"]
        if not i:
            clock[0] = start
            state["deadline"] = start
            state["prev"] = start - period
        actual = start - state["prev"]
        state["prev"] = start
        t = i * dt
        late = start - state["deadline"]
        overrun = 1 if (paced and late > period) else 0
        if not stop:
            code = stop_flag.value if stop_flag is not None else STOP_NONE
            if code:
                stop, why = STOP_REASONS.get(code, STOP_REASONS[STOP_ABORT])
                guard.abort(why, t_s=t)
            elif parent_pid is not None and i % PARENT_CHECK_TICKS == 0 and getppid() != parent_pid:
                stop = "parent_gone"
                guard.abort("session process gone", t_s=t)
            elif paced and i and guard.watchdog(actual, t):
                stop = "watchdog"
            if stop:
                # Run the ramp to its end (its last tick commands exactly zero), then stop.
                state["stop_at"] = min(n, i + guard.ramp_ticks)
        if beat is not None:
            beat.value = i + 1
        try:
            fx, _fy = ramp_tick(i) if stop == "device_error" else tick(i)
        except Exception as exc:  # any failure of a tick, the vendor's above all
            if stop == "device_error":
                # The device refuses the ramp's writes as well: it cannot be driven at all, so
                # the trial ends here (the adapter zeroes and disables force in end_trial).
                state["zeroed"] = True
                return False
            # The device failed (a read or a write): the trial is dropped, and its force ramps
            # to zero through the guard, written without reading the hand, for as long as the
            # device still takes writes.  Any other exception of a tick ends the same way: the
            # person at the handle comes first.
            stop = state["stop"] = "device_error"
            state["error"] = (
                str(exc) if isinstance(exc, DeviceError) else f"{type(exc).__name__}: {exc}"
            )
            guard.abort("device error", t_s=t)
            state["stop_at"] = min(state["stop_at"], i + guard.ramp_ticks)
            try:
                fx, _fy = ramp_tick(i)
            except Exception:
                state["zeroed"] = True
                return False
        if not stop:
            if has_link and device.link_lost:
                stop = "link_lost"
                guard.abort("link lost", t_s=t)
                # The same ramp as every other end (the controller ramps by itself too if the
                # commands no longer reach it).
                state["stop_at"] = min(n, i + guard.ramp_ticks + 1)
            elif guard.tripped:
                stop = "safety"
                state["stop_at"] = min(n, i + guard.ramp_ticks + 1)
        state["stop"] = stop
        busy = perf() - start
        timing[i] = (t, actual, busy, overrun)
        if push is not None:
            push(run, i, t, fx, actual, busy, freq(), guard.phase_code, overrun, start,
                 *loop.ring_tail)  # fmt: skip
        if on_tick is not None:
            on_tick(i, samples)
        state["i"] = i + 1
        if loop.done:
            # The trial ended itself (a reach: in the target, or timed out), its own ramp done.
            return False
        if i + 1 >= state["stop_at"]:
            return False
        state["deadline"] += period
        if paced and late > 10 * period:
            # A long stall (the watchdog has tripped): resynchronise instead of bursting.
            state["deadline"] = perf() + period
        return True

    # A paced trial runs without the cyclic collector (a full collection in a large process
    # takes tens of ms: missed deadlines), after one collection before its first tick.  An
    # unpaced trial has no deadline to miss, and that collection would cost more than the
    # trial itself (69 ms of an 81 ms 200-tick trial in a test process).
    gc_paused = paced and gc.isenabled()
    if gc_paused:
        gc.collect()
        gc.disable()
    try:
        if callback:
            # The device's servo thread paces: it calls one tick per servo period.
            try:
                device.serve_ticks(step, spec.rate_hz)
            except DeviceError as exc:
                # The servo stopped before the trial's end (it failed, or stopped calling):
                # no ramp could be written; the adapter has zeroed what it could.
                state["stop"] = state["stop"] or "device_error"
                state["error"] = state["error"] or str(exc)
                state["zeroed"] = True
        else:
            state["deadline"] = perf()
            while True:
                if paced:
                    wait_until(state["deadline"], perf, sleep)
                if not step(perf()):
                    break
    finally:
        if gc_paused:
            gc.enable()
        try:
            device.end_trial()
        except DeviceError as exc:
            state["stop"] = state["stop"] or "device_error"
            state["error"] = state["error"] or str(exc)
    stop = state["stop"]
    clock_start = clock[0]
    aborted = bool(stop)
    data = loop.finish(aborted=aborted, paced=True)
    if state["error"]:
        t_end = data.events[-1]["t_s"]
        data.events.append({"t_s": t_end, "type": "device_error", "reason": state["error"]})
    if stop:
        data.events.append({"t_s": data.events[-1]["t_s"], "type": "stopped", "reason": stop})
    extra = {}
    if guard.saturated_ticks:
        # The force limit (the lower of the protocol's and the device's) cut the task's force.
        extra["force_saturated_ticks"] = guard.saturated_ticks
    extra["force_limit_n"] = guard.force_limit_n
    if caps.has_events:
        dev_events = device.drain_events()
        if dev_events:
            data.events.extend(dev_events)
            data.events.sort(key=lambda e: (e["t_s"], e["type"] != "start"))
    if caps.has_stats:
        extra["device_stats"] = dict(device.stats)
    truth = device.truth if caps.has_truth else None
    if truth is not None:
        extra["sim_truth"] = {
            k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in truth.as_row().items()
        }
    force_end = "zeroed" if state["zeroed"] else "ramped"
    return LoopResult(
        data=data, stop=stop, extra=extra, clock_start_s=clock_start, force_end=force_end
    )
