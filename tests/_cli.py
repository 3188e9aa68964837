"""Run the ``motorlab`` command as a user would: a subprocess, its exit code and output."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def motorlab(*args, cwd=ROOT, env=None, timeout: float = 1200) -> subprocess.CompletedProcess:
    """``python -m motorlab.cli.main ARGS`` with text output captured (exceptions in main()).

    The timeout only stops a hung command: a loaded machine (the suite beside other work) has
    taken more than 300 s for a whole demo that takes under 60 s on two idle cores."""
    return subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


class StillRunning(BaseException):
    """Raised in a :func:`motorlab_here` command still running after its ``timeout_s``: a
    BaseException, so that no ``except Exception`` of the command takes it for its own."""


def _still_running(signum, frame) -> None:
    raise StillRunning("the command was still running after its timeout_s")


def motorlab_here(*args, capsys=None, timeout_s: float | None = None) -> tuple[int, str, str]:
    """``motorlab ARGS`` run by ``main()`` in this process: (exit code, stdout, stderr).

    The code path of :func:`motorlab` without the interpreter's start-up and imports (seconds
    a run), for commands that stop before they start other processes: refused starts and
    errors a person can act on.  ``capsys`` is the test's fixture; what was captured before is
    dropped.  Without it (a module- or session-scoped fixture, which has no ``capsys``), the
    output is taken from ``sys.stdout`` and ``sys.stderr`` redirected for the call.  ``timeout_s``: a command still running then is stopped by :class:`StillRunning`
    (SIGALRM, in the main thread), so that a refusal that became a hang fails its test instead
    of holding the suite.
    """
    import contextlib
    import io
    import signal

    from motorlab.cli.main import main

    redirected = contextlib.ExitStack()
    if capsys is None:
        out_buffer, err_buffer = io.StringIO(), io.StringIO()
        redirected.enter_context(contextlib.redirect_stdout(out_buffer))
        redirected.enter_context(contextlib.redirect_stderr(err_buffer))
    else:
        capsys.readouterr()
    argv = sys.argv
    sys.argv = ["motorlab", *map(str, args)]
    if timeout_s is not None:
        previous = signal.signal(signal.SIGALRM, _still_running)
        signal.setitimer(signal.ITIMER_REAL, timeout_s)
    try:
        with redirected:
            main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        if timeout_s is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)
        sys.argv = argv
    if capsys is None:
        return code, out_buffer.getvalue(), err_buffer.getvalue()
    out, err = capsys.readouterr()
    return code, out, err


def motorlab_in_process(*args, capsys=None) -> subprocess.CompletedProcess:
    """:func:`motorlab_here` as a :class:`subprocess.CompletedProcess`, for a test written
    against :func:`motorlab` whose command some other test already runs as a process."""
    code, out, err = motorlab_here(*args, capsys=capsys)
    return subprocess.CompletedProcess(["motorlab", *map(str, args)], code, out, err)


def one_line_error(done: subprocess.CompletedProcess) -> str:
    """The one ``error: ...`` line of a refused command (exit 2, no traceback), or fail."""
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    return lines[0]
