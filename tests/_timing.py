"""Where the suite's time goes: per test, its wall time and the CPU it cost.

Enabled by ``tests/conftest.py`` when ``MOTORLAB_TEST_TIMES`` names a file: every test
(setup, call and teardown together) appends one JSON line to it::

    {"nodeid": ..., "wall_s": ..., "cpu_s": ..., "children_cpu_s": ...,
     "queued_s": ..., "load_1min": ..., "worker": ..., "end_unix_s": ...}

``cpu_s`` is the pytest process's own user + system time (its threads included: the sessions
a test runs in-process), ``children_cpu_s`` that of the child processes it waited for (a
subprocess's CPU is counted once it is reaped, with the grandchildren it reaped in turn).
``queued_s`` is how long the main thread waited for a core (a loaded machine's share of the
wall time).  A test whose wall time is far above its CPU and queueing waits: on real-time
sessions, browsers, sleeps.  ``worker`` is the pytest-xdist worker (``"main"`` without one)
and ``end_unix_s`` when the test ended: together they show how long each worker sat idle
while the others finished.

``python tests/_timing.py FILE...`` sums the lines by folder and estimates the suite's wall
time for a number of pytest-xdist workers on two cores (:func:`simulate_wall_s`).  It is a
measuring tool, never a pass/fail check; run it folder by folder with ``-n 0``::

    MOTORLAB_TEST_TIMES=times.jsonl python -m pytest tests/session -n 0 -p no:cacheprovider
    python tests/_timing.py times.jsonl
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest


def _queued_s() -> float:
    """How long this process's main thread has waited for a core so far (Linux's
    ``/proc/self/schedstat``; 0 elsewhere): the part of a test's wall time a loaded machine
    added while the test itself was running, not waiting."""
    try:
        return int(Path("/proc/self/schedstat").read_text().split()[1]) / 1e9
    except (OSError, IndexError, ValueError):
        return 0.0


class TestTimes:
    """The pytest plugin: one JSON line per test in ``path``."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item, nextitem):
        wall0, cpu0, queued0 = time.perf_counter(), os.times(), _queued_s()
        yield
        wall1, cpu1, queued1 = time.perf_counter(), os.times(), _queued_s()
        line = {
            "nodeid": item.nodeid,
            "wall_s": round(wall1 - wall0, 4),
            "cpu_s": round(cpu1.user + cpu1.system - cpu0.user - cpu0.system, 4),
            "children_cpu_s": round(
                cpu1.children_user
                + cpu1.children_system
                - cpu0.children_user
                - cpu0.children_system,
                4,
            ),
            "queued_s": round(queued1 - queued0, 4),
            "load_1min": round(os.getloadavg()[0], 2),  # the machine's, for reading wall_s
            "worker": os.environ.get("PYTEST_XDIST_WORKER", "main"),
            "end_unix_s": round(time.time(), 3),
        }
        with self.path.open("a", encoding="utf-8") as out:
            out.write(json.dumps(line) + "\n")


def _folder(nodeid: str) -> str:
    path = nodeid.split("::")[0]
    return path.rsplit("/", 1)[0] if path.count("/") > 1 else path


def simulate_wall_s(tests: list[tuple[float, float]], workers: int, cores: int) -> float:
    """The suite's wall time when ``workers`` take the tests (wall, cpu) in order on ``cores``.

    A fluid model: a test runs at its own CPU rate (cpu / wall) for its own wall time; while
    the running tests ask for more than ``cores``, every one of them slows in proportion, so
    the waiting part of a test overlaps the others and the CPU-bound part cannot.
    """
    queue = list(tests)
    running: list[list[float]] = []  # [own wall time left, cpu rate]
    now = 0.0
    while queue or running:
        while queue and len(running) < workers:
            wall, cpu = queue.pop(0)
            if wall > 0:
                running.append([wall, min(cpu / wall, float(cores)) if wall else 0.0])
        demand = sum(rate for _, rate in running)
        speed = min(1.0, cores / demand) if demand > 0 else 1.0
        step = min(left for left, _ in running) / speed
        now += step
        for test in running:
            test[0] -= step * speed
        running = [t for t in running if t[0] > 1e-9]
    return now


