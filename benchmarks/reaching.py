"""Throughput of ``motorlab analyze`` on a simulated 20-participant reaching study.

Simulates ``--participants`` (20) participants of the shipped spontaneous-recovery protocol
(740 reaches each at 1 kHz) into a temporary folder, or reuses ``--study``, then analyses it
and prints JSON: wall and CPU time, trials per second, and the same figures for a read-only
pass (every trial file read, checksummed and decoded as the analysis does, nothing else) with
the same number of workers, measured in the same run, alternating, ``--repeats`` times; the
medians are reported and ``ratio`` is analysis / read-only, with the peak of the summed
resident memory of this process and its workers over the analyses (``analysis_peak_rss_mb``).
The bootstrap size is the analysis' default (200 resamples per participant and model) unless
``--bootstrap`` says otherwise.  Run with another checkout first on ``PYTHONPATH`` to measure
that code on the same study (``--study``); ``--results DIR`` writes the last analysis' tables
there, for ``benchmarks/compare_results.py`` to compare the two checkouts' numbers.

``--check-solver`` times nothing of the analysis: it refits every bootstrap resample of every
participant and of the group of ``--study`` (or the simulated study), both models, the gain
fitted with the error measure and fixed at 1, with the stacked least squares
(:func:`motorlab.analysis.statespace_solver.solve_stack`) and with scipy's
``least_squares``, and prints per bootstrap how the stack's final costs and parameters
compare with scipy's (the costs' relative differences, the resamples whose cost is above
scipy's by more than 1e-9 relative and 1e-12 absolute, the share of each column equal to
1e-6 relative) and both solvers' CPU time.

    python benchmarks/reaching.py [--participants 20] [--jobs 2] [--repeats 3] [--bootstrap N]
                                  [--study STUDY] [--results DIR] [--check-solver]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _rss import PeakRss
from analysis import read_one, timed  # the resonance benchmark's read-only pass and timer

import motorlab
from motorlab.recording import StudyLayout
from motorlab.tasks.reaching.batch import (
    ReachingOptions,
    analyze_reaching_study,
    write_reaching_results,
)
from motorlab.tasks.reaching.simulate import simulate_reaching_study

PROTOCOL = Path(__file__).resolve().parents[1] / "protocols" / "reaching-spontaneous-recovery.yaml"


def read_only(study: Path, jobs: int) -> int:
    paths = [str(f.path) for f in StudyLayout(study).iter_trial_files()]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        return sum(pool.map(read_one, paths, chunksize=32))


def _refit_both(resamples, q0, sd) -> dict:
    """One bootstrap's resamples refitted by both solvers, compared (module docstring)."""
    import time

    import numpy as np

    from motorlab.analysis.statespace_bootstrap import _row_at
    from motorlab.analysis.statespace_fit import fit_once
    from motorlab.analysis.statespace_solver import solve_stack

    t0 = time.process_time()
    ref = [fit_once(p, q0, sd) for p in resamples]
    t1 = time.process_time()
    q, cost, stopped = solve_stack(resamples, np.tile(q0[0], (len(resamples), 1)), sd)
    t2 = time.process_time()
    c_ref = np.array([r.cost for r in ref])
    rel = (cost - c_ref) / c_ref
    worse = (cost > c_ref * (1 + 1e-9)) & (cost - c_ref > 1e-12)
    rows_ref = np.array([_row_at(p, r.x) for p, r in zip(resamples, ref, strict=True)])
    rows = np.array([_row_at(p, x) for p, x in zip(resamples, q, strict=True)])
    with np.errstate(divide="ignore", invalid="ignore"):
        close = np.abs(rows - rows_ref) <= 1e-6 * np.abs(rows_ref)
    # The 95 % intervals' ends, and their Monte-Carlo standard error: the sd of the same
    # percentiles over 400 redraws of scipy's samples.
    ends = np.percentile(rows, [2.5, 97.5], axis=0)
    ends_ref = np.percentile(rows_ref, [2.5, 97.5], axis=0)
    rng = np.random.default_rng(0)
    redraws = rows_ref[rng.integers(0, len(rows_ref), size=(400, len(rows_ref)))]
    mc_se = np.percentile(redraws, [2.5, 97.5], axis=1).std(axis=1)
    # An end with no Monte-Carlo spread (a time constant on its bound, 1e9 trials, in every
    # redraw) has no such ratio; its relative difference is reported with the others.
    spread = mc_se > 1e-9 * np.abs(ends_ref)
    in_se = np.where(spread, np.abs(ends - ends_ref) / np.where(spread, mc_se, 1.0), 0.0)
    return {
        "model": resamples[0].model,
        "gain_fitted": resamples[0].gain is None,
        "n": len(resamples),
        "stack_gave_up": int((~stopped).sum()),
        "cost_rel_diff_max": float(rel.max()),
        "cost_rel_diff_min": float(rel.min()),
        "cost_worse": int((worse & stopped).sum()),
        "params_equal_1e-6": [round(float(v), 3) for v in close.mean(axis=0)],
        "ci_ends_rel_diff_max": float(np.max(np.abs(ends - ends_ref) / np.abs(ends_ref))),
        "ci_ends_diff_over_mc_se_max": float(np.nanmax(in_se)),
        "ci_ends_diff_over_mc_se_by_column": [round(float(v), 3) for v in in_se.max(axis=0)],
        "scipy_cpu_s": round(t1 - t0, 3),
        "stack_cpu_s": round(t2 - t1, 3),
    }


