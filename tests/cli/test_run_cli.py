"""`motorlab run` as a user runs it: --fast on the shipped protocol, udp with the reference peer."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
from _cli import motorlab

from motorlab.protocol import load_protocol, seating_order
from motorlab.recording import StudyLayout, read_trial

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def test_fast_headless_first_seating_of_the_shipped_protocol(tmp_path):
    seating = seating_order(load_protocol(SHIPPED), "P01")[0]
    args = ["run", SHIPPED, "--participant", "P01", "--seating", seating, "--device",
            "sim:phenomenological", "--data", tmp_path, "--fast", "--headless"]  # fmt: skip
    out = motorlab(*args)
    assert out.returncode == 0, out.stderr
    manifest = json.loads((tmp_path / "sub-P01" / f"ses-{seating}" / "session.json").read_text())
    assert manifest["status"] == "complete"
    kinds = [t["kind"] for t in manifest["trials"]]
    # 10 catch blocks of 5 levels with one wash-out between blocks (the shipped protocol)
    assert kinds.count("catch") == 50 and kinds.count("washout") == 9
    assert kinds.count("learning") >= 40  # 40 on the first day, more if the criterion extends
    assert "session complete" in out.stdout

    # an existing session is never overwritten ...
    again = motorlab(*args)
    assert again.returncode == 2 and "--resume" in again.stderr
    # ... resuming a complete session changes nothing ...
    hashes = {t["file"]: t["sha256"] for t in manifest["trials"]}
    resumed = motorlab(*args, "--resume")
    assert resumed.returncode == 0, resumed.stderr
    after = json.loads((tmp_path / "sub-P01" / f"ses-{seating}" / "session.json").read_text())
    assert {t["file"]: t["sha256"] for t in after["trials"]} == hashes
    # ... and --force moves it aside (never deletes it)
    forced = motorlab(*args, "--force", "--blocks", "1")
    assert forced.returncode == 0, forced.stderr
    assert list((tmp_path / "sub-P01" / ".replaced").iterdir())


def test_fast_is_refused_for_the_mouse_and_udp(tmp_path):
    for device in ("mouse", "udp"):
        out = motorlab("run", SHORT, "-p", "P01", "-s", "A", "--device", device, "--data",
                       tmp_path, "--fast", "--headless")  # fmt: skip
        assert out.returncode == 2
        assert "--fast" in out.stderr and "real time" in out.stderr
    assert not (tmp_path / "sub-P01").exists()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_udp_session_with_the_reference_peer_over_loopback(tmp_path):
    port = free_port()
    token = "0x00c0ffee12345678"
    env = {**__import__("os").environ, "MOTORLAB_UDP_TOKEN": token}
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate", "500",
         "--quiet"],
        env=env,
    )  # fmt: skip
    try:
        out = motorlab("run", SHORT, "-p", "P02", "-s", "A", "--device",
                       f"udp:127.0.0.1:{port}", "--data", tmp_path, "--headless",
                       "--blocks", "1", env=env)  # fmt: skip
    finally:
        peer.kill()
        peer.wait()
    assert out.returncode == 0, out.stderr
    # the controller's command line is printed without the token, which is never echoed
    assert f"python -m motorlab.devices.udp_peer --port {port}\n" in out.stdout
    assert "c0ffee" not in out.stdout + out.stderr and "--token" not in out.stdout
    files = list(StudyLayout(tmp_path).iter_trial_files())
    assert [f.kind for f in files] == ["learning", "learning", "catch", "catch"]
    record = read_trial(files[0].path)
    assert record.metadata["device"] == f"udp:127.0.0.1:{port}"
    # the peer's simulated hand shakes at 1 Hz with 5 cm (udp_peer defaults)
    assert 0.03 < np.max(np.abs(record.samples["x1_m"])) < 0.08
    assert record.metadata["device_stats"]["accepted"] > 500
    assert np.median(record.timing["period_s"][1:]) > 0
