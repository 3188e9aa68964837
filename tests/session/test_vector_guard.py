"""The guard over a whole open-loop trial (``SafetyGuard.apply_arrays``) is the per-tick guard.

The reference is the one implementation of a tick, :meth:`SafetyGuard.apply`, called on every
tick in turn (``apply_each``, what the simulated trial ran before).  Every comparison is of the
bits: the commanded forces, envelope and phases (as integers, so that -0.0 and 0.0 differ), the
events and the guard's whole final state (``repr`` of its attributes: a float's ``repr`` names
it exactly, NaN and the sign of zero included).  The inputs are hostile: forces above the limit,
steps above the bound, NaN and infinities, hands leaving the workspace or too fast, trips before
and during the fade-out, and guards that start mid-state.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _hands import ScriptedHand

from motorlab.devices.adaptive import AdaptiveParticipant
from motorlab.devices.base import Capabilities
from motorlab.devices.phenomenological import PhenomenologicalParticipant
from motorlab.devices.registry import SIMULATED, capabilities_of, open_device
from motorlab.engine import VirtualSystem
from motorlab.recording import read_trial
from motorlab.session.constraint import YConstraint
from motorlab.session.paced import run_paced_trial
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.session.simulate import simulate_study
from motorlab.session.trial import TickLoop, TrialSpec, run_trial

#: The source's Table 5.1 low and high nominal systems (m kg, b N s/m, k N/m, G), and a catch
#: level of the shipped protocol (high with G = 0.5).
LOW = VirtualSystem(m=1.0, b=2.4, k=40.0, G=0.272, label="low")
HIGH = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.32, label="high")
HIGH_G = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.5, label="high-g")
#: A stiff system (not the source's) whose force a hand's jump takes above the force limit.
STIFF = VirtualSystem(m=0.5, b=4.0, k=400.0, G=1.0, label="stiff")
STIFF_G = VirtualSystem(m=0.5, b=4.0, k=400.0, G=0.8, label="stiff-g")
#: The shipped protocol's y-axis field.
Y = YConstraint(SimpleNamespace(linear_n_per_m=200.0, cubic_n_per_m3=2.0e5, damping_n_s_per_m=5.0))
SHORT = Path(__file__).resolve().parents[1] / "data" / "protocols" / "short.yaml"


def bits(a: np.ndarray) -> np.ndarray:
    """The bytes of an array as integers: equal only if every value is the same float."""
    a = np.ascontiguousarray(a)
    if a.dtype.names or a.dtype.itemsize not in (2, 4, 8):
        return a.view(np.uint8)  # records, and one-byte fields
    return a.view(f"u{a.dtype.itemsize}")


def state(guard: SafetyGuard) -> str:
    return repr(sorted(vars(guard).items()))


def assert_same_guard(a: SafetyGuard, b: SafetyGuard) -> None:
    assert repr(a.drain_events()) == repr(b.drain_events())
    assert state(a) == state(b)


def assert_same_outputs(ref: tuple, got: tuple) -> None:
    for name, r, g in zip(("fx_cmd", "fy_cmd", "envelope", "phase"), ref, got, strict=True):
        assert r.dtype == g.dtype and r.shape == g.shape, name
        assert np.array_equal(bits(r), bits(g)), (name, np.flatnonzero(bits(r) != bits(g))[:5])


# -- the guard over arrays, hostile inputs -----------------------------------------------------


def hostile_case(seed: int):
    """Settings, rate, envelope and per-tick inputs drawn for ``seed``; a few limits engage."""
    rng = np.random.default_rng(seed)
    rate = float(rng.choice([250.0, 333.3, 500.0, 1000.0, 2000.0]))
    settings = SafetySettings(
        force_limit_n=float(rng.uniform(2.0, 20.0)),
        workspace_limit_m=float(rng.uniform(0.05, 0.2)),
        velocity_limit_m_s=float(rng.uniform(0.5, 3.0)),
        ramp_down_s=float(rng.uniform(0.004, 0.1)),
        ramp_up_s=float(rng.uniform(0.004, 2.0)),
        max_force_rate_n_per_s=float(rng.choice([50.0, 200.0, 2000.0, 1e5])),
    )
    n = int(rng.integers(1, 4000))
    t = np.arange(n) / rate
    lim = settings.force_limit_n
    ws, vl = settings.workspace_limit_m, settings.velocity_limit_m_s
    f_hz = rng.uniform(0.3, 3.0)
    phase0 = rng.uniform(0, 2 * np.pi)
    x = 0.8 * ws * np.sin(2 * np.pi * f_hz * t + phase0)
    v = np.clip(0.8 * ws * 2 * np.pi * f_hz * np.cos(2 * np.pi * f_hz * t + phase0), -vl, vl)
    y = rng.normal(0, 0.002, n) if rng.random() < 0.5 else np.zeros(n)
    vy = rng.normal(0, 0.01, n) if rng.random() < 0.5 else np.zeros(n)
    # The force: a swing of up to twice the limit, sometimes a step, sometimes noise.
    fx = rng.uniform(0.05, 2.0) * lim * np.sin(2 * np.pi * f_hz * t + phase0 + 0.7)
    fy = -200.0 * y - 5.0 * vy
    if rng.random() < 0.5:
        at = int(rng.integers(0, n))
        fx[at:] += rng.uniform(-0.5, 0.5) * lim
    if rng.random() < 0.3:
        fx += rng.normal(0, rng.choice([1e-3, 0.05, 0.5]) * lim, n)
    if rng.random() < 0.2:
        fy += rng.uniform(-1.5, 1.5) * lim * np.cos(2 * np.pi * f_hz * t)
    # Values that must trip, at a random tick: NaN, infinities, huge, the hand outside.
    for _ in range(int(rng.integers(0, 3))):
        at = int(rng.integers(0, n))
        what = rng.integers(0, 10)
        if what == 0:
            fx[at] = np.nan
        elif what == 1:
            fy[at] = rng.choice([np.inf, -np.inf])
        elif what == 2:
            fx[at] = rng.choice([1e308, -1e308, 5e307])
        elif what == 3:
            x[at] = rng.choice([np.nan, 1.01 * ws, -1.5 * ws])
        elif what == 4:
            y[at] = rng.choice([np.inf, 1.01 * ws])
        elif what == 5:
            v[at] = rng.choice([np.nan, 1.01 * vl, -2 * vl])
        elif what == 6:
            vy[at] = rng.choice([-np.inf, 1.2 * vl])
        elif what == 7:
            fx[at:] = lim  # exactly on the limit
        elif what == 8:
            fx[at] = -0.0
            fy[at] = -0.0
        else:
            fx[at] += rng.choice([-1, 1]) * settings.max_force_rate_n_per_s / rate * 1.5
    kind = int(rng.integers(0, 4))
    if kind == 0:
        envelope = {"onset_tick": 0, "end_tick": n - 1}
    elif kind == 1:
        envelope = {"onset_tick": int(rng.integers(-50, n)), "end_tick": None}
    elif kind == 2:
        envelope = {"onset_tick": None, "end_tick": int(rng.integers(0, 2 * n))}
    else:
        envelope = None  # no envelope: 1
    step = int(rng.integers(0, n)) if rng.random() < 0.5 else None
    before = int(rng.integers(0, 200)) if rng.random() < 0.3 else 0  # ticks of an earlier part
    abort_at = int(rng.integers(0, n)) if rng.random() < 0.1 else None
    return (settings, rate, envelope, step, before, abort_at, (t, x, v, fx, fy, y, vy))


def prepared(settings, rate, envelope, step, before, rows) -> SafetyGuard:
    guard = SafetyGuard(settings, rate)
    if envelope is not None:
        guard.schedule(**envelope)
    if step is not None:
        guard.allow_step("catch switch", step / rate)
    if before:
        # The guard mid-state: an earlier stretch of ticks (slewed and saturated, maybe).
        t, x, v, fx, fy, y, vy = (a[:before] for a in rows)
        guard.apply_each(t - before / rate, x, v, 1.7 * fx, fy, y, vy)
    return guard


@pytest.mark.parametrize("seed", range(150))
def test_apply_arrays_is_apply_on_every_tick_for_hostile_inputs(seed):
    settings, rate, envelope, step, before, abort_at, rows = hostile_case(seed)
    ref = prepared(settings, rate, envelope, step, before, rows)
    got = prepared(settings, rate, envelope, step, before, rows)
    if abort_at is not None:
        # Tripped before the call: everything is the ramp and the zero hold.
        ref.abort(t_s=0.0)
        got.abort(t_s=0.0)
    assert_same_outputs(ref.apply_each(*rows), got.apply_arrays(*rows))
    assert_same_guard(ref, got)


@pytest.mark.parametrize("limit", ["force", "workspace", "velocity", "nan hand", "nan force",
                                   "slew", "saturation"])  # fmt: skip
@pytest.mark.parametrize("at", [0, 24, 25, 2499, 2500, 2501, 4975, 4999])
def test_each_limit_engaging_at_any_tick_gives_the_per_tick_result(limit, at):
    # The shipped envelope (in from tick 0, out to zero on the last) and catch switch at
    # tick 2500, with the limit engaging around the fades, the switch and the last tick.
    n, rate = 5000, 500.0
    t = np.arange(n) / rate
    x = 0.05 * np.sin(2 * np.pi * t)
    v = 0.05 * 2 * np.pi * np.cos(2 * np.pi * t)
    fx = 3.0 * np.sin(2 * np.pi * t + 0.3)
    fx[2500:] += 1.5
    y = np.zeros(n)
    vy = np.zeros(n)
    fy = np.zeros(n)
    if limit == "force":
        fx[at:] *= 5.0
    elif limit == "workspace":
        x[at] = 0.2
    elif limit == "velocity":
        v[at] = -3.0
    elif limit == "nan hand":
        x[at] = np.nan
    elif limit == "nan force":
        fx[at] = np.nan
    elif limit == "slew":
        fx[at:] += 2.0
    else:
        fx[at] = 10.5
    rows = (t, x, v, fx, fy, y, vy)
    guards = []
    for _ in range(2):
        guard = SafetyGuard(SafetySettings(), rate)
        guard.schedule(onset_tick=0, end_tick=n - 1)
        guard.allow_step("catch switch", 2500 / rate)
        guards.append(guard)
    ref, got = guards
    assert_same_outputs(ref.apply_each(*rows), got.apply_arrays(*rows))
    assert_same_guard(ref, got)


def test_a_clear_trial_never_calls_apply_and_an_engaged_one_calls_it_where_it_engages(
    monkeypatch,
):
    # The point of the arrays, and the fall-back's reach: a clear tick is the arrays' own;
    # every engaged tick is apply's: the declared step, the slewed tick, and the one after it
    # (its state is the slewed force, not the request: apply again, then the arrays resume).
    n, rate = 2000, 500.0
    t = np.arange(n) / rate
    fx = 2.0 * np.sin(2 * np.pi * t)
    z = np.zeros(n)
    calls = []
    inner = SafetyGuard.apply

    def counting(self, t_s, *args, **kwargs):
        calls.append(round(t_s * rate))
        return inner(self, t_s, *args, **kwargs)

    monkeypatch.setattr(SafetyGuard, "apply", counting)

    def run(fx):
        guard = SafetyGuard(SafetySettings(), rate)
        guard.schedule(onset_tick=0, end_tick=n - 1)
        guard.allow_step("catch switch", 1000 / rate)
        guard.apply_arrays(t, z, z, fx, z, z, z)
        return [e["type"] for e in guard.drain_events()]

    assert run(fx) == [] and calls == []
    fx[1000:] += 1.0  # the declared step
    fx[1500] += 0.5  # slewed up, and back down on the next tick
    assert run(fx) == ["step", "slew"]
    assert calls == [1000, 1500, 1501]


# -- whole trials, open-loop hands -------------------------------------------------------------


class OpenLoopHand(ScriptedHand):
    """An open-loop hand from given arrays (the hand does not react to force)."""

    capabilities = Capabilities(realtime=False, simulated=True, open_loop=True)

    def __init__(self, x: np.ndarray, v: np.ndarray) -> None:
        self.trial_signal = (x, v)


def per_tick_guard(monkeypatch) -> None:
    """The simulated trial's guard as it ran before the arrays: apply on every tick."""
    monkeypatch.setattr(SafetyGuard, "apply_arrays", SafetyGuard.apply_each)


