"""The force-step rule on every path: no tick changes the commanded force by more than the
guard's bound (``max_force_rate_n_per_s`` / rate: 200 N/s, 0.4 N at 500 Hz and 0.2 N at 1 kHz
by default), the catch switch aside.

Each case takes the force the device received (what the hand feels): the tick loops' writes
with the device's own zero before and after the trial, or the simulated vendor library's log
of set-force calls.  The bound is written out here (200 N/s, ``DEFAULT_MAX_FORCE_RATE_N_PER_S``)
rather than read from the guard under test.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _cli import motorlab, motorlab_in_process
from _hands import ScriptedHand
from devices.vendor.fixtures import fd_sdk, openhaptics_lib  # noqa: F401 (the fixtures)
from hypothesis import given, settings
from hypothesis import strategies as st

from motorlab.devices.base import Capabilities, HandState
from motorlab.engine import VirtualSystem
from motorlab.errors import ProtocolError
from motorlab.protocol.models import DEFAULT_MAX_FORCE_RATE_N_PER_S
from motorlab.recording import StudyLayout, read_trial
from motorlab.session.constraint import YConstraint
from motorlab.session.rtloop import STOP_ABORT, run_paced_trial
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.session.trial import TrialSpec, run_trial
from motorlab.tasks.reaching.schedule import PlannedChannel, PlannedPerturbation, ReachTrial
from motorlab.tasks.reaching.trial import ReachTrialSpec

#: The default bound, N/s (docs/run.md; the default's data are in motorlab/protocol/models.py).
RATE_BOUND_N_PER_S = 200.0
#: The source's Table 5.1 low and high nominal systems (m kg, b N s/m, k N/m, G).
LOW = VirtualSystem(m=1.0, b=2.4, k=40.0, G=0.272, label="low")
HIGH = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.32, label="high")
#: Test protocols (tests/data/protocols).
MINIMAL = Path(__file__).resolve().parents[1] / "data" / "protocols" / "minimal.yaml"
REACHING = Path(__file__).resolve().parents[1] / "data" / "protocols" / "reaching-small.yaml"
#: The shipped protocol's y-axis field.
Y = YConstraint(SimpleNamespace(linear_n_per_m=200.0, cubic_n_per_m3=2.0e5, damping_n_s_per_m=5.0))


def test_the_bound_is_the_documented_default():
    assert DEFAULT_MAX_FORCE_RATE_N_PER_S == RATE_BOUND_N_PER_S
    assert SafetyGuard(SafetySettings(), 500.0).max_step_n == pytest.approx(0.4)
    assert SafetyGuard(SafetySettings(), 1000.0).max_step_n == pytest.approx(0.2)


class ShakingHand(ScriptedHand):
    """A hand shaking at 1 Hz, 60 mm, already mid-swing at t = 0 (x1 = 60 mm, at rest): the
    virtual force on tick 0 is k G x1 = 40 * 0.272 * 0.06 = 0.653 N.  Logs every write, and the
    device's own zero before and after the trial (as the adapters do in start/end_trial)."""

    def __init__(self, nan_at_s: float | None = None) -> None:
        self.written: list[tuple[float, float]] = []
        self.nan_at_s = nan_at_s

    def start_trial(self, info) -> None:
        self.written.append((0.0, 0.0))

    def read(self, t):
        if self.nan_at_s is not None and t >= self.nan_at_s:
            return HandState(x_m=math.nan, v_m_s=math.nan)
        w = 2 * math.pi
        return HandState(x_m=0.06 * math.cos(w * t), v_m_s=-0.06 * w * math.sin(w * t))

    def write(self, fx, fy=0.0):
        self.written.append((fx, fy))

    def end_trial(self) -> None:
        self.written.append((0.0, 0.0))


def steps(written) -> np.ndarray:
    f = np.asarray(written, float)
    return np.hypot(*np.diff(f, axis=0).T)


