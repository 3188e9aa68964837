"""``motorlab simulate`` of a ``task: reaching`` protocol: the study it writes, and its behaviour.

The shipped reaching protocols are shortened (at most TRIALS trials per phase) so that a test
stays well under 20 s.  References: the learner's own :class:`ReachingLearner` for the truth
(an independent replay, same seed), :mod:`motorlab.tasks.reaching.engine` for the forces and cursors
(the formulas the protocol declares), the file's own bytes for the manifest's SHA-256.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab, motorlab_in_process
from _reaching import SHIPPED_REACHING
from ruamel.yaml import YAML

from motorlab.errors import DataExistsError, SessionError
from motorlab.recording import (
    StudyLayout,
    parse_trial_name,
    read_participants,
    read_trial,
)
from motorlab.session.signals import Interrupted
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.engine import channel_force, clamp_cursor, field_force, rotate_cursor
from motorlab.tasks.reaching.layout import LAYOUT, REACH_SAMPLE_DTYPE, ReachPhase, ReachState
from motorlab.tasks.reaching.learner import (
    ReachingLearner,
    exposure_perturbation,
    target_position_m,
)
from motorlab.tasks.reaching.schedule import compile_reaching_schedule
from motorlab.tasks.reaching.simulate import (
    MANIFEST_FORMAT,
    TRUTH_COLUMNS,
    plan_reaching_study,
    simulate_reaching_study,
)

TRIALS = 14
METADATA_KEYS = {
    "task", "participant", "session", "kind", "run", "phase", "phase_kind", "index_in_phase",
    "direction_deg", "start_m", "target_m", "perturbation", "rendered", "catch", "channel",
    "exposure_B_n_s_per_m", "exposure_angle_deg", "go_delay_s", "rate_hz", "device", "seed",
    "protocol", "protocol_sha256", "software_version",
}  # fmt: skip


def short_copy(source: Path, folder: Path, trials: int = TRIALS) -> Path:
    """``source`` with at most ``trials`` trials per phase (fixed catch positions kept inside)."""
    yaml = YAML(typ="safe", pure=True)
    data = yaml.load(source.read_text())
    for phase in data["phases"]:
        phase["trials"] = min(phase["trials"], trials)
        for catch in phase.get("catch", []):
            if "positions" in catch:
                catch["positions"] = sorted({min(p, phase["trials"]) for p in catch["positions"]})
    path = folder / f"short-{source.name}"
    with path.open("w") as fh:
        yaml.dump(data, fh)
    return path


@pytest.fixture(params=SHIPPED_REACHING, ids=lambda p: p.stem)
def shipped_short(request, tmp_path):
    return short_copy(request.param, tmp_path)


@pytest.fixture
def curl_short(tmp_path):
    return short_copy(
        Path(__file__).resolve().parents[2] / "protocols" / "reaching-curl-channel.yaml",
        tmp_path,
        6,
    )


def files_of(study: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every trial file of a study."""
    return {
        str(f.path.relative_to(study)): hashlib.sha256(f.path.read_bytes()).hexdigest()
        for f in StudyLayout(study).iter_trial_files()
    }