def assert_same_trial(ref, got) -> None:
    assert ref.samples.dtype == got.samples.dtype
    for name in ref.samples.dtype.names:
        assert np.array_equal(bits(ref.samples[name]), bits(got.samples[name])), name
    assert repr(ref.events) == repr(got.events)
    assert ref.aborted == got.aborted
    assert np.array_equal(bits(ref.timing), bits(got.timing))


def both_ways(monkeypatch, make_spec, make_device, settings=SafetySettings()):
    """(per-tick guard, arrays guard) results of the same trial: data and guard."""
    out = []
    for patched in (True, False):
        with monkeypatch.context() as m:
            if patched:
                per_tick_guard(m)
            spec = make_spec()
            guard = SafetyGuard(settings, spec.rate_hz)
            data = run_trial(spec, make_device(), guard=guard, constraint=Y)
            out.append((data, guard))
    (ref, ref_guard), (got, got_guard) = out
    assert_same_trial(ref, got)
    assert_same_guard(ref_guard, got_guard)
    return ref


def trial_spec(*, duration_s=10.0, rate_hz=500.0, switch_time_s=5.0, systems=(HIGH, HIGH_G),
               kind="catch", run=1):  # fmt: skip
    return TrialSpec(participant="P01", seating="S1", run=run, kind=kind, systems=systems,
                     system_names=tuple(s.label for s in systems), duration_s=duration_s,
                     rate_hz=rate_hz, switch_time_s=switch_time_s)  # fmt: skip


