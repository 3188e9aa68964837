"""A simulated tracker with known truth: crossover-model feedback, feedforward, adaptation.

The tracker sees the screen error e = target - cursor and the target, both a delay tau late,
and moves its hand (an ideal position source, as the resonance task's participant):

    h = R(-psi) (C e + F t) + noise,     C = wc exp(-s tau) / s,     F = g_ff exp(-s tau)

C is McRuer's crossover model (the open loop C P crosses unit gain at wc for a direct plant),
F a delayed proportional feedforward of the target (none by default: from the target alone a
feedforward gain is nearly confounded with the crossover gain and delay, so the analysis's fit
assumes none), and R(-psi) the tracker's feedforward compensation for a rotation (a re-aiming
of its commands), which adapts from trial to trial towards the plant's rotation:
``psi' = retention psi + rate (rotation - psi)`` (an existing controller re-aimed: adaptation,
not de novo learning; under a mirror the tracker keeps its controller, and is not simulated).
The motor noise is low-pass (second-order, critically damped) Gaussian noise on the hand's
position, inside the loop.  In discrete time the integrator is the trapezoid rule and the delay a whole number of
ticks, so the closed loop's frequency response at the tick rate (:func:`true_response`) is
exactly what a noise-free trial shows after its transient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motorlab.tasks.tracking.signals import plant_matrix, plant_response, plant_system


@dataclass(frozen=True)
class TrackerParams:
    """The simulated tracker (``simulate --params``): units in the names."""

    crossover_rad_s: float = 3.0
    delay_s: float = 0.15
    feedforward_gain: float = 0.0  # a delayed gain on the target (0: pure feedback)
    adaptation_rate: float = 0.2
    retention: float = 0.98
    motor_noise_m: float = 0.0003  # standard deviation of the hand's position noise
    noise_corner_hz: float = 1.0  # corner of the noise's low-pass
    #: log-normal spreads across participants of wc, tau and the adaptation rate
    crossover_spread: float = 0.15
    delay_spread: float = 0.1
    rate_spread: float = 0.3

    def __post_init__(self) -> None:
        from motorlab.errors import UsageError

        bounds = {"crossover_rad_s": (0.1, 50.0), "delay_s": (0.0, 1.0),
                  "feedforward_gain": (-2.0, 2.0), "adaptation_rate": (0.0, 1.0),
                  "retention": (0.0, 1.0), "motor_noise_m": (0.0, 0.05),
                  "noise_corner_hz": (0.01, 100.0), "crossover_spread": (0.0, 1.0),
                  "delay_spread": (0.0, 1.0), "rate_spread": (0.0, 2.0)}  # fmt: skip
        for name, (lo, hi) in bounds.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise UsageError(f"tracker parameter {name}: expected a number in [{lo:g}, "
                                 f"{hi:g}], found {v!r:.40}")  # fmt: skip


@dataclass(frozen=True)
class Tracker:
    """One participant's tracker: its own crossover gain, delay (whole ticks) and rate."""

    crossover_rad_s: float
    delay_ticks: int
    feedforward_gain: float
    adaptation_rate: float
    retention: float
    motor_noise_m: float
    noise_corner_hz: float
    rate_hz: float

    @property
    def delay_s(self) -> float:
        return self.delay_ticks / self.rate_hz

    def adapt(self, compensation_deg: float, rotation_deg: float) -> float:
        """The compensation of the next trial after one under ``rotation_deg``."""
        return (self.retention * compensation_deg
                + self.adaptation_rate * (rotation_deg - compensation_deg))  # fmt: skip


def participant_tracker(params: TrackerParams, rate_hz: float, rng: np.random.Generator) -> Tracker:
    """One participant's tracker drawn around the population's parameters."""
    draw = rng.standard_normal(3)
    delay = params.delay_s * math.exp(params.delay_spread * draw[1])
    return Tracker(
        crossover_rad_s=params.crossover_rad_s * math.exp(params.crossover_spread * draw[0]),
        delay_ticks=max(1, round(delay * rate_hz)),
        feedforward_gain=params.feedforward_gain,
        adaptation_rate=min(1.0, params.adaptation_rate * math.exp(params.rate_spread * draw[2])),
        retention=params.retention,
        motor_noise_m=params.motor_noise_m,
        noise_corner_hz=params.noise_corner_hz,
        rate_hz=rate_hz,
    )


