"""The reference controller as a separate process: its force log, its own safety rules."""

from __future__ import annotations

import csv
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from motorlab.devices.base import TrialInfo
from motorlab.devices.udp import HELLO_ACK, UdpDevice, decode_packet, pack_command, pack_hello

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


def _finish(proc: subprocess.Popen, timeout_s: float = 10.0) -> int | None:
    """The controller's exit code once it stops by itself (killed after ``timeout_s``: None)."""
    try:
        return proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
        return None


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


def _drive_until(dev: UdpDevice, fx: float, fy: float = 0.0, *, shown, timeout_s: float = 2.0):
    """Command ``(fx, fy)`` tick by tick until ``shown()`` holds of the controller's state."""
    deadline = time.monotonic() + timeout_s
    while not shown():
        assert time.monotonic() < deadline, "the controller's state never showed the command"
        _drive(dev, 1, fx, fy)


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
    # one row per tick at 500 Hz: tick k runs no earlier than k periods after the first, so
    # there are never more rows than periods in the log's span (before: the median spacing
    # was the period, which a loaded machine breaks: the peer runs late ticks back to back)
    assert len(rows) <= times[-1] * RATE_HZ + 1.01, (len(rows), times[-1])  # t_s to 1 us
    assert len(rows) >= 100


# -- the controller's own rules -----------------------------------------------------------------


def test_limit_force_clamps_the_norm_and_zeroes_non_finite_commands():
    from motorlab.devices.udp_peer import limit_force

    assert limit_force(3.0, -4.0, 10.0) == (3.0, -4.0)
    fx, fy = limit_force(3e5, 4e5, 10.0)  # 5e5 N along (0.6, 0.8)
    assert math.hypot(fx, fy) <= 10.0 and fx == pytest.approx(6.0) and fy == pytest.approx(8.0)
    rng = np.random.default_rng(5)
    for fx, fy in rng.normal(0, 1, (2000, 2)) * 10.0 ** rng.uniform(-2, 300, (2000, 1)):
        gx, gy = limit_force(fx, fy, 7.5)
        assert math.hypot(gx, gy) <= 7.5
    for bad in (math.nan, math.inf, -math.inf):
        assert limit_force(bad, 1.0, 10.0) == (0.0, 0.0)
        assert limit_force(1.0, bad, 10.0) == (0.0, 0.0)


def _hello(token: int, seq: int) -> bytes:
    return pack_hello(token, seq, 0.0, 500.0, 0.5)


def _recv_types(sock: socket.socket, token: int, seconds: float) -> list[int]:
    """Types of the valid packets arriving at ``sock`` within ``seconds``."""
    sock.settimeout(0.05)
    types, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(512)
        except TimeoutError:
            continue
        reason, ptype, _ = decode_packet(data, token)
        if not reason:
            types.append(ptype)
    return types


def test_a_second_hosts_hello_and_a_huge_force_never_reach_the_handle(tmp_path):
    port = _free_port()
    dev = UdpDevice(port=port, timeout_s=0.5, device_timeout_s=0.5, connect_timeout_s=10.0)
    log = tmp_path / "force.csv"
    proc = _start_peer(port, dev.token, "--force-log", str(log))
    # Another "host" on this machine with the token: 127.0.0.2 is loopback too (all of 127/8).
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.2", 0))
    try:
        dev.start_trial(INFO)
        _drive(dev, 50, fx=1.0)
        intruder.sendto(_hello(dev.token, 1), ("127.0.0.1", port))
        for seq in range(2, 200):
            intruder.sendto(pack_command(dev.token, seq, 0.0, 1e6, 0.0, 0, 0), ("127.0.0.1", port))
        # before: the controller acked the intruder, streamed states to it and rendered 1e6 N
        assert HELLO_ACK not in _recv_types(intruder, dev.token, 0.3)
        _drive(dev, 50, fx=1.0)
        assert dev.device_fx_n == 1.0 and not dev.link_lost

        # the host itself commands far too much, then garbage: the controller's own limits.
        # (Driven until the controller's state shows it, at most 2 s: a loaded machine can
        # leave the controller a tick or more behind the host's last command.)
        def at_limit():
            return math.isclose(math.hypot(dev.device_fx_n, dev.device_fy_n), 10.0, rel_tol=1e-6)

        _drive_until(dev, 1e6, -1e6, shown=at_limit)
        _drive(dev, 50, fx=1e6, fy=-1e6)
        assert at_limit()
        _drive_until(dev, math.nan, shown=lambda: (dev.device_fx_n, dev.device_fy_n) == (0.0, 0.0))
        _drive(dev, 30, fx=2.0)
    finally:
        dev.close()
        intruder.close()
        rc = _finish(proc)
    assert rc == 0  # the host's bye ends the controller
    rows = _read_log(log)
    rendered = np.array([math.hypot(r["fx_n"], r["fy_n"]) for r in rows])
    commanded = np.array([math.hypot(r["fx_cmd_n"], r["fy_cmd_n"]) for r in rows])
    assert np.nanmax(commanded) > 1e6  # the host's 1e6 N arrived ...
    assert rendered.max() <= 10.0  # ... and the handle never rendered more than its limit
    assert np.isclose(rendered, 10.0).sum() >= 1  # ... but did render the limit
    assert not any(r["fx_cmd_n"] == 1e6 and r["fy_cmd_n"] == 0.0 for r in rows)  # intruder's
    assert any(math.isnan(r["fx_cmd_n"]) and r["fx_n"] == 0.0 for r in rows)