SPECS = [
    {},  # the shipped catch trial: 10 s at 500 Hz, switch at 5 s
    {"switch_time_s": 2.345},
    {"switch_time_s": 0.002},  # the first tick after the start
    {"switch_time_s": 9.998},
    {"duration_s": 3.0, "rate_hz": 1000.0, "switch_time_s": 1.1},
    {"duration_s": 4.0, "rate_hz": 250.0, "switch_time_s": 3.0},
    {"duration_s": 2.5, "rate_hz": 2000.0, "switch_time_s": 0.7},
    {"switch_time_s": None, "systems": (LOW,), "kind": "learning"},
    {"switch_time_s": 5.0, "systems": (LOW,), "kind": "learning"},  # one system: no switch
    {"switch_time_s": None, "systems": (HIGH, HIGH_G), "kind": "washout"},
    {"duration_s": 0.03, "switch_time_s": None, "systems": (LOW,)},  # shorter than the fades
]


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("case", range(len(SPECS)))
def test_phenomenological_trials_are_the_per_tick_guards(monkeypatch, seed, case):
    kw = SPECS[case]

    def device():
        participant = PhenomenologicalParticipant(participant="P01", seed=seed)
        participant.learning_trials_done = seed  # another point of the learning curve
        return participant

    data = both_ways(monkeypatch, lambda: trial_spec(run=seed + 1, **kw), device)
    assert data.samples.shape[0] == round(kw.get("duration_s", 10.0) * kw.get("rate_hz", 500.0))