def _rot(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def controller_response(tracker: Tracker, frequencies_hz) -> tuple[np.ndarray, np.ndarray]:
    """C and F of the discrete tracker at each frequency (trapezoid integrator, whole-tick
    delay), complex arrays."""
    f = np.asarray(frequencies_hz, float)
    zinv = np.exp(-2j * np.pi * f / tracker.rate_hz)
    delay = zinv**tracker.delay_ticks
    ki = tracker.crossover_rad_s / (2 * tracker.rate_hz)
    return ki * (1 + zinv) / (1 - zinv) * delay, tracker.feedforward_gain * delay


def true_response(tracker: Tracker, plant, compensation_deg: float, frequencies_hz) -> np.ndarray:
    """The closed loop's target-to-hand response (n, 2, 2) at each frequency:
    (I + C R(-psi) P)^-1 (C + F) R(-psi), at the tick rate."""
    c, ff = controller_response(tracker, frequencies_hz)
    p = plant_response(plant, frequencies_hz, rate_hz=tracker.rate_hz)
    r = _rot(-compensation_deg)
    eye = np.eye(2)
    out = np.empty((len(c), 2, 2), complex)
    for i in range(len(c)):
        out[i] = np.linalg.solve(eye + c[i] * r @ p[i], (c[i] + ff[i]) * r)
    return out


def track(tracker: Tracker, protocol, plant, compensation_deg: float, target_x, target_y,
          rng: np.random.Generator, *, guard=None) -> dict[str, np.ndarray]:  # fmt: skip
    """Simulate one trial tick by tick; the hand, cursor and (``system`` plant) forces.

    Returns arrays ``hand_x, hand_y, cursor_x, cursor_y, render_x, render_y, force_x,
    force_y, envelope``: the engine's force (``render``) goes through ``guard`` (a
    :class:`motorlab.session.safety.SafetyGuard` scheduled over the trial) before it is
    commanded (``force``).
    """
    n = len(target_x)
    dt = 1.0 / tracker.rate_hz
    d = tracker.delay_ticks
    ki = tracker.crossover_rad_s * dt / 2
    g = tracker.feedforward_gain
    (r11, r12), (r21, r22) = _rot(-compensation_deg)
    (p11, p12), (p21, p22) = plant_matrix(plant)
    system = plant_system(plant)
    sims = None
    if system is not None:
        from motorlab.engine.simulate import Simulator

        sims = (Simulator(system, tracker.rate_hz), Simulator(system, tracker.rate_hz))
    a = math.exp(-2 * math.pi * tracker.noise_corner_hz * dt)
    # two first-order low-passes in series: a smooth tremor (white noise through one would
    # give the hand a white velocity, and a system plant's damper a force that jumps a tick)
    w = rng.standard_normal((2, n)) * (tracker.motor_noise_m
                                       * math.sqrt((1 - a * a) ** 3 / (1 + a * a)))  # fmt: skip
    out = {k: np.zeros(n) for k in ("hand_x", "hand_y", "cursor_x", "cursor_y", "render_x",
                                    "render_y", "force_x", "force_y", "envelope")}  # fmt: skip
    ex, ey = np.zeros(n), np.zeros(n)
    tx, ty = np.asarray(target_x, float), np.asarray(target_y, float)
    sx = sy = nx = ny = mx = my = 0.0
    hx_prev = hy_prev = 0.0
    if guard is not None:
        guard.reset()
        guard.schedule(onset_tick=0, end_tick=n - 1)
    for i in range(n):
        j = i - d
        if j >= 0:
            sx += ki * (ex[j] + (ex[j - 1] if j else 0.0))
            sy += ki * (ey[j] + (ey[j - 1] if j else 0.0))
            ux, uy = sx + g * tx[j], sy + g * ty[j]
        else:
            ux = uy = 0.0
        mx, my = a * mx + w[0, i], a * my + w[1, i]
        nx, ny = a * nx + mx, a * ny + my
        hx = r11 * ux + r12 * uy + nx
        hy = r21 * ux + r22 * uy + ny
        if sims is None:
            cx, cy = p11 * hx + p12 * hy, p21 * hx + p22 * hy
            fx = fy = 0.0
        else:
            vx, vy = (hx - hx_prev) / dt, (hy - hy_prev) / dt
            cx, _, _, fx = sims[0].step(hx, vx)
            cy, _, _, fy = sims[1].step(hy, vy)
            out["render_x"][i], out["render_y"][i] = fx, fy
            if guard is not None:
                fx, fy = guard.apply(i * dt, hx, vx, fx, fy, y_m=hy, vy_m_s=vy)
                out["envelope"][i] = guard.envelope
                out["force_x"][i], out["force_y"][i] = fx, fy
        hx_prev, hy_prev = hx, hy
        ex[i], ey[i] = tx[i] - cx, ty[i] - cy
        out["hand_x"][i], out["hand_y"][i] = hx, hy
        out["cursor_x"][i], out["cursor_y"][i] = cx, cy
    return out
