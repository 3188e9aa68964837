"""`motorlab run` with a reaching protocol, as a user runs it: udp with the reference peer's
reaching hand, and the refusals (one line, exit 2, nothing written)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from _cli import motorlab, motorlab_in_process
from _reaching import ROOT, live_protocol
from devices.realtime_peer import raised_priority

from motorlab.recording import StudyLayout, read_trial
from motorlab.tasks.reaching.engine import channel_force, field_force

from .test_run_cli import free_port

CURL = ROOT / "protocols" / "reaching-curl-channel.yaml"
ROTATION = ROOT / "protocols" / "reaching-rotation.yaml"


def udp_protocol(tmp_path: Path) -> Path:
    """The shipped curl-channel protocol cut to 1 baseline and 3 curl reaches, the second of
    them a channel trial; a short hold and go delay.  The time-out (1.5 s) outlasts what is
    left of the peer hand's 1.2 s rest after a go cue, so its reach falls inside every trial."""
    channel = {"type": "channel", "positions": [2], "stiffness_n_per_m": 2000,
               "damping_n_s_per_m": 50}  # fmt: skip
    timing = {"hold_s": 0.2, "go_delay_s": 0.1, "max_movement_s": 1.5, "too_fast_s": 0.35,
              "too_slow_s": 0.6}  # fmt: skip
    return live_protocol(CURL, tmp_path, [1, 3], timing=timing, catch={0: [], 1: [channel]})


def test_a_udp_reaching_session_renders_the_field_and_channel_formulas(tmp_path, capsys):
    port = free_port()
    env = {**os.environ, "MOTORLAB_UDP_TOKEN": "0x00c0ffee12345678", "SDL_VIDEODRIVER": "dummy"}
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate", "1000",
         "--quiet", "--reach", "0.1"],
        env=env, preexec_fn=raised_priority,
    )  # fmt: skip
    study = tmp_path / "study"
    try:
        out = motorlab("run", udp_protocol(tmp_path), "-p", "P01", "--device",
                       f"udp:127.0.0.1:{port}", "--data", study, "--headless",
                       "--device-damping", "60", env=env, timeout=240)  # fmt: skip
    finally:
        peer.kill()
        peer.wait()
    assert out.returncode == 0, out.stderr
    assert "channel passive: device damping 60 N s/m" in out.stdout
    assert "session complete: 4 reaches" in out.stdout
    records = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]
    assert [r.metadata["rendered"] for r in records] == ["none", "curl", "channel", "curl"]
    pushed = []
    for rec in records:
        s, m = rec.samples, rec.metadata
        assert m["device"] == f"udp:127.0.0.1:{port}" and m["device_stats"]["accepted"] > 100
        moving = s["phase"] == 1
        p = np.column_stack([s["x_m"], s["y_m"]])[moving]
        v = np.column_stack([s["vx_m_s"], s["vy_m_s"]])[moving]
        field = np.column_stack([s["field_x_n"], s["field_y_n"]])[moving]
        if m["rendered"] == "curl":
            ref = field_force(m["perturbation"]["B_n_s_per_m"], v)
        elif m["rendered"] == "channel":
            c = m["channel"]
            ref = channel_force(p, v, m["start_m"], m["target_m"], c["stiffness_n_per_m"],
                                c["damping_n_s_per_m"])  # fmt: skip
        else:
            ref = np.zeros_like(p)
        # the recorded field is the engine's formula on the recorded motion, to 1e-9 N
        np.testing.assert_allclose(field, ref, rtol=0, atol=1e-9)
        cmd = np.column_stack([s["force_x_n"], s["force_y_n"]])
        assert np.hypot(*cmd.T).max() <= 15.0  # the protocol's force limit
        assert not cmd[~moving].any()  # nothing while holding
        assert (cmd[-1] == 0.0).all()  # every reach ends on its ramp's zero
        if m["rendered"] != "none":
            pushed.append(np.abs(ref).max())
        assert rec.timing.size == s.size
    # the peer's hand really moved in the fields (its reach can miss a time-out under load)
    assert max(pushed) > 0.5
    # the study is what analyze reads: main() in this process, in it (--jobs 1; the reaching
    # analysis runs as a process with a pool in tests/reaching/conftest.py)
    analysed = motorlab_in_process("analyze", study, "--out", tmp_path / "results",
                                   "--bootstrap", "5", "--jobs", "1", capsys=capsys)  # fmt: skip
    assert analysed.returncode == 0, analysed.stderr
    with (tmp_path / "results" / "trials.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    # one row per recorded reach, and one per reach the session dropped (a stall of this
    # machine: the controller starved past the link timeout), as the manifest records them
    manifest = json.loads(next(study.rglob("session.json")).read_text())
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert sorted(r["file"] for r in rows if r["status"] != "dropped") == sorted(
        f.path.relative_to(study).as_posix() for f in StudyLayout(study).iter_trial_files()
    )
    assert sorted(int(r["run"]) for r in rows if r["status"] == "dropped") == sorted(
        e["run"] for e in dropped
    )


def test_what_a_reaching_session_cannot_run_is_refused_in_one_line(tmp_path, capsys, monkeypatch):
    study = tmp_path / "study"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MOTORLAB_UDP_TOKEN": "0x1234"}
    for name in ("SDL_VIDEODRIVER", "MOTORLAB_UDP_TOKEN"):
        monkeypatch.setenv(name, env[name])
    udp = f"udp:127.0.0.1:{free_port()}"
    cases = [
        ((CURL, "--device", "mouse"), "renders no force"),
        ((CURL, "--device", udp), "damping_n_s_per_m"),
        ((CURL, "--device", udp, "--device-damping", "20"), "channel not passive"),
        ((CURL, "--device", udp, "--device-damping", "-1"), "--device-damping"),
        ((ROTATION, "--device", "mouse", "--seating", "S1"), "--seating"),
        ((ROTATION, "--device", "mouse", "--fast"), "--fast"),
        ((ROTATION, "--device", "sim:adaptive"), "resonance-task participant"),
    ]
    for i, (args, message) in enumerate(cases):
        # each refused before a session starts: the first as a user runs it, the rest by
        # main() in this process (the same code path without an interpreter start-up each)
        args = ("run", *args, "-p", "P01", "--data", study, "--headless")
        out = motorlab(*args, env=env) if i == 0 else motorlab_in_process(*args, capsys=capsys)
        assert out.returncode == 2, (args, out.stdout, out.stderr)
        assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr, out.stderr
        assert not study.exists()
    # a resonance protocol still needs its seating
    short = ROOT / "tests" / "data" / "protocols" / "short.yaml"
    out = motorlab_in_process("run", short, "-p", "P01", "--device", "mouse", "--data", study,
                              capsys=capsys)  # fmt: skip
    assert out.returncode == 2 and "--seating" in out.stderr


def test_an_existing_reaching_session_is_never_overwritten(tmp_path, capsys, monkeypatch):
    folder = tmp_path / "study" / "sub-P01" / "ses-reach"
    folder.mkdir(parents=True)
    (folder / "session.json").write_text(json.dumps({"format": "motorlab-reach-session/1"}))
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    # refused before the session starts: main() in this process
    out = motorlab_in_process("run", ROTATION, "-p", "P01", "--device", "mouse", "--data",
                              tmp_path / "study", "--headless", capsys=capsys)  # fmt: skip
    assert out.returncode == 2 and "--resume" in out.stderr and "--force" in out.stderr
    assert json.loads((folder / "session.json").read_text()) == {
        "format": "motorlab-reach-session/1"
    }
