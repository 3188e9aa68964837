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

:func:`~motorlab.session.paced.run_paced_trial` is the loop itself; it also runs in-process (the mouse device must live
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

The loop process starts light: it imports the loop, the device and the engine, and nothing of
the session's command line.  *Spawn* would import the session's ``__main__`` again
(``motorlab.cli.main``, typer): while the child is started a bare module stands in for it
(:func:`_main_not_reimported`).  Its arguments carry the seating's ``safety`` and
``y_constraint`` as plain attributes (:func:`_plain_settings`), not the protocol's pydantic
models, and the guard takes its bounds from :mod:`motorlab.limits`: unpickling a model imported
the whole protocol package.  A loop process's start cost 0.65 s of CPU and costs 0.38 s
(``docs/architecture.md``, "What a live session imports").

A stuck loop cannot hold the session either.  The loop counts its ticks in a shared
*heartbeat*; the session process, waiting for a trial, ends a loop process whose heartbeat has
not moved for :data:`LOOP_STALL_S` (SIGKILL: it cannot answer anything else then), long after
the device's watchdog has acted, and reports :class:`LoopGone`.  So does a loop process that
died of anything else (killed, crashed).  The session then stops as ``interrupted``, and can be
resumed.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
import types
from dataclasses import dataclass, replace

from motorlab.devices.registry import is_udp, parse_udp
from motorlab.errors import DeviceError, SessionError
from motorlab.session.constraint import YConstraint
from motorlab.session.paced import (  # noqa: F401  (the loop's names keep their old import path)
    PARENT_CHECK_TICKS,
    RESONANCE_RING_FIELDS,
    RING_DTYPE,
    SPIN_S,
    STOP_ABORT,
    STOP_INTERRUPT,
    STOP_NONE,
    STOP_PAUSE,
    STOP_REASONS,
    LoopResult,
    LoopTrial,
    TrialLoop,
    ring_dtype,
    run_paced_trial,
    wait_until,
)
from motorlab.session.ring import SharedRing
from motorlab.session.safety import SafetyGuard
from motorlab.session.signals import StopSignals, ignoring_signals

#: Real-time priority asked for the loop process (SCHED_FIFO, where the system allows it).
RT_PRIORITY = 10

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


def _plain_settings(settings: object) -> object:
    """A protocol model's fields as plain attributes (a ``SimpleNamespace``; anything else as
    it is): what the loop reads of the seating's ``safety`` and ``y_constraint``, the same
    values, without the pydantic models, whose module costs the loop process ~0.4 s of CPU to
    import when its arguments are unpickled."""
    fields = getattr(type(settings), "model_fields", None)
    if not isinstance(fields, dict):
        return settings
    return types.SimpleNamespace(**{name: getattr(settings, name) for name in fields})


def _is_the_cli(module: object) -> bool:
    """Whether ``module`` (a process' ``__main__``) is motorlab's command line: run as
    ``python -m motorlab.cli.main``, or the console script that imports its ``main``."""
    spec_name = getattr(getattr(module, "__spec__", None), "name", None)
    main_from = getattr(getattr(module, "main", None), "__module__", None)
    return spec_name == "motorlab.cli.main" or main_from == "motorlab.cli.main"


@contextlib.contextmanager
def _main_not_reimported():
    """Start children in this block without this process' ``__main__`` module, where that is
    motorlab's command line.

    A *spawn* child imports its parent's main module again (``multiprocessing.spawn`` sends
    its name or path: ``motorlab.cli.main`` and the whole command line, for a loop process
    that needs none of it).  A main module with neither a ``__spec__`` name nor a
    ``__file__`` is not sent: for the ``start()`` that pickles the preparation data, a bare
    module stands in for it.  The loop's target and arguments live in this package and are
    pickled by reference to it, never to ``__main__``.  Any other main module (a lab's script
    that starts a loop with its own trial classes) is sent as spawn sends it.
    """
    main = sys.modules.get("__main__")
    if not _is_the_cli(main):
        yield
        return
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        yield
    finally:
        sys.modules["__main__"] = main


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
        config = replace(config, safety=_plain_settings(config.safety),
                         y_constraint=_plain_settings(config.y_constraint))  # fmt: skip
        self.process = ctx.Process(
            target=_loop_main,
            args=(child, config, self.ring.name, self.stop_flag, os.getpid(), self.heartbeat),
            name="motorlab-loop",
            daemon=True,
        )
        with ignoring_signals(), _single_threaded_children(), _main_not_reimported():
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
