"""A simulated participant holding the handle still against a bias force, and its trials.

The hand is a mass on the participant's postural spring and damper.  Against the device's bias
force it drifts off the target; between trials it learns a compensating force from the drift it
saw (retention ``a``, learning rate ``b``), so the drift shrinks under exposure and reverses
once the bias is gone (an after-effect).  Every force the device would command goes through the
session room's safety guard, as in every motorlab trial loop: faded in and out, bounded in size
and step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motorlab.session.safety import SafetyGuard
from motorlab_hold.layout import LAYOUT, PHASE_HOLD, PHASE_RAMP_DOWN


@dataclass(frozen=True)
class HandParams:
    """The simulated hand (``simulate --params``): units in the names."""

    mass_kg: float = 1.2
    stiffness_n_per_m: float = 250.0
    damping_n_s_per_m: float = 20.0
    retention: float = 0.9
    learning_rate: float = 0.25
    learning_rate_spread: float = 0.3  # log-normal spread of the learning rate across people
    tremor_n: float = 0.05  # force noise, N (per tick, white)


def participant_rate(params: HandParams, rng: np.random.Generator) -> float:
    """One participant's learning rate, drawn around the population's."""
    return float(params.learning_rate * np.exp(params.learning_rate_spread * rng.standard_normal()))


def hold_trial(
    protocol, bias_n: float, compensation_n: float, params: HandParams, rng: np.random.Generator
) -> np.ndarray:
    """Simulate one trial: the rows of the task's sample layout, one per tick.

    The device's force is the bias through the guard (its envelope fades it in from the start
    and out to zero on the last tick); the hand adds its learned compensation, faded the same
    way, and its postural spring pulls it back to the target.
    """
    rate = protocol.rates.haptic_hz
    n = round(protocol.trial_duration_s * rate) + 1
    dt = 1.0 / rate
    guard = SafetyGuard(protocol.safety, rate)
    guard.reset()
    guard.schedule(onset_tick=0, end_tick=n - 1)
    rows = np.zeros(n, dtype=LAYOUT.dtype)
    x, v = protocol.target.x_m, 0.0
    noise = params.tremor_n * rng.standard_normal(n)
    for i in range(n):
        t = i * dt
        fx, fy = guard.apply(t, x, v, bias_n)
        env = guard.envelope
        phase = PHASE_HOLD if i < n - guard.ramp_ticks else PHASE_RAMP_DOWN
        rows[i] = (t, x, v, bias_n, fx, fy, env, phase)
        own = -params.stiffness_n_per_m * (x - protocol.target.x_m) - params.damping_n_s_per_m * v
        a = (fx - compensation_n * env + own + noise[i]) / params.mass_kg
        v += a * dt
        x += v * dt
    return rows


def learn(compensation_n: float, drift_m: float, rate: float, params: HandParams) -> float:
    """The compensation of the next trial from this one's drift (error-driven, with forgetting)."""
    return params.retention * compensation_n + rate * params.stiffness_n_per_m * drift_m
