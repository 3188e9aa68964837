"""`motorlab analyze`, run as a user would (a subprocess of the console entry point); the
refusals after the first run ``main()`` in this process (the same code path, without an
interpreter's start-up and motorlab's import each)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process, one_line_error


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """Two participants in S1 of the shipped protocol, 2 catch blocks, and a learning session
    of 10 trials instead of 40 and up to 30 more (the catch trials are the shipped ones; the
    learning session is read by every analysis here and checked by tests/analysis)."""
    from _protocols import timed_protocol

    from motorlab.session.simulate import simulate_study

    folder = tmp_path_factory.mktemp("cli")
    protocol = timed_protocol(folder, 10, 20)
    out = folder / "study"
    simulate_study(protocol, out, participants=2, seatings=["S1"], blocks=2, seed=1, jobs=2)
    return out


def test_analyze_writes_every_table(study, tmp_path):
    out = tmp_path / "res"
    res = motorlab(
        "analyze", study, "--out", out, "--jobs", "2", "--estimator", "hilbert",
        "--bootstrap", "50", "--seed", "3", "--reference", "fn",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "analysed 20 of 20 catch trials" in res.stdout
    for name in ("trials", "fits", "anova", "pairwise", "learning", "sessions", "problems"):
        assert (out / f"{name}.csv").exists(), name
    fits = pd.read_csv(out / "fits.csv")
    assert set(fits["estimator"]) == {"hilbert"} and (fits["reference"] == "fn").all()
    info = json.loads((out / "analysis.json").read_text())
    assert info["options"]["bootstrap"] == 50 and info["options"]["jobs"] == 2


def test_not_a_study_exits_2_with_one_line(tmp_path):
    res = motorlab("analyze", tmp_path, "--out", tmp_path / "res")
    assert res.returncode == 2
    assert res.stderr.startswith("error: ") and "not a motorlab study" in res.stderr
    assert "Traceback" not in res.stderr


def test_bad_estimator_exits_2(study, tmp_path, capsys):
    res = motorlab_in_process(
        "analyze", study, "--out", tmp_path, "--estimator", "spectrogrm", capsys=capsys
    )
    assert res.returncode == 2 and "did you mean 'spectrogram'" in res.stderr


@pytest.mark.parametrize(
    ("flag", "value"),
    [("--gain", "fixed"), ("--block-trials", "4"), ("--onset-speed", "0.05")],
)
def test_a_reaching_option_on_a_resonance_study_is_refused_not_ignored(
    study, tmp_path, flag, value, capsys
):
    # Before: the three were accepted and silently ignored (exit 0).
    res = motorlab_in_process("analyze", study, "--out", tmp_path / "o", flag, value, capsys=capsys)
    line = one_line_error(res)
    assert line.startswith(f"error: {flag}: does not apply to a resonance study")
    assert "--estimator" in line and "--gain" not in line.split("(", 1)[1]
    assert not (tmp_path / "o").exists()


def test_a_second_analysis_into_a_full_folder_needs_force(study, tmp_path, capsys):
    out = tmp_path / "res"
    args = ("analyze", study, "--out", out, "--estimator", "hilbert", "--bootstrap", "0")
    # main() in this process, the three of them (the first test runs analyze as a process)
    assert motorlab_in_process(*args, "-j", "1", capsys=capsys).returncode == 0
    info = json.loads((out / "analysis.json").read_text())
    assert info["format"] == "motorlab-analysis/2" and info["task"] == "resonance"
    (out / "fits.csv").write_text("kept\n")
    # Before: the resonance analysis replaced the files silently (exit 0).
    line = one_line_error(motorlab_in_process(*args, "--reference", "fn", "-j", "1", capsys=capsys))
    assert f"--out {out}: exists and is not empty; --force replaces its files" in line
    assert (out / "fits.csv").read_text() == "kept\n"
    res = motorlab_in_process(*args, "--reference", "fn", "-j", "1", "--force", capsys=capsys)
    assert res.returncode == 0, res.stderr
    assert (pd.read_csv(out / "fits.csv")["reference"] == "fn").all()


def test_a_study_naming_an_unknown_task_is_refused_in_one_line(study, tmp_path, capsys):
    import shutil

    copy = tmp_path / "study"
    shutil.copytree(study, copy)
    for manifest in copy.glob("sub-*/ses-*/session.json"):
        data = json.loads(manifest.read_text())
        manifest.write_text(json.dumps({**data, "task": "hold"}))
    # Before: a manifest that was not a reaching one was read as resonance (exit 0).
    line = one_line_error(
        motorlab_in_process("analyze", copy, "--out", tmp_path / "o", capsys=capsys)
    )
    assert "task 'hold' is not installed; installed tasks: reaching, resonance, tracking" in line
    assert not (tmp_path / "o").exists()
