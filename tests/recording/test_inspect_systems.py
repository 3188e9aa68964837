"""`motorlab inspect` names the systems of a trial, the catch system of a catch trial."""

from __future__ import annotations

from typer.testing import CliRunner

from motorlab.cli.main import app
from motorlab.recording import read_trial, summarize_trial
from motorlab.tasks.registry import task_for_schema


def test_inspect_names_the_catch_system_and_the_switch(golden_module):
    path = golden_module.HERE / "catch.mcap"
    meta = read_trial(path).metadata  # make_golden.py: low-nominal, then high-nominal at 0.4 s
    first, catch = (s["label"] for s in meta["systems"])
    result = CliRunner().invoke(app, ["inspect", str(path)])
    assert result.exit_code == 0, result.output
    line = f"catch system {catch} (from {first} at {meta['switch_time_s']:g} s)"
    assert f"systems:     {line}" in result.output
    summary = summarize_trial(path)
    assert summary.systems == [first, catch] and summary.switch_time_s == 0.4


def test_inspect_of_a_learning_trial_names_its_one_system(golden_module):
    summary = summarize_trial(golden_module.HERE / "learning.mcap", find_task=task_for_schema)
    assert summary.systems == ["low-nominal"] and summary.switch_time_s is None
    assert summary.task == "resonance"
    assert "systems:     low-nominal\n" in summary.to_text() + "\n"
