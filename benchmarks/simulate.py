"""Throughput of ``motorlab simulate`` with files written, and what bounds it: loop or writer.

Two measurements, printed as one JSON object:

``study``
    ``simulate_study`` of ``--participants`` phenomenological participants of the shipped
    protocol (all six seatings) with ``--jobs`` workers into a temporary folder: wall and CPU
    time, simulated time, times real time (simulated / wall, and simulated over half the CPU
    time: what two idle cores would give), MB written and MB/s, and the peak of the summed
    resident memory of this process and its workers.
``session_split``
    One session (``--seating``) run in this process with the CPU time of each part measured
    around it: the per-tick loop (``run_trial``), the writer side (``SeatingRecorder.record``:
    encoding the MCAP file, writing and fsyncing it, the manifest), the learning verdicts, and
    the rest.  Per simulated second, the loop's and the writer's CPU say which bounds the
    throughput on a fixed number of cores: ``bound`` names the larger, and
    ``max_x_real_time_per_core_*`` the ceiling if the other part cost nothing.
    ``verdict_alone_ms_per_trial`` is the learning verdict (``excitation_frequency``) run again
    on the positions the session's verdicts were given, best of 5 passes, per trial: the
    verdict's own cost, without the session's noise around it.

``study_without_fsync`` (with ``--fsync-cost``)
    The same study with ``os.fsync`` a no-op (in this process and its forked workers), each
    repeat run right after a ``study`` repeat: what durability costs.  Never a way to simulate,
    only a measurement: without fsync a crash can lose every trial the page cache still held.
    ``fsync_share_of_wall`` is ``1 - wall without / wall with`` of the medians.

Each is run ``--repeats`` times (3) and the medians reported (every repeat's figures under
``repeats``).  Run with another checkout first on ``PYTHONPATH`` to measure that code in the
same run (``checkout`` names the one measured).

    python benchmarks/simulate.py [--participants 7] [--jobs 2] [--seating S1] [--no-study]
                                  [--repeats 3] [--fsync-cost]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import os
import shutil
import statistics
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _rss import PeakRss
from analysis import _cpu_s

PROTOCOL = Path(__file__).resolve().parents[1] / "protocols" / "erdogan2014-resonance.yaml"


@contextlib.contextmanager
def _without_fsync():
    """``os.fsync`` a no-op until the block ends (forked workers inherit it)."""
    if multiprocessing.get_start_method() != "fork":
        raise SystemExit("--fsync-cost needs the fork start method (the workers must inherit it)")
    real = os.fsync
    os.fsync = lambda fd: None
    try:
        yield
    finally:
        os.fsync = real


def study_run(participants: int, jobs: int, *, fsync: bool = True) -> dict:
    from motorlab.session.simulate import simulate_study

    tmp = Path(tempfile.mkdtemp(prefix="motorlab-bench-sim-"))
    try:
        cpu, t0 = _cpu_s(), time.perf_counter()
        with PeakRss() as peak, contextlib.nullcontext() if fsync else _without_fsync():
            results = simulate_study(PROTOCOL, tmp / "study", participants=participants, jobs=jobs)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu
        size = sum(p.stat().st_size for p in (tmp / "study").rglob("*.mcap"))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    simulated = sum(r.simulated_s for r in results)
    return {
        "participants": participants,
        "jobs": jobs,
        "trials": sum(r.trials for r in results),
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "simulated_s": round(simulated, 1),
        "x_real_time": round(simulated / wall),
        # What the CPU spent would give on two otherwise idle cores (the goal's figure):
        # simulated time over half the CPU time.
        "x_real_time_cpu_2_cores": round(simulated / (cpu / 2)),
        "mb": round(size / 1e6, 1),
        "mb_per_s": round(size / 1e6 / wall, 1),
        "peak_rss_mb": peak.as_dict(),
    }


def session_split(seating: str) -> dict:
    import motorlab.session.machine as machine
    import motorlab.session.recorder as recorder
    import motorlab.session.seating as seating_room
    import motorlab.session.simulate as simulate

    spent: dict[str, float] = defaultdict(float)

    def timed(owner, name: str, key: str) -> None:
        inner = getattr(owner, name)

        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            try:
                return inner(*args, **kwargs)
            finally:
                spent[key] += time.process_time() - t0

        setattr(owner, name, wrapper)

    timed(simulate, "run_trial", "loop")
    timed(seating_room.SeatingRecorder, "record", "writer")
    timed(recorder, "write_trial", "writer_trial_file")
    timed(recorder.SessionRecorder, "_save", "writer_manifest")
    timed(simulate.SessionMachine, "complete", "verdicts")
    import scipy.signal  # noqa: F401  (the device's import, outside the timing)

    verdict = machine.excitation_frequency
    inputs: list[tuple] = []

    def kept(x1_m, rate_hz, **kwargs):
        inputs.append((np.array(x1_m, dtype=float), rate_hz, kwargs))
        return verdict(x1_m, rate_hz, **kwargs)

    machine.excitation_frequency = kept

    tmp = Path(tempfile.mkdtemp(prefix="motorlab-bench-sim-"))
    try:
        t0 = time.process_time()
        results = simulate.simulate_study(
            PROTOCOL, tmp / "study", participants=1, seatings=[seating], jobs=1
        )
        total = time.process_time() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        machine.excitation_frequency = verdict
    passes = []
    for _ in range(5):
        t0 = time.process_time()
        for x, rate, kwargs in inputs:
            verdict(x, rate, **kwargs)
        passes.append(time.process_time() - t0)
    simulated = sum(r.simulated_s for r in results)
    per_s = {k: v / simulated for k, v in spent.items()}
    bound = "writer" if spent["writer"] > spent["loop"] else "loop"
    return {
        "seating": seating,
        "ticks": sum(r.ticks for r in results),
        "simulated_s": simulated,
        "cpu_s": round(total, 3),
        "cpu_s_by_part": {k: round(v, 3) for k, v in sorted(spent.items())},
        "other_cpu_s": round(total - spent["loop"] - spent["writer"] - spent["verdicts"], 3),
        "cpu_us_per_tick": {
            k: round(1e6 * v / sum(r.ticks for r in results), 3) for k, v in sorted(spent.items())
        },
        "verdict_trials": len(inputs),
        "verdict_alone_ms_per_trial": round(1e3 * min(passes) / max(1, len(inputs)), 3),
        "x_real_time_per_core": round(simulated / total),
        "max_x_real_time_per_core_loop_only": round(1.0 / per_s["loop"]),
        "max_x_real_time_per_core_writer_only": round(1.0 / per_s["writer"]),
        "bound": bound,
    }


def _median(runs: list[dict]) -> dict:
    """The median of every number across the repeats (nested dicts alike), and the repeats."""

    def med(values):
        first = values[0]
        if isinstance(first, dict):
            return {k: med([v[k] for v in values]) for k in first}
        if isinstance(first, bool) or not isinstance(first, int | float):
            return first if all(v == first for v in values) else values
        return statistics.median(values)

    return {**med(runs), "repeats": runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=7)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seating", default="S1")
    parser.add_argument("--no-study", action="store_true", help="Only the one-session split.")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--fsync-cost", action="store_true", help="Also run the study with fsync a no-op."
    )
    args = parser.parse_args()
    import motorlab

    out = {"checkout": Path(motorlab.__file__).parent.parent.name}
    out["session_split"] = _median([session_split(args.seating) for _ in range(args.repeats)])
    if not args.no_study:
        runs: dict[str, list[dict]] = defaultdict(list)
        for _ in range(args.repeats):  # alternating, so the machine's drift hits both alike
            runs["study"].append(study_run(args.participants, args.jobs))
            if args.fsync_cost:
                runs["study_without_fsync"].append(
                    study_run(args.participants, args.jobs, fsync=False)
                )
        out.update({k: _median(v) for k, v in runs.items()})
        if args.fsync_cost:
            walls = [out[k]["wall_s"] for k in ("study", "study_without_fsync")]
            out["fsync_share_of_wall"] = round(1.0 - walls[1] / walls[0], 3)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