def spec(duration_s=2.0, rate=500.0, switch_time_s=None, systems=(LOW,)):
    return TrialSpec(participant="P01", seating="A", run=1,
                     kind="catch" if switch_time_s else "learning", systems=systems,
                     system_names=tuple(s.label for s in systems), duration_s=duration_s,
                     rate_hz=rate, switch_time_s=switch_time_s)  # fmt: skip


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_a_resonance_trial_starts_and_ends_without_a_step(rate):
    # Before: tick 0 commanded the full virtual force, 0 -> 0.653 N, and the normal end wrote
    # zero at once from the last tick's force (0.58-0.59 N).  Now both lie inside the fades.
    hand = ShakingHand()
    guard = SafetyGuard(SafetySettings(), rate)
    data = run_trial(spec(rate=rate), hand, guard=guard, constraint=Y)
    bound = RATE_BOUND_N_PER_S / rate
    s = steps(hand.written)
    assert s[0] <= bound, f"start step {s[0]:.3f} N"
    assert s[-1] <= bound, f"end step {s[-1]:.3f} N"
    assert s.max() <= bound
    assert hand.written[-2] == (0.0, 0.0)  # the last tick commands exactly zero
    # the trial's duration is unchanged and the envelope is recorded
    env = data.samples["envelope"]
    assert len(env) == round(2.0 * rate) and env[0] == 0.0 and env[-1] == 0.0
    assert env[guard.ramp_up_ticks] == 1.0 and np.all(np.diff(env[: guard.ramp_up_ticks]) > 0)
    assert abs(data.samples["force_n"][0]) > 0.4  # the virtual force on tick 0 (0.653 N)


def test_the_open_loop_path_fades_the_same_way():
    # The vectorised path of run_trial (a hand that does not react to force).
    class OpenLoop(ShakingHand):
        capabilities = Capabilities(realtime=False, simulated=True, open_loop=True)

        @property
        def trial_signal(self):
            t = np.arange(1000) / 500.0
            w = 2 * np.pi
            return 0.06 * np.cos(w * t), -0.06 * w * np.sin(w * t)

    hand = OpenLoop()
    guard = SafetyGuard(SafetySettings(), 500.0)
    open_loop = run_trial(spec(), hand, guard=guard, constraint=Y)
    closed = run_trial(spec(), ShakingHand(), guard=guard, constraint=Y)
    for name in ("force_cmd_n", "envelope", "phase"):
        np.testing.assert_allclose(open_loop.samples[name], closed.samples[name], atol=1e-12)
    f = np.concatenate([[0.0], open_loop.samples["force_cmd_n"], [0.0]])
    assert np.abs(np.diff(f)).max() <= RATE_BOUND_N_PER_S / 500.0


def test_the_catch_switch_is_the_one_step_allowed_and_it_is_logged():
    # The paradigm's own step: the force may jump at the switch; the guard logs it, and only
    # there.
    hand = ShakingHand()
    guard = SafetyGuard(SafetySettings(), 500.0)
    high_g = VirtualSystem(m=0.8, b=2.4, k=64.0, G=1.28, label="high-g")
    data = run_trial(spec(4.0, switch_time_s=2.1, systems=(LOW, high_g)), hand, guard=guard,
                     constraint=Y)  # fmt: skip
    s = steps(hand.written)
    switch = round(2.1 * 500)  # written[k] is tick k - 1, so steps[k] ends on tick k
    assert s[switch] > 0.4  # the switch's jump, as the paradigm has it
    assert np.delete(s, switch).max() <= 0.4
    step_events = [e for e in data.events if e["type"] == "step"]
    assert len(step_events) == 1 and step_events[0]["reason"] == "catch switch"
    assert step_events[0]["t_s"] == pytest.approx(2.1)


def test_an_abort_at_the_end_of_a_trial_still_reaches_zero_before_it_ends():
    # Before: an abort within the last ramp of a trial had its ramp cut by the trial's end,
    # and the device's zero followed as a step.  Now the ramp reaches zero by the last tick.
    rate = 500.0
    n = 1000
    for ticks_before_end in (3, 10, 24):
        hand = ShakingHand()
        guard = SafetyGuard(SafetySettings(), rate)
        flag = type("Flag", (), {"value": 0})()
        at = n - ticks_before_end

        def on_tick(i, samples, at=at, flag=flag):
            if i == at - 1:
                flag.value = STOP_ABORT

        result = run_paced_trial(spec(), hand, guard=guard, constraint=Y, paced=False,
                                 stop_flag=flag, on_tick=on_tick)  # fmt: skip
        assert result.stop == "abort"
        s = steps(hand.written)
        assert s.max() <= RATE_BOUND_N_PER_S / rate, (ticks_before_end, s.max())
        assert hand.written[-2] == (0.0, 0.0)


