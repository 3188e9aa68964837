"""`motorlab power`, run as a user would."""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path

import pandas as pd
import pytest
from _cli import motorlab, motorlab_here

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def test_power_writes_csv_and_plot(tmp_path):
    out = motorlab(
        "power",
        SHIPPED,
        "--seating",
        "S5",
        "--participants",
        "3:4",
        "--sims",
        "3",
        "--effect",
        "law:0.5",
        "--seed",
        "1",
        "-o",
        tmp_path / "power.csv",
        "--plot",
        tmp_path / "power.png",
    )
    assert out.returncode == 0, out.stderr
    table = pd.read_csv(tmp_path / "power.csv")
    assert list(table.columns[:4]) == ["participants", "power", "ci_low", "ci_high"]
    assert list(table["participants"]) == [3, 4]
    assert "S5-lowest vs S5-lower" in table.columns
    assert (tmp_path / "power.png").stat().st_size > 1000
    assert "participants" in out.stdout


def test_power_bad_input_exits_2(tmp_path, capsys):
    code, _, err = motorlab_here(
        "power", SHIPPED, "--seating", "S1", "--effect", "means:S1-G-lowst=2", capsys=capsys
    )
    assert code == 2 and "did you mean 'S1-G-lowest'" in err
    code, _, err = motorlab_here("power", SHIPPED, "--seating", "S9", capsys=capsys)
    assert code == 2 and "no seating" in err
    code, _, err = motorlab_here(
        "power", SHIPPED, "--seating", "S1", "--calibrate", tmp_path / "none.csv", capsys=capsys
    )
    assert code == 2 and "--calibrate" in err


def test_calibrate_from_fits_csv(tmp_path, capsys):
    rows = []
    for p in range(4):
        for j, name in enumerate(["S1-G-lowest", "S1-G-lower", "high_nominal"]):
            rows.append(
                dict(
                    participant=f"p{p}",
                    seating="S1",
                    system=name,
                    estimator="hilbert",
                    l0_hz=1.0 + 0.01 * p,
                    linf_hz=1.4 + 0.01 * ((p + j) % 3),
                    tau_per_s=2.0 * (1 + 0.1 * p) * (1 + 0.05 * ((p * j) % 2)),
                )
            )
    fits = tmp_path / "fits.csv"
    pd.DataFrame(rows).to_csv(fits, index=False)
    # main() in this process (the first test runs power as a process)
    code, _, err = motorlab_here(
        "power", SHIPPED, "--seating", "S1", "--participants", "3", "--sims", "2",
        "--calibrate", fits, capsys=capsys,
    )  # fmt: skip
    assert code == 0, err
    assert "tau_sd_between" in err


def _ignore_sigint() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


#: The progress display's "done/total" counts of simulated seatings, in its frames.
_COUNTS = re.compile(rb"(\d+)/(\d+)")


def _follow_progress(stream, seen: list[bytes], rounds_done: threading.Event) -> None:
    """Keep what ``stream`` says in ``seen``; set ``rounds_done`` once the progress display
    shows a chunk of the second round finished, so the first round's rows have been gathered.

    A round is one chunk per worker: the first count shown is one chunk (or the whole first
    round, if a frame was missed), so a count above twice the first one is past the round."""
    first = 0
    while chunk := os.read(stream.fileno(), 65536):
        seen.append(chunk)
        for done, _total in _COUNTS.findall(b"".join(seen[-2:])):
            first = first or int(done)
            if first and int(done) > 2 * first:
                rounds_done.set()


@pytest.mark.parametrize("sig, code, jobs", [("SIGINT", 130, 2), ("SIGTERM", 143, 1)])
def test_ctrl_c_writes_the_rows_so_far_marked_partial(tmp_path, sig, code, jobs):
    # SIGINT: Ctrl-C in a terminal, to the whole process group, with a pool of two workers.
    # The run starts with SIGINT ignored, as a command started in the background from a script
    # does: Python's default KeyboardInterrupt is then never armed, and only motorlab's own
    # handler stops the run.  SIGTERM: what a batch scheduler sends at its time limit, to a
    # job given one core (--jobs 1: the chunks run in the command's own process, no pool).
    # The short test protocol: its chunks cost less than the shipped one's, and the rows, the
    # interruption and the partial row are the same for any protocol.
    # The signal goes once the progress display (drawn as on a terminal) shows the first round
    # gathered, not after a fixed sleep (20 s before), which a loaded machine can outlast.
    import signal
    import subprocess
    import sys
    import time

    csv = tmp_path / "power.csv"
    env = {**os.environ, "FORCE_COLOR": "1", "TTY_COMPATIBLE": "1", "TTY_INTERACTIVE": "1",
           "TERM": "xterm", "COLUMNS": "120"}  # fmt: skip
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "power", str(SHORT), "--seating", "A",
         "--participants", "2", "--sims", "100000", "--precision", "0.0001", "--jobs", str(jobs),
         "-o", str(csv)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True,
        preexec_fn=_ignore_sigint,
    )  # fmt: skip
    shown: list[bytes] = []
    rounds_done = threading.Event()
    reader = threading.Thread(target=_follow_progress, args=(proc.stdout, shown, rounds_done))
    reader.start()
    try:
        gathered = rounds_done.wait(300)
        os.killpg(proc.pid, getattr(signal, sig) if gathered else signal.SIGKILL)
        waited = time.monotonic()
        proc.wait(timeout=120)
        # The workers are ended, not waited for: their chunks' results would be discarded.
        assert time.monotonic() - waited < 60
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        reader.join(30)
    err = proc.stderr.read().decode()
    assert gathered, (b"".join(shown)[-2000:], err)
    assert proc.returncode == code, err
    assert "interrupted: wrote the 0 finished rows and 1 partial ones" in err, err
    assert "Traceback" not in err, err
    table = pd.read_csv(csv)
    assert list(table["participants"]) == [2] and bool(table["partial"].iloc[0])
    assert 0 < table["sims"].iloc[0] < 100000
