"""Crash safety: ``motorlab run`` killed with SIGKILL at random moments, then resumed."""

from __future__ import annotations

import hashlib
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from motorlab.protocol import compile_schedule, load_protocol, seating_order
from motorlab.recording import StudyLayout, is_temp_name, read_trial

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
#: A quarter at any moment from launch, the rest mid-session.  Each kill costs a process start
#: (seconds of imports) and the resume after it; 8 seeded moments cover launch, mid-trial and
#: between trials as 12 did, at two thirds of the test's time.
KILLS = 8
BLOCKS = 2  # 40 learning + 2 catch blocks of 5 + 1 wash-out: about 1 s of work with --fast


def command(study: Path, participant: str, seating: str, *, resume: bool) -> list[str]:
    return [
        sys.executable, "-m", "motorlab.cli.main", "run", str(SHIPPED), "--participant",
        participant, "--seating", seating, "--device", "sim:phenomenological", "--data",
        str(study), "--fast", "--headless", "--blocks", str(BLOCKS),
        *(["--resume"] if resume else []),
    ]  # fmt: skip


def trial_hashes(study: Path) -> dict[str, str]:
    return {
        f.path.name: hashlib.sha256(f.path.read_bytes()).hexdigest()
        for f in StudyLayout(study).iter_trial_files()
    }


def count_trials(study: Path) -> int:
    return sum(1 for _ in StudyLayout(study).iter_trial_files())


def check_study(study: Path, before: dict[str, str]) -> dict[str, str]:
    now = trial_hashes(study)
    for name, digest in before.items():
        assert now.get(name) == digest, f"{name} changed or vanished after a kill and resume"
    runs = [(f.participant, f.seating, f.run) for f in StudyLayout(study).iter_trial_files()]
    assert len(runs) == len(set(runs)), "a run number was recorded twice"
    for f in StudyLayout(study).iter_trial_files():
        assert not is_temp_name(f.path.name)
    return now


def test_sigkill_at_random_moments_then_resume(tmp_path):
    rng = np.random.default_rng(20140905)  # the kill times are seeded: the test is repeatable
    protocol = load_protocol(SHIPPED)
    study = tmp_path / "study"
    kills = 0
    kills_mid_session = 0  # kills after the killed run had written at least one trial
    sessions = 0
    while kills < KILLS:
        sessions += 1
        participant = f"P{sessions:02d}"
        seating = seating_order(protocol, participant)[0]
        resume = False
        before: dict[str, str] = {}
        while True:
            proc = subprocess.Popen(
                command(study, participant, seating, resume=resume),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                cwd=ROOT,
            )
            # A quarter of the kills fall at any moment from launch (startup included); the
            # rest a random time after this run has recorded a trial, so that they land mid-
            # session however long the startup takes on a loaded machine.
            if rng.random() < 0.25:
                deadline = time.monotonic() + rng.uniform(0.0, 1.5)
            else:
                deadline = math.inf
                delay = rng.uniform(0.0, 0.5)
            while proc.poll() is None and time.monotonic() < deadline:
                if deadline == math.inf and count_trials(study) > len(before):
                    deadline = time.monotonic() + delay
                time.sleep(0.01)
            if proc.poll() is None and kills < KILLS:
                proc.send_signal(signal.SIGKILL)
                proc.wait()
                kills += 1
                kills_mid_session += count_trials(study) > len(before)
            else:
                _, err = proc.communicate(timeout=120)
                assert proc.returncode == 0, err.decode()
                before = check_study(study, before)
                break
            before = check_study(study, before)
            resume = True
        # the completed session: the compiled schedule, every run once, hashes in the manifest
        plan = compile_schedule(protocol, participant, seating, blocks=BLOCKS)
        session = StudyLayout(study).session_dir(participant, seating)
        manifest = json.loads((session / "session.json").read_text())
        assert manifest["status"] == "complete"
        assert manifest["schedule"] == json.loads(json.dumps(plan.to_dict()))
        runs = [t["run"] for t in manifest["trials"]]
        assert runs == list(range(1, len(runs) + 1))
        catch = [t for t in manifest["trials"] if t["kind"] != "learning"]
        assert [tuple(t["systems"]) for t in catch] == [tuple(c.systems) for c in plan.catch]
        for t in manifest["trials"]:
            path = session / t["file"]
            assert hashlib.sha256(path.read_bytes()).hexdigest() == t["sha256"]
        read_trial(session / manifest["trials"][-1]["file"])
    assert kills == KILLS
    print(f"{kills} kills ({kills_mid_session} mid-session) over {sessions} sessions")
    assert not list(StudyLayout(study).iter_temp_files())
    assert kills_mid_session >= KILLS // 2
