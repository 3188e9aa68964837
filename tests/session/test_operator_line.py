"""The operator's terminal: a live line that fits 80 columns, SDL's own messages kept out."""

from __future__ import annotations

import io
import os
import subprocess
import sys

import pytest

from motorlab.session.live import STATUS_WIDTH, OperatorLine
from motorlab.tasks.resonance.live import status_text


def test_widest_live_line_fits_80_columns():
    # The widest values the line is designed for: run 999 of 999, late in a 99 s trial, the
    # longest phase word, 9.99 Hz, 99.99 ms periods and 9,999 overruns.
    text = status_text(
        run=999, total=999, phase="ramp-down", t_s=98.99, duration_s=99,
        frequency_hz=9.99, period_median_ms=99.99, period_max_ms=99.99, overruns=9999,
    )  # fmt: skip
    assert len(text) < STATUS_WIDTH == 80, (len(text), text)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("columns", ["50", "120"])
def test_live_line_is_cut_to_the_terminal_and_rewritten_in_place(monkeypatch, columns):
    monkeypatch.setenv("COLUMNS", columns)
    term = _Terminal()
    line = OperatorLine(term, interval_s=0.0)
    line.update("x" * 200)
    line.update("y" * 10)
    writes = term.getvalue().split("\r\x1b[2K")[1:]
    assert "\n" not in term.getvalue()  # redrawn in place, never a new row
    assert [len(w) for w in writes] == [min(int(columns), 80) - 1, 10]


def test_sdl_start_up_messages_become_one_motorlab_line():
    # SDL's Wayland probe prints "error: XDG_RUNTIME_DIR is invalid or not set in the
    # environment." on fd 2 when there is no desktop session; "wayland,offscreen" forces the
    # probe on any machine and then opens no window.
    env = {k: v for k, v in os.environ.items() if k != "XDG_RUNTIME_DIR"}
    env["SDL_VIDEODRIVER"] = "wayland,offscreen"
    code = (
        "from motorlab.session.display import Display, DisplaySettings\n"
        "d = Display(DisplaySettings(width_px=64, height_px=48))\n"
        "print(d.start_note)\n"
        "d.close()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "XDG_RUNTIME_DIR is invalid" not in out.stderr, out.stderr
    note = out.stdout.strip()
    assert note.count("\n") == 0 and note.startswith("display: "), note
    assert "XDG_RUNTIME_DIR" in note and "'offscreen'" in note and "no window" in note