def pushed_hand(limit: str, at: int, n: int, rate: float):
    """A 1 Hz hand pushed to trip ``limit`` at tick ``at`` (or to make the engine's force
    saturate from there)."""
    t = np.arange(n) / rate
    x = 0.06 * np.sin(2 * np.pi * t)
    v = 0.06 * 2 * np.pi * np.cos(2 * np.pi * t)
    if limit == "force":
        # The hand jumps 80 mm at tick `at` (inside the workspace): against STIFF the spring
        # alone pulls k G 0.08 = 32 N, far above the 10 N limit.
        x[at:] += 0.08
    elif limit == "workspace":
        x[at] = 0.151
    elif limit == "velocity":
        v[at:] = np.clip(v[at:] * 10, -2.5, 2.5)
    elif limit == "nan hand":
        x[at] = np.nan
    elif limit == "inf velocity":
        v[at] = -np.inf
    return x, v


@pytest.mark.parametrize("limit", ["force", "workspace", "velocity", "nan hand", "inf velocity"])
@pytest.mark.parametrize("at", [0, 10, 1500, 2499, 2500, 4990, 4999])
def test_a_hand_pushed_to_each_limit_gives_the_per_tick_trial(monkeypatch, limit, at):
    n, rate = 5000, 500.0
    x, v = pushed_hand(limit, at, n, rate)
    systems = (STIFF, STIFF_G) if limit == "force" else (HIGH, HIGH_G)
    data = both_ways(monkeypatch, lambda: trial_spec(systems=systems), lambda: OpenLoopHand(x, v))
    kinds = {e["type"] for e in data.events}
    if limit == "force":
        assert "saturation" in kinds
    else:
        assert "safety" in kinds  # the trip the per-tick guard logged is there


