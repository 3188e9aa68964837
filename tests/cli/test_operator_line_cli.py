"""`motorlab run` in a terminal: the live operator line fits 80 columns and redraws in place."""

from __future__ import annotations

import fcntl
import os
import pty
import re
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def run_in_terminal(args, *, columns: int, cwd: Path) -> tuple[int, str]:
    """Run ``motorlab ARGS`` with stdout on a pseudo-terminal of ``columns`` columns."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, columns, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}
    env["SDL_VIDEODRIVER"] = "dummy"
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", *map(str, args)],
        stdin=subprocess.DEVNULL, stdout=slave, stderr=slave, cwd=cwd, env=env,
    )  # fmt: skip
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(timeout=120), b"".join(chunks).decode("utf-8", "replace")


@pytest.mark.parametrize("columns", [80, 120])
def test_live_line_of_a_real_time_session_fits_80_columns(tmp_path, columns):
    pytest.importorskip("pygame")
    rc, text = run_in_terminal(
        ["run", SHORT, "-p", "P01", "-s", "A", "--device", "sim:adaptive",
         "--data", tmp_path / "study", "--blocks", "1", "--headless"],
        columns=columns, cwd=tmp_path,
    )  # fmt: skip
    assert rc == 0, text
    # Each live redraw starts with CR + erase-line and has no newline, so the next one
    # overwrites it (the lines that stay, one per trial, end in a newline).
    live = [part for part in text.split("\r\x1b[2K")[1:] if "\n" not in part and "| loop" in part]
    assert len(live) >= 5, text
    for part in live:
        visible = re.sub(r"\x1b\[[0-9;]*[A-Za-z]", "", part)
        assert len(visible) < 80, repr(visible)
    assert "session complete" in text
