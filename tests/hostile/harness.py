"""Run the installed ``motorlab`` command as a child and measure what the child itself used.

``os.wait4(pid, 0)`` returns the rusage of that one child, so its ``ru_maxrss`` (KiB on Linux)
is the child's own peak resident memory; ``resource.getrusage(RUSAGE_CHILDREN)`` would report
the largest child ever waited for by this test process.

One catch: Linux carries a process's resident high-water mark across ``fork`` and ``exec``, so
a child started straight from the test process (hundreds of MB under pytest-xdist) would report
at least the test process's own peak.  A small launcher process (plain Python, about 10 MB)
therefore spawns the motorlab command, waits for it with ``os.wait4(pid, 0)`` and hands back
that rusage and the wall time from the command's start.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

_LAUNCHER = """
import json, os, sys, time
report, argv = sys.argv[1], sys.argv[2:]
started = time.monotonic()
pid = os.posix_spawn(argv[0], argv, os.environ)
_, status, usage = os.wait4(pid, 0)
wall = time.monotonic() - started
with open(report, "w") as fh:
    json.dump([wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss], fh)
code = os.waitstatus_to_exitcode(status)
sys.exit(code if code >= 0 else 128 - code)
"""


@dataclass(frozen=True)
class ChildRun:
    """What one child did: exit code, output, wall time from start, CPU time, peak memory."""

    args: tuple[str, ...]
    returncode: int
    stdout: str
    stderr: str
    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    timed_out: bool

    def describe(self) -> str:
        return (
            f"motorlab {' '.join(self.args)}: exit {self.returncode} in {self.wall_s:.2f} s "
            f"(cpu {self.cpu_s:.2f} s), peak {self.peak_rss_mb:.0f} MB"
        )


def motorlab_command() -> list[str]:
    """The console script installed next to this Python, else ``python -m motorlab.cli.main``."""
    script = Path(sys.executable).with_name("motorlab")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "motorlab.cli.main"]


def run_motorlab(*args, timeout_s: float = 60.0, cwd: Path | None = None) -> ChildRun:
    """Run ``motorlab ARGS``; kill it (and report ``timed_out``) after ``timeout_s``."""
    args = tuple(map(str, args))
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    env["MPLBACKEND"] = "Agg"
    with (
        tempfile.TemporaryFile() as out,
        tempfile.TemporaryFile() as err,
        tempfile.TemporaryDirectory() as scratch,
    ):
        report = Path(scratch) / "rusage.json"
        launcher = subprocess.Popen(
            [sys.executable, "-c", _LAUNCHER, str(report), *motorlab_command(), *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            cwd=cwd or ROOT,
            env=env,
            start_new_session=True,  # its own process group, killed whole on a hang
        )
        fired = threading.Event()

        def kill() -> None:
            fired.set()
            os.killpg(launcher.pid, signal.SIGKILL)

        timer = threading.Timer(timeout_s, kill)
        timer.start()
        try:
            returncode = launcher.wait()
        finally:
            timer.cancel()
        wall_s, cpu_s, maxrss_kib = (
            json.loads(report.read_text()) if report.exists() else (timeout_s, 0.0, 0)
        )
        out.seek(0)
        err.seek(0)
        return ChildRun(
            args=args,
            returncode=returncode,
            stdout=out.read().decode("utf-8", "replace"),
            stderr=err.read().decode("utf-8", "replace"),
            wall_s=wall_s,
            cpu_s=cpu_s,
            peak_rss_mb=maxrss_kib / 1024.0,
            timed_out=fired.is_set(),
        )
