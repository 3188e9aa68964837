"""A crash between a trial file's link and the manifest's rewrite, for every task.

Each trial is written file first (linked into place complete), then the manifest listing it.
A process killed between the two leaves the next run's file on disk and unlisted; ``--resume``
must adopt it (its entry rebuilt from the file's own metadata, marked ``adopted_after_crash``)
and continue with the run after it, never refuse to overwrite it.  The same test code runs
for the resonance task (a simulated participant) and the reaching task (the reference udp
controller's reaching hand, or the mouse in this process); only how a session is started
differs, in the :class:`Resonance` and :class:`Reaching` drivers.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from _protocols import short_protocol
from _reaching import live_protocol
from devices.realtime_peer import aborted_by_a_loaded_machine, raised_priority

from motorlab.recording import StudyLayout, is_temp_name, read_trial, sha256_file

from ..cli.test_run_cli import free_port

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"  # 7 trials of 2 s
CURL = ROOT / "protocols" / "reaching-curl-channel.yaml"
ROTATION = ROOT / "protocols" / "reaching-rotation.yaml"
KILL_AFTER = 3  # trials recorded when the live session is killed
TOKEN = "0x00c0ffee87654321"


class Resonance:
    """A resonance seating of ``short.yaml``, run by a simulated participant."""

    name = "resonance"

    def session_dir(self, study: Path) -> Path:
        return StudyLayout(study).session_dir("P01", "A")

    # -- live, as a user runs it ------------------------------------------------------------

    def protocol(self, tmp_path: Path) -> Path:
        # 1 s trials: what is adopted after the kill does not depend on a trial's length
        return short_protocol(tmp_path)

    @contextlib.contextmanager
    def device(self):
        yield "sim:phenomenological"  # paced in real time (no --fast): 1 s a trial

    def command(self, protocol: Path, study: Path, device: str, *, resume: bool) -> list[str]:
        return ["run", str(protocol), "-p", "P01", "-s", "A", "--device", device, "--data",
                str(study), "--headless", "--blocks", "2", *(["--resume"] if resume else [])]  # fmt: skip

    # -- in this process -----------------------------------------------------------------------

    def record(self, study: Path, tmp_path: Path, monkeypatch, *, stop_after=None, resume=False):
        from motorlab.devices.registry import open_device
        from motorlab.protocol import compile_schedule, load_protocol
        from motorlab.session.seating import SeatingRecorder
        from motorlab.session.simulate import run_session

        protocol = load_protocol(SHORT)
        plan = compile_schedule(protocol, "P01", "A", blocks=2)
        device = open_device("sim:phenomenological", participant="P01", seed=1)

        class Stop(Exception):
            pass

        def on_trial(machine, data):
            if stop_after is not None and len(machine.completed) >= stop_after:
                raise Stop

        with SeatingRecorder.open(study, protocol, plan, device="sim:phenomenological",
                                  resume=resume) as recorder:  # fmt: skip
            with contextlib.suppress(Stop):
                run_session(protocol, recorder, device, device_name="sim:phenomenological",
                            on_trial=on_trial)  # fmt: skip
        device.close()


class Reaching:
    """A reaching session: live over udp (the reference controller's reaching hand) on a
    short curl protocol, or in this process with the mouse on a short rotation protocol."""

    name = "reaching"

    def session_dir(self, study: Path) -> Path:
        return StudyLayout(study).session_dir("P01", "reach")

    # -- live, as a user runs it ------------------------------------------------------------

    def protocol(self, tmp_path: Path) -> Path:
        # 2 null and 4 curl reaches, no channels; the time-out outlasts what is left of the
        # peer hand's rest after a go cue, so its reach falls inside every trial.
        timing = {"hold_s": 0.2, "go_delay_s": 0.1, "max_movement_s": 1.5, "too_fast_s": 0.35,
                  "too_slow_s": 0.6}  # fmt: skip
        return live_protocol(CURL, tmp_path, [2, 4], timing=timing, catch={0: [], 1: []})

    @contextlib.contextmanager
    def device(self):
        # A fresh controller for each run: the reference peer serves one host until it says
        # bye, and a killed session never says it.
        port = free_port()
        peer = subprocess.Popen(
            [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate",
             "1000", "--quiet", "--reach", "0.1"],
            env={**os.environ, "MOTORLAB_UDP_TOKEN": TOKEN},
            preexec_fn=raised_priority,  # a controller keeps its rate, whatever the host's load
        )  # fmt: skip
        try:
            yield f"udp:127.0.0.1:{port}"
        finally:
            peer.kill()
            peer.wait()

    def command(self, protocol: Path, study: Path, device: str, *, resume: bool) -> list[str]:
        return ["run", str(protocol), "-p", "P01", "--device", device, "--data", str(study),
                "--headless", "--device-damping", "60", *(["--resume"] if resume else [])]  # fmt: skip

    # -- in this process -----------------------------------------------------------------------

    def record(self, study: Path, tmp_path: Path, monkeypatch, *, stop_after=None, resume=False):
        from motorlab.session.signals import Interrupted

        from .test_live_reaching import counter_rotated, mouse_session, quick

        path = quick(ROTATION, tmp_path, [2, 3], max_movement_s=0.6)
        assert study == tmp_path / "study"  # where mouse_session records
        try:
            mouse_session(tmp_path, monkeypatch, path, counter_rotated, resume=resume,
                          stop_after=stop_after)  # fmt: skip
        except Interrupted:
            assert stop_after is not None


TASKS = [Resonance(), Reaching()]


def listed(session: Path) -> dict:
    return json.loads((session / "session.json").read_text())


def trial_files(session: Path) -> dict[str, str]:
    """Every trial file of the session (listed or not): name -> SHA-256."""
    return {
        f.path.name: sha256_file(f.path)
        for f in StudyLayout(session.parent.parent).iter_trial_files()
        if f.path.parent == session
    }


def lose_last_entry(session: Path) -> dict:
    """What a kill between the last file's link and the manifest's rewrite leaves: the file,
    unlisted.  Returns the lost entry."""
    manifest = listed(session)
    lost = manifest["trials"].pop()
    (session / "session.json").write_text(json.dumps(manifest))
    return lost


def check_adopted(session: Path, before: dict[str, str], lost_file: str) -> None:
    """The resumed session: complete, every run once and in order, every file listed with
    its hash, the files from before the crash unchanged, the lost one adopted."""
    manifest = listed(session)
    assert manifest["status"] == "complete"
    runs = [t["run"] for t in manifest["trials"]]
    assert runs == list(range(1, len(runs) + 1))
    after = trial_files(session)
    assert sorted(after) == sorted(t["file"] for t in manifest["trials"])
    for t in manifest["trials"]:
        assert after[t["file"]] == t["sha256"]
    assert {name: after.get(name) for name in before} == before
    (entry,) = [t for t in manifest["trials"] if t.get("adopted_after_crash")]
    assert entry["file"] == lost_file
    assert [e["file"] for e in manifest["events"] if e["type"] == "adopted"] == [lost_file]
    assert len(after) > len(before)  # the session went on after the adopted trial
    assert not [p for p in session.iterdir() if is_temp_name(p.name)]
    read_trial(session / manifest["trials"][-1]["file"])


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_a_trial_file_the_manifest_lost_is_adopted_on_resume(task, tmp_path, monkeypatch):
    study = tmp_path / "study"
    task.record(study, tmp_path, monkeypatch, stop_after=KILL_AFTER)
    session = task.session_dir(study)
    lost = lose_last_entry(session)
    before = trial_files(session)
    assert lost["file"] in before and len(before) == KILL_AFTER
    task.record(study, tmp_path, monkeypatch, resume=True)
    check_adopted(session, before, lost["file"])


def _launch(task, protocol: Path, study: Path, device: str, *, resume: bool):
    env = {**os.environ, "MOTORLAB_UDP_TOKEN": TOKEN, "SDL_VIDEODRIVER": "dummy"}
    return subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main",
         *task.command(protocol, study, device, resume=resume)],
        cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip


#: An unattended session that drops three attempts in a row for a link loss or a missed
#: deadline stops as "aborted" (exit 1): a loaded machine can make it so (the reaching case
#: did, before a third trial was recorded, at load 9).  That session is resumable, so the test
#: resumes it, at most this many times.
ABORTED_RESUMES = 3


def _run_until(task, protocol: Path, study: Path, session: Path, *, resume: bool, kill: bool):
    """Run the session (``--resume`` if asked) and resume it after each unattended abort;
    with ``kill``, SIGKILL it once it has :data:`KILL_AFTER` trial files, else let it complete."""
    for _ in range(ABORTED_RESUMES + 1):
        with task.device() as device:
            proc = _launch(task, protocol, study, device, resume=resume)
            try:
                deadline = time.monotonic() + 300  # a bound on a loaded machine, not a check
                while (
                    kill
                    and proc.poll() is None
                    and (not session.is_dir() or len(trial_files(session)) < KILL_AFTER)
                ):
                    assert time.monotonic() < deadline, "the session recorded too few trials"
                    time.sleep(0.01)
                if kill and proc.poll() is None:
                    proc.send_signal(signal.SIGKILL)
                    proc.wait()
                    assert proc.returncode == -signal.SIGKILL
                    return
                _, err = proc.communicate(timeout=300)
            finally:
                proc.kill()
                proc.wait()
        err = err.decode()
        if proc.returncode == 0 and not kill:
            return
        # Only an abort a loaded machine causes is resumed: any other stop fails the test.
        assert proc.returncode == 1 and aborted_by_a_loaded_machine(err), (proc.returncode, err)
        resume = True
    raise AssertionError(f"the session aborted {ABORTED_RESUMES + 1} times in a row: {err}")


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_a_live_session_killed_after_some_trials_resumes_and_adopts(task, tmp_path):
    study = tmp_path / "study"
    protocol = task.protocol(tmp_path)
    session = task.session_dir(study)
    _run_until(task, protocol, study, session, resume=False, kill=True)
    # The kill fell after the trial's manifest rewrite, or (rarely) between its link and the
    # rewrite; the second is the case under test, so make it so in the first.
    names = trial_files(session)
    unlisted = set(names) - {t["file"] for t in listed(session)["trials"]}
    if not unlisted:
        unlisted = {lose_last_entry(session)["file"]}
    (lost,) = unlisted
    before = trial_files(session)
    _run_until(task, protocol, study, session, resume=True, kill=False)
    check_adopted(session, before, lost)