@pytest.mark.parametrize("nan_at_s", [0.01, 1.0, 1.99])
def test_a_nan_hand_mid_trial_ramps_within_the_bound(nan_at_s):
    hand = ShakingHand(nan_at_s=nan_at_s)
    guard = SafetySettings()
    result = run_paced_trial(spec(), hand, guard=SafetyGuard(guard, 500.0), constraint=Y,
                             paced=False)  # fmt: skip
    assert result.stop == "safety"
    assert steps(hand.written).max() <= RATE_BOUND_N_PER_S / 500.0
    assert hand.written[-2] == (0.0, 0.0)
    # the recorded envelope falls with the ramp, to zero
    samples = result.data.samples
    env = samples["envelope"][samples["phase"] == 2]
    assert env[-1] == 0.0 and np.all(np.diff(env) <= 0.0)


def test_a_step_the_task_asks_for_is_slewed_and_logged():
    # A task that forgets to fade (no envelope declared) still cannot step: the guard slews.
    guard = SafetyGuard(SafetySettings(), 500.0)
    out = [guard.apply(i / 500.0, 0.0, 0.0, 8.0, 0.0) for i in range(30)]
    fx = np.array([0.0] + [f[0] for f in out])
    assert np.diff(fx).max() <= 0.4
    assert fx[20] == pytest.approx(8.0) and fx[19] < 8.0  # 8 N reached in 20 ticks (40 ms)
    (event,) = guard.drain_events()
    assert event["type"] == "slew" and event["value"] == pytest.approx(8.0)
    assert guard.slewed_ticks == 20  # ticks 0-19; tick 20 adds the last few ulps


# -- reaching: a channel switched on at the go cue -------------------------------------------


class RestingOffTheLine(ScriptedHand):
    """A hand resting 4 mm off the start-to-target line, inside the 5 mm start circle."""

    def __init__(self):
        self.written = []

    def start_trial(self, info):
        self.written.append((0.0, 0.0))

    def read(self, t):
        return HandState(x_m=0.004, v_m_s=0.0, y_m=0.0, vy_m_s=0.0)

    def write(self, fx, fy=0.0):
        self.written.append((fx, fy))

    def end_trial(self):
        self.written.append((0.0, 0.0))


def reach_spec(rate=1000.0):
    # the shipped protocols' channel: 2000 N/m, 50 N s/m
    trial = ReachTrial("baseline", "baseline", 1, 90.0, PlannedPerturbation("none"),
                       catch="channel", channel=PlannedChannel(2000.0, 50.0))  # fmt: skip
    return ReachTrialSpec(participant="P01", run=1, trial=trial, start_m=(0.0, 0.0),
                          target_m=(0.0, 0.1), rate_hz=rate, hold_s=0.2, go_delay_s=0.1,
                          max_movement_s=0.5, start_radius_m=0.005,
                          target_radius_m=0.01)  # fmt: skip


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_a_channel_fades_in_from_the_go_cue(rate):
    # Before: 0 -> 8.0 N in one tick at the go cue (2000 N/m x 4 mm).  Now it fades in over
    # ramp_up_s, and the time-out's end fades it out.
    hand = RestingOffTheLine()
    guard = SafetyGuard(SafetySettings(force_limit_n=15.0), rate)
    result = run_paced_trial(reach_spec(rate), hand, guard=guard, constraint=None, paced=False)
    s = result.data.samples
    assert np.hypot(s["field_x_n"], s["field_y_n"]).max() == pytest.approx(8.0)
    f = np.asarray(hand.written)
    assert np.hypot(*f.T).max() == pytest.approx(8.0)  # the channel does act, in full
    assert steps(hand.written).max() <= RATE_BOUND_N_PER_S / rate
    go = next(e["t_s"] for e in result.data.events if e["type"] == "go")
    k = round(go * rate)
    assert s["envelope"][k] == 0.0 and s["envelope"][:k].max() == 0.0
    assert s["envelope"][k + guard.ramp_up_ticks] == 1.0
    assert s["envelope"][-1] == 0.0


# -- the protocol's fields -----------------------------------------------------------------


