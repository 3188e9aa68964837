"""The one results writer, the stamp every task's analysis.json carries, and the task a study's
manifests name (:mod:`motorlab.analysis.results`, :func:`motorlab.analysis.study.study_task`).

No reference numbers here: these are the contracts of files the project writes and reads.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pytest

from motorlab.analysis.results import (
    ANALYSIS_FORMAT,
    HEADER_KEYS,
    check_results_folder,
    results_header,
    write_results_folder,
)
from motorlab.analysis.study import scan_study, study_task
from motorlab.errors import AnalysisError, DataExistsError

RECORD = {
    "software_version": "0",
    "created_utc": "2026-01-01 00:00:00",
    "study": "study",
    "options": {"seed": 0},
    "protocol": {"name": "p", "sha256": "0" * 64},
    "counts": {"problems": 0, "ratio": float("nan")},
}


def _tables() -> dict:
    return {"trials": pd.DataFrame({"a": [1.5, 2.0]}), "problems": pd.DataFrame(columns=["file"])}


def test_written_record_is_stamped_and_read_back_by_the_header_reader(tmp_path):
    out = tmp_path / "res"
    written = write_results_folder(out, _tables(), {**RECORD, "format": "x"}, task="hold")
    assert set(written) == {"trials", "problems", "analysis"}
    data = json.loads((out / "analysis.json").read_text())
    assert list(data)[:2] == ["format", "task"]  # the stamp first, never the task's own
    assert data["format"] == ANALYSIS_FORMAT and data["task"] == "hold"
    assert data["counts"]["ratio"] is None  # NaN written as null
    header = results_header(out)
    assert header.task == "hold" and header.format == ANALYSIS_FORMAT
    assert pd.read_csv(out / "trials.csv")["a"].tolist() == [1.5, 2.0]


def test_one_overwrite_rule_a_non_empty_folder_needs_force(tmp_path):
    out = tmp_path / "res"
    write_results_folder(out, _tables(), RECORD, task="hold")
    before = (out / "trials.csv").read_bytes()
    with pytest.raises(DataExistsError, match="exists and is not empty; force=True"):
        write_results_folder(out, {"trials": pd.DataFrame({"a": [9]})}, RECORD, task="hold")
    assert (out / "trials.csv").read_bytes() == before
    write_results_folder(out, {"trials": pd.DataFrame({"a": [9]})}, RECORD, force=True)
    assert pd.read_csv(out / "trials.csv")["a"].tolist() == [9]
    # An empty folder is not refused; a file is never a results folder.
    (tmp_path / "empty").mkdir()
    assert check_results_folder(tmp_path / "empty") == tmp_path / "empty"
    (tmp_path / "file").write_text("x")
    with pytest.raises(AnalysisError, match="expected a folder, found a file"):
        check_results_folder(tmp_path / "file", force=True)


def _record(folder: Path, data) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "analysis.json").write_text(json.dumps(data))
    return folder


def test_header_reader_accepts_the_records_of_every_version_that_loads(tmp_path):
    # A resonance record from before records named their task: its own reader checks it.
    old = results_header(_record(tmp_path / "a", {"format": ANALYSIS_FORMAT}))
    assert old.task is None and old.format == ANALYSIS_FORMAT
    # A reaching record from before the stamp: it named its task and nothing else.
    legacy = results_header(_record(tmp_path / "b", {"task": "reaching", "problems": 0}))
    assert legacy.task == "reaching" and legacy.format is None


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"format": "motorlab-analysis/1", "task": "resonance"}, "expected format"),
        ({"settings": {}}, "expected format 'motorlab-analysis/2', found None"),
        ([1, 2], "expected a JSON object, found list"),
        ({"format": ANALYSIS_FORMAT, "task": "x", **dict.fromkeys(HEADER_KEYS, "")}, "should be"),
        ({"format": ANALYSIS_FORMAT, "task": "x"}, "expected key 'software_version'"),
    ],
)
def test_header_reader_refuses_what_is_not_a_record_in_one_line(tmp_path, data, message):
    folder = _record(tmp_path / "r", data)
    with pytest.raises(AnalysisError, match=message) as info:
        results_header(folder)
    assert str(folder / "analysis.json") in str(info.value)
    assert "\n" not in str(info.value)


def test_header_reader_refuses_a_missing_or_broken_file(tmp_path):
    with pytest.raises(AnalysisError, match="found no such folder"):
        results_header(tmp_path / "nope")
    with pytest.raises(AnalysisError, match="it is missing"):
        results_header(tmp_path)
    (tmp_path / "analysis.json").write_text("{" * 100_000)  # hostile: deep nesting
    with pytest.raises(AnalysisError, match="not valid JSON"):
        results_header(tmp_path)
    (tmp_path / "analysis.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(AnalysisError, match="cannot be read"):
        results_header(tmp_path)


# ------------------------------------------------------------------ the task of a study


def _session(root: Path, participant: str, manifest) -> Path:
    folder = root / f"sub-{participant}" / "ses-a"
    folder.mkdir(parents=True)
    text = manifest if isinstance(manifest, str) else json.dumps(manifest)
    (folder / "session.json").write_text(text)
    (folder / f"sub-{participant}_ses-a_run-0001_reach.mcap").write_bytes(b"")
    return folder


def _manifest(task=None) -> dict:
    return {
        "format": "m/1",
        "protocol": {"name": "p", "sha256": "0" * 64},
        "trials": [],
        **({} if task is None else {"task": task}),
    }


def test_the_task_of_a_study_is_the_one_its_manifests_name(tmp_path):
    _session(tmp_path, "P01", _manifest("hold"))
    _session(tmp_path, "P02", _manifest("hold"))
    assert study_task(tmp_path) == "hold"
    assert scan_study(tmp_path).task == "hold"
    # A manifest naming none is the default's, which the caller chooses (the registry's).
    _session(tmp_path / "x", "P01", _manifest())
    assert study_task(tmp_path / "x") is None
    assert study_task(tmp_path / "x", default_task="d") == "d"
    assert scan_study(tmp_path / "x", default_task="d").task == "d"


def test_mixed_tasks_are_refused_in_one_line_naming_them(tmp_path):
    _session(tmp_path, "P01", _manifest("hold"))
    _session(tmp_path, "P02", _manifest())
    for call in (study_task, scan_study):
        with pytest.raises(AnalysisError, match="mixed tasks") as info:
            call(tmp_path, default_task="resonance")
        text = str(info.value)
        assert "hold (sub-P01/ses-a)" in text and "resonance (sub-P02/ses-a)" in text
        assert "\n" not in text


def test_hostile_task_values_are_passed_on_for_the_registry_to_refuse(tmp_path):
    _session(tmp_path, "P01", _manifest(["a", {"b": 1}]))
    assert study_task(tmp_path) == "['a', {'b': 1}]"
    _session(tmp_path / "y", "P01", _manifest("x" * 100_000))
    assert study_task(tmp_path / "y") == "x" * 100_000  # the registry refuses it, shortened


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="no symbolic links")
def test_a_manifest_reached_through_a_link_leaving_the_study_names_no_task(tmp_path):
    study = tmp_path / "study"
    folder = _session(study, "P01", _manifest())
    outside = tmp_path / "outside.json"
    outside.write_text(json.dumps(_manifest("hold")))
    (folder / "session.json").unlink()
    (folder / "session.json").symlink_to(outside)
    assert study_task(study, default_task="d") == "d"
    assert study_task(study, follow_links=True, default_task="d") == "hold"


def test_a_mixed_tasks_line_stays_short_with_a_hostile_name(tmp_path):
    _session(tmp_path, "P01", _manifest("x" * 100_000))
    _session(tmp_path, "P02", _manifest())
    with pytest.raises(AnalysisError, match="mixed tasks") as info:
        study_task(tmp_path)
    assert len(str(info.value)) < 400
