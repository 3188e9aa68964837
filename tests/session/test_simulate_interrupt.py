"""Ctrl-C during ``motorlab simulate``, then ``simulate --resume``."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from _cli import motorlab, motorlab_in_process

from motorlab.recording import StudyLayout, read_participants

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
PARTICIPANTS = 8


def statuses(study: Path) -> dict[tuple[str, str], str]:
    out = {}
    for session in StudyLayout(study).find_sessions():
        if session.manifest_path.exists():
            try:
                manifest = json.loads(session.manifest_path.read_text())
            except ValueError:  # being replaced this very moment
                continue
            out[(session.participant, session.seating)] = manifest["status"]
    return out


def snapshot(folder: Path) -> dict[str, tuple[bytes, int]]:
    """Every file of a session folder: its bytes and its modification time (ns)."""
    return {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in folder.iterdir()}


def test_ctrl_c_during_simulate_then_resume_completes_only_the_missing_sessions(tmp_path, capsys):
    study = tmp_path / "study"
    args = ["simulate", SHORT, "-n", PARTICIPANTS, "-o", study, "--jobs", "2", "--seed", "4"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", *map(str, args)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while list(statuses(study).values()).count("complete") < 2:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read().decode()
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)  # the terminal's Ctrl-C: the command and its workers
    _, err = proc.communicate(timeout=60)
    err = err.decode()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("simulate interrupted by SIGINT: ")
    assert lines[0].endswith(f"of {PARTICIPANTS} sessions complete; finish with the same "
                             "command and --resume")  # fmt: skip

    on_disk = statuses(study)
    complete = {k for k, v in on_disk.items() if v == "complete"}
    assert 2 <= len(complete) < PARTICIPANTS
    assert set(on_disk.values()) <= {"complete", "interrupted"}
    assert f"{len(complete)} of {PARTICIPANTS}" in lines[0]
    # participants.tsv lists exactly the participants with a session on disk
    assert set(read_participants(study / "participants.tsv")) == {p for p, _ in on_disk}
    layout = StudyLayout(study)
    kept = {k: snapshot(layout.session_dir(*k)) for k in complete}

    again = motorlab(*args, "--resume")
    assert again.returncode == 0, again.stderr
    assert f"{len(complete)} sessions already complete were kept" in again.stdout
    final = statuses(study)
    assert len(final) == PARTICIPANTS and set(final.values()) == {"complete"}
    for key, files in kept.items():  # the finished sessions were not touched
        assert snapshot(layout.session_dir(*key)) == files
    assert len(read_participants(study / "participants.tsv")) == PARTICIPANTS
    # truth.csv: one row per recorded trial of every session, each once
    with (study / "truth.csv").open() as fh:
        truth = [(r["participant"], r["seating"], int(r["run"])) for r in csv.DictReader(fh)]
    recorded = [
        (s.participant, s.seating, t["run"])
        for s in layout.find_sessions()
        for t in json.loads(s.manifest_path.read_text())["trials"]
    ]
    assert sorted(truth) == sorted(recorded) and len(set(truth)) == len(truth)

    # without --resume an existing study is still refused (main() in this process: a refusal)
    refused = motorlab_in_process(*args, capsys=capsys)
    assert refused.returncode == 2 and "already exists" in refused.stderr
