"""Build the golden trial files from fixed inputs: ``python tests/data/golden/make_golden.py``.

The signals use only +, -, * and / on floats (no sin/cos from a maths library, whose last bit
can differ between platforms), so the same inputs, and hence the same bytes, come out on every
machine.  Regenerating the files is a deliberate format change: review the diff of
``tests/recording/test_golden.py`` before committing new ones.

``format-1/`` holds the same four files as format 1 wrote them (no ``envelope`` field): they
are never regenerated, and must keep reading (``tests/recording/test_golden.py``).  The
envelope values of the format 2 files only exercise the format (a fade-in over the first
50 ticks); the commanded force of these signals is left unfaded, as format 1 had it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from motorlab.recording import (
    Phase,
    TrialRecord,
    empty_samples,
    empty_timing,
    write_trial,
)
from motorlab.tasks.reaching.layout import LAYOUT as REACH_LAYOUT
from motorlab.tasks.reaching.layout import ReachPhase, ReachState, empty_reach_samples

HERE = Path(__file__).resolve().parent
#: The golden files of format 1, as that format wrote them (read-only inputs).
FORMAT_1 = HERE / "format-1"
RATE_HZ = 500.0
# cos and sin of 2*pi*1.0 Hz / 500 Hz, as literals so no maths library is involved.
COS_STEP = 0.9999210442038161
SIN_STEP = 0.012566039883352607

PROTOCOL_YAML = b"""\
name: golden
rate_hz: 500
systems:
  low-nominal: {m: 1.0, b: 2.4, k: 40, G: 0.272}
  high-nominal: {m: 0.8, b: 2.4, k: 64, G: 0.32}