@pytest.mark.parametrize("settings", [
    SafetySettings(force_limit_n=4.0),
    SafetySettings(max_force_rate_n_per_s=20.0),  # slews nearly every tick
    SafetySettings(ramp_up_s=2.0, ramp_down_s=0.1),
    SafetySettings(ramp_up_s=0.002, ramp_down_s=0.002, max_force_rate_n_per_s=1e4),
])  # fmt: skip
def test_other_safety_settings_give_the_per_tick_trial(monkeypatch, settings):
    x, v = pushed_hand("force", 3000, 5000, 500.0)
    spec = lambda: trial_spec(systems=(HIGH, STIFF))  # noqa: E731
    data = both_ways(monkeypatch, spec, lambda: OpenLoopHand(x, v), settings)
    assert "saturation" in {e["type"] for e in data.events}


def test_a_nan_hand_on_the_open_loop_path_trips_as_the_tick_loop_does():
    # Before, the vectorised engine refused the non-finite hand (EngineError): the trial
    # never reached the guard.  Now the engine keeps the last finite input, as TickLoop does,
    # and the guard trips on the tick of the NaN and ramps to zero.
    n, rate = 5000, 500.0
    x, v = pushed_hand("nan hand", 1234, n, rate)

    class PerTick(ScriptedHand):
        def read(self, t_s):
            i = round(t_s * rate)
            from motorlab.devices.base import HandState

            return HandState(float(x[i]), float(v[i]))

    guard = SafetyGuard(SafetySettings(), rate)
    data = run_trial(trial_spec(), OpenLoopHand(x, v), guard=guard, constraint=Y)
    trip = [e for e in data.events if e["type"] == "safety"]
    assert [(e["t_s"], e["reason"]) for e in trip] == [(1234 / rate, "nonfinite state")]
    assert np.all(data.samples["force_cmd_n"][1234 + guard.ramp_ticks - 1 :] == 0.0)
    ticked = run_trial(trial_spec(), PerTick(), guard=SafetyGuard(SafetySettings(), rate),
                       constraint=Y)  # fmt: skip
    # The engines agree to rounding (engine tests); the guard's path is the same.
    np.testing.assert_allclose(data.samples["force_cmd_n"], ticked.samples["force_cmd_n"],
                               rtol=0, atol=1e-9)  # fmt: skip
    assert np.array_equal(data.samples["phase"], ticked.samples["phase"])
    assert repr([e for e in data.events if e["type"] != "safety"]) == repr(
        [e for e in ticked.events if e["type"] != "safety"]
    )


