"""Run the installed ``motorlab`` command as a child and measure what the child itself used.

``os.wait4(pid, 0)`` returns the rusage of that one child, so its ``ru_maxrss`` (KiB on Linux)
is the child's own peak resident memory; ``resource.getrusage(RUSAGE_CHILDREN)`` would report
the largest child ever waited for by this test process.

One catch: Linux carries a process's resident high-water mark across ``fork`` and ``exec``, so
a child started straight from the test process (hundreds of MB under pytest-xdist) would report
at least the test process's own peak.  A small launcher process (plain Python, about 10 MB)
therefore spawns the motorlab command, waits for it with ``os.wait4(pid, 0)`` and hands back
that rusage and the wall time from the command's start.

:func:`run_motorlab_cases` runs many inputs of one command in one such child, each by the
command's ``main()`` in turn: a command path starts one interpreter (about 0.5 s of CPU, 1.5 s
for ``simulate``, which imports scipy) instead of one per input, and every input still gets its
own exit code, output, CPU time and a memory figure of a real process.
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


#: Runs ``main()`` once per case of a JSON file in this one process, appending one JSON line per
#: case as it ends (so a case that hangs is the first one missing): its exit code, output, the
#: CPU time and wall time it took, and the process's resident high-water mark after it.
_CASES = """
import io, json, resource, signal, sys, time, traceback
cases, results, file_bytes = json.load(open(sys.argv[1])), sys.argv[2], int(sys.argv[3])
started = time.monotonic()

def cpu():
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime, usage.ru_maxrss

from motorlab.cli.main import main
startup_cpu, _ = cpu()
startup_wall = time.monotonic() - started
if file_bytes:  # a write past it fails with EFBIG (SIGXFSZ ignored), as on a full disk
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (file_bytes, file_bytes))
for args in cases:
    wall0, (cpu0, _) = time.monotonic(), cpu()
    out, err = io.StringIO(), io.StringIO()
    sys.stdout, sys.stderr, sys.argv = out, err, ["motorlab", *args]
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=err)
    except BaseException:
        traceback.print_exc(file=err)
        code = 1
    finally:
        sys.stdout, sys.stderr = sys.__stdout__, sys.__stderr__
    cpu1, maxrss = cpu()
    line = [code, out.getvalue(), err.getvalue(), startup_wall + time.monotonic() - wall0,
            startup_cpu + cpu1 - cpu0, maxrss]
    with open(results, "a") as fh:
        fh.write(json.dumps(line) + "\\n")
"""


def run_motorlab(*args, timeout_s: float = 60.0, cwd: Path | None = None) -> ChildRun:
    """Run ``motorlab ARGS``; kill it (and report ``timed_out``) after ``timeout_s``."""
    args = tuple(map(str, args))
    run = run_motorlab_command([*motorlab_command(), *args], timeout_s=timeout_s, cwd=cwd)
    return ChildRun(args, run.returncode, run.stdout, run.stderr, run.wall_s, run.cpu_s,
                    run.peak_rss_mb, run.timed_out)  # fmt: skip


def run_motorlab_command(argv: list[str], *, timeout_s: float, cwd: Path | None = None) -> ChildRun:
    """Run ``argv`` through the launcher with the environment of a headless ``motorlab``."""
    args = tuple(argv)
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}
    env["MPLBACKEND"] = "Agg"
    with (
        tempfile.TemporaryFile() as out,
        tempfile.TemporaryFile() as err,
        tempfile.TemporaryDirectory() as scratch,
    ):
        report = Path(scratch) / "rusage.json"
        launcher = subprocess.Popen(
            [sys.executable, "-c", _LAUNCHER, str(report), *args],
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


def run_motorlab_cases(
    cases, *, timeout_s: float = 120.0, file_bytes: int | None = None
) -> list[ChildRun]:
    """``motorlab ARGS`` for every ``ARGS`` of ``cases``, one after the other in one child.

    Each case is run by ``main()`` in that child, as :func:`_cli.motorlab_here` runs it in the
    test process, and gets its own :class:`ChildRun`: exit code, stdout and stderr (a traceback
    included), and the figures a child of its own would have, as near as one process can give
    them:

    - ``cpu_s`` and ``wall_s`` are the child's start-up (Python and ``motorlab.cli.main``
      imported) plus the case's own; the first case also pays the imports of its command, the
      later ones find them done;
    - ``peak_rss_mb`` is the child's resident high-water mark after the case: never less than
      the case's own peak, so a bound on it is at least as strict as on a child of its own.

    ``timeout_s`` bounds the whole run; the child is then killed and the case it was on, and
    every one after it, come back ``timed_out``.  With ``file_bytes``, no file the cases write
    may grow past that many bytes: the write fails with EFBIG, as on a full disk (the results
    the child hands back, a few hundred bytes a case, must fit too).
    """
    cases = [tuple(map(str, args)) for args in cases]
    with tempfile.TemporaryDirectory() as scratch:
        listed = Path(scratch) / "cases.json"
        listed.write_text(json.dumps(cases))
        results = Path(scratch) / "results.jsonl"
        total = run_motorlab_command(
            [sys.executable, "-c", _CASES, str(listed), str(results), str(file_bytes or 0)],
            timeout_s=timeout_s,
        )
        done = [json.loads(line) for line in results.read_text().splitlines()] if (
            results.exists()
        ) else []  # fmt: skip
    runs = [
        ChildRun(args, code, out, err, wall, cpu, maxrss / 1024.0, timed_out=False)
        for args, (code, out, err, wall, cpu, maxrss) in zip(cases, done, strict=False)
    ]
    for args in cases[len(runs) :]:  # hung (the first of them) or never reached
        runs.append(ChildRun(args, total.returncode, total.stdout, total.stderr[-2000:],
                             total.wall_s, total.cpu_s, total.peak_rss_mb, timed_out=True))  # fmt: skip
    return runs
