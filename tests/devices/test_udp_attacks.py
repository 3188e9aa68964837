"""``motorlab run`` over loopback with the reference controller, while a hostile local process
that knows the session token attacks the link.  Everything is a real process: the session, its
real-time loop, the controller; the attacker is a thread of this test on its own socket.

The spoofed states, the replayed byes and the second host attack one session in turn, one
trial each (:func:`in_turn`): each is checked on the trial it attacked, and on the session's
end, for the price of one session instead of three.

Every attack is bounded in time and ends by itself; every address is on 127.0.0.0/8 (the
"second host" is 127.0.0.2, which is loopback too); every port is ephemeral.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import math
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from _protocols import short_protocol

from motorlab.devices.udp import pack_bye, pack_command, pack_hello, pack_state
from motorlab.recording import StudyLayout, read_trial

from .realtime_peer import raised_priority
from .test_vendor_adapters import trials_written

ROOT = Path(__file__).resolve().parents[2]
NAN_CONTROLLER = Path(__file__).with_name("nan_controller.py")
FORGED_X_M = 0.0777  # a position the simulated hand never reports exactly
#: Trial files of the tiny protocol with --blocks 1: one learning trial, two catch trials.
KINDS = ["learning", "catch", "catch"]
SESSION_TIMEOUT_S = 240.0


def tiny_protocol(folder: Path) -> Path:
    """short.yaml with one learning trial: three 1 s trials per session (the catch at 0.5 s),
    and a lenient watchdog (0.25 s): these attacks load a small machine, and a missed deadline
    is not what they test."""
    return short_protocol(
        folder,
        ("  rates: {", "  safety: {watchdog_period_s: 0.25}\n  rates: {"),
        ("trials_first_day: 2", "trials_first_day: 1"),
        ("trials_later_days: 2", "trials_later_days: 1"),
        ("criterion: {window: 2, required: 2,", "criterion: {window: 1, required: 1,"),
        name="tiny.yaml",
    )


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Controller:
    """A controller process; its output is followed to learn the address of the host it serves."""

    def __init__(self, argv: list[str], env: dict) -> None:
        self.proc = subprocess.Popen(
            argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            preexec_fn=raised_priority,
        )  # fmt: skip
        self.lines: list[str] = []
        self.host: tuple[str, int] | None = None
        self.connected = threading.Event()
        self._reader = threading.Thread(target=self._follow, daemon=True)
        self._reader.start()

    def _follow(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)
            found = re.match(r"hello from ([\d.]+):(\d+): .*connected", line)
            if found and self.host is None:
                self.host = (found[1], int(found[2]))
                self.connected.set()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        self._reader.join(5)


@contextlib.contextmanager
def one_live_session_at_a_time():
    """Hold a machine-wide lock: under pytest-xdist two of these sessions at once would each
    spin a real-time loop on a small machine and starve the controllers into link losses."""
    with open(Path(tempfile.gettempdir()) / "motorlab-udp-attack-tests.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def run_session(tmp_path: Path, **kwargs):
    """:func:`_run_session`, one at a time."""
    with one_live_session_at_a_time():
        return _run_session(tmp_path, **kwargs)


def _run_session(tmp_path: Path, *, attack=None, controller_argv=None, force_log=None):
    """Run the tiny protocol over udp while ``attack(controller_address, host_address, stop)``
    runs in a thread; return (completed process, study folder, controller output)."""
    token = "0x5a5a0123456789ab"
    env = {**os.environ, "MOTORLAB_UDP_TOKEN": token}
    port = free_port()
    argv = controller_argv or [sys.executable, "-m", "motorlab.devices.udp_peer"]
    argv = [*argv, "--port", str(port), "--rate", "500"]
    if force_log is not None:
        argv += ["--force-log", str(force_log)]
    controller = Controller(argv, env)
    study = tmp_path / "study"
    session = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", "run", tiny_protocol(tmp_path), "-p", "P01",
         "-s", "A", "--device", f"udp:127.0.0.1:{port}", "--data", study, "--headless",
         "--blocks", "1", "--connect-timeout", "60"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    stop = threading.Event()
    attacker = None
    try:
        assert controller.connected.wait(90), "".join(controller.lines)
        if attack is not None:
            attacker = threading.Thread(
                target=attack, args=(("127.0.0.1", port), controller.host, stop), daemon=True
            )
            attacker.start()
        out, err = session.communicate(timeout=SESSION_TIMEOUT_S)
    finally:
        stop.set()
        if attacker is not None:
            attacker.join(30)
        if session.poll() is None:
            session.kill()
            session.communicate()
        controller.stop()
    done = subprocess.CompletedProcess(session.args, session.returncode, out, err)
    return done, study, "".join(controller.lines), token


def read_session(study: Path):
    manifest = json.loads((study / "sub-P01" / "ses-A" / "session.json").read_text())
    records = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files()]
    return manifest, records


def _stall(dropped: dict) -> bool:
    """A trial dropped because the machine stalled: no state came for the 50 ms link timeout
    (the controller process starved), or the loop itself missed its deadline (watchdog).  On a
    shared, loaded test machine either happens; the session reconnects and repeats the trial.
    Never a bye, never a safety trip."""
    reasons = [e.get("reason") for e in dropped["events"] if e["type"] == "link_lost"]
    if dropped["reason"] == "watchdog":
        return reasons in ([], ["no valid state packet"])
    return dropped["reason"] == "link_lost" and reasons == ["no valid state packet"]


def assert_complete_and_clean(done, study):
    """The session completed with every trial and no forged position recorded; no trial was
    dropped, except after a stall of the machine (never after a bye or a safety trip)."""
    manifest, records = read_session(study)
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert done.returncode == 0, (done.stderr, dropped)
    assert manifest["status"] == "complete"
    assert [r.metadata["kind"] for r in records] == KINDS
    assert all(_stall(e) for e in dropped), dropped
    for record in records:
        x = record.samples["x1_m"]
        assert np.all(np.isfinite(x)) and not np.any(x == FORGED_X_M)
        assert record.metadata["device_stats"]["link_lost"] is False
    return manifest, records


def bounded(stop: threading.Event, seconds: float):
    """Yield until ``stop`` is set or ``seconds`` have passed (the attack ends by itself)."""
    end = time.monotonic() + seconds
    while not stop.is_set() and time.monotonic() < end:
        yield


def _token(env_token: str) -> int:
    return int(env_token, 0)


TOKEN = _token("0x5a5a0123456789ab")


# -- the attacks --------------------------------------------------------------------------------


def spoof_states(controller, host, stop):
    """A local process with the token streams its own trajectory at motorlab, seq far ahead."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        seq = 2**62
        for _ in bounded(stop, 20.0):
            seq += 1
            s.sendto(pack_state(TOKEN, seq, 0.0, 0.0, FORGED_X_M, 0.0, 0.0, 0.0, 0.0, 0.0, 1,
                                0), host)  # fmt: skip
            time.sleep(0.002)