def test_force_limit_option_is_the_limit(tmp_path):
    port = _free_port()
    dev = UdpDevice(port=port, timeout_s=0.5, device_timeout_s=0.5, connect_timeout_s=10.0)
    proc = _start_peer(port, dev.token, "--force-limit", "2.5")
    try:
        dev.start_trial(INFO)
        _drive(dev, 50, fx=-4.0, fy=3.0)
        assert (dev.device_fx_n, dev.device_fy_n) == pytest.approx((-2.0, 1.5))
    finally:
        dev.close()
        _finish(proc)


def test_the_host_served_may_reconnect_and_after_its_bye_another_may_connect():
    from motorlab.devices.udp_peer import HostLink

    link = HostLink()
    a, b = ("127.0.0.1", 4000), ("127.0.0.2", 4000)
    assert link.hello(a, 1, 0.05, 0.0) and not link.hello(b, 1, 0.05, 0.0)
    assert link.command(a, 2, 1.0, 0.0, 0, 0.0) and not link.command(b, 3, 5.0, 0.0, 0, 0.0)
    assert link.hello(a, 3, 0.05, 0.0)  # a reconnect of the same host
    assert not link.hello(a, 3, 0.05, 0.0)  # a replay of that hello
    assert not link.bye(b, 4) and not link.bye(a, 2) and link.host == a  # forged, replayed
    assert link.bye(a, 4) and link.host is None and link.fx_n == 0.0
    assert link.hello(b, 1, 0.05, 0.0)
    assert link.counts["refused"] == 1


# -- the token -------------------------------------------------------------------------------


def test_the_controller_refuses_a_token_on_its_command_line():
    out = subprocess.run(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--token", "0x1234", "--port", "1"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2
    assert "visible to every user" in out.stderr and "MOTORLAB_UDP_TOKEN" in out.stderr
    assert "Traceback" not in out.stderr


def test_the_controller_reads_a_private_token_file_only(tmp_path):
    from motorlab.devices.udp import create_token_file

    path = tmp_path / "token"
    token = create_token_file(path)
    assert path.stat().st_mode & 0o777 == 0o600
    port = _free_port()
    dev = UdpDevice(port=port, token=token, timeout_s=0.5, connect_timeout_s=10.0)
    env = {k: v for k, v in os.environ.items() if k != "MOTORLAB_UDP_TOKEN"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--quiet",
         "--token-file", str(path)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        dev.start_trial(INFO)
        assert dev.connected
    finally:
        dev.close()
        _finish(proc)
    path.chmod(0o640)
    out = subprocess.run(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--token-file",
         str(path)],
        env=env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert out.returncode == 2 and "mode 600" in out.stderr and "chmod 600" in out.stderr
    assert f"{token:x}" not in out.stderr


def test_a_command_timeout_ramps_the_rendered_force_to_zero_linearly():
    from motorlab.devices.udp_peer import HostLink

    link = HostLink(command_timeout_s=0.05, ramp_s=0.04)
    host = ("127.0.0.1", 5000)
    assert link.hello(host, 1, 0.05, now=0.0)
    assert link.command(host, 2, 2.0, -1.0, 0, now=0.01)
    assert link.render(0.03) == (2.0, -1.0)
    assert not link.check_timeout(0.06)  # 50 ms after the command: not yet
    assert link.check_timeout(0.0601)
    forces = [link.render(0.0601 + k * 0.002) for k in range(25)]
    fx = np.array([f[0] for f in forces])
    assert fx[0] == 2.0 and np.all(np.diff(fx[:21]) < 0.0)  # 20 ticks = 40 ms
    assert np.all(fx[21:] == 0.0)
    np.testing.assert_allclose(fx[:21], 2.0 * (1.0 - np.arange(21) / 20), atol=1e-12)
    np.testing.assert_allclose([f[1] for f in forces[:21]], -fx[:21] / 2.0, atol=1e-12)
    # commands resuming end the ramp (the host reconnected and commands again)
    assert link.command(host, 3, 0.5, 0.0, 0, now=0.2)
    assert link.render(0.2) == (0.5, 0.0)


@pytest.mark.parametrize("ramp", ["0", "-0.05", "0.5", "nan", "inf"])
def test_a_ramp_outside_zero_to_100_ms_is_refused(ramp, monkeypatch, capsys):
    # the controller's main() in this process: a refusal before it serves (its command line
    # runs as a process in the token tests above)
    from motorlab.devices.udp_peer import main

    monkeypatch.setenv("MOTORLAB_UDP_TOKEN", "0x1234")
    with pytest.raises(SystemExit) as exited:
        main(["--port", str(_free_port()), "--ramp", ramp])
    err = capsys.readouterr().err
    assert exited.value.code == 2 and "Traceback" not in err
    assert "--ramp: expected a duration in (0, 0.1] s" in err
    from motorlab.devices.udp_peer import HostLink
    from motorlab.errors import DeviceError

    with pytest.raises(DeviceError, match="ramp_s"):
        HostLink(ramp_s=float(ramp))
