"""Real-time loop timing: period error at 500 Hz and 1 kHz with recording on.

Runs a live headless session (``sim:adaptive`` in the loop process, the display drawn, every
trial recorded to a temporary study) for ``--seconds`` at each rate, reads the recorded loop
timing back from the trial files, and prints JSON: median, p99 and max of |period - 1/rate|,
the number of overruns (ticks that started more than one period late), and the same figures
for a bare ``time.sleep(period)`` loop measured in the same run, for comparison.

With ``--lsl`` it also runs the same session with ``--lsl`` (both outlets, a pylsl inlet
pulling them in another process) and reports both, alternating ``--repeats`` times, with the
medians and the difference of the p99 period error.

    python benchmarks/loop.py [--seconds 60] [--rates 500 1000] [--baseline-seconds S]
    python benchmarks/loop.py --lsl --seconds 20 --rates 500 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

ROOT = Path(__file__).resolve().parents[1]
TRIAL_S = 10.0

PROTOCOL = """\
format_version: 1
name: loop-benchmark
seed: 1
systems:
  low: {{m: 1.0, b: 2.4, k: 40, G: 0.272}}
  high: {{m: 0.8, b: 2.4, k: 64, G: 0.32}}
  high-g: {{m: 0.8, b: 2.4, k: 64, G: 0.5}}
defaults:
  learning:
    system: low
    trials_first_day: {n_learning}
    trials_later_days: {n_learning}
    trial_duration_s: {trial_s}
    criterion: {{window: 1, required: 1, tolerance: 0.05}}
    extension_trials: 1
    max_extensions: 0
  catch:
    blocks: 1
    trial_duration_s: {trial_s}
    switch_time_s: {switch_s}
    washout: {{trials: 1, duration_s: {trial_s}}}
  rates: {{haptic_hz: {rate}, display_hz: 50}}
  # The benchmark counts stalls instead of stopping on them: a relaxed watchdog.
  safety: {{watchdog_period_s: 1.0}}
seating_order: {{mode: fixed, order: [A]}}
seatings:
  - id: A
    title: benchmark
    nominal: high
    levels: [high, high-g]