def replay_byes(controller, host, stop):
    """Byes with the token, to both sides: replayed (low seq) and far ahead."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        for _ in bounded(stop, 20.0):
            for seq in (1, 2, 3, 2**62):
                s.sendto(pack_bye(TOKEN, seq, 0.0), host)
                s.sendto(pack_bye(TOKEN, seq, 0.0), controller)
            time.sleep(0.01)


def second_host(controller, host, stop):
    """Another host (127.0.0.2) says hello to the controller, then commands 1e6 N."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.2", 0))
        seq = 0
        for _ in bounded(stop, 20.0):
            seq += 1
            s.sendto(pack_hello(TOKEN, seq, 0.0, 500.0, 1.0), controller)
            for _ in range(5):
                seq += 1
                s.sendto(pack_command(TOKEN, seq, 0.0, 1e6, 0.0, 0, 0), controller)
            time.sleep(0.01)


FLOOD_RATE = 20_000  # packets per second
FLOOD_S = 4.0
FLOOD_PACKET = pack_state(TOKEN ^ 1, 2**62, 0.0, 0.0, FORGED_X_M, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0)
flood_sent: list[int] = []


def buffer_packets() -> int:
    """How many flood packets a fresh UDP socket's receive buffer holds, at most (by bytes)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        return s.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) // len(FLOOD_PACKET)


def flood(controller, host, stop):
    """Wrong-token state packets at motorlab's socket, up to 20 000 per second for 4 s (a
    loaded machine sends fewer)."""
    packet = FLOOD_PACKET
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        start = time.monotonic()
        sent = 0
        for _ in bounded(stop, FLOOD_S):
            due = int((time.monotonic() - start) * FLOOD_RATE)
            while sent < due:
                s.sendto(packet, host)
                sent += 1
            time.sleep(0.0005)
        flood_sent.append(sent)


def in_turn(study: Path, phases: list[dict], *attacks):
    """One attack after the other, each until the session has written one more trial file (the
    last until the session ends): the k-th attack is on the k-th trial recorded, and on any
    trial the machine's stalls dropped before it.  ``phases`` gets, per attack, its name and
    the trial files written when it ended."""

    def attack(controller, host, stop):
        for k, one in enumerate(attacks, 1):
            phase = threading.Event()

            def until_written(k=k, phase=phase):
                while not stop.is_set() and (k == len(attacks) or trials_written(study) < k):
                    time.sleep(0.01)
                phase.set()

            watcher = threading.Thread(target=until_written, daemon=True)
            watcher.start()
            while not phase.is_set():  # an attack bounded in time runs again until its trial ends
                one(controller, host, phase)
            watcher.join()
            phases.append({"attack": one.__name__, "written": trials_written(study)})

    return attack


# -- the tests ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def attacked_in_turn(tmp_path_factory):
    """One session attacked by :func:`spoof_states` in its first recorded trial,
    :func:`replay_byes` in its second and :func:`second_host` in its third: (completed process,
    study, controller output, force log, phases)."""
    tmp_path = tmp_path_factory.mktemp("attacked-in-turn")
    force_log = tmp_path / "force.csv"
    phases: list[dict] = []
    attack = in_turn(tmp_path / "study", phases, spoof_states, replay_byes, second_host)
    done, study, log, _ = run_session(tmp_path, attack=attack, force_log=force_log)
    return done, study, log, force_log, phases


#: The attacks of :func:`attacked_in_turn`, in their order: the k-th is on run k.
IN_TURN = ("spoof_states", "replay_byes", "second_host")


def attacked_trial(attacked, name: str):
    """The record of the run ``name`` attacked, checked as :func:`assert_complete_and_clean`
    checks a whole session: written while the attack ran, no forged position in it, the link
    never lost, and no try of it dropped but by a stall of the machine.  Each attack is judged
    on its own run: one that breaks the session fails its own test (and those of the attacks
    it kept from their runs), not the ones before it."""
    done, study, _, _, phases = attacked
    manifest, records = read_session(study)
    k = IN_TURN.index(name)
    assert [p["attack"] for p in phases] == list(IN_TURN), phases
    # the attack ran until its run was written (the last one until the session ended)
    assert phases[k]["written"] >= k + 1 and len(records) > k, (phases, done.stderr)
    record = records[k]
    assert record.metadata["run"] == k + 1 and record.metadata["kind"] == KINDS[k]
    tries = [e for e in manifest["events"] if e["type"] == "trial_dropped" and e["run"] == k + 1]
    assert all(_stall(e) for e in tries), tries
    x = record.samples["x1_m"]
    assert np.all(np.isfinite(x)) and not np.any(x == FORGED_X_M)
    assert record.metadata["device_stats"]["link_lost"] is False
    return record


def test_spoofed_states_from_another_source_are_never_recorded(attacked_in_turn):
    # before: the forged x = 0.0777 with seq 2**62 was the hand, the real packets "stale"
    attacked_trial(attacked_in_turn, "spoof_states")


def test_replayed_byes_end_nothing(attacked_in_turn):
    # before: one bye from anywhere declared the link lost and dropped the trial
    attacked_trial(attacked_in_turn, "replay_byes")
    log = attacked_in_turn[2]
    assert log.count("bye from host") == 1  # motorlab's own bye, at the end


def test_a_second_host_never_takes_the_controller_over(attacked_in_turn):
    attacked_trial(attacked_in_turn, "second_host")
    done, study, log, force_log, _ = attacked_in_turn
    assert_complete_and_clean(done, study)  # the last attack: the session's end is its run's
    assert "127.0.0.2" in log and "refused" in log
    with open(force_log, newline="") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    assert len(rows) > 1000  # 500 Hz for the whole session (three 1 s trials and the pauses)
    commanded = [r["fx_cmd_n"] for r in rows]
    rendered = [math.hypot(r["fx_n"], r["fy_n"]) for r in rows]
    # before: the intruder's hello took the handle over and 1e6 N was rendered
    assert 1e6 not in commanded and max(rendered) <= 10.0


def test_a_wrong_token_flood_does_not_abort_the_session(tmp_path):
    flood_sent.clear()
    done, study, _, _ = run_session(tmp_path, attack=flood)
    _, records = assert_complete_and_clean(done, study)
    # The flood was real: more packets than motorlab's receive buffer could hold twice over
    # (before: a rate of 0.75 x 20 000 per second, which a loaded machine's thread misses).
    assert flood_sent and flood_sent[0] > 2 * buffer_packets(), flood_sent
    # The socket is connected to the controller: the kernel dropped the flood before it was
    # queued, so motorlab never even counted it (before: tens of thousands of "token" drops).
    assert sum(r.metadata["device_stats"]["dropped_token"] for r in records) == 0


def test_a_nan_state_trips_the_guard_drops_the_trial_and_the_session_goes_on(tmp_path):
    # The controller glitches in every trial until the manifest records the safety drop: a
    # glitch that lands in a trial the loaded machine has already lost (the controller starved
    # past the 50 ms link timeout) is never read, and used to leave no safety drop at all.
    manifest_path = tmp_path / "study" / "sub-P01" / "ses-A" / "session.json"
    controller = [sys.executable, str(NAN_CONTROLLER), "--nan-after", "0.5",
                  "--manifest", str(manifest_path)]  # fmt: skip
    done, study, _, _ = run_session(tmp_path, controller_argv=controller)
    assert done.returncode == 0, done.stderr
    manifest, records = read_session(study)
    dropped = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    # the learning trial is dropped once by the safety guard (a non-finite hand state); any
    # other drop is a stall of the machine ...
    tripped = [e for e in dropped if not _stall(e)]
    assert [(e["kind"], e["reason"]) for e in tripped] == [("learning", "safety")], dropped
    assert any(ev["type"] == "safety" or "finite" in json.dumps(ev) for ev in tripped[0]["events"])
    # ... and run again after the pause: the session completes with every trial, all finite
    assert manifest["status"] == "complete"
    assert [r.metadata["kind"] for r in records] == KINDS
    assert all(np.all(np.isfinite(r.samples["x1_m"])) for r in records)
    assert "dropped (safety)" in done.stdout