def test_each_shipped_protocol_simulates_to_a_study_that_reads_back(shipped_short, tmp_path):
    study = tmp_path / "study"
    protocol = load_protocol(shipped_short, task="reaching")
    results = simulate_reaching_study(shipped_short, study, participants=2, seed=3, jobs=1)
    assert [r.status for r in results] == ["complete", "complete"]
    with (study / "truth.csv").open(newline="") as fh:
        truth = list(csv.DictReader(fh))
    assert tuple(truth[0]) == TRUTH_COLUMNS
    assert set(read_participants(study / "participants.tsv")) == {"P01", "P02"}
    n_truth = 0
    for pid in ("P01", "P02"):
        plan = compile_reaching_schedule(protocol, pid, seed=3)
        manifest = json.loads((study / f"sub-{pid}" / "ses-reach" / "session.json").read_text())
        assert manifest["format"] == MANIFEST_FORMAT
        assert manifest["status"] == "complete"
        assert manifest["protocol"] == {"name": protocol.name, "sha256": protocol.sha256}
        assert (manifest["participant"], manifest["seed"]) == (pid, 3)
        assert len(manifest["trials"]) == len(plan.trials)
        # the schedule, once per session (not in every trial file)
        assert manifest["schedule"] == json.loads(json.dumps(plan.to_dict()))
        learner = ReachingLearner(
            participant=pid, seed=3, exposure=exposure_perturbation(plan.trials)
        )
        rows = [r for r in truth if r["participant"] == pid]
        assert [int(r["run"]) for r in rows] == list(range(1, len(plan.trials) + 1))
        n_truth += len(rows)
        for run, (trial, entry, row) in enumerate(
            zip(plan.trials, manifest["trials"], rows, strict=True), 1
        ):
            path = study / f"sub-{pid}" / "ses-reach" / entry["file"]
            assert parse_trial_name(entry["file"]) == (pid, "reach", run, "reach")
            assert hashlib.sha256(path.read_bytes()).hexdigest() == entry["sha256"]
            assert (entry["run"], entry["phase"], entry["index_in_phase"], entry["catch"]) == (
                run, trial.phase, trial.index_in_phase, trial.catch
            )  # fmt: skip
            record = read_trial(path)
            assert record.layout == LAYOUT and record.samples.dtype == REACH_SAMPLE_DTYPE
            assert record.n_ticks == entry["ticks"]
            meta = record.metadata
            assert set(meta) >= METADATA_KEYS
            assert (meta["participant"], meta["run"], meta["phase"], meta["catch"]) == (
                pid, run, trial.phase, trial.catch
            )  # fmt: skip
            assert set(record.attachments) == {"protocol.yaml"}
            assert [e["type"] for e in record.events] == ["start", "go", "end"]

            # The truth: an independent learner, same seed, same trials in order.
            start = np.zeros(2)
            target = target_position_m(trial.direction_deg, protocol.targets.distance_m, start)
            expected = learner.reach(
                trial, start_m=start, target_m=target, rate_hz=protocol.rates.haptic_hz
            )
            for key in ("x_fast", "x_slow", "x", "perturbation", "error"):
                assert float(row[key]) == getattr(expected, key), (run, key)
            assert row["phase"] == trial.phase and row["catch"] == (trial.catch or "")

            # Forces and cursor against the engine's formulas on the recorded motion.
            s = record.samples
            hand = np.column_stack([s["x_m"], s["y_m"]])
            vel = np.column_stack([s["vx_m_s"], s["vy_m_s"]])
            force = np.column_stack([s["force_x_n"], s["force_y_n"]])
            fieldf = np.column_stack([s["field_x_n"], s["field_y_n"]])
            cursor = np.column_stack([s["cursor_x_m"], s["cursor_y_m"]])
            assert np.array_equal(np.asarray(meta["target_m"]), target)
            if trial.rendered == "channel":
                ch = trial.channel
                want = channel_force(
                    hand, vel, start, target, ch.stiffness_n_per_m, ch.damping_n_s_per_m
                )
                assert meta["channel"] == {
                    "stiffness_n_per_m": ch.stiffness_n_per_m,
                    "damping_n_s_per_m": ch.damping_n_s_per_m,
                }
            elif trial.rendered == "curl":
                want = field_force(trial.perturbation.B_n_s_per_m, vel)
            else:
                want = np.zeros_like(vel)
            np.testing.assert_allclose(force, want, rtol=0, atol=1e-9)
            np.testing.assert_allclose(fieldf, want, rtol=0, atol=1e-9)
            if trial.rendered == "rotation":
                want_cursor = rotate_cursor(hand, start, np.radians(trial.perturbation.angle_deg))
            elif trial.rendered == "clamp":
                want_cursor = clamp_cursor(hand, start, target)
            else:
                want_cursor = hand
            np.testing.assert_allclose(cursor, want_cursor, rtol=0, atol=1e-12)

            # Timeline: hold at rest until the go cue, then the movement.
            go = next(e["t_s"] for e in record.events if e["type"] == "go")
            hold = s["t_s"] < go - 1e-9
            assert np.all(s["phase"][hold] == ReachPhase.HOLD)
            assert np.all(s["phase"][~hold] == ReachPhase.MOVEMENT)
            assert np.all(s["state"][hold] == ReachState.WAITING)
            assert np.all(hand[hold] == 0) and np.all(vel[hold] == 0)
    assert len(truth) == n_truth


def test_size_estimate_is_close_to_the_files(curl_short, tmp_path):
    study = tmp_path / "study"
    protocol = load_protocol(curl_short, task="reaching")
    planned = plan_reaching_study(protocol, participants=2, seed=0)
    simulate_reaching_study(curl_short, study, participants=2, jobs=1)
    written = sum(f.path.stat().st_size for f in StudyLayout(study).iter_trial_files())
    assert planned.trials == len(files_of(study))
    assert 0.8 < written / planned.bytes < 1.25, (written, planned.bytes)