def unloaded_wall_s(line: dict, cores: int = 2) -> float:
    """A test's wall time on an otherwise idle machine, estimated from a loaded one.

    With a load of ``L`` runnable processes on ``cores`` cores, CPU work runs about
    ``L / cores`` times slower and real-time waiting does not, so the wall time is about
    ``wait + cpu * L / cores``: the wait is what is left after the CPU at that slowdown, and
    the idle machine's wall time is that wait plus the CPU.  A rough figure (the load average
    lags), for the worker-count estimate only.
    """
    cpu = line["cpu_s"] + line["children_cpu_s"]
    slowdown = max(1.0, line.get("load_1min", 0.0) / cores)
    wait = max(0.0, line["wall_s"] - cpu * slowdown)
    return min(line["wall_s"], wait + cpu)


def main(argv: list[str]) -> None:
    """``python tests/_timing.py TIMES.jsonl [...]``: wall vs CPU by folder, the slowest tests,
    each worker's idle time at the end, and the estimated ``-n 1/2/3/4/6`` wall times on 2
    idle cores (from :func:`unloaded_wall_s`), as JSON."""
    lines = [json.loads(line) for name in argv for line in Path(name).read_text().splitlines()]
    folders: dict[str, dict[str, float]] = {}
    for line in lines:
        cpu = line["cpu_s"] + line["children_cpu_s"]
        row = folders.setdefault(_folder(line["nodeid"]), {"tests": 0, "wall_s": 0.0, "cpu_s": 0.0})
        row["tests"] += 1
        row["wall_s"] += line["wall_s"]
        row["unloaded_wall_s"] = row.get("unloaded_wall_s", 0.0) + unloaded_wall_s(line)
        row["cpu_s"] += cpu
    for row in folders.values():
        row["unloaded_wait_s"] = row["unloaded_wall_s"] - row["cpu_s"]
        row["unloaded_cpu_share"] = row["cpu_s"] / row["unloaded_wall_s"] if row["cpu_s"] else 0.0
    tests = [(unloaded_wall_s(t), t["cpu_s"] + t["children_cpu_s"]) for t in lines]
    # longest first, as pytest-xdist would take them after LONG_FIRST's sort, roughly
    ordered = sorted(tests, reverse=True)
    wall = sum(w for w, _ in tests)
    cpu = sum(c for _, c in tests)
    out = {
        "tests": len(lines),
        "measured_wall_s": round(sum(t["wall_s"] for t in lines), 1),
        "unloaded_wall_s": round(wall, 1),
        "cpu_s": round(cpu, 1),
        "by_folder": {
            k: {n: round(v, 2) for n, v in row.items()}
            for k, row in sorted(folders.items(), key=lambda kv: -kv[1]["wall_s"])
        },
        "estimate_2_cores_s": {
            f"-n {k}": {
                "lower_bound": round(max(cpu / 2, wall / k, max(w for w, _ in tests)), 1),
                "fluid_model": round(simulate_wall_s(ordered, k, 2), 1),
            }
            for k in (1, 2, 3, 4, 6)
        },
        "slowest": [
            {
                "nodeid": t["nodeid"],
                "wall_s": t["wall_s"],
                "cpu_s": round(t["cpu_s"] + t["children_cpu_s"], 2),
            }
            for t in sorted(lines, key=lambda t: -t["wall_s"])[:30]
        ],
    }
    ends: dict[str, float] = {}
    for line in lines:
        if "end_unix_s" in line:
            ends[line["worker"]] = max(ends.get(line["worker"], 0.0), line["end_unix_s"])
    if ends:  # how long each worker had nothing left while another still ran
        last = max(ends.values())
        out["idle_at_end_s"] = {w: round(last - t, 1) for w, t in sorted(ends.items())}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
