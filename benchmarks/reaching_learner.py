"""Reaching-learner figures: cost of one simulated reach, and a shipped protocol run through.

Run as ``python benchmarks/reaching_learner.py``; prints one JSON document.  Timings are
medians of repeated runs on this machine (the first reach, which builds the limb's filter,
is left out of the per-trial figure and reported on its own).
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.learner import (
    ReachingLearner,
    exposure_perturbation,
    target_position_m,
)
from motorlab.tasks.reaching.schedule import compile_reaching_schedule

ROOT = Path(__file__).resolve().parents[1]
REPEATS = 7


def run(name: str, rate_hz: float | None = None) -> dict:
    protocol = load_protocol(ROOT / "protocols" / f"reaching-{name}.yaml", task="reaching")
    plan = compile_reaching_schedule(protocol, "P01")
    rate = float(rate_hz or plan.rates_hz["haptic"])
    targets = [target_position_m(t.direction_deg, protocol.targets.distance_m) for t in plan.trials]
    per_trial, totals, first = [], [], []
    for _ in range(REPEATS):
        learner = ReachingLearner(
            None, participant="P01", seed=0, exposure=exposure_perturbation(plan.trials)
        )
        times = []
        for t, target in zip(plan.trials, targets, strict=True):
            start = time.perf_counter()
            learner.reach(t, start_m=(0.0, 0.0), target_m=target, rate_hz=rate)
            times.append(time.perf_counter() - start)
        first.append(times[0])
        per_trial.append(statistics.median(times[1:]))
        totals.append(sum(times))
    return {
        "protocol": protocol.name,
        "rate_hz": rate,
        "trials": len(plan.trials),
        "median_ms_per_trial": 1e3 * statistics.median(per_trial),
        "first_trial_ms": 1e3 * statistics.median(first),
        "whole_protocol_s": statistics.median(totals),
    }


def main() -> None:
    out = {
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "runs": [
            run("spontaneous-recovery"),
            run("spontaneous-recovery", 500.0),
            run("curl-channel"),
            run("rotation"),
        ],
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