def test_a_guard_reused_across_trials_carries_nothing_over(monkeypatch):
    # run_trial resets the guard: a trial after a tripped one is the same either way.
    def run_three(patched: bool):
        with monkeypatch.context() as m:
            if patched:
                per_tick_guard(m)
            guard = SafetyGuard(SafetySettings(), 500.0)
            out = []
            for limit, at in (("nan hand", 100), ("force", 2000), ("workspace", 4000)):
                x, v = pushed_hand(limit, at, 5000, 500.0)
                spec = trial_spec(systems=(STIFF, HIGH))
                out.append(run_trial(spec, OpenLoopHand(x, v), guard=guard, constraint=Y))
            return out, guard

    (ref, ref_guard), (got, got_guard) = run_three(True), run_three(False)
    for a, b in zip(ref, got, strict=True):
        assert_same_trial(a, b)
    assert_same_guard(ref_guard, got_guard)


# -- whole studies: other protocols, the files written ----------------------------------------


def protocol_variant(tmp_path: Path, name: str, **edits) -> Path:
    text = SHORT.read_text()
    for old, new in edits.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


VARIANTS = {
    "short": {},
    "fast-late-switch": {
        "haptic_hz: 500": "haptic_hz: 1000",
        "switch_time_s: 1\n": "switch_time_s: 1.7\n",
        "trial_duration_s: 2\n    switch": "trial_duration_s: 2.5\n    switch",
    },
    "slow-three-levels": {
        "haptic_hz: 500": "haptic_hz: 250",
        "switch_time_s: 1\n": "switch_time_s: 0.35\n",
        "levels: [high, high-g]": "levels: [high, high-g, low]",
    },
}


def trial_files(study: Path) -> dict[str, object]:
    return {str(p.relative_to(study)): read_trial(p) for p in sorted(study.rglob("*.mcap"))}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_simulated_studies_write_the_per_tick_guards_files(monkeypatch, tmp_path, variant):
    protocol = protocol_variant(tmp_path, variant, **VARIANTS[variant])
    studies = []
    for patched in (True, False):
        with monkeypatch.context() as m:
            if patched:
                per_tick_guard(m)
            out = tmp_path / ("per-tick" if patched else "arrays")
            simulate_study(protocol, out, participants=2, seed=7, jobs=1)
            studies.append(trial_files(out))
    ref, got = studies
    assert sorted(ref) == sorted(got) and len(ref) > 10
    for name in ref:
        a, b = ref[name], got[name]
        for field in a.samples.dtype.names:
            assert np.array_equal(bits(a.samples[field]), bits(b.samples[field])), (name, field)
        assert repr(a.events) == repr(b.events), name
        assert np.array_equal(bits(a.timing), bits(b.timing)), name


# -- where the arrays may not go ----------------------------------------------------------------


def hand_under(device, forces) -> np.ndarray:
    """The hand a device reports over 2 s at 500 Hz while ``forces`` are written to it."""
    spec = trial_spec(duration_s=2.0, switch_time_s=1.0)
    device.start_trial(spec.info())
    out = []
    for i, f in enumerate(forces):
        hand = device.read(i / 500.0)
        out.append((hand.x_m, hand.v_m_s))
        device.write(float(f), 0.0)
    device.end_trial()
    return np.asarray(out)


@pytest.mark.parametrize("kind", SIMULATED)
def test_a_device_declares_open_loop_only_if_its_hand_ignores_the_force(kind):
    # The arrays guard is only right for a hand that does not depend on the force it is sent:
    # a model that reacts to it (the adaptive oscillator's lock-in) must keep the tick loop.
    t = np.arange(1000) / 500.0
    pushes = [np.zeros(1000), 3.0 * np.sin(2 * np.pi * 1.3 * t), np.full(1000, -2.0)]
    hands = [hand_under(open_device(kind, participant="P01", seed=4), f) for f in pushes]
    ignores = all(np.array_equal(hands[0], h) for h in hands[1:])
    assert capabilities_of(kind).open_loop == ignores, kind
    assert open_device(kind, participant="P01", seed=4).capabilities.open_loop == ignores


