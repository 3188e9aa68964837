"""The target (a sum of sinusoids) and the plants from hand to cursor.

A trial's target is ``sum_i A_i sin(2 pi f_i t + phi_i)`` on each axis, its phases drawn from
the protocol's seed, the participant and the trial (:func:`trial_phases`), faded in over the
first half of the lead-in (a raised cosine, so the target does not jump at the start; the
analysed part is the pure sum).  The plants are static maps (``direct``, ``rotation``,
``mirror``: a 2x2 matrix) or the resonance engine (``system``: the cursor is x2 of the
engine's virtual system on each axis, driven by the hand as block 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motorlab.tasks.tracking.protocol import target_amplitudes


@dataclass(frozen=True)
class Components:
    """The target's sinusoids of one trial: per axis, frequencies (Hz), amplitudes (m) and
    phases (rad)."""

    x_hz: np.ndarray
    x_m: np.ndarray
    x_rad: np.ndarray
    y_hz: np.ndarray
    y_m: np.ndarray
    y_rad: np.ndarray


def trial_phases(protocol, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Uniform random phases of the x and y components of one trial (rad)."""
    t = protocol.target
    return (rng.uniform(-math.pi, math.pi, len(t.x_frequencies_hz)),
            rng.uniform(-math.pi, math.pi, len(t.y_frequencies_hz)))  # fmt: skip


def components(protocol, x_rad, y_rad) -> Components:
    x_amp, y_amp = target_amplitudes(protocol)
    t = protocol.target
    return Components(np.asarray(t.x_frequencies_hz, float), np.asarray(x_amp, float),
                      np.asarray(x_rad, float), np.asarray(t.y_frequencies_hz, float),
                      np.asarray(y_amp, float), np.asarray(y_rad, float))  # fmt: skip


def n_ticks(protocol) -> int:
    return round(protocol.trial_s * protocol.rates.haptic_hz)


def lead_in_ticks(protocol) -> int:
    return round(protocol.target.lead_in_s * protocol.rates.haptic_hz)


def target_path(protocol, comps: Components) -> tuple[np.ndarray, np.ndarray]:
    """The target's x and y (m) at every tick of a trial."""
    rate = protocol.rates.haptic_hz
    t = np.arange(n_ticks(protocol)) / rate
    fade_s = protocol.target.lead_in_s / 2
    fade = np.ones_like(t) if fade_s <= 0 else 0.5 - 0.5 * np.cos(np.pi * np.clip(t / fade_s, 0, 1))
    out = []
    for hz, amp, rad in (
        (comps.x_hz, comps.x_m, comps.x_rad),
        (comps.y_hz, comps.y_m, comps.y_rad),
    ):
        s = np.zeros_like(t)
        for f, a, p in zip(hz, amp, rad, strict=True):
            s += a * np.sin(2 * np.pi * f * t + p)
        out.append(s * fade)
    return out[0], out[1]


def plant_matrix(plant) -> np.ndarray:
    """The static 2x2 map from hand to cursor of a direct, rotation or mirror plant (the
    identity for a ``system`` plant: its dynamics act on each axis)."""
    if plant.kind == "rotation":
        a = math.radians(plant.angle_deg)
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    if plant.kind == "mirror":
        a = 2 * math.radians(plant.axis_deg)
        return np.array([[math.cos(a), math.sin(a)], [math.sin(a), -math.cos(a)]])
    return np.eye(2)


def plant_rotation_deg(plant) -> float:
    """The rotation a plant imposes (0 but for a rotation)."""
    return float(plant.angle_deg) if plant.kind == "rotation" else 0.0


def plant_system(plant):
    """The engine's virtual system of a ``system`` plant (None for the static plants)."""
    if plant.kind != "system":
        return None
    from motorlab.engine import VirtualSystem

    return VirtualSystem(plant.m, plant.b, plant.k, plant.G, label="tracking plant")


def plant_response(
    plant, frequencies_hz: np.ndarray, *, rate_hz: float | None = None
) -> np.ndarray:
    """The plant's 2x2 frequency response at each frequency, shape (n, 2, 2).

    With ``rate_hz`` the ``system`` plant is the engine's exact discretisation at that rate
    (the hand's velocity its backward difference, as the simulated tracker drives it);
    without, the continuous X2/X1 of python-control's ``frequency_response``.
    """
    f = np.asarray(frequencies_hz, float)
    system = plant_system(plant)
    if system is None:
        return np.broadcast_to(plant_matrix(plant), (f.size, 2, 2)).astype(complex)
    if rate_hz is None:
        p = control_response(system.position_tf(), f)
    else:
        p = _discrete_system_response(system, f, rate_hz)
    return p.reshape(-1, 1, 1) * np.eye(2)


def control_response(sys, frequencies_hz) -> np.ndarray:
    """python-control's ``frequency_response`` of ``sys`` at each frequency (Hz), in the order
    given (python-control sorts its frequencies)."""
    import control

    f = np.asarray(frequencies_hz, float)
    unique, back = np.unique(f, return_inverse=True)
    return np.asarray(control.frequency_response(sys, 2 * np.pi * unique).complex)[back]


def _discrete_system_response(system, f: np.ndarray, rate_hz: float) -> np.ndarray:
    """X2/X1 of the engine's recursion at ``rate_hz``, its input the hand's position and
    backward-difference velocity."""
    from motorlab.engine.simulate import step_coefficients

    dt = 1.0 / rate_hz
    c = np.asarray(step_coefficients(system.m, system.b, system.k, system.G, dt, "exact"))
    phi, prev, cur = c[:4].reshape(2, 2), c[4:8].reshape(2, 2), c[8:12].reshape(2, 2)
    out = np.empty(f.size, complex)
    for i, fi in enumerate(f):
        zinv = np.exp(-2j * np.pi * fi * dt)
        u = np.array([1.0, (1 - zinv) / dt])  # (x1, v1) per unit x1
        z = np.linalg.solve(np.eye(2) - phi * zinv, (prev * zinv + cur) @ u)
        out[i] = z[0]
    return out