def test_the_guard_refuses_a_fade_in_above_two_seconds():
    with pytest.raises(ProtocolError, match=r"safety\.ramp_up_s"):
        SafetyGuard(SafetySettings(ramp_up_s=2.5), 500.0)
    with pytest.raises(ProtocolError, match=r"safety\.max_force_rate_n_per_s"):
        SafetyGuard(SafetySettings(max_force_rate_n_per_s=math.nan), 500.0)


def test_the_ramp_after_a_trip_keeps_the_bound():
    # 15 N at the default 200 N/s needs 75 ms: the ramp lasts that long, not ramp_down_s.
    guard = SafetyGuard(replace(SafetySettings(), force_limit_n=15.0), 500.0)
    assert guard.ramp_ticks == 38
    last = 0.0
    for i in range(100):
        fx, _ = guard.apply(i / 500.0, 0.0, 0.0, 15.0, 0.0)
        assert abs(fx - last) <= guard.max_step_n * (1 + 1e-12)
        last = fx
    guard.abort("test", t_s=0.2)
    for i in range(100, 200):
        fx, _ = guard.apply(i / 500.0, 0.0, 0.0, 15.0, 0.0)
        assert abs(fx - last) <= guard.max_step_n * (1 + 1e-12)
        last = fx
    assert last == 0.0


# -- at the library: the simulated vendor SDKs ---------------------------------------------


def vendor_protocol(rate: int) -> str:
    """tests/data/protocols/minimal.yaml cut to one learning trial and one catch block of three,
    all 0.5 s (switch at 0.25 s; a step is a step whatever a trial lasts, and each trial still
    holds its 0.1 s fade-in and 0.05 s fade-out), at ``rate``, with a lenient watchdog for a
    loaded machine."""
    text = MINIMAL.read_text()
    for old, new in (
        ("trials_first_day: 12", "trials_first_day: 1"),
        ("trials_later_days: 10", "trials_later_days: 1"),
        ("trial_duration_s: 4", "trial_duration_s: 0.5"),
        ("{window: 10, required: 8, tolerance: 0.05}", "{window: 1, required: 1, tolerance: 0.05}"),
        ("max_extensions: 1", "max_extensions: 0"),
        ("blocks: 2\n    trial_duration_s: 6\n    switch_time_s: 3",
         "blocks: 1\n    trial_duration_s: 0.5\n    switch_time_s: 0.25"),
        ("seating_order:", f"  rates: {{haptic_hz: {rate}, display_hz: 50}}\n"
         "  safety: {watchdog_period_s: 0.25}\nseating_order:"),
    ):  # fmt: skip
        assert old in text, old
        text = text.replace(old, new)
    return text


VENDOR_CASES = {
    # device, shipped configuration, rate, the simulated hand's amplitude per device axis (m)
    "forcedimension": ("devices/omega3.yaml", 500, "0.0,0.03,0.004"),
    "openhaptics": ("devices/touch.yaml", 1000, "0.03,0.0,0.004"),
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(VENDOR_CASES))
def test_at_the_library_no_set_force_call_steps_above_the_bound(
    kind,
    fd_sdk,  # noqa: F811
    openhaptics_lib,  # noqa: F811
    tmp_path,
):
    # Before: every trial started with a step (0 -> the virtual force) and ended with one
    # (the last force -> 0; 1.15 N through the Force Dimension adapter).  The library's own
    # log of set-force calls is the evidence.
    lib = fd_sdk if kind == "forcedimension" else openhaptics_lib
    shipped, rate, amplitude = VENDOR_CASES[kind]
    root = Path(__file__).resolve().parents[2]
    protocol = tmp_path / "steps.yaml"
    protocol.write_text(vendor_protocol(rate))
    log = tmp_path / "force.csv"
    study = tmp_path / "study"
    env = lib.child_env(SDL_VIDEODRIVER="dummy", SDL_AUDIODRIVER="dummy", HOME=str(tmp_path),
                        MLSIM_FORCE_LOG=str(log), MLSIM_HAND_AMPLITUDE_M=amplitude)  # fmt: skip
    done = motorlab("run", protocol, "-p", "P01", "-s", "A", "--device", kind, "--device-config",
                    root / shipped, "--data", study, "--headless", env=env,
                    timeout=240)  # fmt: skip
    assert done.returncode == 0, done.stderr
    rows = np.loadtxt(log, delimiter=",", skiprows=1, ndmin=2)  # t_s, fx, fy, fz, enabled, dev
    records = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]
    assert [r.metadata["kind"] for r in records] == ["learning", "catch", "catch", "catch"]
    forces = rows[:, 1:4]
    lib_steps = np.linalg.norm(np.diff(forces, axis=0), axis=1)
    # the catch switches are the paradigm's steps: leave out the two calls that carry them
    # (each trial is its ticks between the adapter's zero before and after it)
    k = 0
    switches = []
    for rec in records:
        for e in rec.events:
            if e["type"] == "switch":
                switches.append(k + 1 + round(e["t_s"] * rate) - 1)
        k += rec.n_ticks + 2
    kept = np.delete(lib_steps, switches)
    assert kept.max() <= RATE_BOUND_N_PER_S / rate * (1 + 1e-9), kept.max()
    for rec in records:
        assert rec.samples["envelope"][0] == 0.0 and rec.samples["envelope"][-1] == 0.0


