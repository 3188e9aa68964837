"""The reaching schedule: deterministic, direction-balanced, catch trials where declared."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from _reaching import SMALL, reaching_text
from hypothesis import given, settings
from hypothesis import strategies as st

from motorlab.errors import ProtocolError
from motorlab.tasks import load_protocol, loads_protocol
from motorlab.tasks.reaching.schedule import (
    ReachingPlan,
    balanced_directions,
    compile_reaching_schedule,
)


def _protocol(n_directions, lengths, catch=None, extra=None):
    phases = [
        {"name": f"ph{i}", "kind": "baseline", "trials": n, "catch": catch or []}
        for i, n in enumerate(lengths)
    ]
    changes = {("targets", "directions"): n_directions, ("phases",): phases, **(extra or {})}
    return loads_protocol(reaching_text(changes), task="reaching")


def _assert_balanced(trials, angles):
    n = len(angles)
    dirs = [t.direction_deg for t in trials]
    for start in range(0, len(dirs), n):
        cycle = dirs[start : start + n]
        # a full cycle visits every direction once; a trailing partial one, distinct ones
        assert len(set(cycle)) == len(cycle), cycle
        if len(cycle) == n:
            assert sorted(cycle) == sorted(angles)


@pytest.mark.parametrize("n_directions", [4, 8, 3])
@pytest.mark.parametrize("lengths", [(8, 24), (13, 40, 5), (1, 16)])
def test_every_cycle_visits_every_direction_once(n_directions, lengths):
    protocol = _protocol(n_directions, lengths)
    angles = protocol.targets.angles_deg
    assert angles == tuple(360.0 * i / n_directions for i in range(n_directions))
    for participant in ("P01", "P02", "S-17"):
        plan = compile_reaching_schedule(protocol, participant)
        assert len(plan.trials) == sum(lengths)
        for i, n in enumerate(lengths):
            trials = plan.phase_trials(f"ph{i}")
            assert [t.index_in_phase for t in trials] == list(range(1, n + 1))
            _assert_balanced(trials, angles)


def test_explicit_angles_are_balanced_too():
    protocol = _protocol([10, 100, 250], (9, 7))
    plan = compile_reaching_schedule(protocol, "P01")
    assert plan.directions_deg == (10.0, 100.0, 250.0)
    _assert_balanced(plan.phase_trials("ph0"), (10.0, 100.0, 250.0))


def test_first_direction_offsets_evenly_spaced_targets():
    protocol = _protocol(4, (4,), extra={("targets", "first_direction_deg"): 22.5})
    assert protocol.targets.angles_deg == (22.5, 112.5, 202.5, 292.5)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 12), st.integers(1, 60), st.integers(0, 2**31))
def test_balanced_directions_property(n_directions, n_trials, seed):
    out = balanced_directions(n_trials, n_directions, np.random.default_rng(seed))
    assert len(out) == n_trials
    for start in range(0, n_trials, n_directions):
        cycle = out[start : start + n_directions]
        assert len(set(cycle)) == len(cycle) and set(cycle) <= set(range(n_directions))


def test_plan_is_deterministic_and_round_trips():
    protocol = load_protocol(SMALL, task="reaching")
    plan = compile_reaching_schedule(protocol, "P01", seed=4)
    assert compile_reaching_schedule(protocol, "P01", seed=4) == plan
    assert ReachingPlan.from_dict(plan.to_dict()) == plan
    # A reload of the same bytes gives the same plan; other ids and seeds give others.
    assert compile_reaching_schedule(load_protocol(SMALL, task="reaching"), "P01", seed=4) == plan
    others = {
        tuple(t.direction_deg for t in compile_reaching_schedule(protocol, p, seed=s).trials)
        for p in ("P01", "P02", "P03")
        for s in (0, 1)
    }
    assert len(others) == 6


def test_lengthening_one_phase_leaves_the_others_as_they_were():
    short = compile_reaching_schedule(_protocol(4, (8, 12, 8)), "P01")
    longer = compile_reaching_schedule(_protocol(4, (8, 40, 8)), "P01")
    for name in ("ph0", "ph2"):
        assert short.phase_trials(name) == longer.phase_trials(name)


def test_trials_carry_phase_perturbation_and_catch():
    protocol = load_protocol(SMALL, task="reaching")
    plan = compile_reaching_schedule(protocol, "P05")
    exposure = plan.phase_trials("exposure")
    assert {t.phase_kind for t in exposure} == {"exposure"}
    # cw curl of 15 N s/m: F = B v with B = b [[0, 1], [-1, 0]]; moving along +x the force
    # points along -y, i.e. the velocity turned 90 deg clockwise.
    B = exposure[0].perturbation.B_n_s_per_m
    assert B == ((0.0, 15.0), (-15.0, 0.0))
    force = np.array(B) @ np.array([1.0, 0.0])
    assert math.isclose(math.degrees(math.atan2(force[1], force[0])), -90.0)
    counter = plan.phase_trials("counter")
    assert counter[0].perturbation.B_n_s_per_m == ((0.0, -15.0), (15.0, 0.0))
    assert all(t.catch is None for t in counter)
    channels = [t for t in exposure if t.catch == "channel"]
    assert all(t.channel.stiffness_n_per_m == 2000 for t in channels)
    assert all(t.channel is None for t in exposure if t.catch != "channel")
    clamp = plan.phase_trials("clamp")
    assert all(t.catch == "channel" and t.rendered == "channel" for t in clamp)
    assert {t.rendered for t in plan.phase_trials("washout")} == {"none"}


def test_fixed_positions_are_honoured():
    protocol = load_protocol(SMALL, task="reaching")
    for participant in ("P01", "P02", "P09"):
        exposure = compile_reaching_schedule(protocol, participant).phase_trials("exposure")
        nulls = [t.index_in_phase for t in exposure if t.catch == "null"]
        assert nulls == [5, 10]
        assert all(t.rendered == "none" for t in exposure if t.catch == "null")


def test_positions_only_phase_has_exactly_those_catch_trials():
    catch = [
        {"type": "channel", "positions": [1, 7, 30], "stiffness_n_per_m": 3000,
         "damping_n_s_per_m": 40},
    ]  # fmt: skip
    phase = {"name": "curl", "kind": "exposure", "trials": 30, "catch": catch,
             "perturbation": {"kind": "curl", "b_n_s_per_m": 12, "direction": "ccw"}}  # fmt: skip
    protocol = loads_protocol(reaching_text({("phases",): [phase]}), task="reaching")
    trials = compile_reaching_schedule(protocol, "P01").trials
    assert [t.index_in_phase for t in trials if t.catch] == [1, 7, 30]
    assert trials[6].channel.damping_n_s_per_m == 40


@pytest.mark.parametrize("p", [0.15, 0.2, 0.5])
def test_catch_probability_is_honoured_within_four_binomial_sd(p):
    # With independent draws the number of catch trials in n trials is Binomial(n, p): mean
    # n p, sd sqrt(n p (1 - p)).  We accept |count - n p| <= 4 sd for each of 5 participants;
    # a correct sampler fails that with probability about 6e-5 per participant (normal
    # approximation), and the plans are seeded, so the test cannot flake.
    n = 2000
    catch = [{"type": "channel", "probability": p, "stiffness_n_per_m": 2000,
              "damping_n_s_per_m": 50}]  # fmt: skip
    phase = {"name": "curl", "kind": "exposure", "trials": n, "catch": catch,
             "perturbation": {"kind": "curl", "b_n_s_per_m": 15, "direction": "cw"}}  # fmt: skip
    protocol = loads_protocol(
        reaching_text({("targets", "directions"): 8, ("phases",): [phase]}), task="reaching"
    )
    sd = math.sqrt(n * p * (1 - p))
    for i in range(1, 6):
        plan = compile_reaching_schedule(protocol, f"P{i:02d}")
        count = sum(t.catch == "channel" for t in plan.trials)
        assert abs(count - n * p) <= 4 * sd, (p, count, n * p, sd)


def test_two_catch_types_by_probability_and_fixed_positions_together():
    n = 3000
    catch = [
        {"type": "channel", "probability": 0.1, "stiffness_n_per_m": 2000,
         "damping_n_s_per_m": 50},
        {"type": "null", "probability": 0.2},
        {"type": "channel", "positions": [2, 4, 6], "stiffness_n_per_m": 5000,
         "damping_n_s_per_m": 60},
    ]  # fmt: skip
    phase = {"name": "curl", "kind": "exposure", "trials": n, "catch": catch,
             "perturbation": {"kind": "curl", "b_n_s_per_m": 15, "direction": "cw"}}  # fmt: skip
    protocol = loads_protocol(reaching_text({("phases",): [phase]}), task="reaching")
    trials = compile_reaching_schedule(protocol, "P01").trials
    assert [trials[k].channel.stiffness_n_per_m for k in (1, 3, 5)] == [5000] * 3
    free = [t for t in trials if t.index_in_phase not in (2, 4, 6)]
    counts = Counter(t.catch for t in free)
    m = len(free)
    for kind, p in (("channel", 0.1), ("null", 0.2)):  # Binomial(m, p), 4 sd as above
        assert abs(counts[kind] - m * p) <= 4 * math.sqrt(m * p * (1 - p)), (kind, counts)


def test_participant_ids_are_checked():
    protocol = load_protocol(SMALL, task="reaching")
    with pytest.raises(ProtocolError, match="letters, digits or dashes"):
        compile_reaching_schedule(protocol, "../P01")


def test_each_compiler_refuses_the_other_task():
    from motorlab.protocol import compile_schedule

    reaching = load_protocol(SMALL, task="reaching")
    resonance = load_protocol(SMALL.parent / "minimal.yaml")
    with pytest.raises(ProtocolError, match="is a reaching protocol; its own task plans it"):
        compile_schedule(reaching, "P01", "A")
    with pytest.raises(ProtocolError, match="is a resonance protocol; its own task plans it"):
        compile_reaching_schedule(resonance, "P01")
