"""sim:adaptive closes the loop with the engine at 500 Hz and finds the resonance.

Systems are the source's Table 5.1 (docs/task.md §2); fn of the low nominal (1.0066 Hz) and of every catch system
(1.4235 Hz) are from docs/task.md §2 and the engine's VirtualSystem.  The frequencies are read
from the recorded hand position (zero crossings), not from the model's state.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from motorlab.devices.adaptive import (
    LOW_NOMINAL_FORCE_PHASE_DEG,
    AdaptiveParams,
    AdaptiveParticipant,
    closed_loop,
)
from motorlab.devices.base import Device, TrialInfo
from motorlab.devices.simbase import ModelParameterError
from motorlab.engine import Simulator, VirtualSystem
from motorlab.errors import DeviceError

LOW = VirtualSystem(m=1.0, b=2.4, k=40.0, G=0.272, label="low_nominal")
HIGH = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.32, label="high_nominal")
FN_LOW_HZ = 1.0066  # docs/task.md §2
FN_CATCH_HZ = 1.4235  # docs/task.md §2: every catch system has k/m = 80
RATE_HZ = 500.0


def catch_info(participant="P01", catch=HIGH, run=1):
    return TrialInfo(participant, "1", run, "catch", 20.0, RATE_HZ, (LOW, catch), 10.0)


def learning_info(participant="P01", run=1):
    return TrialInfo(participant, "1", run, "learning", 10.0, RATE_HZ, (LOW,))


def zero_crossing_hz(t, x, lo_s, hi_s):
    """Mean excitation frequency over [lo_s, hi_s] from upward zero crossings of x."""
    up = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    t_up = t[up] - x[up] * (t[up + 1] - t[up]) / (x[up + 1] - x[up])
    t_up = t_up[(t_up >= lo_s) & (t_up <= hi_s)]
    return (len(t_up) - 1) / (t_up[-1] - t_up[0])


def run_catch(participant="P01", catch=HIGH, seed=0):
    dev = AdaptiveParticipant(participant=participant, seed=seed)
    return dev, closed_loop(dev, catch_info(participant, catch), Simulator(LOW, RATE_HZ))


def test_reference_values():
    assert LOW.fn_hz == pytest.approx(FN_LOW_HZ, abs=5e-5)
    assert HIGH.fn_hz == pytest.approx(FN_CATCH_HZ, abs=5e-5)
    # atan(2 zeta) - 90 deg with zeta = 0.190 (the source's Table 5.1 (docs/task.md §2)).
    assert LOW_NOMINAL_FORCE_PHASE_DEG == pytest.approx(
        math.degrees(math.atan(0.3795)) - 90, abs=0.01
    )


@pytest.mark.parametrize("participant", ["P01", "P02"])
def test_settles_on_the_low_nominal_then_moves_to_the_catch_system(participant):
    # A naive participant (first guess about 0.8 Hz, 20 % low) on its very first trial.
    dev, rec = run_catch(participant)
    t, x1 = rec["t_s"], rec["x1_m"]
    assert dev.traits.initial_frequency_hz < 0.95 * FN_LOW_HZ or participant == "P02"
    before = zero_crossing_hz(t, x1, 8.0, 10.0)
    assert before == pytest.approx(FN_LOW_HZ, rel=0.05)
    after = zero_crossing_hz(t, x1, 18.0, 20.0)
    assert after == pytest.approx(FN_CATCH_HZ, rel=0.05)
    middle = zero_crossing_hz(t, x1, 12.0, 14.0)
    assert before < middle < after  # it moves towards the new resonance
    assert dev.frequency_hz == pytest.approx(rec["frequency_hz"][-1])


def test_other_catch_systems():
    # the source's Table 5.1 (docs/task.md §2): S1 lowest gain, S3 low damping / high gain, S6 lowest (equal impedance TF).
    systems = [
        VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.128, label="S1_lowest"),
        VirtualSystem(m=0.8, b=1.2, k=64.0, G=0.512, label="S3_lowD_highG"),
        VirtualSystem(m=3.2, b=9.6, k=256.0, G=0.08, label="S6_lowest"),
    ]
    for catch in systems:
        _, rec = run_catch("P03", catch)
        t, x1 = rec["t_s"], rec["x1_m"]
        assert zero_crossing_hz(t, x1, 8.0, 10.0) == pytest.approx(FN_LOW_HZ, rel=0.05)
        assert zero_crossing_hz(t, x1, 18.0, 20.0) == pytest.approx(FN_CATCH_HZ, rel=0.05), catch


def test_heavy_damping_overshoots_towards_its_lock_point():
    # S2 highest damping (b = 5.2, zeta 0.363): the felt force reaches the trained lag only
    # above fn.  The lock point is where the engine's F/X1 phase equals the target.
    catch = VirtualSystem(m=0.8, b=5.2, k=64.0, G=0.32, label="S2_highest")

    def lag_error(f_hz):
        phase = np.angle(catch.impedance_response(np.array([f_hz]))[0], deg=True)
        return phase - LOW_NOMINAL_FORCE_PHASE_DEG

    lock_hz = brentq(lag_error, 0.5, 3.0)
    assert lock_hz > catch.fn_hz > catch.fd_hz
    _, rec = run_catch("P01", catch)
    end = zero_crossing_hz(rec["t_s"], rec["x1_m"], 18.0, 20.0)
    assert catch.fn_hz < end < lock_hz * 1.03


def test_memory_across_trials_and_reset():
    dev = AdaptiveParticipant(participant="P01", seed=0)
    sim = Simulator(LOW, RATE_HZ)
    first_guess = dev.traits.initial_frequency_hz
    closed_loop(dev, learning_info(run=1), sim)
    assert dev.memory_hz == pytest.approx(FN_LOW_HZ, rel=0.05)
    # The next trial starts near what was learned, not at the first guess.
    dev.start_trial(learning_info(run=2))
    assert dev.estimate_hz == pytest.approx(dev.memory_hz, rel=0.05)
    dev.end_trial()
    # A catch trial leaves the nominal in memory (catch_retention 0 by default).
    rec = closed_loop(dev, catch_info(run=3), sim)
    assert rec["estimate_hz"][-1] > 1.3
    assert dev.memory_hz == pytest.approx(FN_LOW_HZ, rel=0.05)
    dev.reset_memory()
    assert dev.memory_hz == first_guess
    no_carry = AdaptiveParticipant(AdaptiveParams(carry_over=False), participant="P01", seed=0)
    closed_loop(no_carry, learning_info(run=1), sim)
    no_carry.start_trial(learning_info(run=2))
    assert no_carry.estimate_hz == pytest.approx(first_guess, rel=0.05)


def test_seeded_reproducible_and_participants_differ():
    _, a = run_catch("P01", seed=4)
    _, b = run_catch("P01", seed=4)
    _, c = run_catch("P02", seed=4)
    np.testing.assert_array_equal(a["x1_m"], b["x1_m"])
    assert not np.allclose(a["x1_m"], c["x1_m"])


def test_hand_starts_at_rest_and_velocity_is_consistent():
    dev = AdaptiveParticipant(participant="P01", seed=0)
    assert isinstance(dev, Device) and dev.capabilities.simulated and not dev.capabilities.realtime and dev.name == "sim:adaptive"
    rec = closed_loop(dev, learning_info(), Simulator(LOW, RATE_HZ))
    x1, v1 = rec["x1_m"], rec["v1_m_s"]
    assert x1[0] == 0.0 and v1[0] == 0.0
    central = (x1[2:] - x1[:-2]) * (RATE_HZ / 2)
    # Central differences against the reported velocity: within 0.5 % of the velocity scale.
    assert np.max(np.abs(central - v1[1:-1])) < 0.005 * np.max(np.abs(v1))
    assert 0.02 < np.max(np.abs(x1)) < 0.08  # a few cm


def test_open_loop_keeps_its_frequency():
    dev = AdaptiveParticipant(AdaptiveParams(frequency_noise_cv=0.0), participant="P01")
    dev.start_trial(learning_info())
    start = dev.estimate_hz
    for n in range(5001):
        dev.read(n / RATE_HZ)
    assert dev.estimate_hz == start
    dev.end_trial()


def test_errors():
    with pytest.raises(ModelParameterError, match="phase_target_deg"):
        AdaptiveParams(phase_target_deg=10.0)
    with pytest.raises(ModelParameterError, match="catch_retention"):
        AdaptiveParams(catch_retention=2.0)
    dev = AdaptiveParticipant(participant="P01")
    with pytest.raises(DeviceError, match="start_trial"):
        dev.read(0.0)
    with pytest.raises(DeviceError, match="P01"):
        dev.start_trial(learning_info("P09"))
    dev.close()
    dev.close()
