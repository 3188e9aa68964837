"""The reaching tick's cost against the resonance tick's, in the same run.

Run as ``python benchmarks/reach_loop.py [--rate 1000] [--repeats 7]``; prints one JSON
document.  Both loops run unpaced through :func:`~motorlab.session.rtloop.run_paced_trial`
(the real loop, guard and timing, no sleeping) with a scripted hand that costs the same for
both; the figure is the median over repeats of the per-tick busy time (its median and p99 over
the trial's ticks) and the ratio reach / resonance.  At 1 kHz the whole period is 1000 us.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import statistics
import sys
from pathlib import Path

import numpy as np

from motorlab.devices.base import Capabilities, HandState
from motorlab.protocol import compile_schedule, load_protocol
from motorlab.session.constraint import YConstraint
from motorlab.session.machine import SessionMachine
from motorlab.session.rtloop import run_paced_trial
from motorlab.session.safety import SafetyGuard, SafetySettings
from motorlab.tasks.reaching.engine import curl_matrix
from motorlab.tasks.reaching.schedule import PlannedChannel, PlannedPerturbation, ReachTrial
from motorlab.tasks.reaching.trial import ReachTrialSpec

ROOT = Path(__file__).resolve().parents[1]


class Hand:
    """Rests 0.5 s on the start, then a 0.5 s minimum-jerk reach of 10 cm at 45 deg, then
    holds there (a resonance trial reads the same numbers as x1, v1, y, vy)."""

    name = "bench"
    capabilities = Capabilities(realtime=False)

    def start_trial(self, info):
        pass

    def read(self, t):
        u = min(max((t - 0.5) / 0.5, 0.0), 1.0)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / 0.5
        c = 0.1 * math.cos(math.pi / 4)
        return HandState(c * s, c * ds, c * s, c * ds)

    def write(self, fx, fy=0.0):
        pass

    def end_trial(self):
        pass

    def close(self):
        pass


def busy_us(result) -> tuple[float, float]:
    busy = result.data.timing["busy_s"] * 1e6
    return float(np.median(busy)), float(np.percentile(busy, 99))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=1000.0)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args(argv)
    rate = args.rate
    safety = SafetySettings(force_limit_n=15.0)
    curl = PlannedPerturbation("curl", B_n_s_per_m=tuple(map(tuple, curl_matrix(15.0, "cw"))))
    reaches = {
        "curl": ReachTrial("e", "exposure", 1, 45.0, curl),
        "channel": ReachTrial("e", "exposure", 1, 45.0, curl, catch="channel",
                              channel=PlannedChannel(2000.0, 50.0)),
        "rotation": ReachTrial("r", "exposure", 1, 45.0,
                               PlannedPerturbation("rotation", angle_deg=30.0)),
    }  # fmt: skip
    protocol = load_protocol(ROOT / "protocols" / "erdogan2014-resonance.yaml")
    plan = compile_schedule(protocol, "P01", "S1", seed=0)
    settings = protocol.seating("S1").settings
    machine = SessionMachine(protocol, plan)
    # a catch trial (two systems, a switch mid-trial) of the reach's length, at the rate
    resonance = dataclasses.replace(machine.spec_for(plan.catch[0], 1), rate_hz=rate,
                                    duration_s=2.0, switch_time_s=1.0)  # fmt: skip
    out: dict = {"rate_hz": rate, "repeats": args.repeats, "python": platform.python_version(),
                 "machine": platform.machine(), "loops": {}}  # fmt: skip
    runs: dict[str, list] = {"resonance": [], **{k: [] for k in reaches}}
    for _ in range(args.repeats):  # alternate, so a busy neighbour hits every loop alike
        guard = SafetyGuard(settings.safety, rate)
        r = run_paced_trial(
            resonance,
            Hand(),
            guard=guard,
            constraint=YConstraint(settings.y_constraint),
            paced=False,
        )
        runs["resonance"].append(busy_us(r))
        for name, trial in reaches.items():
            spec = ReachTrialSpec(participant="P01", run=1, trial=trial, start_m=(0.0, 0.0),
                                  target_m=(0.0707, 0.0707), rate_hz=rate, hold_s=0.3,
                                  go_delay_s=0.1, max_movement_s=0.9, start_radius_m=0.005,
                                  target_radius_m=0.006)  # fmt: skip
            r = run_paced_trial(
                spec, Hand(), guard=SafetyGuard(safety, rate), constraint=None, paced=False
            )
            runs[name].append(busy_us(r))
    base = statistics.median(m for m, _ in runs["resonance"])
    for name, values in runs.items():
        med = statistics.median(m for m, _ in values)
        out["loops"][name] = {
            "busy_median_us": round(med, 2),
            "busy_p99_us": round(statistics.median(p for _, p in values), 2),
            "ratio_to_resonance": round(med / base, 3),
        }
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