def test_a_hand_that_reacts_to_force_never_takes_the_arrays(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("apply_arrays used for a closed-loop hand")

    monkeypatch.setattr(SafetyGuard, "apply_arrays", refuse)
    spec = trial_spec(duration_s=2.0, switch_time_s=1.0)
    guard = SafetyGuard(SafetySettings(), 500.0)
    data = run_trial(spec, AdaptiveParticipant(participant="P01", seed=2), guard=guard,
                     constraint=Y)  # fmt: skip
    # The same as the tick loop driven by hand, tick by tick, bit for bit.
    device = AdaptiveParticipant(participant="P01", seed=2)
    ticked_guard = SafetyGuard(SafetySettings(), 500.0)
    device.start_trial(spec.info())
    loop = TickLoop(spec, device, guard=ticked_guard, constraint=Y)
    for i in range(spec.n_ticks):
        loop.tick(i)
    device.end_trial()
    assert_same_trial(loop.finish(), data)


def test_a_hand_that_reacts_to_force_would_differ_on_the_arrays():
    # Why the rule matters: the adaptive participant's hand, driven open loop from the force
    # the engine computes, is not the trial the tick loop runs (it would be the wrong record).
    spec = trial_spec(duration_s=4.0, switch_time_s=2.0)
    device = AdaptiveParticipant(participant="P01", seed=2)
    data = run_trial(spec, device, guard=SafetyGuard(SafetySettings(), 500.0), constraint=Y)
    device.start_trial(spec.info())
    reads = [device.read(i / 500.0) for i in range(spec.n_ticks)]  # never told the force
    device.end_trial()
    open_x = np.array([r.x_m for r in reads])
    assert not np.array_equal(open_x, data.samples["x1_m"])


def test_the_live_loop_never_takes_the_arrays(monkeypatch):
    # The live loop runs every trial through run_paced_trial and its TickLoop, even with an
    # open-loop device whose whole trial is known.
    def refuse(*args, **kwargs):
        raise AssertionError("apply_arrays used by the live loop")

    monkeypatch.setattr(SafetyGuard, "apply_arrays", refuse)
    calls = []
    inner = SafetyGuard.apply

    def counting(self, *args, **kwargs):
        calls.append(1)
        return inner(self, *args, **kwargs)

    monkeypatch.setattr(SafetyGuard, "apply", counting)
    spec = trial_spec(duration_s=1.0, switch_time_s=0.5)
    device = PhenomenologicalParticipant(participant="P01", seed=1)
    assert device.capabilities.open_loop
    result = run_paced_trial(spec, device, guard=SafetyGuard(SafetySettings(), 500.0),
                             constraint=Y, paced=False)  # fmt: skip
    assert result.data.samples.shape[0] == spec.n_ticks
    assert len(calls) == spec.n_ticks


def test_apply_arrays_of_no_ticks_and_of_non_finite_times():
    guard = SafetyGuard(SafetySettings(), 500.0)
    empty = np.zeros(0)
    out = guard.apply_arrays(empty, empty, empty, empty, empty, empty, empty)
    assert [a.shape for a in out] == [(0,)] * 4
    # A non-finite time (never a simulated trial's) goes to apply on every tick.
    t = np.array([0.0, np.nan, np.inf, 0.006])
    z = np.zeros(4)
    ref = SafetyGuard(SafetySettings(), 500.0)
    assert_same_outputs(ref.apply_each(t, z, z, z + 1.0, z, z, z),
                        guard.apply_arrays(t, z, z, z + 1.0, z, z, z))  # fmt: skip
    assert_same_guard(ref, guard)
