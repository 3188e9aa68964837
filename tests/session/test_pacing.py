"""The paced loop sleeps to within SPIN_S of each deadline and spins only the rest.

Under SCHED_FIFO, Linux's real-time throttling (``sched_rt_runtime_us`` 950000 of 1000000 by
default) suspends a task that has not slept for 950 ms of a second until that second ends: a
loop that spins a whole 1 ms period at 1 kHz stalled ~50 ms once a second.  These tests drive
:func:`wait_until` with a scripted clock, so they check the behaviour, not this machine's timing.
"""

from __future__ import annotations

import math

import pytest

from motorlab.session import rtloop
from motorlab.session.rtloop import SPIN_S, wait_until


class ScriptedClock:
    """``perf`` advances 1 us per read; ``sleep`` advances the time asked plus an overshoot."""

    def __init__(self, overshoot_s: float = 30e-6) -> None:
        self.t = 100.0
        self.overshoot_s = overshoot_s
        self.sleeps: list[float] = []
        self.spin_reads = 0

    def perf(self) -> float:
        self.t += 1e-6
        if self.sleeps:
            self.spin_reads += 1
        return self.t

    def sleep(self, s: float) -> None:
        self.sleeps.append(s)
        self.t += s + self.overshoot_s


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 2000.0])
def test_the_loop_sleeps_most_of_each_period_and_spins_at_most_spin_s(rate_hz):
    clock = ScriptedClock()
    deadline = clock.t + 1.0 / rate_hz
    wait_until(deadline, clock.perf, clock.sleep)
    assert clock.t >= deadline
    assert len(clock.sleeps) == 1
    # One sleep to SPIN_S before the deadline, then at most SPIN_S (less the overshoot) spun.
    assert clock.sleeps[0] == pytest.approx(1.0 / rate_hz - SPIN_S - 1e-6, abs=1e-9)
    spun_s = clock.spin_reads * 1e-6
    assert spun_s <= SPIN_S
    # Whatever the rate a real session uses (up to 2 kHz), spinning is a small part of it.
    assert spun_s < 0.25 / rate_hz


def test_spin_margin_is_about_a_tenth_of_a_millisecond():
    # The figure: sleep to within about 0.1 ms of each deadline.
    assert SPIN_S <= 0.0001 + 1e-12


def test_a_deadline_already_past_returns_without_sleeping():
    clock = ScriptedClock()
    wait_until(clock.t - 0.005, clock.perf, clock.sleep)
    assert clock.sleeps == []


def test_an_oversleep_is_not_followed_by_spinning():
    clock = ScriptedClock(overshoot_s=0.0005)  # the sleep woke 0.4 ms after the deadline
    deadline = clock.t + 0.001
    wait_until(deadline, clock.perf, clock.sleep)
    assert clock.spin_reads == 1  # one read to find the deadline past
    assert math.isclose(clock.t, deadline - SPIN_S + 0.0005 + 1e-6, abs_tol=1e-9)


def test_raise_priority_names_what_it_got(monkeypatch):
    calls = []

    def refuse(pid, policy, param):
        calls.append(param.sched_priority)
        raise PermissionError("not allowed")

    monkeypatch.setattr(rtloop.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(rtloop.os, "nice", lambda n: 0)
    assert rtloop.raise_priority(12) == "nice -10"
    assert calls == [12]