"""


def error_stats(period_s: np.ndarray, rate_hz: float) -> dict:
    """|period - nominal| statistics in microseconds, plus the overrun count."""
    nominal = 1.0 / rate_hz
    err = np.abs(period_s - nominal)
    return {
        "ticks": int(period_s.size),
        "period_median_us": float(np.median(period_s) * 1e6),
        "error_median_us": float(np.median(err) * 1e6),
        "error_p99_us": float(np.percentile(err, 99) * 1e6),
        "error_max_us": float(err.max() * 1e6),
        "overruns": int(np.sum(period_s > 2.0 * nominal)),
    }


def _inlet(prefix: str, seconds: float) -> int:
    """Pull both LSL streams of a session (the ``--inlet`` mode of this script)."""
    import pylsl
    from pylsl.util import LostError

    inlets = []
    for name in ("haptic", "markers"):
        found = pylsl.resolve_byprop("source_id", f"{prefix}-{name}", timeout=60)
        if not found:
            return 1
        inlets.append(pylsl.StreamInlet(found[0], max_buflen=360, recover=False))
    pulled = 0
    deadline = time.monotonic() + seconds
    while inlets and time.monotonic() < deadline:
        for inlet in list(inlets):
            try:
                _, ts = inlet.pull_chunk(timeout=0.02)
                pulled += len(ts)
            except LostError:
                inlets.remove(inlet)
    print(pulled)
    return 0


def live_loop(rate_hz: float, seconds: float, *, lsl: bool = False) -> dict:
    from motorlab.protocol import compile_schedule, load_protocol
    from motorlab.recording import StudyLayout, read_trial
    from motorlab.session.live import LiveOptions, run_live_session
    from motorlab.session.recorder import SessionRecorder

    trial_s = min(TRIAL_S, seconds)
    n_trials = max(3, math.ceil(seconds / trial_s))  # learning trials, then 2 catch trials
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.yaml"
        path.write_text(
            PROTOCOL.format(
                n_learning=n_trials - 2, trial_s=trial_s, switch_s=trial_s / 2, rate=int(rate_hz)
            )
        )
        protocol = load_protocol(path)
        plan = compile_schedule(protocol, "B01", "A")
        study = Path(tmp) / "study"
        recorder = SessionRecorder.open(study, protocol, plan, device="sim:adaptive")
        inlet = None
        if lsl:
            import subprocess

            prefix = f"motorlab-{protocol.name}-B01-A"
            inlet = subprocess.Popen(
                [sys.executable, __file__, "--inlet", prefix, str(seconds + 120)],
                stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
        started = time.perf_counter()
        options = LiveOptions(device="sim:adaptive", headless=True, lsl=lsl, lsl_wait_s=60)
        try:
            outcome = run_live_session(protocol, recorder, options, out=sys.stderr)
        finally:
            if inlet is not None:
                pulled = int(inlet.communicate(timeout=60)[0].strip() or 0)
        wall = time.perf_counter() - started
        periods, busy, overruns = [], [], 0
        for f in StudyLayout(study).iter_trial_files():
            timing = read_trial(f.path).timing
            periods.append(timing["period_s"][1:])
            busy.append(timing["busy_s"])
            overruns += int(timing["overrun"].sum())
    if not periods:
        raise SystemExit(f"{rate_hz:g} Hz: no trial was recorded ({outcome.status}); see above")
    period = np.concatenate(periods)
    stats = error_stats(period, rate_hz)
    stats["overruns"] = overruns  # the loop's own flag: a tick started > 1 period late
    stats["busy_median_us"] = float(np.median(np.concatenate(busy)) * 1e6)
    stats["busy_max_us"] = float(np.max(np.concatenate(busy)) * 1e6)
    stats["trials"] = outcome.trials_recorded
    stats["wall_s"] = round(wall, 2)
    if lsl:
        stats["lsl_samples_pulled"] = pulled
    return stats


def sleep_baseline(rate_hz: float, seconds: float) -> dict:
    """A bare ``time.sleep(period)`` loop (no deadline, no work): what plain Python gives."""
    period = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    stamps = np.empty(n)
    perf = time.perf_counter
    for i in range(n):
        time.sleep(period)
        stamps[i] = perf()
    return error_stats(np.diff(stamps), rate_hz)


def lsl_comparison(rate_hz: float, seconds: float, repeats: int) -> dict:
    """The live loop without and with --lsl, alternating; medians of the runs."""
    runs: dict[str, list[dict]] = {"without_lsl": [], "with_lsl": []}
    for _ in range(repeats):
        runs["without_lsl"].append(live_loop(rate_hz, seconds))
        runs["with_lsl"].append(live_loop(rate_hz, seconds, lsl=True))
    out: dict = {"runs": runs}
    for key, stats in runs.items():
        out[f"{key}_p99_error_us_median"] = float(np.median([s["error_p99_us"] for s in stats]))
        out[f"{key}_median_error_us_median"] = float(
            np.median([s["error_median_us"] for s in stats])
        )
    out["p99_error_rise_us"] = (
        out["with_lsl_p99_error_us_median"] - out["without_lsl_p99_error_us_median"]
    )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="loop time per rate, s")
    parser.add_argument("--rates", type=float, nargs="+", default=[500.0, 1000.0])
    parser.add_argument(
        "--baseline-seconds", type=float, default=None, help="baseline time per rate, s"
    )
    parser.add_argument("--lsl", action="store_true", help="also with --lsl, alternating")
    parser.add_argument("--repeats", type=int, default=1, help="--lsl: runs of each")
    parser.add_argument("--inlet", nargs=2, metavar=("PREFIX", "SECONDS"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.inlet:
        return _inlet(args.inlet[0], float(args.inlet[1]))
    baseline_s = args.seconds if args.baseline_seconds is None else args.baseline_seconds
    results = {"seconds": args.seconds, "python": sys.version.split()[0], "rates": {}}
    for rate in args.rates:
        if args.lsl:
            results["rates"][f"{rate:g}"] = lsl_comparison(rate, args.seconds, args.repeats)
            continue
        results["rates"][f"{rate:g}"] = {
            "live_loop_with_recording": live_loop(rate, args.seconds),
            "baseline_sleep_loop": sleep_baseline(rate, baseline_s),
        }
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