def check_solver(study: Path, jobs: int, n_boot: int, gains=("fit", None)) -> list[dict]:
    """Every bootstrap of the study's participants and group refitted by both solvers."""

    import motorlab.analysis.statespace_bootstrap as boot
    from motorlab.analysis.statespace import bootstrap_state_space
    from motorlab.tasks.reaching.study import group_fits

    curves = analyze_reaching_study(study, options=ReachingOptions(1), jobs=jobs).curves
    taken: list[tuple] = []
    scipy_refits = boot._refits

    def spy(resamples, q0, sd, solver):
        taken.append((resamples, q0, sd))
        return scipy_refits(resamples, q0, sd, "scipy")

    boot._refits = spy
    out = []
    try:
        for gain in gains:
            people = curves[curves["participant"] != "group"]
            for pid, sub in people.groupby("participant", sort=True):
                sub = sub.sort_values("run")
                error = sub["error"].to_numpy(float) if gain else None
                for model in ("one-state", "two-state"):
                    taken.clear()
                    bootstrap_state_space(
                        sub["perturbation"].to_numpy(float), sub["measured"].to_numpy(float),
                        clamp=sub["clamped"].to_numpy(bool), n_boot=n_boot, seed=1,
                        model=model, gain=gain, error=error,
                    )  # fmt: skip
                    out.append({"fit": str(pid), **_refit_both(*taken[0])})
            taken.clear()
            group_fits(people, n_boot=n_boot, seed=1, gain=gain)
            out += [{"fit": "group", **_refit_both(*t)} for t in taken]
    finally:
        boot._refits = scipy_refits
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=None, help="Analyse this study instead.")
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--bootstrap", type=int, default=None)
    parser.add_argument("--results", type=Path, default=None, help="Write the tables here.")
    parser.add_argument(
        "--check-solver", action="store_true", help="Compare the refits' two solvers."
    )
    args = parser.parse_args()
    options = ReachingOptions() if args.bootstrap is None else ReachingOptions(args.bootstrap)
    with tempfile.TemporaryDirectory() as tmp:
        study = args.study
        simulate_s = None
        if study is None:
            study = Path(tmp) / "study"
            _, simulate_s, _ = timed(
                lambda: simulate_reaching_study(
                    PROTOCOL, study, participants=args.participants, jobs=args.jobs
                )
            )
        if args.check_solver:
            print(json.dumps(check_solver(study, args.jobs, options.bootstrap), indent=1))
            return
        runs = {"read_only": [], "analysis": []}
        trials = 0
        peak = PeakRss()
        for _ in range(args.repeats):
            ticks, wall, cpu = timed(lambda: read_only(study, args.jobs))
            runs["read_only"].append((wall, cpu))
            with PeakRss() as one:
                res, wall, cpu = timed(
                    lambda: analyze_reaching_study(study, options=options, jobs=args.jobs)
                )
            peak.total_mb = max(peak.total_mb, one.total_mb)
            peak.largest_mb = max(peak.largest_mb, one.largest_mb)
            runs["analysis"].append((wall, cpu))
            trials = len(res.trials)
        if args.results is not None:
            write_reaching_results(res, args.results, force=True)
        out = {
            "checkout": Path(motorlab.__file__).parent.parent.name,
            "protocol": PROTOCOL.name if args.study is None else None,
            "participants": args.participants if args.study is None else None,
            "trials": trials,
            "ticks": ticks,
            "jobs": args.jobs,
            "bootstrap": options.bootstrap,
            "simulate_wall_s": None if simulate_s is None else round(simulate_s, 2),
        }
        for name, values in runs.items():
            walls = [w for w, _ in values]
            out[f"{name}_wall_s_median"] = round(statistics.median(walls), 2)
            out[f"{name}_wall_s_all"] = [round(w, 2) for w in walls]
            out[f"{name}_cpu_s_median"] = round(statistics.median(c for _, c in values), 2)
        out["analysis_trials_per_s"] = round(trials / out["analysis_wall_s_median"], 1)
        out["ratio"] = round(out["analysis_wall_s_median"] / out["read_only_wall_s_median"], 2)
        out["cpu_ratio"] = round(out["analysis_cpu_s_median"] / out["read_only_cpu_s_median"], 2)
        out["analysis_peak_rss_mb"] = peak.as_dict()
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