# -- hostile protocol values: one located line each -----------------------------------------


@pytest.mark.parametrize(
    ("safety", "message"),
    [
        ("{ramp_up_s: -1}", r"defaults\.safety\.ramp_up_s"),
        ("{ramp_up_s: fast}", r"defaults\.safety\.ramp_up_s"),
        ("{ramp_up_s: .nan}", r"defaults\.safety\.ramp_up_s"),
        ("{ramp_up_s: 1e300}", r"defaults\.safety\.ramp_up_s"),
        ("{ramp_up_s: true}", r"defaults\.safety\.ramp_up_s"),
        ("{max_force_rate_n_per_s: 0}", r"defaults\.safety\.max_force_rate_n_per_s"),
        ("{max_force_rate_n_per_s: .inf}", r"defaults\.safety\.max_force_rate_n_per_s"),
        # 10 N to zero at 50 N/s takes 200 ms, not the 100 ms the session promises
        ("{max_force_rate_n_per_s: 50}",
         r"defaults\.safety\.max_force_rate_n_per_s: expected at least 100 N/s"),
        # 2 s of fade-in and 50 ms of fade-out do not fit in 1.5 s wash-out trials
        ("{ramp_up_s: 2.0}", None),
    ],
)  # fmt: skip
def test_bad_fade_and_bound_values_are_refused_in_one_located_line(safety, message, tmp_path):
    from motorlab.tasks import loads_protocol

    text = MINIMAL.read_text().replace("seating_order:", f"  safety: {safety}\nseating_order:")
    if message is None:
        text = text.replace(
            "washout: {trials: 1, duration_s: 4}", "washout: {trials: 1, duration_s: 1.5}"
        )
        message = r"defaults\.safety\.ramp_up_s: expected the fade-in and the fade-out"
    with pytest.raises(ProtocolError, match=message) as info:
        loads_protocol(text, filename="p.yaml")
    line = str(info.value).splitlines()[0]
    assert line.startswith("p.yaml:") and len(str(info.value).splitlines()) <= 2


def test_a_reaching_protocol_takes_the_same_fields(tmp_path):
    from motorlab.tasks import loads_protocol

    text = REACHING.read_text()
    assert loads_protocol(text, filename="r.yaml", task="reaching").safety.ramp_up_s == 0.1
    ok = loads_protocol(text + "safety: {ramp_up_s: 0.2}\n", filename="r.yaml", task="reaching")
    assert ok.safety.ramp_up_s == 0.2 and ok.safety.max_force_rate_n_per_s == 200.0
    with pytest.raises(ProtocolError, match=r"safety\.max_force_rate_n_per_s: expected at least"):
        loads_protocol(text + "safety: {max_force_rate_n_per_s: 20}\n", filename="r.yaml",
                       task="reaching")  # fmt: skip


def test_the_cli_refuses_a_bad_bound_in_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "p.yaml"
    path.write_text(MINIMAL.read_text().replace(
        "seating_order:", "  safety: {max_force_rate_n_per_s: -3}\nseating_order:"))  # fmt: skip
    done = motorlab_in_process("protocol", "validate", path, capsys=capsys)  # main(), here
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert "safety.max_force_rate_n_per_s" in done.stderr and "Traceback" not in done.stderr