def test_an_existing_study_is_refused_and_force_moves_it_aside(curl_short, tmp_path):
    study = tmp_path / "study"
    simulate_reaching_study(curl_short, study, participants=2, jobs=1)
    before = files_of(study)
    with pytest.raises(DataExistsError, match="already holds files"):
        simulate_reaching_study(curl_short, study, participants=2, jobs=1)
    assert files_of(study) == before
    simulate_reaching_study(curl_short, study, participants=2, seed=1, jobs=1, force=True)
    assert set(files_of(study)) == set(before) and files_of(study) != before
    aside = list((study / "sub-P01" / ".replaced").iterdir())
    assert len(aside) == 1 and (aside[0] / "session.json").exists()
    assert list((study / ".replaced").glob("truth-*.csv"))


def test_resume_after_ctrl_c_completes_only_the_missing_trials(curl_short, tmp_path):
    reference = tmp_path / "reference"
    simulate_reaching_study(curl_short, reference, participants=2, jobs=2)
    study = tmp_path / "study"

    def ctrl_c_after_5(done, total):
        if done == 5:
            os.kill(os.getpid(), signal.SIGINT)  # what the terminal sends; handled between trials

    with pytest.raises(Interrupted, match="0 of 2 sessions complete"):
        simulate_reaching_study(curl_short, study, participants=2, jobs=1, progress=ctrl_c_after_5)
    manifest = json.loads((study / "sub-P01" / "ses-reach" / "session.json").read_text())
    assert manifest["status"] == "interrupted" and len(manifest["trials"]) == 5
    assert not (study / "sub-P02").exists()
    kept = {p: p.stat().st_mtime_ns for p in (study / "sub-P01" / "ses-reach").glob("*.mcap")}
    with pytest.raises(DataExistsError):
        simulate_reaching_study(curl_short, study, participants=2, jobs=1)
    results = simulate_reaching_study(curl_short, study, participants=2, jobs=1, resume=True)
    assert [(r.status, r.trials) for r in results] == [("complete", 13), ("complete", 18)]
    assert {p: p.stat().st_mtime_ns for p in kept} == kept  # the finished trials untouched
    assert files_of(study) == files_of(reference)  # same bytes as an uninterrupted run (2 jobs)
    assert (study / "truth.csv").read_bytes() == (reference / "truth.csv").read_bytes()
    again = simulate_reaching_study(curl_short, study, participants=2, jobs=1, resume=True)
    assert [r.status for r in again] == ["skipped", "skipped"]
    assert files_of(study) == files_of(reference)
    with pytest.raises(SessionError, match="seed"):
        simulate_reaching_study(curl_short, study, participants=2, seed=9, resume=True)


