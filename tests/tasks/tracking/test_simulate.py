"""Simulated tracking studies: resume after Ctrl-C, a study analysed with a damaged trial, the
refusals of simulate and analyze."""

from __future__ import annotations

import hashlib
import os
import signal

import pandas as pd
import pytest
from _cli import motorlab_in_process
from _protocols import short_tracking_protocol

from motorlab.errors import UsageError
from motorlab.recording import StudyLayout
from motorlab.session.signals import Interrupted
from motorlab.tasks import get_task


def _digests(study):
    return {f.path.name: hashlib.sha256(f.path.read_bytes()).hexdigest()
            for f in StudyLayout(study).iter_trial_files()}  # fmt: skip


def test_an_interrupted_simulation_resumes_to_the_files_of_a_straight_run(tmp_path):
    task = get_task("tracking")
    path = short_tracking_protocol(tmp_path)
    task.simulate_study(path, tmp_path / "straight", participants=2, seed=1)
    calls = []

    def progress(done, total):
        calls.append(done)
        if done == 7:  # the second participant's second trial: Ctrl-C
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(Interrupted):
        task.simulate_study(path, tmp_path / "resumed", participants=2, seed=1,
                            progress=progress)  # fmt: skip
    assert len(_digests(tmp_path / "resumed")) == 7
    task.simulate_study(path, tmp_path / "resumed", participants=2, seed=1, resume=True)
    assert _digests(tmp_path / "resumed") == _digests(tmp_path / "straight")
    truth = [pd.read_csv(tmp_path / s / "truth.csv") for s in ("straight", "resumed")]
    pd.testing.assert_frame_equal(*truth)


def test_a_mirror_is_not_simulated(tmp_path):
    with pytest.raises(UsageError, match="mirror plant"):
        get_task("tracking").simulate_study(short_tracking_protocol(tmp_path, "{kind: mirror}"),
                                            tmp_path / "s", participants=1)  # fmt: skip
    assert not (tmp_path / "s").exists()


def test_a_damaged_trial_is_a_problem_row_and_the_rest_is_analysed(tmp_path, capsys):
    # The study by the task's simulation, its analysis by the command's main(), both in this
    # process (test_chain.py runs both commands as processes).
    study = tmp_path / "study"
    get_task("tracking").simulate_study(
        short_tracking_protocol(tmp_path), study, participants=2, jobs=1
    )
    files = sorted(f.path for f in StudyLayout(study).iter_trial_files())
    files[3].write_bytes(files[3].read_bytes()[:500])  # cut short
    out = motorlab_in_process("analyze", study, "--out", tmp_path / "res", "--bootstrap", "5",
                              capsys=capsys)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "analysed 9 tracking trials of 2 participants" in out.stdout
    problems = pd.read_csv(tmp_path / "res" / "problems.csv")
    assert len(problems) == 1 and problems["file"].iloc[0].endswith(files[3].name)
    # a second analysis into the same folder is refused in one line, before any work
    again = motorlab_in_process("analyze", study, "--out", tmp_path / "res", capsys=capsys)
    assert again.returncode == 2 and len(again.stderr.strip().splitlines()) == 1


def test_options_the_task_lacks_are_refused_in_one_line(tmp_path, capsys):
    # Refused before anything is simulated: main() in this process.
    path = short_tracking_protocol(tmp_path)
    for args, words in ((("--seating", "S1"), "no seatings"),
                        (("--blocks", "2"), "no catch blocks")):  # fmt: skip
        out = motorlab_in_process("simulate", path, "-n", "1", "--out", tmp_path / "s", *args,
                                  capsys=capsys)  # fmt: skip
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2 and len(lines) == 1 and words in lines[0], out.stderr
    bad = tmp_path / "params.yaml"
    bad.write_text("delay_s: 5.0\n")
    args = ("simulate", path, "-n", "1", "--out", tmp_path / "s", "--params", bad)
    out = motorlab_in_process(*args, capsys=capsys)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "delay_s" in lines[0], out.stderr
    assert not (tmp_path / "s").exists()
