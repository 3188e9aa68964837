"""One live reach in the real-time loop: timeline, cursor, fields, and every end through a ramp.

The reference values are the engine's vectorised formulas (motorlab.tasks.reaching.engine), applied
to the recorded motion; the loop computes the same things per tick in plain floats.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from motorlab.devices.base import Capabilities
from motorlab.errors import DeviceError
from motorlab.session.rtloop import STOP_ABORT, run_paced_trial
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.tasks.reaching.engine import (
    channel_force,
    clamp_cursor,
    curl_matrix,
    field_force,
    rotate_cursor,
)
from motorlab.tasks.reaching.layout import ReachPhase, ReachState
from motorlab.tasks.reaching.schedule import PlannedChannel, PlannedPerturbation, ReachTrial
from motorlab.tasks.reaching.trial import ReachTrialSpec, movement_time_s, went

SAFETY = SafetySettings(force_limit_n=15.0, workspace_limit_m=0.15, velocity_limit_m_s=2.0)
CURL = PlannedPerturbation("curl", B_n_s_per_m=tuple(map(tuple, curl_matrix(15.0, "cw"))))


def trial(rendered: str = "none", *, angle: float = 30.0) -> ReachTrial:
    if rendered == "curl":
        return ReachTrial("exposure", "exposure", 1, 45.0, CURL)
    if rendered == "channel":
        return ReachTrial("exposure", "exposure", 1, 45.0, CURL, catch="channel",
                          channel=PlannedChannel(2000.0, 50.0))  # fmt: skip
    if rendered == "rotation":
        return ReachTrial(
            "r", "exposure", 1, 45.0, PlannedPerturbation("rotation", angle_deg=angle)
        )
    if rendered == "clamp":
        rotation = PlannedPerturbation("rotation", angle_deg=angle)
        return ReachTrial("r", "exposure", 1, 45.0, rotation, catch="clamp")
    return ReachTrial("baseline", "baseline", 1, 45.0, PlannedPerturbation("none"))


def spec_for(t: ReachTrial, *, rate=500.0, hold=0.2, delay=0.1, max_move=1.0, **kw):
    a = math.radians(t.direction_deg)
    return ReachTrialSpec(
        participant="P01", run=1, trial=t, start_m=(0.0, 0.0),
        target_m=(0.1 * math.cos(a), 0.1 * math.sin(a)), rate_hz=rate, hold_s=hold,
        go_delay_s=delay, max_movement_s=max_move, start_radius_m=0.005,
        target_radius_m=0.006, **kw,
    )  # fmt: skip


class PlanarHand:
    """A scripted hand in the plane: rests at ``rest`` for ``rest_s``, then a minimum-jerk
    reach to ``aim`` (m) over ``move_s``, then stays.  Remembers every force written."""

    name = "planar"
    capabilities = Capabilities(realtime=False)

    def __init__(self, aim, *, rest=(0.0, 0.0), rest_s=0.5, move_s=0.4, nan_at_s=None,
                 fail_at_s=None):  # fmt: skip
        self.aim = np.asarray(aim, float)
        self.rest = np.asarray(rest, float)
        self.rest_s, self.move_s = rest_s, move_s
        self.nan_at_s, self.fail_at_s = nan_at_s, fail_at_s
        self.written: list[tuple[float, float]] = []

    def start_trial(self, info) -> None:
        self.written.clear()

    def read(self, t):
        from motorlab.devices.base import HandState

        if self.fail_at_s is not None and t >= self.fail_at_s:
            raise DeviceError("simulated vendor error")
        if self.nan_at_s is not None and t >= self.nan_at_s:
            return HandState(math.nan, math.nan, math.nan, math.nan)
        u = min(max((t - self.rest_s) / self.move_s, 0.0), 1.0)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / self.move_s
        p = self.rest + s * (self.aim - self.rest)
        v = ds * (self.aim - self.rest)
        return HandState(float(p[0]), float(v[0]), float(p[1]), float(v[1]))

    def write(self, fx, fy=0.0) -> None:
        self.written.append((fx, fy))

    def end_trial(self) -> None:
        pass

    def close(self) -> None:
        pass


def run(spec, hand, stop_at=None, safety=SAFETY):
    guard = SafetyGuard(safety, spec.rate_hz)
    flag = type("Flag", (), {"value": 0})()

    def on_tick(i, samples):
        if stop_at is not None and i == stop_at:
            flag.value = STOP_ABORT

    result = run_paced_trial(spec, hand, guard=guard, constraint=None, paced=False,
                             stop_flag=flag, on_tick=on_tick)  # fmt: skip
    return result, guard


def events(result):
    return [e["type"] for e in result.data.events]


def movement(s):
    return s["phase"] == ReachPhase.MOVEMENT


@pytest.mark.parametrize("rate, hold, delay", [(500.0, 0.2, 0.1), (1000.0, 0.5, 0.0),
                                               (200.0, 0.35, 0.25)])  # fmt: skip
def test_a_reach_into_the_target_has_its_timeline_and_ends_with_a_ramp(rate, hold, delay):
    spec = spec_for(trial("none"), rate=rate, hold=hold, delay=delay)
    hand = PlanarHand(spec.target_m, rest_s=hold + delay + 0.2)
    result, guard = run(spec, hand)
    assert not result.stop and went(result.data)
    assert events(result) == ["start", "target", "go", "reached", "end"]
    s = result.data.samples
    ev = {e["type"]: e for e in result.data.events}
    # the hand rests on the start from tick 0: the target after hold_s, the go cue go_delay later
    assert ev["target"]["t_s"] == pytest.approx(hold - 1 / rate, abs=1e-9)
    assert ev["go"]["t_s"] == pytest.approx(hold + delay - 1 / rate, abs=1e-9)
    go = int(np.argmax(movement(s)))
    assert (s["phase"][:go] == ReachPhase.HOLD).all() and (
        s["state"][:go] == ReachState.WAITING
    ).all()
    # the reach started 0.2 s after the go cue and took 0.4 s: in the target about 0.5 s after it
    mt = movement_time_s(s, rate)
    assert 0.35 < mt < 0.6 and ev["end"]["movement_s"] == pytest.approx(ev["reached"]["movement_s"])
    # the cursor stayed END_HOLD_S in the target, then the ramp ran and the trial ended
    assert (s["state"][-guard.ramp_ticks - 5 :] == ReachState.IN_TARGET).all()
    assert len(s) < spec.n_ticks
    np.testing.assert_array_equal(np.array(hand.written), np.column_stack(
        [s["force_x_n"], s["force_y_n"]]))  # fmt: skip


def test_the_end_fades_the_field_out_to_exactly_zero():
    spec = spec_for(trial("curl"), rate=500.0)
    # an arm that stops just outside the target circle, still moving slowly: a timeout with force
    aim = 0.9 * np.asarray(spec.target_m)
    result, guard = run(spec, PlanarHand(aim, rest_s=0.4, move_s=3.0))
    assert "timeout" in events(result) and not result.stop
    s = result.data.samples
    n = guard.ramp_ticks
    start = int(np.flatnonzero(np.array(events(result)) == "timeout")[0])
    t_end = next(e["t_s"] for e in result.data.events if e["type"] == "timeout")
    k0 = round(t_end * spec.rate_hz)
    last = np.array([s["force_x_n"][k0 - 1], s["force_y_n"][k0 - 1]])
    assert np.hypot(*last) > 0.1 and start
    # the guard's envelope falls linearly to exactly zero over its ramp_ticks; the field it
    # scales is the live formula (the hand still moves slowly)
    fade = 1.0 - np.arange(1, n + 1) / n
    np.testing.assert_allclose(s["envelope"][k0 : k0 + n], fade, rtol=0, atol=1e-15)
    ramp = np.column_stack([s["force_x_n"], s["force_y_n"]])[k0 : k0 + n]
    field = np.column_stack([s["field_x_n"], s["field_y_n"]])[k0 : k0 + n]
    np.testing.assert_allclose(ramp, field * fade[:, None], rtol=0, atol=1e-12)
    steps = np.hypot(*np.diff(np.vstack([last, ramp]), axis=0).T)
    assert steps.max() <= guard.max_step_n
    assert (ramp[-1] == 0.0).all() and len(s) == k0 + n


@pytest.mark.parametrize("rate", [500.0, 1000.0])
def test_the_curl_and_channel_forces_are_the_engines_formulas_on_the_recorded_motion(rate):
    for kind in ("curl", "channel"):
        spec = spec_for(trial(kind), rate=rate)
        # a reach 20 deg off the line, so the channel pushes back
        a = math.radians(65.0)
        # (a position source pushing 20 deg across a 2000 N/m channel asks ~300 N/s, above the
        # step bound: this test is about the formulas, so the bound is lifted; the envelope
        # stays)
        result, _ = run(spec, PlanarHand((0.1 * math.cos(a), 0.1 * math.sin(a)), rest_s=0.4),
                        safety=replace(SAFETY, max_force_rate_n_per_s=1e12))  # fmt: skip
        s = result.data.samples
        m = movement(s)
        p = np.column_stack([s["x_m"], s["y_m"]])
        v = np.column_stack([s["vx_m_s"], s["vy_m_s"]])
        if kind == "curl":
            ref = field_force(np.array(CURL.B_n_s_per_m), v)
        else:
            ref = channel_force(p, v, spec.start_m, spec.target_m, 2000.0, 50.0)
        field = np.column_stack([s["field_x_n"], s["field_y_n"]])
        np.testing.assert_allclose(field[m], ref[m], rtol=0, atol=1e-9)
        assert not field[~m].any()  # no field while holding
        cmd = np.column_stack([s["force_x_n"], s["force_y_n"]])
        # commanded = formula times the envelope, saturated at the limit, until the end ramp
        before = m & (s["t_s"] < result.data.events[-2]["t_s"])
        faded = ref[before] * s["envelope"][before][:, None]
        norm = np.hypot(*faded.T)
        scale = np.minimum(1.0, SAFETY.force_limit_n / np.maximum(norm, 1e-300))
        np.testing.assert_allclose(cmd[before], faded * scale[:, None], rtol=1e-12,
                                   atol=1e-12)  # fmt: skip
        assert np.hypot(*cmd.T).max() <= SAFETY.force_limit_n
        assert np.abs(ref[m]).max() > 1.0


@pytest.mark.parametrize("angle", [30.0, -45.0, 90.0])
def test_the_cursor_is_the_hand_rotated_or_clamped(angle):
    a = math.radians(10.0)
    aim = (0.1 * math.cos(a), 0.1 * math.sin(a))
    for kind, ref in (("rotation", lambda h, sp: rotate_cursor(h, sp.start_m, math.radians(angle))),
                      ("clamp", lambda h, sp: clamp_cursor(h, sp.start_m, sp.target_m)),
                      ("none", lambda h, sp: h)):  # fmt: skip
        spec = spec_for(trial(kind, angle=angle))
        result, _ = run(spec, PlanarHand(aim, rest_s=0.4))
        s = result.data.samples
        hand = np.column_stack([s["x_m"], s["y_m"]])
        cursor = np.column_stack([s["cursor_x_m"], s["cursor_y_m"]])
        np.testing.assert_allclose(cursor, ref(hand, spec), rtol=0, atol=1e-12)
        assert not np.column_stack([s["force_x_n"], s["force_y_n"]]).any()


def test_leaving_the_start_before_the_go_cue_starts_the_hold_again():
    spec = spec_for(trial("none"), hold=0.2, delay=0.2)

    # the hand drifts out of the start circle 0.3 s in (after the target appeared), comes back
    class Drifting(PlanarHand):
        def read(self, t):
            from motorlab.devices.base import HandState

            if 0.3 <= t < 0.4:
                return HandState(0.01, 0.0, 0.0, 0.0)
            return super().read(t)

    result, _ = run(spec, Drifting(spec.target_m, rest_s=1.2))
    assert events(result)[:5] == ["start", "target", "hold_broken", "target", "go"]
    go = next(e["t_s"] for e in result.data.events if e["type"] == "go")
    assert go == pytest.approx(0.4 + 0.2 + 0.2 - 1 / spec.rate_hz, abs=1e-9)


def test_a_hand_that_never_holds_still_ends_the_trial_without_a_go_cue():
    spec = spec_for(trial("curl"), max_wait_s=0.5)
    result, guard = run(spec, PlanarHand((0.05, 0.0), rest=(0.05, 0.0)))
    assert not went(result.data) and "no_start" in events(result)
    s = result.data.samples
    assert not np.column_stack([s["force_x_n"], s["force_y_n"]]).any()
    assert len(s) == round((0.5 + spec.hold_s + spec.go_delay_s) * spec.rate_hz) + guard.ramp_ticks


def test_a_hand_that_never_leaves_the_start_times_out():
    spec = spec_for(trial("curl"), max_move=0.5)
    result, guard = run(spec, PlanarHand((0.0, 0.0)))
    assert events(result) == ["start", "target", "go", "timeout", "end"]
    s = result.data.samples
    go = int(np.argmax(movement(s)))
    late = go + round(0.5 * spec.rate_hz) + 1
    assert (s["state"][go:late] == ReachState.GO).all()
    assert (s["state"][late:] == ReachState.TIMEOUT).all()
    assert len(s) == late + guard.ramp_ticks


@pytest.mark.parametrize("how", ["abort", "nan", "vendor"])
def test_every_early_end_mid_reach_ramps_the_field_force_to_zero(how):
    spec = spec_for(trial("curl"), rate=500.0)
    when = 0.6  # mid-reach: the hand started at 0.4 s and moves fastest at 0.6 s
    hand = PlanarHand(spec.target_m, rest_s=0.4, move_s=0.4,
                      nan_at_s=when if how == "nan" else None,
                      fail_at_s=when if how == "vendor" else None)  # fmt: skip
    k = round(when * spec.rate_hz)
    # the stop flag set after tick k - 1 is read at the start of tick k
    result, guard = run(spec, hand, stop_at=k - 1 if how == "abort" else None)
    assert result.stop == {"abort": "abort", "nan": "safety", "vendor": "device_error"}[how]
    written = np.array(hand.written)
    last = written[k - 1]
    assert np.hypot(*last) > 1.0  # the field was pushing when it happened
    n = guard.ramp_ticks
    expected = last[None, :] * (1.0 - np.arange(1, n + 1) / n)[:, None]
    np.testing.assert_allclose(written[k : k + n], expected, rtol=0, atol=1e-12)
    assert (written[k + n - 1] == 0.0).all() and len(written) <= k + n + 1
    assert (result.data.samples["phase"][k:] == ReachPhase.RAMP_DOWN).all()