def test_cli_simulates_a_reaching_protocol_and_inspect_reads_its_files(
    curl_short, tmp_path, capsys
):
    # main() in this process, with one worker (the command's own process simulates the shared
    # study of conftest.py, with two, and test_ctrl_c_on_the_command_line_exits_130_and_resume_
    # finishes runs it with one); inspect too (test_reach_recording.py runs it as a process on
    # reaching files).
    study = tmp_path / "study"
    args = ("simulate", curl_short, "-n", "2", "-o", study, "--seed", "2", "-j", "1")
    done = motorlab_in_process(*args, capsys=capsys)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert lines[0].startswith("simulating 2 sessions, ") and lines[0].endswith(f"into {study}")
    assert lines[-1] == f"truth: {study / 'truth.csv'}"
    first = study / "sub-P01" / "ses-reach" / "sub-P01_ses-reach_run-0001_reach.mcap"
    shown = motorlab_in_process("inspect", first, capsys=capsys)
    assert shown.returncode == 0, shown.stderr
    assert "task:        reaching" in shown.stdout and "kind: reach" in shown.stdout
    assert "participant: P01   session: reach   run: 1" in shown.stdout
    # refused before anything is written: main() in this process
    again = motorlab_in_process("simulate", curl_short, "-n", "2", "-o", study, capsys=capsys)
    assert again.returncode == 2
    assert again.stderr.count("\n") == 1 and "already holds files" in again.stderr


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--seating", "A"], "--seating: a reaching protocol has no seatings"),
        (["--blocks", "2"], "--blocks: a reaching protocol has no catch blocks"),
        (["--model", "adaptive"], "--model: a reaching protocol is simulated by the reaching"),
        (["--resume", "--force"], "--resume and --force exclude each other"),
        (["-n", "0"], "participants: expected at least 1"),
        (["--params", "PARAMS"], "unknown reaching parameter 'a_fats'; did you mean 'a_fast'?"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(curl_short, tmp_path, extra, message, capsys):
    # Refused before anything is simulated: main() in this process (the test above runs the
    # command).
    params = tmp_path / "params.yaml"
    params.write_text("a_fats: 0.9\n")
    extra = [str(params) if a == "PARAMS" else a for a in extra]
    args = ("simulate", curl_short, "-n", "1", "-o", tmp_path / "s", *extra)
    done = motorlab_in_process(*args, capsys=capsys)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stderr.count("\n") == 1 and message in done.stderr, done.stderr
    assert not (tmp_path / "s").exists()


def test_trial_names_of_reach_sessions_parse_and_resonance_names_parse_as_before():
    assert parse_trial_name("sub-P01_ses-reach_run-0012_reach.mcap") == (
        "P01",
        "reach",
        12,
        "reach",
    )
    assert parse_trial_name("sub-P01_ses-A_run-045_catch.mcap") == ("P01", "A", 45, "catch")
    assert parse_trial_name("sub-P01_ses-A_run-0045_learning.mcap") == ("P01", "A", 45, "learning")
    # a trial kind is any lower-case word its task declares (a lab's task has its own), but
    # never something else
    assert parse_trial_name("sub-P01_ses-A_run-0045_reaching.mcap") == ("P01", "A", 45, "reaching")
    assert parse_trial_name("sub-P01_ses-A_run-0045_Reach.mcap") is None
    assert parse_trial_name("sub-P01_ses-A_run-0045_re-ach.mcap") is None


def test_ctrl_c_on_the_command_line_exits_130_and_resume_finishes(tmp_path):
    import subprocess
    import sys
    import time

    protocol = short_copy(SHIPPED_REACHING[0], tmp_path, 30)
    study = tmp_path / "study"
    args = ["simulate", protocol, "-n", "2", "-o", study, "-j", "1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "motorlab.cli.main", *map(str, args)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
    )  # fmt: skip
    session = study / "sub-P01" / "ses-reach"
    deadline = time.monotonic() + 120
    while len(list(session.glob("*.mcap")) if session.exists() else []) < 3:
        assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read().decode()
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    err = err.decode()
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("simulate interrupted by SIGINT: 0 of 2")
    manifest = json.loads((session / "session.json").read_text())
    assert manifest["status"] == "interrupted"
    assert len(manifest["trials"]) == len(list(session.glob("*.mcap")))
    done = motorlab(*args, "--resume")
    assert done.returncode == 0, done.stderr
    statuses = [
        json.loads((study / f"sub-{p}" / "ses-reach" / "session.json").read_text())["status"]
        for p in ("P01", "P02")
    ]
    assert statuses == ["complete", "complete"]


def test_resume_adopts_a_trial_written_before_a_crash_and_refuses_a_changed_file(
    curl_short, tmp_path
):
    study = tmp_path / "study"
    simulate_reaching_study(curl_short, study, participants=1, jobs=1)
    reference = files_of(study)
    manifest_path = study / "sub-P01" / "ses-reach" / "session.json"
    manifest = json.loads(manifest_path.read_text())
    # A crash after the 4th file was linked into place, before the manifest listed it.
    manifest["trials"] = manifest["trials"][:3]
    manifest["status"] = "in_progress"
    manifest_path.write_text(json.dumps(manifest))
    for f in StudyLayout(study).iter_trial_files():
        if f.run > 4:
            f.path.unlink()
    simulate_reaching_study(curl_short, study, participants=1, jobs=1, resume=True)
    assert files_of(study) == reference
    assert json.loads(manifest_path.read_text())["status"] == "complete"

    manifest = json.loads(manifest_path.read_text())
    manifest["status"] = "interrupted"
    manifest_path.write_text(json.dumps(manifest))
    first = study / "sub-P01" / "ses-reach" / manifest["trials"][0]["file"]
    first.write_bytes(first.read_bytes()[:-1] + b"\0")
    with pytest.raises(SessionError, match="changed since it was recorded"):
        simulate_reaching_study(curl_short, study, participants=1, jobs=1, resume=True)
