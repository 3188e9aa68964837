"""The steps of the device check on a pure-Python stand-in device (no vendor library, no pacing
against a clock of this machine: the stand-in's own tick count is its time)."""

from __future__ import annotations

import math

import pytest

from motorlab.devices.base import PACING_CALLBACK, Capabilities, HandState
from motorlab.session.devicecheck import CheckSettings, run_device_check

K_N_M = 50.0  # the stand-in hand's spring: a force F settles the handle at F / K


class StandIn:
    """A handle on a hand spring: at F/K along the force while force is on (times ``sign``),
    tracing a circle of ``trace_m`` around ``offset_m`` while it is off."""

    name = "stand-in"

    def __init__(self, *, sign=1.0, offset_m=(0.0, 0.0), trace_m=0.03, callback=False):
        pacing = PACING_CALLBACK if callback else "loop"
        self.capabilities = Capabilities(realtime=True, has_motors=True, pacing=pacing,
                                         max_continuous_force_n=2.0)  # fmt: skip
        self.sign, self.offset, self.trace_m = sign, offset_m, trace_m
        self.on = False
        self.force = (0.0, 0.0)
        self.ticks_off = 0
        self.forces: list[tuple[float, float, bool]] = []

    def start_trial(self, info):
        self.on = True

    def read(self, t_s):
        if self.on:
            x, y = (self.sign * f / K_N_M for f in self.force)
        else:
            self.ticks_off += 1
            a = 2 * math.pi * self.ticks_off / 2000
            x, y = self.trace_m * math.cos(a), self.trace_m * math.sin(a)
        return HandState(x + self.offset[0], 0.0, y + self.offset[1], 0.0)

    def write(self, fx, fy=0.0):
        self.force = (fx, fy)
        self.forces.append((fx, fy, self.on))

    def end_trial(self):
        self.force = (0.0, 0.0)
        self.on = False

    def serve_ticks(self, step, rate_hz):
        while step(0.0):
            pass

    def close(self):
        pass


class Script:
    """Scripted operator: answers in order; presses abort after ``abort_after`` polls."""

    def __init__(self, answers, abort_after=0):
        self.answers = list(answers)
        self.abort_after = abort_after
        self.polls = 0
        self.said: list[str] = []

    def say(self, text):
        self.said.append(text)

    def confirm(self, question):
        return self.answers.pop(0) if self.answers else False

    def abort_pressed(self):
        self.polls += 1
        return self.abort_after is not None and self.polls > self.abort_after


FAST = CheckSettings(rate_hz=1000.0, trace_timeout_s=5.0, abort_timeout_s=0.5)


def verdicts(result):
    return [s.passed for s in result.steps]


@pytest.mark.parametrize("callback", [False, True])
def test_a_correct_device_passes_in_both_pacing_styles(callback, monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)
    device = StandIn(callback=callback)
    result = run_device_check(device, operator=Script([True, True], abort_after=3), settings=FAST)
    assert verdicts(result) == [True, True, True, True], [s.line for s in result.steps]
    assert result.steps[0].figures["displacement_m"] == pytest.approx(0.3 / K_N_M)
    assert max(math.hypot(fx, fy) for fx, fy, _ in device.forces) <= 0.3 + 1e-12
    # the abort step's ramp ends in an exact zero, and no force is ever sent with output off
    on = [(fx, fy) for fx, fy, enabled in device.forces if enabled]
    assert on[-1] == (0.0, 0.0)
    assert all(fx == fy == 0.0 for fx, fy, enabled in device.forces if not enabled)
    assert result.steps[3].figures["ramp_to_zero_s"] <= FAST.ramp_down_s + 1.5e-3


def test_a_flipped_sign_fails_the_first_pulse_and_stops(monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)
    device = StandIn(sign=-1.0)
    result = run_device_check(device, operator=Script([True, True]), settings=FAST)
    assert verdicts(result) == [False, None, None, None]
    assert "force_sign" in result.steps[0].detail
    assert not result.passed


def test_a_workspace_centre_off_the_real_one_fails_the_trace(monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)
    device = StandIn(offset_m=(0.05, 0.0))  # the configured centre is 50 mm off
    result = run_device_check(device, operator=Script([True, True]), settings=FAST)
    assert verdicts(result) == [True, True, False, None]
    assert "centre_m" in result.steps[2].detail


def test_no_abort_key_fails_the_abort_step_after_ramping_to_zero(monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)
    device = StandIn()
    result = run_device_check(device, operator=Script([True, True], abort_after=None),
                              settings=FAST)  # fmt: skip
    assert verdicts(result) == [True, True, True, False]
    assert "no abort key" in result.steps[3].detail
    on = [(fx, fy) for fx, fy, enabled in device.forces if enabled]
    assert on[-1] == (0.0, 0.0)


def test_the_pulse_is_a_quarter_of_a_weak_devices_limit_at_most(monkeypatch):
    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)
    device = StandIn()
    device.capabilities = Capabilities(realtime=True, has_motors=True, max_continuous_force_n=0.4)
    result = run_device_check(device, operator=Script([True, True], abort_after=3), settings=FAST)
    assert result.pulse_force_n == pytest.approx(0.1)
    assert max(math.hypot(fx, fy) for fx, fy, _ in device.forces) <= 0.1 + 1e-12


@pytest.mark.parametrize("callback", [False, True])
def test_ctrl_c_mid_pulse_ramps_the_force_to_zero_then_stops(callback, monkeypatch):
    import os
    import signal

    from motorlab.session.signals import Interrupted

    monkeypatch.setattr("motorlab.session.devicecheck.wait_until", lambda deadline: None)

    class Interruptible(StandIn):
        def write(self, fx, fy=0.0):
            super().write(fx, fy)
            if len(self.forces) == 500:  # mid-pulse, at the hold (0.3 + 0.15 s of 1 kHz ticks)
                os.kill(os.getpid(), signal.SIGINT)

    device = Interruptible(callback=callback)
    with pytest.raises(Interrupted):
        run_device_check(device, operator=Script([True, True]), settings=FAST)
    on = [abs(fx) for fx, _fy, enabled in device.forces if enabled]
    f0 = on[499]
    assert f0 > 0.1  # the signal came with force on
    ramp = on[499:]
    n = round(FAST.ramp_down_s * FAST.rate_hz)
    assert len(ramp) == n + 1 and ramp[-1] == 0.0  # linear over ramp_down_s, then stopped
    assert ramp == pytest.approx([f0 * (1 - k / n) for k in range(n + 1)], abs=1e-12)
