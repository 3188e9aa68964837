"""Run the installed ``motorlab`` command as a child and measure what the child itself used.

``os.wait4(pid, 0)`` returns the rusage of that one child, so its ``ru_maxrss`` (KiB on Linux)
is the child's own peak resident memory; ``resource.getrusage(RUSAGE_CHILDREN)`` would report
the largest child ever waited for by this test process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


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
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        started = time.monotonic()
        proc = subprocess.Popen(
            [*motorlab_command(), *args],
            stdin=subprocess.DEVNULL,
            stdout=out,
            stderr=err,
            cwd=cwd or ROOT,
            env=env,
            start_new_session=True,
        )
        fired = threading.Event()

        def kill() -> None:
            fired.set()
            os.killpg(proc.pid, signal.SIGKILL)

        timer = threading.Timer(timeout_s, kill)
        timer.start()
        try:
            _pid, status, usage = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
        wall = time.monotonic() - started
        proc.returncode = os.waitstatus_to_exitcode(status)  # reaped here, not by Popen
        out.seek(0)
        err.seek(0)
        return ChildRun(
            args=args,
            returncode=proc.returncode,
            stdout=out.read().decode("utf-8", "replace"),
            stderr=err.read().decode("utf-8", "replace"),
            wall_s=wall,
            cpu_s=usage.ru_utime + usage.ru_stime,
            peak_rss_mb=usage.ru_maxrss / 1024.0,
            timed_out=fired.is_set(),
        )
