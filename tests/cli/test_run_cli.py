"""`motorlab run` as a user runs it: --fast on the shipped protocol, udp with the reference peer."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab, motorlab_here, motorlab_in_process
from _protocols import short_protocol
from devices.realtime_peer import aborted_by_a_loaded_machine, raised_priority

from motorlab.protocol import load_protocol, seating_order
from motorlab.recording import StudyLayout, read_participants, read_trial

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"


def test_fast_headless_first_seating_of_the_shipped_protocol(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # what --headless sets, for the run in here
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

    # an existing session is never overwritten (refused before it starts: run in this process) ...
    code, _, err = motorlab_here(*args, capsys=capsys)
    assert code == 2 and "--resume" in err
    # ... resuming a complete session changes nothing (it stops at the manifest: in this
    # process; test_resume_stops_on_a_missing_or_changed_trial_file resumes as a process) ...
    hashes = {t["file"]: t["sha256"] for t in manifest["trials"]}
    code, _, err = motorlab_here(*args, "--resume", capsys=capsys)
    assert code == 0, err
    after = json.loads((tmp_path / "sub-P01" / f"ses-{seating}" / "session.json").read_text())
    assert {t["file"]: t["sha256"] for t in after["trials"]} == hashes
    # ... and --force moves it aside (never deletes it)
    forced = motorlab(*args, "--force", "--blocks", "1")
    assert forced.returncode == 0, forced.stderr
    assert list((tmp_path / "sub-P01" / ".replaced").iterdir())


def test_fast_is_refused_for_the_mouse_and_udp(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # what --headless sets, for the run in here
    for device in ("mouse", "udp"):
        args = ("run", SHORT, "-p", "P01", "-s", "A", "--device", device, "--data", tmp_path,
                "--fast", "--headless")  # fmt: skip
        # the mouse's as a user runs it, udp's by main() in this process (the same check)
        out = motorlab(*args) if device == "mouse" else motorlab_in_process(*args, capsys=capsys)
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
    # 1 s trials: what is checked is what came over the link, not a trial's length
    (tmp_path / "protocol").mkdir()
    protocol = short_protocol(tmp_path / "protocol")
    args = ("run", protocol, "-p", "P02", "-s", "A", "--device", f"udp:127.0.0.1:{port}",
            "--data", tmp_path, "--headless", "--blocks", "1")  # fmt: skip
    # On a loaded machine the 50 ms link-loss rule can drop three trials in a row, and the
    # unattended session then stops as "aborted", exit 1 (it did, beside a busy loop): that
    # is resumable, so the session is resumed, at most twice, with the controller started
    # again (as tests/session/test_interrupt.py does).
    for attempt in range(3):
        peer = subprocess.Popen(
            [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate",
             "500", "--quiet"],
            env=env, preexec_fn=raised_priority,
        )  # fmt: skip
        try:
            out = motorlab(*args, *(("--resume",) if attempt else ()), env=env)
        finally:
            peer.kill()
            peer.wait()
        said = out.stdout + out.stderr
        assert out.returncode == 0 or aborted_by_a_loaded_machine(said), said
        if out.returncode == 0:
            break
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
    assert record.metadata["device_stats"]["accepted"] > 250  # half the trial's 500 ticks
    assert np.median(record.timing["period_s"][1:]) > 0


# -- a start that fails leaves nothing behind ---------------------------------------------------


def run_short(study, device, *extra, env=None, participant="P05"):
    return motorlab("run", SHORT, "-p", participant, "-s", "A", "--device", device, "--data",
                    study, "--blocks", "1", *extra, env=env)  # fmt: skip


def run_short_here(study, device, *extra, capsys, participant="P05"):
    """:func:`run_short` in this process (:func:`motorlab_here`), for starts that are refused."""
    return motorlab_here("run", SHORT, "-p", participant, "-s", "A", "--device", device,
                         "--data", study, "--blocks", "1", *extra, capsys=capsys)  # fmt: skip


def assert_nothing_left(study: Path) -> None:
    # no session folder, no manifest, no participants.tsv row: not even the study folder
    assert not study.exists(), sorted(p.name for p in study.rglob("*"))


def test_failed_starts_leave_nothing_and_the_corrected_retry_works(tmp_path, capsys, monkeypatch):
    study = tmp_path / "study"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MOTORLAB_UDP_TOKEN": "0x1234"}
    for name in ("SDL_VIDEODRIVER", "MOTORLAB_UDP_TOKEN"):
        monkeypatch.setenv(name, env[name])
    failures = {
        # mistyped device, with and without --fast: a device problem, with the near name
        ("sim:adaptiv", "--headless"): "did you mean 'sim:adaptive'?",
        ("sim:adaptiv", "--fast", "--headless"): "did you mean 'sim:adaptive'?",
        ("udp:127.0.0.1:70000", "--headless"): "expected a port from 1 to 65535",
        # no controller answering (a start that opens the device: its own process)
        (f"udp:127.0.0.1:{free_port()}", "--headless", "--connect-timeout", "0.5"):
            "expected an answer to its hello",
    }  # fmt: skip
    for (device, *extra), message in failures.items():
        if device.startswith("sim:") or device.endswith(":70000"):  # refused before it starts
            code, _, err = run_short_here(study, device, *extra, capsys=capsys)
        else:
            out = run_short(study, device, *extra, env=env)
            code, err = out.returncode, out.stderr
        assert code == 2, err
        assert len(err.strip().splitlines()) == 1 and message in err, err
        assert "--fast" not in err
        assert_nothing_left(study)
    # the retry as a fast session in this process (the first test runs one as a process)
    code, _, err = run_short_here(study, "sim:adaptive", "--fast", "--headless", capsys=capsys)
    assert code == 0, err
    assert read_participants(study / "participants.tsv").keys() == {"P05"}


def test_the_mouse_without_a_display_fails_at_once(tmp_path):
    study = tmp_path / "study"
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}  # fmt: skip
    started = time.monotonic()
    out = run_short(study, "mouse", env=env)
    assert time.monotonic() - started < 20  # a start-up, not a session waiting for SPACE
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: device 'mouse': the participant's window needs a display, found none (DISPLAY "
        "and WAYLAND_DISPLAY are unset); run it from the lab PC's desktop, or headless (no window)"
    ]
    assert_nothing_left(study)


# -- resume verifies the recorded trials; one session, one process ----------------------------


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> Path:
    """A study with one complete session (P05, seating A), recorded once for the module by
    ``main()`` in this process (the first test records a fast session as a process)."""
    import contextlib
    import io

    from motorlab.cli.main import main

    study = tmp_path_factory.mktemp("recorded") / "study"
    err = io.StringIO()
    with (
        pytest.MonkeyPatch.context() as patch,
        contextlib.redirect_stdout(io.StringIO()),
        contextlib.redirect_stderr(err),
    ):
        patch.setenv("SDL_VIDEODRIVER", "dummy")  # what --headless sets, for the run in here
        patch.setattr(sys, "argv", ["motorlab", "run", str(SHORT), "-p", "P05", "-s", "A",
                                    "--device", "sim:phenomenological", "--data", str(study),
                                    "--blocks", "1", "--fast", "--headless"])  # fmt: skip
        try:
            main()
        except SystemExit as exc:
            assert exc.code in (0, None), err.getvalue()
    assert (study / "sub-P05" / "ses-A" / "session.json").is_file(), err.getvalue()
    return study


def complete_session(recorded: Path, study: Path) -> tuple[Path, dict]:
    """A copy of the ``recorded`` study at ``study``: its session folder and manifest."""
    shutil.copytree(recorded, study)
    session = study / "sub-P05" / "ses-A"
    return session, json.loads((session / "session.json").read_text())


def reopen(session: Path, manifest: dict) -> None:
    """Make the complete session look interrupted (resumable with trials still to check)."""
    (session / "session.json").write_text(json.dumps({**manifest, "status": "in_progress"}))


def test_resume_stops_on_a_missing_or_changed_trial_file(recorded, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # what --headless sets, for the runs in here
    study = tmp_path / "study"
    session, manifest = complete_session(recorded, study)
    second = session / manifest["trials"][1]["file"]
    kept = second.read_bytes()
    second.unlink()
    reopen(session, manifest)
    # refused before the session starts: in this process; the last resume is a real run
    code, _, err = run_short_here(study, "sim:phenomenological", "--fast", "--headless",
                                  "--resume", capsys=capsys)  # fmt: skip
    assert code == 2
    assert err.strip().splitlines() == [
        f"error: {second}: recorded trial 2 is missing (session.json lists it with its "
        "SHA-256); restore the file before resuming"
    ]
    assert json.loads((session / "session.json").read_text())["status"] == "in_progress"

    second.write_bytes(kept[:-1] + bytes([kept[-1] ^ 1]))  # one bit changed
    code, _, err = run_short_here(study, "sim:phenomenological", "--fast", "--headless",
                                  "--resume", capsys=capsys)  # fmt: skip
    assert code == 2 and str(second) in err and "changed since" in err
    assert json.loads((session / "session.json").read_text())["status"] == "in_progress"

    second.write_bytes(kept)  # restored: the resume goes through
    out = run_short(study, "sim:phenomenological", "--fast", "--headless", "--resume")
    assert out.returncode == 0, out.stderr
    assert json.loads((session / "session.json").read_text())["status"] == "complete"


def test_a_manifest_of_the_wrong_shape_is_one_line(recorded, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # what --headless sets, for the runs in here
    study = tmp_path / "study"
    session, manifest = complete_session(recorded, study)
    wrong = {
        "protocol": ({**manifest, "protocol": "short"}, "protocol: expected an object"),
        "trials": ({**manifest, "trials": {"1": "x"}}, "trials: expected a list"),
        "entry": ({**manifest, "trials": [{"run": 1}]}, "trials[0].kind: expected a string"),
        "schedule": ({**manifest, "schedule": {"seating": "A"}}, "schedule: expected the"),
        "format": ({"format": 3}, "expected a motorlab session manifest"),
    }
    for name, (content, message) in wrong.items():
        (session / "session.json").write_text(json.dumps(content))
        args = (study, "sim:phenomenological", "--fast", "--headless", "--resume")
        if name == "protocol":  # one as the user runs it, the others in this process
            out = run_short(*args)
            code, err = out.returncode, out.stderr
        else:
            code, _, err = run_short_here(*args, capsys=capsys)
        assert code == 2, (name, err)
        assert len(err.strip().splitlines()) == 1 and message in err, err


def test_a_second_run_or_resume_of_a_session_in_use_exits_at_once(tmp_path, capsys, monkeypatch):
    study = tmp_path / "study"
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MOTORLAB_UDP_TOKEN": "0x1234"}
    for name in ("SDL_VIDEODRIVER", "MOTORLAB_UDP_TOKEN"):
        monkeypatch.setenv(name, env[name])
    # The first run waits for a controller that is not there: it holds the session meanwhile.
    first = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "run", str(SHORT), "-p", "P05", "-s", "A",
         "--device", f"udp:127.0.0.1:{free_port()}", "--data", str(study), "--headless",
         "--connect-timeout", "60"],
        env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    lock = study / "sub-P05" / "ses-A" / ".session.lock"
    try:
        deadline = time.monotonic() + 60
        while not (lock.exists() and lock.read_text().strip()):
            assert time.monotonic() < deadline and first.poll() is None
            time.sleep(0.02)
        for extra in ((), ("--resume",), ("--force",)):
            # refused at the lock, before the session starts: in this process
            started = time.monotonic()
            code, _, err = run_short_here(study, "sim:adaptive", "--fast", "--headless", *extra,
                                          capsys=capsys)  # fmt: skip
            assert time.monotonic() - started < 20
            assert code == 2
            assert f"is being recorded by process {first.pid}" in err, err
        assert not (study / "sub-P05" / "ses-A" / "session.json").exists()
        assert not (study / "sub-P05" / ".replaced").exists()
    finally:
        first.send_signal(signal.SIGINT)  # Ctrl-C while it waits: exit 130, nothing written
        _, err = first.communicate(timeout=30)
    assert first.returncode == 130, err.decode()
    assert_nothing_left(study)
