"""The reference controller as a separate process: its force log, its own safety rules."""

from __future__ import annotations

import csv
import itertools
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from motorlab.devices.base import TrialInfo
from motorlab.devices.udp import UdpDevice

RATE_HZ = 500.0
INFO = TrialInfo(participant="p01", seating="1", run=1, kind="learning", duration_s=10.0,
                 rate_hz=RATE_HZ)  # fmt: skip
LOG_HEADER = ["t_s", "fx_cmd_n", "fy_cmd_n", "fx_n", "fy_n"]


def _free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _start_peer(port: int, token: int, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port),
         "--rate", str(RATE_HZ), "--quiet", *extra],
        env={**os.environ, "MOTORLAB_UDP_TOKEN": str(token)},
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _read_log(path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == LOG_HEADER
        return [{k: float(v) for k, v in row.items()} for row in reader]


def _drive(dev: UdpDevice, ticks: int, fx: float, fy: float = 0.0) -> None:
    for i in range(ticks):
        dev.read(i / RATE_HZ)
        dev.write(fx, fy)
        time.sleep(1.0 / RATE_HZ)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_force_log_has_a_row_per_tick_and_is_complete_after_a_signal(tmp_path, sig):
    port = _free_port()
    dev = UdpDevice(port=port, timeout_s=0.5, device_timeout_s=0.5, connect_timeout_s=10.0)
    log = tmp_path / "force.csv"
    proc = _start_peer(port, dev.token, "--force-log", str(log))
    try:
        dev.start_trial(INFO)
        _drive(dev, 100, fx=1.5, fy=-0.5)
        # flushed at least every 0.1 s: a reader sees the commanded force while the peer runs
        time.sleep(0.3)
        rows = _read_log(log)
        assert any(r["fx_cmd_n"] == 1.5 and r["fx_n"] == 1.5 and r["fy_n"] == -0.5 for r in rows)
        proc.send_signal(sig)
        assert proc.wait(5) == 0
    finally:
        dev.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
    rows = _read_log(log)
    times = [r["t_s"] for r in rows]
    assert times == sorted(times) and times[0] >= 0.0
    # one row per tick at 500 Hz: the median spacing is the period (2 ms)
    gaps = sorted(b - a for a, b in itertools.pairwise(times))
    assert gaps[len(gaps) // 2] == pytest.approx(1.0 / RATE_HZ, rel=0.25)
    assert len(rows) >= 100
