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
with the window, and the tests drive it directly).  Per tick it waits for the deadline
(:func:`wait_until`: sleep to within :data:`SPIN_S` of it, spin the rest), reads the stop flag,
runs the tick, records the tick's actual period and busy time into the preallocated ``timing``
array, feeds the watchdog and pushes one ring row.  Garbage collection is off for the length of
a trial.

The loop never spins a whole period.  Under SCHED_FIFO the kernel's real-time throttling
(``sched_rt_runtime_us``, 950 ms of every 1 s by default) suspends a task that never sleeps for
the rest of each second: a loop spinning 1 ms at 1 kHz stalled ~50 ms once a second.  Sleeping
to within 0.1 ms of each deadline keeps the loop's CPU share near its real work.

Nothing else in the loop process may busy-wait either.  A multi-threaded BLAS does: the
discretisation of each trial's systems (``scipy.linalg.expm``) hands work to OpenBLAS worker
threads and spins until they finish.  Under SCHED_FIFO that spinning thread keeps its CPU, and
on a two-CPU machine with a second such loop (two sessions at once, or two test workers) the
workers get no CPU but the 5 % that real-time throttling leaves: both loop processes sat at 95 %
CPU for minutes, starving everything else.  The loop process therefore runs every BLAS and
OpenMP pool single-threaded (the variables are set for the child when it starts, and
threadpoolctl limits whatever was loaded before).

Nor may the loop wait for the disk.  Under memory pressure the kernel drops pages of mapped
files (the interpreter's and the libraries' code among them) and reads each back on its next
use: a tick that touches one blocks for milliseconds while its CPU stands idle, a stall no
stall detector sees as the host's.  With real-time priority the loop process locks its pages
in memory once the device is open (:func:`lock_memory`).

The loop process never outlives the session process.  On Linux the kernel sends it SIGKILL
when its parent dies (``PR_SET_PDEATHSIG``): a signal a Python handler would answer cannot run
while the loop is stuck in a vendor call, and SIGKILL needs no handler.  The force the device
last received is then the device's own business: its watchdog, armed by the adapter where the
SDK has one (``docs/devices.md``), or the udp controller's link timeout.  Elsewhere the loop
polls ``os.getppid()`` every :data:`PARENT_CHECK_TICKS` ticks and stops through the ramp.

A stuck loop cannot hold the session either.  The loop counts its ticks in a shared
*heartbeat*; the session process, waiting for a trial, ends a loop process whose heartbeat has
not moved for :data:`LOOP_STALL_S` (SIGKILL: it cannot answer anything else then), long after
the device's watchdog has acted, and reports :class:`LoopGone`.  So does a loop process that
died of anything else (killed, crashed).  The session then stops as ``interrupted``, and can be
resumed.
"""

from __future__ import annotations

import contextlib
import gc
import math
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from motorlab.devices.base import PACING_CALLBACK, TrialInfo
from motorlab.devices.registry import is_udp, parse_udp
from motorlab.errors import DeviceError, SessionError
from motorlab.session.constraint import YConstraint
from motorlab.session.ring import SharedRing
from motorlab.session.safety import SafetyGuard
from motorlab.session.signals import StopSignals, ignoring_signals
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
#: given a 1 ns timer slack by :func:`raise_priority` for the same reason.
SPIN_S = 0.0001
#: Real-time priority asked for the loop process (SCHED_FIFO, where the system allows it).
RT_PRIORITY = 10

#: Check every this many ticks that the main process is still alive (a killed session must
#: not leave the device commanding force).
PARENT_CHECK_TICKS = 16
#: A trial's heartbeat that has not moved for this long, s, is a stuck loop process: the
#: session ends it.  Longer than any stall a loaded host shows (the guard's watchdog has
#: dropped the trial long before) and than the OpenHaptics adapter's own servo-silence bound,
#: and far longer than a device watchdog's few periods.
LOOP_STALL_S = 2.0
#: Before a trial's first tick (its systems are discretised, the device starts the trial) the
#: bound is this long, s.
LOOP_START_STALL_S = 10.0

#: Environment of the loop process: one thread for every BLAS / OpenMP pool (see the module
#: docstring: a pool's spinning wait must never run under SCHED_FIFO).
SINGLE_THREADED_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
}
_PR_SET_PDEATHSIG = 1


class ParentGone(BaseException):
    """The session process died before the loop process was ready.

    A BaseException, so that no ``except Exception`` on the way out holds it up.
    """


class LoopGone(SessionError):
    """The loop process died during a trial, or was ended because it stopped ticking."""


def exit_with_parent(parent_pid: int) -> None:
    """Have the kernel SIGKILL this process when ``parent_pid``, its parent, dies (Linux).

    SIGKILL, not a signal with a Python handler: a handler cannot run while the main thread is
    blocked in a C call (a vendor call that never returns), and the loop process must not
    outlive its session then either.  Then a check for the race where the parent died before
    the request (:class:`ParentGone`).  Elsewhere the callers' getppid polls remain.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        raise ParentGone


