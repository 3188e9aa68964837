"""Safety through the live loop: force limit, abort ramp, udp link loss and stray packets."""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _hands import ScriptedHand
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motorlab.devices.base import HandState
from motorlab.devices.udp import STATE_PACKET, pack_state
from motorlab.engine import VirtualSystem
from motorlab.protocol import compile_schedule, load_protocol
from motorlab.session.constraint import YConstraint
from motorlab.session.machine import SessionMachine
from motorlab.session.rtloop import STOP_ABORT, LoopConfig, LoopProcess, run_paced_trial
from motorlab.session.safety import SafetyGuard
from motorlab.session.trial import TrialSpec

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
PROTOCOL = load_protocol(SHORT)
SETTINGS = PROTOCOL.seating("A").settings
LIMIT_N = SETTINGS.safety.force_limit_n  # 10 N (short.yaml keeps the default limits)
RAMP_LIMIT_S = 0.1  # the safety requirement: zero force within 100 ms
#: Trials a test runs at most when a stall of the machine itself trips the watchdog before the
#: event the test makes (a stall it makes, a link loss).
ATTEMPTS = 3


def first_spec() -> TrialSpec:
    plan = compile_schedule(PROTOCOL, "P01", "A", blocks=1)
    return SessionMachine(PROTOCOL, plan).next_trial()


