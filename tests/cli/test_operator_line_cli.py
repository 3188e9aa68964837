"""`motorlab run` in a terminal: the live operator line fits 80 columns, or a narrower terminal,
and redraws in place."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def _set_columns(fd: int, columns: int) -> None:
    fcntl.ioctl(fd, termios.TIOCSWINSZ, struct.pack("HHHH", 40, columns, 0, 0))


#: The operator line's redraws: CR + erase-line, then the line, with no newline (the lines
#: that stay, one per trial, end in one).
REDRAW = "\r\x1b[2K"


def _live_lines(text: str) -> list[str]:
    return [part for part in text.split(REDRAW)[1:] if "\n" not in part and "| loop" in part]


def run_in_terminal(args, *, columns: int, resize_to: int, after: int, cwd: Path):
    """Run ``motorlab ARGS`` with stdout on a pseudo-terminal of ``columns`` columns, resized
    to ``resize_to`` columns once ``after`` live redraws have been read (the terminal sends
    the session SIGWINCH, as a window resized by hand does).

    Returns the exit code, the output before the resize and the output after it."""
    master, slave = pty.openpty()
    _set_columns(slave, columns)
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["SDL_VIDEODRIVER"] = "dummy"
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", *map(str, args)],
        stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, cwd=cwd, env=env,
    )  # fmt: skip
    os.close(slave)  # the child's end: reading the master ends once the child has exited
    chunks: list[bytes] = []
    before: bytes | None = None
    deadline = time.monotonic() + 120  # a hung session fails the test, not the suite's run
    while True:
        if not select.select([master], [], [], 1.0)[0]:
            if time.monotonic() > deadline:
                proc.kill()
                break
            continue
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
        so_far = b"".join(chunks)
        if before is None and len(_live_lines(so_far.decode("utf-8", "replace"))) > after:
            before = so_far
            _set_columns(master, resize_to)  # the master's window is the terminal's
    os.close(master)
    whole = b"".join(chunks)
    before = whole if before is None else before
    return (proc.wait(timeout=120), before.decode("utf-8", "replace"),
            whole[len(before):].decode("utf-8", "replace"))  # fmt: skip


def _visible(part: str) -> str:
    return re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", part)


def test_live_line_of_a_real_time_session_fits_80_columns_and_a_narrower_terminal(tmp_path):
    # One real-time session on a terminal of 120 columns (wider than the line's 80), resized
    # to 50 columns halfway (narrower than the line, which is then cut): the line is fitted to
    # the terminal again at every redraw.  The line is under 80 characters by design, so only
    # a narrower terminal shows the cut.
    pytest.importorskip("pygame")
    rc, wide, narrow = run_in_terminal(
        ["run", SHORT, "-p", "P01", "-s", "A", "--device", "sim:adaptive",
         "--data", tmp_path / "study", "--blocks", "1", "--headless"],
        columns=120, resize_to=50, after=5, cwd=tmp_path,
    )  # fmt: skip
    assert rc == 0, wide + narrow
    # Each live redraw has no newline, so the next one overwrites it.
    wide_lines, narrow_lines = map(_live_lines, (wide, narrow))
    assert len(wide_lines) >= 5 and len(narrow_lines) >= 5, (wide, narrow)
    assert all(len(_visible(part)) < 80 for part in wide_lines + narrow_lines), wide + narrow
    assert max(len(_visible(part)) for part in wide_lines) >= 50, wide  # long enough to cut
    # Redraws written before the resize reached the session were drawn for 120 columns; from
    # the first one drawn for 50, every one is cut to 49.
    widths = [len(_visible(part)) for part in narrow_lines]
    cut = next((i for i, width in enumerate(widths) if width < 50), len(widths))
    assert len(widths) - cut >= 3 and max(widths[cut:]) < 50, widths
    assert "session complete" in narrow
