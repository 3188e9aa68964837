"""Recovery of the tracking analysis against the simulated trackers' truth.

Run as ``python benchmarks/tracking.py [--participants 20] [--protocol FILE] [--seed 0]``;
prints one JSON document.  A study of simulated trackers at the protocol's default noise
(:class:`~motorlab.tasks.tracking.tracker.TrackerParams`) is simulated, analysed as ``motorlab
analyze`` does, and every estimate compared with ``truth.csv``:

- per excited frequency, the median over all trials of the relative error of the gain along
  the driven axis, and of the absolute phase error (deg);
- per frequency pair, under the rotation (the phases whose plant is a rotation), the median
  absolute error of the gain matrix's rotation angle (deg) against the true matrix's;
- per participant, the baseline block's crossover gain and delay against the tracker's
  (median relative error over participants).

The issue's bounds are 3 %, 3 deg, 3 deg and 5 %; ``within_bounds`` says whether each holds.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def recovery(study: Path, results) -> dict:
    truth = pd.read_csv(study / "truth.csv")
    est = results.frequencies.merge(truth, on=["participant", "run", "axis", "pair"],
                                    suffixes=("", "_true"))  # fmt: skip
    own = np.where(est["axis"] == "x", est["re_x"] + 1j * est["im_x"],
                   est["re_y"] + 1j * est["im_y"])  # fmt: skip
    true = np.where(est["axis"] == "x", est["true_re_x"] + 1j * est["true_im_x"],
                    est["true_re_y"] + 1j * est["true_im_y"])  # fmt: skip
    est["gain_error"] = np.abs(np.abs(own) / np.abs(true) - 1)
    est["phase_error_deg"] = np.abs(np.degrees(np.angle(own / true)))
    per_f = est.groupby(["axis", "frequency_hz"])[["gain_error", "phase_error_deg"]].median()
    out = {
        "gain_error_median_by_frequency": {f"{a}{f:g}Hz": round(float(v), 5)
                                           for (a, f), v in per_f["gain_error"].items()},
        "phase_error_deg_median_by_frequency": {f"{a}{f:g}Hz": round(float(v), 4)
                                                for (a, f), v in per_f["phase_error_deg"].items()},
    }  # fmt: skip
    rotated = est[(est["plant"] == "rotation") & (est["axis"] == "x")]
    if len(rotated):
        err = np.abs(rotated["angle_deg"] - rotated["true_angle_deg"])
        by_pair = err.groupby(rotated["pair"]).median()
        out["angle_error_deg_median_by_pair"] = {int(k): round(float(v), 4)
                                                 for k, v in by_pair.items()}  # fmt: skip
        out["true_angle_deg_range"] = [round(float(rotated["true_angle_deg"].min()), 2),
                                       round(float(rotated["true_angle_deg"].max()), 2)]  # fmt: skip
    first = truth.groupby("participant")[["crossover_rad_s", "delay_s"]].first()
    base = results.blocks[results.blocks["order"] == 0].set_index("participant")
    rel = {k: (base[k] / first[k] - 1).abs() for k in ("crossover_rad_s", "delay_s")}
    out["crossover_gain_rel_error_median"] = round(float(rel["crossover_rad_s"].median()), 5)
    out["crossover_delay_rel_error_median"] = round(float(rel["delay_s"].median()), 5)
    out["within_bounds"] = {
        "gain_3pct": max(out["gain_error_median_by_frequency"].values()) <= 0.03,
        "phase_3deg": max(out["phase_error_deg_median_by_frequency"].values()) <= 3.0,
        "angle_3deg": max(out.get("angle_error_deg_median_by_pair", {0: 0}).values()) <= 3.0,
        "crossover_5pct": max(out["crossover_gain_rel_error_median"],
                              out["crossover_delay_rel_error_median"]) <= 0.05,
    }  # fmt: skip
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument(
        "--protocol", type=Path, default=ROOT / "protocols" / "tracking-rotation.yaml"
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from motorlab.tasks import get_task

    task = get_task("tracking")
    with tempfile.TemporaryDirectory() as tmp:
        study = Path(tmp) / "study"
        t0 = time.perf_counter()
        task.simulate_study(args.protocol, study, participants=args.participants, seed=args.seed)
        t1 = time.perf_counter()
        results = task.analyze_study(study, options=task.analysis_options(bootstrap=0))
        t2 = time.perf_counter()
        out = {"protocol": args.protocol.name, "participants": args.participants,
               "seed": args.seed, "simulate_s": round(t1 - t0, 2), "analyze_s": round(t2 - t1, 2),
               **recovery(study, results)}  # fmt: skip
    json.dump(out, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