@contextlib.contextmanager
def _single_threaded_children():
    """Start children in this block with :data:`SINGLE_THREADED_ENV` in their environment."""
    saved = {key: os.environ.get(key) for key in SINGLE_THREADED_ENV}
    os.environ.update(SINGLE_THREADED_ENV)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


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
    (see the module docstring); a deadline already past returns at once.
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
        loop whose heartbeat stops (see :class:`LoopProcess`).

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

    gc_was_enabled = gc.isenabled()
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
        if gc_was_enabled:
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
    device_config: object = None
    #: The ring's task fields (the task's sample layout's ``ring_fields``; None: resonance).
    ring_fields: tuple | None = None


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

    return open_device(
        spec,
        participant=config.participant,
        seed=config.seed,
        device_config=config.device_config,
        rate_hz=config.rate_hz,
    )


def loop_guard(safety, rate_hz: float, device) -> SafetyGuard:
    """The trial's guard: the protocol's limits, with the lower of its force limit and the device's."""
    from dataclasses import replace

    from motorlab.session.safety import SafetySettings

    limit = device.capabilities.max_continuous_force_n
    if limit < float(safety.force_limit_n):
        fields = {f: getattr(safety, f) for f in SafetySettings.__dataclass_fields__}
        safety = replace(SafetySettings(**fields), force_limit_n=float(limit))
    return SafetyGuard(safety, rate_hz)


def lock_memory() -> str:
    """Best effort: lock the process's pages in memory (Linux ``mlockall``); returns the outcome.

    A page of code or data the kernel dropped (page cache is reclaimed under memory pressure)
    is read back from disk on its next use: a tick that touches it blocks for milliseconds
    while the CPU is free.  Locked pages are never dropped.  Future mappings are locked too
    only when no locked-memory limit applies (a later allocation over the limit would fail).
    """
    if not sys.platform.startswith("linux"):
        return "memory not locked (not Linux)"
    import ctypes
    import resource

    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    flags = _MCL_CURRENT | (_MCL_FUTURE if soft == resource.RLIM_INFINITY else 0)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(flags) != 0:
            return f"memory not locked ({os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError) as exc:
        return f"memory not locked ({exc})"
    return "memory locked"


_MCL_CURRENT, _MCL_FUTURE = 1, 2


def _shortest_timer_slack() -> None:
    # Linux delays an ordinary task's timer wake-ups by up to its timer slack (50 us by
    # default) to batch them; the loop sleeps to within SPIN_S of a deadline and wants none.
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0)
    except (OSError, AttributeError):
        pass


_PR_SET_TIMERSLACK = 29


def raise_priority(priority: int = RT_PRIORITY) -> str:
    """Best effort: SCHED_FIFO ``priority`` for this process, else a lower nice value; returns which.

    The timer slack is set to 1 ns as well (Linux), so the sleeps of :func:`wait_until` end
    on time under ordinary scheduling too.
    """
    if sys.platform.startswith("linux"):
        _shortest_timer_slack()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return f"SCHED_FIFO {priority}"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal"


def device_watchdog_text(device) -> str:
    """What the session's first line says of the device's own watchdog ('' for devices without
    motors: simulated participants, the mouse)."""
    caps = device.capabilities
    if not caps.has_motors:
        return ""
    if caps.watchdog_s > 0:
        return f"device watchdog {caps.watchdog_s * 1e3:.3g} ms"
    note = caps.watchdog_note
    return f"no device watchdog ({note})" if note else "no device watchdog"


