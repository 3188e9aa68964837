"""The one interface every hand source implements: hand state in, force out, close.

A session calls, per trial, ``start_trial(info)``; then per tick ``read(t_s)`` for the hand
state and ``write(force_x_n, force_y_n)`` with the force the loop commands after the safety
limits; then ``end_trial()``.  ``close()`` releases the device and must be safe to call twice.

Each device class declares its :class:`Capabilities`; the session decides how to run trials
from them (paced or not, in which process, who paces, which force limit), never from a name,
and uses a device's optional members (``link_lost``, ``drain_events``, ``stats``, ``truth``,
``frequency_hz``, ``trial_signal``, ``learning_trials_done``) only when its capabilities declare
them, never by probing.
A *callback-paced* device (:data:`PACING_CALLBACK`) also implements
``serve_ticks(step, rate_hz)``: its own thread calls ``step(now_s)`` once per servo tick, where
``step`` runs one tick of motorlab's loop (it calls ``read`` and ``write`` itself) and returns
False when the trial is over; ``serve_ticks`` returns then, or raises
:class:`~motorlab.errors.DeviceError` if the device failed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

#: motorlab's loop paces the trial and calls ``read`` / ``write`` every tick.
PACING_LOOP = "loop"
#: The device's own servo thread paces the trial and calls one tick of motorlab's loop.
PACING_CALLBACK = "callback"


@dataclass(frozen=True)
class Capabilities:
    """What a kind of device is, as far as running a session goes.

    Attributes
    ----------
    realtime : bool
        A person or hardware at the handle: trials run paced in real time (never ``--fast``).
    simulated : bool
        A simulated participant: nobody at a window, trials may run back to back.
    pacing : str
        :data:`PACING_LOOP` or :data:`PACING_CALLBACK`.
    has_motors : bool
        The device renders force (False for the mouse).
    max_continuous_force_n : float
        The largest force the device renders continuously, N (``inf``: no limit of its own;
        a device configuration may lower it).  The lower of this and the protocol's
        ``force_limit_n`` caps every command.
    needs_window : bool
        The device lives with the participant's window, so the loop runs in that process.
    watchdog_s : float
        The device's own watchdog as armed, s: force output stops by itself when the host
        sends no force for this long (0: the device has none, or none is armed).
    watchdog_note : str
        Why a device with motors has no watchdog armed (``watchdog_s`` 0), for the session's
        first line ("" when it says nothing).
    has_link : bool
        A network link the loop watches: the device has a bool ``link_lost``, True once the
        controller stopped answering (the trial then stops through the guard's ramp), and
        its ``token`` and ``local_address`` (the socket's own address).
    has_events : bool
        The device logs events of its own: ``drain_events()`` returns and clears them (dicts
        with ``t_s`` and ``type``), added to the trial's events.
    has_stats : bool
        The device counts what it did: ``stats`` is a dict of plain values, kept in the trial
        file's metadata as ``device_stats``.
    has_truth : bool
        A simulated participant that knows what it meant to do: ``truth`` is None or an
        object whose ``as_row()`` is a dict of plain values (``sim_truth`` in the metadata).
    reports_frequency : bool
        The device knows its own excitation frequency: ``frequency_hz`` (Hz), streamed to the
        session's display; others get a zero-crossing estimate there.
    open_loop : bool
        The whole hand path of a trial is known at its start: ``trial_signal`` is the
        (x1, v1) arrays, and a trial run without pacing takes the vectorised path.
    has_practice : bool
        A simulated participant whose learning carries over between sessions: its
        ``learning_trials_done`` (int) is set to the practice of the earlier days.
    """

    realtime: bool
    simulated: bool = False
    pacing: str = PACING_LOOP
    has_motors: bool = False
    max_continuous_force_n: float = math.inf
    needs_window: bool = False
    watchdog_s: float = 0.0
    watchdog_note: str = ""
    has_link: bool = False
    has_events: bool = False
    has_stats: bool = False
    has_truth: bool = False
    reports_frequency: bool = False
    open_loop: bool = False
    has_practice: bool = False


@dataclass(frozen=True)
class HandState:
    """Hand (block 1) state at one tick: x along the task axis, y across it (SI units)."""

    x_m: float
    v_m_s: float
    y_m: float = 0.0
    vy_m_s: float = 0.0


@dataclass(frozen=True)
class TrialInfo:
    """What a device may know about the trial about to start.

    ``systems`` are the systems the trial uses in order (one for learning and wash-out trials,
    two for catch trials); ``switch_time_s`` is None for single-system trials.  Simulated
    participants use this to seed their behaviour; real devices ignore it.
    """

    participant: str
    seating: str
    run: int
    kind: str
    duration_s: float
    rate_hz: float
    systems: tuple = ()
    switch_time_s: float | None = None
    extra: dict = field(default_factory=dict)

    @classmethod
    def of(cls, spec, **more) -> TrialInfo:
        """The info of a trial spec (any task's: it has ``participant, seating, run, kind,
        duration_s, rate_hz``), with the task's own ``more`` fields."""
        return cls(
            participant=spec.participant,
            seating=spec.seating,
            run=spec.run,
            kind=spec.kind,
            duration_s=spec.duration_s,
            rate_hz=spec.rate_hz,
            **more,
        )


@runtime_checkable
class Device(Protocol):
    """A source of hand motion that can render a force."""

    name: str
    capabilities: Capabilities

    def start_trial(self, info: TrialInfo) -> None: ...

    def read(self, t_s: float) -> HandState: ...

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None: ...

    def end_trial(self) -> None: ...

    def close(self) -> None: ...


class HeldDevice:
    """Base of the vendor adapters: the device lock of
    :func:`motorlab.devices.registry.hold_device` (an open descriptor, or None), held from
    opening until :meth:`_release`, and released at once when the device fails to open."""

    _lock_fd: int | None = None

    def _hold_while_opening(self, lock_fd: int | None, open_device, *args) -> None:
        """Keep ``lock_fd`` and call ``open_device(*args)``; release the lock if it raises."""
        self._lock_fd = lock_fd
        try:
            open_device(*args)
        except BaseException:
            self._release()
            raise

    def _release(self) -> None:
        """Close the lock's descriptor, once."""
        import os

        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)