# -- the udp reference controller: what it rendered ----------------------------------------


def test_the_udp_reference_controller_renders_no_step_at_the_start_or_the_end(tmp_path):
    # Before: the normal end of every trial wrote zero at once (1.98 N -> 0 rendered by the
    # reference controller), and tick 0 the full virtual force.  The controller's force log
    # (one row per controller tick, the force after its own rules) is the evidence.
    import os
    import socket
    import subprocess
    import sys

    from motorlab.devices.udp import UdpDevice

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # lenient timeouts: a stall of the shared test machine must not look like a lost link
    dev = UdpDevice(port=port, timeout_s=0.5, device_timeout_s=0.5, connect_timeout_s=10.0)
    log = tmp_path / "force.csv"
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate",
         "500", "--quiet", "--amplitude", "0.1", "--force-log", str(log)],
        env={**os.environ, "MOTORLAB_UDP_TOKEN": str(dev.token)},
    )  # fmt: skip
    try:
        dev.connect(10.0, rate_hz=500.0)
        # a bound of 100 N/s (0.2 N per tick), the lowest the loader allows for 10 N
        settings = replace(SafetySettings(), watchdog_period_s=1.0, max_force_rate_n_per_s=100.0)
        for run in (1, 2):
            result = run_paced_trial(replace(spec(1.5), run=run), dev, constraint=Y,
                                     guard=SafetyGuard(settings, 500.0), paced=True)  # fmt: skip
            assert result.stop == "", result.stop
    finally:
        dev.close()
        try:
            peer.wait(10)
        except subprocess.TimeoutExpired:
            peer.kill()
            peer.wait(5)
    rows = np.loadtxt(log, delimiter=",", skiprows=1, ndmin=2)  # t_s, fx_cmd, fy_cmd, fx, fy
    rendered = np.hypot(rows[:, 3], rows[:, 4])
    assert rendered.max() > 0.5  # the trials did render force
    # Every stretch of rendered force starts and ends near zero.  The controller keeps its own
    # clock: between two of its log rows (gap g) motorlab may have sent up to g * 500 + 1
    # commands (two clocks), and one more when it catches up after a stall of this shared
    # machine; each moves the command by at most 0.2 N.  (Before: the full force, 1.1-1.4 N.)
    on = rendered > 0.0
    edges = np.flatnonzero(np.diff(on.astype(int)))
    assert len(edges) >= 4  # two trials: on and off twice
    for k in edges:
        gap_s = rows[k + 1, 0] - rows[k, 0]
        allowed = 0.2 * (math.floor(gap_s * 500.0) + 2)
        assert abs(rendered[k + 1] - rendered[k]) <= allowed, (k, rendered[k : k + 2], gap_s)


# -- the guarantee, fuzzed ------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    limit=st.floats(0.5, 20.0),
    rate=st.sampled_from([500.0, 1000.0]),
    ramp_up=st.floats(0.001, 0.5),
    onset=st.integers(0, 20),
    length=st.integers(60, 200),
    forces=st.lists(st.tuples(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6)), min_size=1, max_size=50),
)
def test_no_request_makes_the_command_step_above_the_bound(
    limit, rate, ramp_up, onset, length, forces
):
    # Whatever the task asks (jumps of a million newtons included), inside the fades or not,
    # the command never moves more than max_step_n in a tick, and the fade-out's last tick is
    # an exact zero.  (The bound at least 10 times the limit, as the loader requires.)
    settings_ = SafetySettings(force_limit_n=limit, ramp_up_s=ramp_up,
                               max_force_rate_n_per_s=max(200.0, 10.0 * limit))  # fmt: skip
    guard = SafetyGuard(settings_, rate)
    end = onset + length
    guard.schedule(onset_tick=onset, end_tick=end)
    last = (0.0, 0.0)
    for i in range(end + 1):
        fx, fy = forces[i % len(forces)]
        out = guard.apply(i / rate, 0.0, 0.0, fx, fy)
        assert math.hypot(out[0] - last[0], out[1] - last[1]) <= guard.max_step_n * (1 + 1e-12)
        assert math.hypot(*out) <= limit
        last = out
    assert last == (0.0, 0.0)
