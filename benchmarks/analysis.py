"""Throughput of ``motorlab analyze`` on a full simulated study of the shipped protocol.

Simulates 7 phenomenological participants x all six seatings x 10 catch blocks (about 2 GB)
into a temporary folder, or reuses ``--study``, then analyses it with both estimators and
prints JSON: trials per second, wall time, the stage breakdown (read, track, fit,
statistics) and the omnibus df of every seating (docs/task.md §4: (4, 24) with 7 participants).

The baseline, timed in the same run on the same files with the same executor and workers, is
a read-only pass: every trial file read, checksummed and decoded as the analysis does, and
nothing else. The machine may be shared, so each measurement is repeated (``--repeats``,
alternating read-only and analysis) and the medians are reported, with the CPU time of this
process and its workers beside the wall time; ``ratio`` is analysis / read-only.

    python benchmarks/analysis.py [--study STUDY] [--jobs 2] [--executor local|dask] [--keep DIR]
                                  [--repeats 3] [--results DIR] [--no-warm]

``peak_rss_mb`` is the peak of the summed resident memory of this process and its workers
during the analyses (``read_only_peak_rss_mb`` during the read-only passes,
``simulate_peak_rss_mb`` during the simulation, when it ran).  The sampler is a thread of this
process, in both passes alike; its own CPU time (``sampler_cpu_s``, per pass: about 1 % of a
core) is taken out of each pass's CPU, since neither an analysis nor a read-only pass does
that work.  Before, psutil's way of finding the workers cost 6-7 % of a core, in the analysis
only: several seconds of its CPU under load.
``--results`` writes the last analysis' tables, to compare the numbers of two code versions
with ``benchmarks/compare_results.py``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _rss import PeakRss  # noqa: E402

from motorlab.analysis.batch import AnalysisOptions, analyze_study  # noqa: E402
from motorlab.analysis.executors import open_executor  # noqa: E402
from motorlab.analysis.study import scan_study  # noqa: E402
from motorlab.session.simulate import simulate_study  # noqa: E402

PROTOCOL = Path(__file__).resolve().parents[1] / "protocols" / "erdogan2014-resonance.yaml"


def read_one(path: str) -> int:
    """What the analysis does to a file before any computing: read, checksum, decode (the
    bytes checksummed, read once)."""
    from motorlab.recording import read_trial_bytes, trial_from_bytes

    data = read_trial_bytes(path)
    hashlib.sha256(data).hexdigest()
    return trial_from_bytes(data, path).n_ticks


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def timed(fn):
    """(result, wall s, CPU s of this process and of the workers it waited for)."""
    cpu, t0 = _cpu_s(), time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0, _cpu_s() - cpu


def read_only(study: Path, jobs, executor: str) -> int:
    paths = [t.path for t in scan_study(study).tasks]
    with open_executor(executor, jobs=jobs) as pool:
        return sum(pool.map(read_one, paths))


def _keep_peak(peak: PeakRss, run: PeakRss) -> None:
    peak.total_mb = max(peak.total_mb, run.total_mb)
    peak.largest_mb = max(peak.largest_mb, run.largest_mb)


def omnibus_dfs(anova) -> dict[str, list[tuple[int, int | None]]]:
    """The distinct (df1, df2) of each seating's omnibus tests; a mixed model's
    likelihood-ratio test has no denominator df (NaN in anova.csv): None."""
    return {
        s: sorted(
            {
                (int(a), int(b) if np.isfinite(b) else None)
                for a, b in zip(g["df1"], g["df2"], strict=True)
            },
            key=str,
        )
        for s, g in anova.groupby("seating")
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=None, help="Analyse this study instead.")
    parser.add_argument("--participants", type=int, default=7)
    parser.add_argument("--blocks", type=int, default=None, help="Catch blocks (default 10).")
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--executor", default="local")
    parser.add_argument("--bootstrap", type=int, default=1000)
    parser.add_argument("--keep", type=Path, default=None, help="Simulate into this folder.")
    parser.add_argument("--repeats", type=int, default=3, help="Timed runs of each pass.")
    parser.add_argument(
        "--no-warm",
        action="store_true",
        help="Skip the untimed read-only pass that warms the page cache (it is warm already).",
    )
    parser.add_argument(
        "--results",
        type=Path,
        default=None,
        help="Write the last analysis' tables here (compare two with compare_results.py).",
    )
    args = parser.parse_args()

    tmp = None
    simulate_s = None
    simulate_rss = None
    study = args.study
    if study is None:
        if args.keep is not None:
            study = args.keep
        else:
            tmp = Path(tempfile.mkdtemp(prefix="motorlab-bench-"))
            study = tmp / "study"
        t0 = time.perf_counter()
        with PeakRss() as simulate_rss:
            simulate_study(
                PROTOCOL, study, participants=args.participants, blocks=args.blocks, jobs=args.jobs
            )
        simulate_s = time.perf_counter() - t0
    try:
        size = sum(p.stat().st_size for p in study.rglob("*.mcap"))
        if not args.no_warm:
            read_only(study, args.jobs, args.executor)  # warm the page cache for both passes
        base_wall, base_cpu, walls, cpus = [], [], [], []
        peak, base_peak = PeakRss(), PeakRss()
        sampler_cpu = {"read_only": [], "analysis": []}
        for _ in range(max(1, args.repeats)):
            # Both passes carry the same memory sampler; its own CPU is taken out of theirs.
            with PeakRss() as run_peak:
                _, w, c = timed(lambda: read_only(study, args.jobs, args.executor))
            _keep_peak(base_peak, run_peak)
            sampler_cpu["read_only"].append(run_peak.cpu_s)
            base_wall.append(w)
            base_cpu.append(c - run_peak.cpu_s)
            with PeakRss() as run_peak:
                res, w, c = timed(
                    lambda: analyze_study(
                        study,
                        options=AnalysisOptions(bootstrap=args.bootstrap),
                        jobs=args.jobs,
                        executor=args.executor,
                    )
                )
            _keep_peak(peak, run_peak)
            sampler_cpu["analysis"].append(run_peak.cpu_s)
            walls.append(w)
            cpus.append(c - run_peak.cpu_s)
            print(
                f"read-only {base_wall[-1]:.1f} s wall, {base_cpu[-1]:.1f} s CPU; "
                f"analysis {w:.1f} s wall, {cpus[-1]:.1f} s CPU",
                file=sys.stderr,
                flush=True,
            )
        if args.results is not None:
            from motorlab.analysis.results import write_results

            write_results(res, args.results)
        wall = statistics.median(walls)
        baseline = statistics.median(base_wall)
        tm = res.record.timings_s
        counts = res.record.counts
        dfs = omnibus_dfs(res.anova)
        report = {
            "study_mb": round(size / 1e6),
            "simulate_s": None if simulate_s is None else round(simulate_s, 1),
            "executor": res.record.options["executor"],
            "workers": res.record.options["workers"],
            "estimators": list(res.record.options["estimators"]),
            "bootstrap": args.bootstrap,
            "trials": counts["trials"],
            "catch_trials": counts["catch_trials"],
            "fits": counts["fits"],
            "wall_s": round(wall, 2),
            "read_only_wall_s": round(baseline, 2),
            "ratio": round(wall / baseline, 2),
            "cpu_s": round(statistics.median(cpus), 1),
            "read_only_cpu_s": round(statistics.median(base_cpu), 1),
            "cpu_ratio": round(statistics.median(cpus) / statistics.median(base_cpu), 2),
            "repeats": {
                "wall_s": [round(w, 2) for w in walls],
                "read_only_wall_s": [round(w, 2) for w in base_wall],
                "cpu_s": [round(c, 2) for c in cpus],
                "read_only_cpu_s": [round(c, 2) for c in base_cpu],
            },
            "peak_rss_mb": peak.as_dict(),
            "read_only_peak_rss_mb": base_peak.as_dict(),
            "sampler_cpu_s": {k: [round(c, 3) for c in v] for k, v in sampler_cpu.items()},
            "simulate_peak_rss_mb": None if simulate_rss is None else simulate_rss.as_dict(),
            "trials_per_s": round(counts["trials"] / wall, 1),
            "catch_trials_per_s": round(counts["catch_trials"] / wall, 1),
            "breakdown_s": {
                "scan": tm["scan_s"],
                "read_cpu": tm["read_cpu_s"],
                "track_cpu": tm["track_cpu_s"],
                "fit_cpu": round(tm["fit_trials_cpu_s"] + tm["fit_cells_cpu_s"], 3),
                "sessions_wall": tm["sessions_wall_s"],
                "statistics": tm["statistics_s"],
            },
            "anova_df_by_seating": dfs,
            "all_df_4_24": all(v == [(4, 24)] for v in dfs.values()),
            "methods": sorted(set(res.anova["method"])),
            "problems": counts["problems"],
        }
        print(json.dumps(report, indent=1))
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