class NoisyHand(ScriptedHand):
    """A fuzzed hand: random positions and velocities, sometimes huge, drawn per tick."""

    name = "fuzz"

    def __init__(self, rng: np.random.Generator, scale_m: float) -> None:
        self.rng = rng
        self.scale_m = scale_m

    def read(self, t_s: float) -> HandState:
        x, v, y, vy = (self.scale_m * self.rng.standard_normal(4)).tolist()
        return HandState(x, 50.0 * v, y, 50.0 * vy)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    m=st.floats(1e-3, 1e3),
    b=st.floats(0.0, 1e3),
    k=st.floats(1e-2, 1e6),
    g=st.floats(1e-3, 1e3),
    scale=st.floats(1e-4, 0.2),
    method=st.sampled_from(["exact", "euler"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_commanded_force_never_exceeds_the_limit(m, b, k, g, scale, method, seed):
    # Stiff systems under explicit Euler (wn dt > 2) diverge: an unstable loop the guard must
    # still hold to the limit, ramping to zero once the force stops being finite.
    base = first_spec()
    system = VirtualSystem(m=m, b=b, k=k, G=g)
    spec = TrialSpec(**{**base.__dict__, "systems": (system,), "duration_s": 0.4})
    guard = SafetyGuard(SETTINGS.safety, spec.rate_hz)
    result = run_paced_trial(
        spec,
        NoisyHand(np.random.default_rng(seed), scale),
        guard=guard,
        constraint=YConstraint(SETTINGS.y_constraint),
        method=method,
        paced=False,
    )
    s = result.data.samples
    norm = np.hypot(s["force_cmd_n"], s["force_y_n"])
    assert np.all(np.isfinite(norm))
    assert np.all(norm <= LIMIT_N)


def test_unstable_system_trips_and_ramps_to_zero():
    base = first_spec()
    # m = 0.01 kg, k = 1e4 N/m: wn = 1000 rad/s, wn dt = 2 at 500 Hz; explicit Euler grows by
    # sqrt(5) per tick and overflows after about 900 ticks: saturated, then tripped (non-finite).
    system = VirtualSystem(m=0.01, b=0.0, k=1e4, G=1.0)
    spec = TrialSpec(**{**base.__dict__, "systems": (system,), "duration_s": 3.0})
    guard = SafetyGuard(SETTINGS.safety, spec.rate_hz)
    result = run_paced_trial(
        spec,
        NoisyHand(np.random.default_rng(3), 0.01),
        guard=guard,
        constraint=YConstraint(SETTINGS.y_constraint),
        method="euler",
        paced=False,
    )
    s = result.data.samples
    assert result.stop == "safety"
    assert np.all(np.abs(s["force_cmd_n"]) <= LIMIT_N)
    assert s["force_cmd_n"][-1] == 0.0 and s["phase"][-1] == 2


def ramp_duration_s(samples: np.ndarray) -> float:
    """From the first ramp-down sample (phase 2) to the first sample with exactly zero force."""
    ramp = np.flatnonzero(samples["phase"] == 2)
    zero = ramp[samples["force_cmd_n"][ramp] == 0.0]
    assert ramp.size and zero.size
    assert np.all(samples["force_cmd_n"][zero[0] :] == 0.0)
    return float(samples["t_s"][zero[0]] - samples["t_s"][ramp[0]])


def loop_config(device: str, **kw) -> LoopConfig:
    return LoopConfig(
        device=device,
        participant="P01",
        seed=0,
        rate_hz=SETTINGS.rates.haptic_hz,
        y_constraint=SETTINGS.y_constraint,
        **{"safety": SETTINGS.safety, **kw},
    )


def wait_result(loop: LoopProcess, timeout_s: float = 10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        result = loop.poll_result(0.05)
        if result is not None:
            return result
    raise AssertionError("the loop did not hand the trial back")


def test_abort_in_the_loop_process_ramps_force_to_zero_within_100_ms():
    # A lenient watchdog: on a loaded machine a late tick would otherwise stop the trial first
    # (as "watchdog"), and the abort this test is about would never be seen.
    lenient = SETTINGS.safety.model_copy(update={"watchdog_period_s": 0.25})
    loop = LoopProcess(loop_config("sim:adaptive", safety=lenient))
    try:
        spec = first_spec()
        loop.start_trial(spec, paced=True)
        time.sleep(1.2)  # well into the trial (the adaptive hand is moving, force is non-zero)
        loop.stop(STOP_ABORT)
        result = wait_result(loop)
        lost = loop.ring.lost
    finally:
        loop.close()
    s = result.data.samples
    assert result.stop == "abort" and result.data.aborted
    assert len(s) < spec.n_ticks
    ramp = np.flatnonzero(s["phase"] == 2)
    assert abs(s["force_cmd_n"][ramp[0] - 1]) > 0.0
    assert ramp_duration_s(s) <= RAMP_LIMIT_S
    assert [e["type"] for e in result.data.events].count("abort") >= 1
    # the ring took every tick (nobody read it here; it holds 4 s of rows)
    assert lost == 0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _link_loss_trial(token: int):
    """A paced udp trial fed stray traffic with another token, its controller killed mid-trial:
    the loop's result."""
    port = free_port()
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate",
         "500", "--quiet"],
        env={**os.environ, "MOTORLAB_UDP_TOKEN": hex(token)},
    )  # fmt: skip
    try:
        # A 0.25 s link timeout and watchdog: a stall of the shared machine must not look like
        # the link loss this test causes (the two-tick promise counts from detection whatever
        # the timeout), nor trip the watchdog first (the protocol's 20 ms did, with the suite's
        # real-time tests beside a busy loop: "watchdog", not "link_lost").
        safety = SETTINGS.safety.model_copy(update={"watchdog_period_s": 0.25})
        config = loop_config(f"udp:127.0.0.1:{port}", token=token, connect_timeout_s=10,
                             link_timeout_s=0.25, safety=safety)  # fmt: skip
        loop = LoopProcess(config)
        try:
            host = loop.info["local_address"]
            loop.start_trial(first_spec(), paced=True)
            # Stray traffic with another token claims the hand sits at 0.12 m: it must be dropped.
            stray = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            for seq in range(1, 200):
                packet = pack_state(token ^ 1, 10**9 + seq, 0.0, 0.0, 0.12, 0.0, 0.0, 0.0,
                                    0.0, 0.0, 1, 10**9)  # fmt: skip
                assert len(packet) == STATE_PACKET.size
                stray.sendto(packet, host)
                time.sleep(0.003)
            stray.close()
            peer.send_signal(signal.SIGKILL)  # the controller vanishes mid-trial
            return wait_result(loop)
        finally:
            loop.close()
    finally:
        peer.kill()
        peer.wait()


def test_udp_wrong_token_ignored_and_link_loss_ramps_the_force_to_zero():
    token = 0x5EED_0000_1234_ABCD
    spec = first_spec()
    stops = []
    for _ in range(ATTEMPTS):  # a stall of 0.25 s trips the watchdog first: run it again
        result = _link_loss_trial(token)
        stops.append(result.stop)
        if result.stop != "watchdog":
            break
    s = result.data.samples
    assert result.stop == "link_lost", stops
    # motorlab's socket is connected to the controller: the kernel drops the stray traffic
    assert result.extra["device_stats"]["dropped_token"] == 0
    assert not np.any(np.isclose(s["x1_m"], 0.12))
    assert np.max(np.abs(s["force_cmd_n"])) > 0.0  # force was being rendered before the loss
    lost = [e for e in result.data.events if e["type"] == "link_lost"]
    assert len(lost) == 1
    detected = int(np.searchsorted(s["t_s"], lost[0]["t_s"] - 1e-9))
    assert math.isclose(s["t_s"][detected], lost[0]["t_s"])
    # From the detection tick the guard's ramp (the same as an abort's), never a step: linear
    # from the last force to exactly zero over its ramp_ticks, and the trial ends there.  The
    # detection tick is the ramp's first (the tick loop sees the loss before it commands).
    assert np.all(s["phase"][detected:] == 2)
    last = abs(s["force_cmd_n"][detected - 1])
    ramp = np.abs(s["force_cmd_n"][detected:])
    n = SafetyGuard(SETTINGS.safety, spec.rate_hz).ramp_ticks
    assert len(ramp) == n + 1 and ramp[-1] == ramp[-2] == 0.0
    np.testing.assert_allclose(ramp[:n], last * (1.0 - np.arange(1, n + 1) / n), atol=1e-9)
    assert ramp_duration_s(s) <= RAMP_LIMIT_S


def test_a_missed_deadline_trips_the_watchdog_and_ramps_force_to_zero():
    # The paced loop itself (in this process): one tick stalls for 300 ms, three times a
    # 100 ms watchdog period (not the protocol's 20 ms: an ordinary stall of this shared
    # machine would trip that first, before the stall this test makes).  A loaded machine can
    # still leave the loop unscheduled for 100 ms before tick 400 (it did, at 0.194 s, with
    # the suite's real-time tests beside a busy loop): the watchdog then rightly trips there,
    # and the trial is run again, at most ATTEMPTS times, for the stall the test makes.
    from motorlab.devices.registry import open_device
    from motorlab.session.constraint import YConstraint
    from motorlab.session.rtloop import run_paced_trial
    from motorlab.session.safety import SafetyGuard

    spec = first_spec()
    stall_at = 400
    stall_t = (stall_at + 1) / spec.rate_hz  # the watchdog sees it on the tick after it

    def on_tick(i, samples):
        if i == stall_at:
            time.sleep(0.3)

    safety = SETTINGS.safety.model_copy(update={"watchdog_period_s": 0.1})
    early = []
    for _ in range(ATTEMPTS):
        device = open_device("sim:adaptive", participant="P01")
        result = run_paced_trial(
            spec,
            device,
            guard=SafetyGuard(safety, spec.rate_hz),
            constraint=YConstraint(SETTINGS.y_constraint),
            paced=True,
            on_tick=on_tick,
        )
        assert result.stop == "watchdog"
        events = [e for e in result.data.events if e["type"] == "watchdog"]
        assert len(events) == 1 and events[0]["value"] > 0.1
        if events[0]["t_s"] >= stall_t - 1e-9:
            break
        early.append(events[0]["t_s"])  # a stall of the machine, before the one made here
    else:
        raise AssertionError(f"the machine itself stalled first in every attempt: at {early} s")
    s = result.data.samples
    assert abs(events[0]["t_s"] - stall_t) < 1e-9
    assert abs(s["force_cmd_n"][stall_at]) > 0.0  # force was on when the stall hit
    assert ramp_duration_s(s) <= RAMP_LIMIT_S
    assert np.max(result.data.timing["period_s"]) > 0.25  # the stall is in the timing record


class FailingHand(ScriptedHand):
    """A moving hand whose reads fail from tick ``fail_at`` on (and its writes too, optionally)."""

    def __init__(self, fail_at: int, *, writes_fail: bool = False) -> None:
        self.fail_at = fail_at
        self.writes_fail = writes_fail
        self.reads = 0
        self.written: list[tuple[float, float]] = []

    def read(self, t_s: float) -> HandState:
        from motorlab.errors import DeviceError

        self.reads += 1
        if self.reads > self.fail_at:
            raise DeviceError("scripted: reading the handle failed")
        w = 2 * math.pi * 1.2
        return HandState(0.03 * math.sin(w * t_s), 0.03 * w * math.cos(w * t_s), 0.0, 0.0)

    def write(self, fx: float, fy: float = 0.0) -> None:
        from motorlab.errors import DeviceError

        if self.writes_fail and self.reads > self.fail_at:
            raise DeviceError("scripted: setting the force failed")
        self.written.append((fx, fy))


def _failing_trial(hand: FailingHand):
    spec = first_spec()
    guard = SafetyGuard(SETTINGS.safety, spec.rate_hz)
    result = run_paced_trial(spec, hand, guard=guard, constraint=YConstraint(SETTINGS.y_constraint),
                             paced=False)  # fmt: skip
    return result, guard


def test_a_device_error_ramps_the_force_to_zero_without_reading_the_hand():
    hand = FailingHand(300)
    result, guard = _failing_trial(hand)
    assert result.stop == "device_error"
    n = guard.ramp_ticks
    written = np.array(hand.written)
    assert len(written) == 300 + n  # the ramp's ticks, then no more
    before = written[299]
    assert abs(before[0]) > 0.01
    k = np.arange(1, n + 1)[:, None]
    np.testing.assert_allclose(written[300:], before * (1.0 - k / n), rtol=0, atol=1e-12)
    assert written[-1].tolist() == [0.0, 0.0]
    assert hand.reads == 301  # the failed read was the last one
    # the recorded command is the ramp as well; the trial is dropped with the error's text
    s = result.data.samples
    np.testing.assert_array_equal(s["force_cmd_n"][300:], written[300:, 0])
    assert any(e["type"] == "device_error" and "scripted" in e["reason"]
               for e in result.data.events)  # fmt: skip


def test_a_device_that_refuses_the_ramp_too_is_left_at_once():
    hand = FailingHand(300, writes_fail=True)
    result, _ = _failing_trial(hand)
    assert result.stop == "device_error"
    assert len(hand.written) == 300  # nothing after the error: the device takes no call
