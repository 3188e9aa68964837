"""Real-time loop timing: period error at 500 Hz and 1 kHz with recording on, and every stall.

Runs a live headless session (``sim:adaptive`` in the loop process, the display drawn, every
trial recorded to a temporary study) for ``--seconds`` at each rate, reads the recorded loop
timing back from the trial files, and prints JSON: median, p99 and max of |period - 1/rate|,
the number of overruns (ticks that started more than one period late), the same figures per
trial, and the same figures for a bare ``time.sleep(period)`` loop measured in the same run.

Beside the loop runs a *stall detector*: one process per CPU, pinned to it, one real-time
priority above the loop (SCHED_FIFO where allowed, so the loop can never hold it back), that
sleeps 0.2 ms at a time and notes every wake-up more than 0.2 ms late; a process that samples
each CPU's *steal* time (``/proc/stat``: time a virtual machine's CPU was not run by its
hypervisor) every 5 ms; and a sleeper at the loop's own priority, on any CPU, which is late
when other real-time work of that priority (another program's loop, say) held the CPUs.  Every
tick of the loop more than 1 ms late (period above nominal + 1 ms) is listed as a stall, with
``host`` true when a CPU lost time to the hypervisor then, or when the machine held one CPU
for so much of the tick (the detector's lateness on that CPU within the tick, summed) that
what is left is not over 1 ms; ``competing_rt`` true when the same-priority sleeper was over
1 ms late then; and ``own`` true when neither: a stall of the loop's own making.
``busy_before_ms`` is the previous tick's own time: a stall after a short one is a late
wake-up.  (A loop that sleeps every period cannot hold the same-priority sleeper back for more
than its spin; one that spins whole periods can, so for such a loop ``competing_rt`` would hide
its own stalls: compare with ``host``.)  All use the monotonic clock the trial files stamp
(``loop.clock_start_s``).

With ``--lsl`` it also runs the same session with ``--lsl`` (both outlets, a pylsl inlet
pulling them in another process) and reports both, alternating ``--repeats`` times, with the
medians and the difference of the p99 period error: over whole runs, and over the trials the
host never stalled (no host-attributed stall over 1 ms), the figure that isolates what
``--lsl`` costs on a virtual machine whose hypervisor takes its CPUs away at times.

    python benchmarks/loop.py [--seconds 60] [--rates 500 1000] [--baseline-seconds S]
    python benchmarks/loop.py --lsl --seconds 20 --rates 500 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

ROOT = Path(__file__).resolve().parents[1]
TRIAL_S = 10.0
#: A tick (or a detector wake-up) this much later than due counts as a stall, s.
STALL_S = 0.001
#: A detector wake-up this much later than due is noted: how long the machine held that CPU, s.
DETECTOR_LATE_S = 0.0002
#: The stall detector's sleep, s.
DETECTOR_SLEEP_S = 0.0002
#: How often the steal sampler reads /proc/stat, s.
STEAL_SAMPLE_S = 0.005
#: Steal time is accounted at the CPU's next scheduler tick: a sampled increase may describe
#: time this much before the previous sample, s.
STEAL_SLACK_S = 0.01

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


def _detector_main(stop, conn, above: int = 1, cpu: int | None = None) -> None:
    """Sleep DETECTOR_SLEEP_S at a time until ``stop`` is set; send back every late wake-up.

    ``above``: real-time priority relative to the loop's; ``cpu``: the one CPU to run on (None:
    any).
    """
    from motorlab.session.rtloop import RT_PRIORITY, ParentGone, exit_with_parent, raise_priority

    try:
        exit_with_parent(os.getppid())  # a killed benchmark must not leave it sleeping at RT
    except ParentGone:
        return
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    scheduling = raise_priority(RT_PRIORITY + above)
    perf = time.perf_counter
    sleep = time.sleep
    stalls = []
    wakeups = 0
    while not stop.is_set():
        before = perf()
        sleep(DETECTOR_SLEEP_S)
        after = perf()
        wakeups += 1
        if after - before - DETECTOR_SLEEP_S > DETECTOR_LATE_S:
            stalls.append((before, after))
    conn.send({"scheduling": scheduling, "wakeups": wakeups, "stalls": stalls})
    conn.close()


def _cpu_steal() -> list[int]:
    with open("/proc/stat") as f:
        return [int(line.split()[8]) for line in f if line.startswith("cpu") and line[3] != " "]


def _steal_main(stop, conn) -> None:
    """Every STEAL_SAMPLE_S until ``stop``: note each CPU whose steal time grew, and when."""
    from motorlab.session.rtloop import RT_PRIORITY, ParentGone, exit_with_parent, raise_priority

    try:
        exit_with_parent(os.getppid())
    except ParentGone:
        return
    raise_priority(RT_PRIORITY + 1)
    perf = time.perf_counter
    events = []
    try:
        prev, t_prev = _cpu_steal(), perf()
    except (OSError, IndexError, ValueError):
        conn.send({"available": False, "events": []})
        return
    while not stop.is_set():
        time.sleep(STEAL_SAMPLE_S)
        now, t_now = _cpu_steal(), perf()
        for cpu, (a, b) in enumerate(zip(prev, now, strict=True)):
            if b > a:
                events.append((t_prev - STEAL_SLACK_S, t_now, cpu))
        prev, t_prev = now, t_now
    conn.send({"available": True, "events": events})
    conn.close()


def _over_1ms(stalls: list[tuple[float, float]]) -> int:
    return sum(b - a - DETECTOR_SLEEP_S > STALL_S for a, b in stalls)


class StallDetector:
    """The stall detector processes, as a context manager.

    One sleeper per CPU, pinned to it, one priority above the loop: the loop cannot hold it
    back, so it is late only when the machine holds that CPU back (the hypervisor stopped the
    virtual CPU, or the kernel kept it), whichever CPU the loop runs on.  The steal sampler
    tells when a CPU lost time to the hypervisor (coarsely: the kernel counts steal in whole
    scheduler ticks).  A last sleeper at the loop's own priority, on any CPU, tells, for
    information, when other real-time work of that priority competed for the CPUs (it is not
    counted as the host's: a loop that spins could cause it).
    """

    def __enter__(self) -> StallDetector:
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self._procs = []
        cpus = sorted(os.sched_getaffinity(0))
        jobs = [(_detector_main, (1, cpu)) for cpu in cpus]
        jobs += [(_steal_main, ()), (_detector_main, (0, None))]
        for target, args in jobs:
            conn, child = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=target, args=(self._stop, child, *args), daemon=True)
            proc.start()
            child.close()
            self._procs.append((proc, conn))
        self._cpus = cpus
        self.results: list[dict] = []
        self.steal: dict = {}
        self.peer: dict = {}
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        got = []
        for proc, conn in self._procs:
            got.append(conn.recv() if conn.poll(10.0) else {})
            proc.join(5.0)
        n = len(self._cpus)
        self.results, self.steal, self.peer = got[:n], got[n], got[n + 1]

    @property
    def stalls(self) -> list[list[tuple[float, float]]]:
        """Each CPU's late wake-ups: (time it went to sleep, time it woke), s."""
        return [r.get("stalls", []) for r in self.results]

    @property
    def peer_stalls(self) -> list[tuple[float, float]]:
        return self.peer.get("stalls", [])

    @property
    def steal_events(self) -> list[tuple[float, float, int]]:
        return self.steal.get("events", [])

    def summary(self) -> dict:
        return {
            "scheduling": [r.get("scheduling") for r in self.results],
            "cpus": self._cpus,
            "wakeups": sum(r.get("wakeups", 0) for r in self.results),
            "stalls_over_1ms_per_cpu": [_over_1ms(r.get("stalls", [])) for r in self.results],
            "steal_sampled": self.steal.get("available", False),
            "steal_events": len(self.steal_events),
            "same_priority_stalls_over_1ms": _over_1ms(self.peer_stalls),
        }


def loop_stalls(
    timing: np.ndarray,
    clock_start_s: float,
    rate_hz: float,
    host: list[list[tuple[float, float]]],
    steal: list[tuple[float, float, int]],
    peer: list[tuple[float, float]] = (),
) -> list[dict]:
    """Ticks that started more than STALL_S late, each with whether the host stalled too."""
    period = timing["period_s"].astype(float)
    period[0] = 0.0
    starts = clock_start_s + np.cumsum(period)
    late = period - 1.0 / rate_hz
    out = []
    for i in np.flatnonzero(late > STALL_S):
        i = int(i)
        a, b = starts[i - 1], starts[i]
        # How long the machine held a CPU during the tick: per CPU, the detector's lateness
        # (from when it was due to when it woke) within the tick, summed; the most of any CPU.
        per_cpu = [
            sum(max(0.0, min(hb, b) - max(ha + DETECTOR_SLEEP_S, a)) for ha, hb in cpu)
            for cpu in host
        ]
        held = max(per_cpu, default=0.0)
        seen = held > 0
        stolen = sorted({cpu for sa, sb, cpu in steal if sa < b and sb > a})
        competed = [
            pb - pa - DETECTOR_SLEEP_S
            for pa, pb in peer
            if pa < b and pb > a and pb - pa - DETECTOR_SLEEP_S > STALL_S
        ]
        out.append(
            {
                "tick": i,
                "t_s": round(float(timing["t_s"][i]), 4),
                "late_ms": round(float(late[i]) * 1e3, 3),
                # The previous tick's own work: a stall after a short one is a late wake-up.
                "busy_before_ms": round(float(timing["busy_s"][i - 1]) * 1e3, 3),
                # Host: a CPU lost time to the hypervisor, or the machine held a CPU long
                # enough that what is left of the stall is not over STALL_S.
                "host": bool(stolen) or bool(held > 0 and late[i] - held <= STALL_S),
                "competing_rt": bool(competed),
                "own": False,
                "detector_stall_ms": round(held * 1e3, 3) if seen else None,  # held, in the tick
                "steal_cpus": stolen,
                "same_priority_stall_ms": round(max(competed) * 1e3, 3) if competed else None,
            }
        )
        out[-1]["own"] = not (out[-1]["host"] or competed)
    return out


def host_held_ticks(
    timing: np.ndarray, clock_start_s: float, host: list[list[tuple[float, float]]]
) -> np.ndarray:
    """Per tick: True when a detector was late on any CPU during it (the machine held a CPU)."""
    period = timing["period_s"].astype(float)
    period[0] = 0.0
    starts = clock_start_s + np.cumsum(period)
    a = np.concatenate([[starts[0] - 1.0], starts[:-1]])  # tick i spans starts[i-1]..starts[i]
    held = np.zeros(starts.size, dtype=bool)
    for cpu in host:
        if not cpu:
            continue
        late = np.array([(ha + DETECTOR_SLEEP_S, hb) for ha, hb in cpu])
        late = late[np.argsort(late[:, 0])]
        # Intervals that start before the tick ends, and of those, any still running at its
        # start (the latest end so far).
        k = np.searchsorted(late[:, 0], starts, side="left")
        latest_end = np.maximum.accumulate(late[:, 1])
        before = np.where(k > 0, latest_end[np.maximum(k - 1, 0)], -np.inf)
        held |= before > a
    return held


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
    from motorlab.session.live import LiveOptions
    from motorlab.session.seating import SeatingRecorder
    from motorlab.tasks.resonance.live import run_live_session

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
        recorder = SeatingRecorder.open(study, protocol, plan, device="sim:adaptive")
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
            with StallDetector() as detector:
                outcome = run_live_session(protocol, recorder, options, out=sys.stderr)
        finally:
            if inlet is not None:
                pulled = int(inlet.communicate(timeout=60)[0].strip() or 0)
        wall = time.perf_counter() - started
        periods, busy, overruns, trials, stalls = [], [], 0, [], []
        for f in StudyLayout(study).iter_trial_files():
            record = read_trial(f.path)
            timing = record.timing
            periods.append(timing["period_s"][1:])
            busy.append(timing["busy_s"])
            overruns += int(timing["overrun"].sum())
            clock = record.metadata["loop"]["clock_start_s"]
            found = loop_stalls(
                timing, clock, rate_hz, detector.stalls, detector.steal_events,
                detector.peer_stalls,
            )  # fmt: skip
            for stall in found:
                stall["run"] = record.metadata["run"]
            stalls += found
            err = np.abs(timing["period_s"][1:] - 1.0 / rate_hz)
            quiet = ~host_held_ticks(timing, clock, detector.stalls)[1:]
            trials.append(
                {
                    "run": record.metadata["run"],
                    "ticks": int(timing.size),
                    "error_p99_us": round(float(np.percentile(err, 99)) * 1e6, 1),
                    "error_max_us": round(float(err.max()) * 1e6, 1),
                    # The same over the ticks during which no CPU was held (no detector late).
                    "error_p99_us_host_quiet_ticks": round(
                        float(np.percentile(err[quiet], 99)) * 1e6, 1
                    )
                    if quiet.any()
                    else None,
                    "host_quiet_ticks_pct": round(100.0 * float(quiet.mean()), 2),
                    "stalls_over_1ms": len(found),
                    "host_stalls_over_1ms": sum(st["host"] for st in found),
                    "own_stalls_over_1ms": sum(st["own"] for st in found),
                }
            )
    if not periods:
        raise SystemExit(f"{rate_hz:g} Hz: no trial was recorded ({outcome.status}); see above")
    period = np.concatenate(periods)
    stats = error_stats(period, rate_hz)
    stats["overruns"] = overruns  # the loop's own flag: a tick started > 1 period late
    stats["busy_median_us"] = float(np.median(np.concatenate(busy)) * 1e6)
    stats["busy_max_us"] = float(np.max(np.concatenate(busy)) * 1e6)
    stats["trials"] = outcome.trials_recorded
    stats["wall_s"] = round(wall, 2)
    stats["stalls_over_1ms"] = len(stalls)
    stats["host_stalls_over_1ms"] = sum(st["host"] for st in stalls)
    stats["competing_rt_stalls_over_1ms"] = sum(
        st["competing_rt"] and not st["host"] for st in stalls
    )
    stats["own_stalls_over_1ms"] = sum(st["own"] for st in stalls)
    stats["detector"] = detector.summary()
    stats["per_trial"] = trials
    stats["stalls"] = stalls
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
    # A virtual machine's host takes its CPUs away now and then (the detector's "host" stalls,
    # hundreds in a bad 10 s), which swamps a run's p99 whether or not --lsl is on.  So the
    # comparison also takes every trial on its own and sets aside the trials the host held back
    # (any host-attributed stall over 1 ms): what remains is what --lsl itself costs the loop.
    for key, stats in runs.items():
        trials = [t for s in stats for t in s["per_trial"]]
        clean = [t["error_p99_us"] for t in trials if t["host_stalls_over_1ms"] == 0]
        out[f"{key}_trials"] = len(trials)
        out[f"{key}_trials_without_host_stalls"] = len(clean)
        out[f"{key}_p99_error_us_median_of_trials_without_host_stalls"] = (
            float(np.median(clean)) if clean else None
        )
    a = out["with_lsl_p99_error_us_median_of_trials_without_host_stalls"]
    b = out["without_lsl_p99_error_us_median_of_trials_without_host_stalls"]
    out["p99_error_rise_us_trials_without_host_stalls"] = None if a is None or b is None else a - b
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
    results = {
        "seconds": args.seconds,
        "python": sys.version.split()[0],
        "cpus": os.cpu_count(),
        "load_average_before": [round(x, 2) for x in os.getloadavg()],
        "rates": {},
    }
    for rate in args.rates:
        if args.lsl:
            results["rates"][f"{rate:g}"] = lsl_comparison(rate, args.seconds, args.repeats)
            continue
        results["rates"][f"{rate:g}"] = {
            "live_loop_with_recording": live_loop(rate, args.seconds),
            "baseline_sleep_loop": sleep_baseline(rate, baseline_s),
        }
    results["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