def _loop_main(
    conn, config: LoopConfig, ring_name: str, stop_flag, parent_pid: int, heartbeat=None
) -> None:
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
        exit_with_parent(parent_pid)
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1)  # pools loaded before the environment could say so
        ring = SharedRing.attach(ring_name)
        scheduling = raise_priority() if config.realtime_priority else "normal"
        # A vendor device is held by this process until it is closed, or the process ends
        # (motorlab.devices.registry.hold_device): a resumed session cannot drive the device
        # of a loop process still stuck in it.
        device = open_loop_device(config)
        if config.realtime_priority:
            # After the device is open, so that its library's pages are locked as well.
            scheduling = f"{scheduling}, {lock_memory()}"
        guard = loop_guard(config.safety, config.rate_hz, device)
        # A reach has no y-axis field: the plane is the task.
        constraint = None if config.y_constraint is None else YConstraint(config.y_constraint)
        conn.send(
            (
                "ready",
                {
                    "token": device.token if device.capabilities.has_link else None,
                    "local_address": (
                        device.local_address if device.capabilities.has_link else None
                    ),
                    "scheduling": scheduling,
                    "device_watchdog": device_watchdog_text(device),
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
                    heartbeat=heartbeat,
                )  # fmt: skip
                conn.send(("done", result))
    except (EOFError, BrokenPipeError, ParentGone):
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


def _exit_text(process) -> str:
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            pass
    return f"exit code {code}"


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
    stall_s : float
        A running trial whose heartbeat has not moved for this long is a stuck loop process:
        :meth:`poll_result` ends it (SIGKILL) and raises :class:`LoopGone`.
    """

    def __init__(
        self,
        config: LoopConfig,
        *,
        ready_timeout_s: float = 60.0,
        signals: StopSignals | None = None,
        stall_s: float = LOOP_STALL_S,
    ) -> None:
        self._signals = signals
        ctx = mp.get_context("spawn")
        capacity = config.ring_capacity or int(4 * config.rate_hz)
        self.ring = SharedRing.create(ring_dtype(config.ring_fields), capacity)
        self.stop_flag = ctx.RawValue("i", STOP_NONE)
        self.heartbeat = ctx.RawValue("q", 0)
        self.stall_s = stall_s
        self._conn, child = ctx.Pipe()
        self.process = ctx.Process(
            target=_loop_main,
            args=(child, config, self.ring.name, self.stop_flag, os.getpid(), self.heartbeat),
            name="motorlab-loop",
            daemon=True,
        )
        with ignoring_signals(), _single_threaded_children():
            self.process.start()
        child.close()
        self.busy = False
        self._beat = (0, time.monotonic())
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
            try:
                if self._conn.poll(0.05):
                    return self._conn.recv()
                if not self.process.is_alive() and self._conn.poll(0):
                    return self._conn.recv()
            except (EOFError, OSError):
                self.process.join(2.0)  # the pipe closed: the process is ending
            if not self.process.is_alive():
                raise SessionError(
                    f"real-time loop process ended unexpectedly ({_exit_text(self.process)})"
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

    def start_trial(self, spec: LoopTrial, *, paced: bool = True) -> None:
        """Clear the stop flag and start ``spec`` in the loop process (returns at once)."""
        if self.busy:
            raise SessionError("real-time loop: a trial is already running")
        self.stop_flag.value = STOP_NONE
        self.heartbeat.value = 0
        if not self.process.is_alive():
            raise LoopGone(
                f"the real-time loop process died between trials ({_exit_text(self.process)})"
            )
        try:
            self._conn.send(("trial", spec, paced))
        except OSError:
            self.process.join(2.0)
            raise LoopGone(
                f"the real-time loop process died between trials ({_exit_text(self.process)})"
            ) from None
        self.busy = True
        self._beat = (0, time.monotonic())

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
                raise LoopGone(
                    f"the real-time loop process died during a trial ({_exit_text(self.process)})"
                )
            self._check_heartbeat()
            return None
        try:
            message = self._conn.recv()
        except (EOFError, OSError):
            # The pipe is closed: the loop process died (EOF is what a poll reports then).
            self.process.join(2.0)
            self.busy = False
            raise LoopGone(
                f"the real-time loop process died during a trial ({_exit_text(self.process)})"
            ) from None
        self.busy = False
        if message[0] != "done":
            self._raise(message)
        return message[1]

    def _check_heartbeat(self) -> None:
        """End the loop process (and raise :class:`LoopGone`) if its trial stopped ticking."""
        beat, seen = self._beat
        now = time.monotonic()
        value = self.heartbeat.value
        if value != beat:
            self._beat = (value, now)
            return
        bound = self.stall_s if value else max(self.stall_s, LOOP_START_STALL_S)
        if now - seen < bound:
            return
        # Stuck (in a vendor call, most likely): nothing but SIGKILL reaches it now.  The
        # device's watchdog, where it has one, zeroed the force long ago.
        self.process.kill()
        self.process.join(2.0)
        self.busy = False
        where = f"after tick {value - 1}" if value else "before its first tick"
        raise LoopGone(
            f"the real-time loop process stopped responding ({where}, nothing for "
            f"{now - seen:.1f} s) and was ended"
        )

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