"""


def _signals(n: int, switch: int | None, ramp_from: int | None) -> tuple[np.ndarray, np.ndarray]:
    """Hand on a 1 Hz circle recurrence, block 2 by explicit Euler, forces from the ODE."""
    systems = [(1.0, 2.4, 40.0, 0.272), (0.8, 2.4, 64.0, 0.32)]
    samples = empty_samples(n)
    timing = empty_timing(n)
    c, s = 1.0, 0.0
    x2 = v2 = 0.0
    amplitude_m = 0.04
    dt = 1.0 / RATE_HZ
    for i in range(n):
        t = i / RATE_HZ
        x1 = amplitude_m * s
        v1 = amplitude_m * 6.283185307179586 * c
        system = 1 if switch is not None and i >= switch else 0
        m, b, k, g = systems[system]
        force = b * (v2 - g * v1) + k * (x2 - g * x1)
        a2 = -force / m
        phase = Phase.BEFORE_SWITCH if system == 0 else Phase.AFTER_SWITCH
        cmd = force
        if ramp_from is not None and i >= ramp_from:
            phase = Phase.RAMP_DOWN
            cmd = force * (1.0 - (i - ramp_from) / (n - ramp_from))
        envelope = min(1.0, i / 50.0)
        samples[i] = (t, x1, v1, x2, v2, a2, force, cmd, 0.001 * s, -0.5 * s, envelope, system,
                      phase)  # fmt: skip
        jitter_s = ((i * 37) % 11 - 5) * 1e-6
        period = 0.0 if i == 0 else dt + jitter_s
        timing[i] = (t, period, 0.0004 + ((i * 13) % 7) * 1e-5, 1 if jitter_s > 4e-6 else 0)
        x2, v2 = x2 + dt * v2, v2 + dt * a2
        c, s = c * COS_STEP - s * SIN_STEP, s * COS_STEP + c * SIN_STEP
    return samples, timing


def build_records() -> dict[str, tuple[TrialRecord, int]]:
    """File name -> (record, chunk_ticks) of every golden file."""
    schedule = {"trials": [{"run": 1, "kind": "learning"}, {"run": 2, "kind": "catch"}]}
    attachments = {
        "protocol.yaml": PROTOCOL_YAML,
        "schedule.json": json.dumps(schedule, sort_keys=True).encode(),
    }
    low = {"label": "low-nominal", "m": 1.0, "b": 2.4, "k": 40.0, "G": 0.272}
    high = {"label": "high-nominal", "m": 0.8, "b": 2.4, "k": 64.0, "G": 0.32}

    samples, timing = _signals(400, switch=200, ramp_from=None)
    catch = TrialRecord(
        samples=samples,
        timing=timing,
        events=[
            {"t_s": 0.0, "type": "start"},
            {"t_s": 0.4, "type": "switch", "from": "low-nominal", "to": "high-nominal"},
            {"t_s": 0.798, "type": "end"},
        ],
        metadata={
            "participant": "P01",
            "seating": "1",
            "run": 2,
            "kind": "catch",
            "rate_hz": RATE_HZ,
            "duration_s": 0.8,
            "switch_time_s": 0.4,
            "systems": [low, high],
        },
        attachments=attachments,
    )

    samples, timing = _signals(300, switch=None, ramp_from=None)
    learning = TrialRecord(
        samples=samples,
        timing=timing,
        events=[{"t_s": 0.0, "type": "start"}, {"t_s": 0.598, "type": "end"}],
        metadata={
            "participant": "P01",
            "seating": "1",
            "run": 1,
            "kind": "learning",
            "rate_hz": RATE_HZ,
            "duration_s": 0.6,
            "switch_time_s": None,
            "systems": [low],
            "feedback": "within",
        },
        attachments=attachments,
    )

    samples, timing = _signals(250, switch=None, ramp_from=150)
    aborted = TrialRecord(
        samples=samples,
        timing=timing,
        events=[
            {"t_s": 0.0, "type": "start"},
            {"t_s": 0.3, "type": "safety", "reason": "force limit", "force_n": 12.5},
            {"t_s": 0.498, "type": "abort"},
        ],
        metadata={
            "participant": "P02",
            "seating": "2",
            "run": 7,
            "kind": "washout",
            "rate_hz": RATE_HZ,
            "systems": [low],
            "aborted": True,
        },
        attachments={"protocol.yaml": PROTOCOL_YAML},
    )
    return {
        "catch.mcap": (catch, 128),
        "learning.mcap": (learning, 1000),
        "aborted.mcap": (aborted, 100),
    }


# cos and sin of 30 degrees (the visuomotor rotation of the golden reach), as literals.
COS_30 = 0.8660254037844387
SIN_30 = 0.5


def _reach_signals(n_hold: int, n_move: int, n_after: int) -> tuple[np.ndarray, np.ndarray]:
    """A 10 cm forward minimum-jerk reach in a clockwise curl field, cursor rotated by 30 deg.

    Hold still, then x(tau) = D (10 tau^3 - 15 tau^4 + 6 tau^5) along y over ``n_move`` ticks
    with a small drift in x, then still in the target.  Field F = B (v_y, -v_x) with
    B = 15 N s/m; the commanded force is the field clipped to +-1.2 N per axis (a stand-in for
    the safety limits).  Arithmetic only, as for the resonance files.
    """
    n = n_hold + n_move + n_after
    samples = empty_reach_samples(n)
    timing = empty_timing(n)
    distance_m, drift_m, b = 0.1, 0.01, 15.0
    duration_s = n_move / RATE_HZ
    for i in range(n):
        t = i / RATE_HZ
        tau = min(max((i - n_hold) / n_move, 0.0), 1.0)
        shape = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau))
        rate = tau * tau * (30.0 + tau * (-60.0 + 30.0 * tau)) / duration_s
        x, y = drift_m * shape, distance_m * shape
        vx, vy = drift_m * rate, distance_m * rate
        fx, fy = b * vy, -b * vx
        cx, cy = COS_30 * x - SIN_30 * y, SIN_30 * x + COS_30 * y
        if i < n_hold:
            phase = ReachPhase.HOLD
            state = ReachState.WAITING if i < n_hold // 2 else ReachState.GO
        elif i < n_hold + n_move:
            phase, state = ReachPhase.MOVEMENT, ReachState.MOVING
        else:
            phase, state = ReachPhase.MOVEMENT, ReachState.IN_TARGET
        cmd_x, cmd_y = min(max(fx, -1.2), 1.2), min(max(fy, -1.2), 1.2)
        envelope = min(1.0, i / 50.0)
        samples[i] = (t, x, y, vx, vy, cx, cy, cmd_x, cmd_y, fx, fy, envelope, phase, state)
        jitter_s = ((i * 37) % 11 - 5) * 1e-6
        period = 0.0 if i == 0 else 1.0 / RATE_HZ + jitter_s
        timing[i] = (t, period, 0.0004 + ((i * 13) % 7) * 1e-5, 1 if jitter_s > 4e-6 else 0)
    return samples, timing


REACH_PROTOCOL_YAML = b"""\
name: golden-reach
task: reaching
rate_hz: 500
"""


def build_reach_records() -> dict[str, tuple[TrialRecord, int]]:
    """File name -> (record, chunk_ticks) of the golden reaching files."""
    samples, timing = _reach_signals(50, 300, 50)
    curl = TrialRecord(
        samples=samples,
        timing=timing,
        events=[
            {"t_s": 0.0, "type": "start"},
            {"t_s": 0.05, "type": "go", "target": 0, "direction_deg": 90.0},
            {"t_s": 0.798, "type": "end", "outcome": "in_target"},
        ],
        metadata={
            "participant": "P03",
            "seating": "1",
            "run": 4,
            "kind": "exposure",
            "rate_hz": RATE_HZ,
            "perturbation": {"kind": "curl", "b_n_s_m": 15.0, "direction": "cw"},
            "rotation_deg": 30.0,
        },
        attachments={"protocol.yaml": REACH_PROTOCOL_YAML},
        layout=REACH_LAYOUT,
    )
    return {"reach-curl.mcap": (curl, 128)}


def main(folder: Path = HERE) -> None:
    for name, (record, chunk_ticks) in {**build_records(), **build_reach_records()}.items():
        target = folder / name
        write_trial(target, record, overwrite=True, chunk_ticks=chunk_ticks)
        print(f"{target} ({target.stat().st_size} bytes)")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
