"""The one interface every hand source implements: hand state in, force out, close.

A session calls, per trial, ``start_trial(info)``; then per tick ``read(t_s)`` for the hand
state and ``write(force_x_n, force_y_n)`` with the force the loop commands after the safety
limits; then ``end_trial()``.  ``close()`` releases the device and must be safe to call twice.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable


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


@runtime_checkable
class Device(Protocol):
    """A source of hand motion that can render a force."""

    name: str
    #: True for devices that must be paced in real time (a person or hardware at the handle).
    realtime: bool

    def start_trial(self, info: TrialInfo) -> None: ...

    def read(self, t_s: float) -> HandState: ...

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None: ...

    def end_trial(self) -> None: ...

    def close(self) -> None: ...
