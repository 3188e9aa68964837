"""``motorlab report`` goes through the task a results folder names, and only through it.

The results folder's ``analysis.json`` says which task analysed it (``task``; none means the
registry's default); that task's ``write_report`` hook writes the files.  A task that is not
installed, a record that is no regular file, or an option the task's report does not take is
refused in one line.  The shared report room and the pipeline name no task.
"""

from __future__ import annotations

import ast
import json
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab, motorlab_here

from motorlab.errors import AnalysisError, UsageError
from motorlab.pipeline import results_task, write_report
from motorlab.tasks.registry import DEFAULT_TASK, UnknownTaskError, installed

PACKAGE = Path(__file__).resolve().parents[2] / "motorlab"


def _set_task(results: Path, value) -> None:
    path = results / "analysis.json"
    record = json.loads(path.read_text())
    record["task"] = value
    path.write_text(json.dumps(record))


def test_a_record_without_a_task_is_the_default_tasks(tmp_path, results_maker):
    results = results_maker(tmp_path / "R", participants=2, seatings=("S1",))
    record = json.loads((results / "analysis.json").read_text())
    assert "task" not in record  # what the resonance analysis writes
    assert results_task(results).name == DEFAULT_TASK
    # a folder with no record at all goes to the default task's reader, which names the problem
    assert results_task(tmp_path / "nothing").name == DEFAULT_TASK


@pytest.mark.parametrize(
    ("value", "said"),
    [
        ("hold", "task 'hold' is not installed"),
        ("resonanse", "did you mean 'resonance'?"),
        (5, "expected a task name, found 5"),
        (None, "expected a task name, found None"),
        (["reaching"], "expected a task name"),
        ("x" * 5000, "expected a task name"),
        ("../../etc", "expected a task name"),
    ],
)
def test_a_results_folder_of_a_task_not_installed_is_refused(tmp_path, results_maker, value, said):
    results = results_maker(tmp_path / "R", participants=2, seatings=("S1",))
    _set_task(results, value)
    with pytest.raises(UnknownTaskError) as caught:
        write_report(results, [tmp_path / "r.html"])
    text = str(caught.value)
    assert said in text and ", ".join(installed()) in text
    assert str(results / "analysis.json") in text and len(text) < 400
    assert not (tmp_path / "r.html").exists()


def test_the_command_refuses_an_unknown_task_in_one_line(tmp_path, capsys, results_maker):
    # Before the task interface, any task but reaching was read as a resonance record and a
    # report was written (exit 0).
    results = results_maker(tmp_path / "R", participants=2, seatings=("S1",))
    _set_task(results, "hold")
    code, out, err = motorlab_here("report", results, "-o", tmp_path / "r.html", capsys=capsys)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "task 'hold' is not installed" in err, err


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_for_analysis_json_is_refused_not_read(tmp_path):
    # Reading a FIFO blocks until a writer comes: the old reader of the task hung here.
    results = tmp_path / "R"
    results.mkdir()
    os.mkfifo(results / "analysis.json")
    out = motorlab("report", results, "-o", tmp_path / "r.html", timeout=120)
    assert out.returncode == 2, out.stderr
    assert "expected a regular analysis.json, found" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_a_reaching_report_refuses_an_example_catch_trial(tmp_path):
    # --example was silently ignored for a reaching results folder (the record below was then
    # read, and refused for its missing keys).
    results = tmp_path / "R"
    results.mkdir()
    (results / "analysis.json").write_text(json.dumps({"task": "reaching"}))
    with pytest.raises(UsageError, match="example: a reaching report has no example catch"):
        write_report(results, [tmp_path / "r.html"], example="P01:S1:3")
    # without --example the reaching reader names what the record lacks
    with pytest.raises(AnalysisError, match=r"expected key .protocol."):
        write_report(results, [tmp_path / "r.html"])


def test_the_protocol_is_found_when_trial_files_carry_none(tmp_path, results_maker):
    """Trial files without a protocol attachment fall back to the shipped protocol.

    The old reader let the last trial file read replace the analysis record, and then asked
    that trial for the protocol's name: an AttributeError traceback.
    """
    from motorlab.recording.model import SAMPLE_DTYPE, TrialRecord
    from motorlab.recording.writer import write_trial
    from motorlab.tasks.resonance.report_study import resolve_protocol

    results = results_maker(tmp_path / "R", participants=2, seatings=("S1",))
    samples = np.zeros(20, dtype=SAMPLE_DTYPE)
    samples["t_s"] = np.arange(20) / 1000.0
    study = tmp_path / "STUDY"
    write_trial(
        study / "sub-P01" / "ses-S1" / "sub-P01_ses-S1_run-0001_catch.mcap",
        TrialRecord(samples=samples, metadata={"participant": "P01"}),
    )
    protocol = resolve_protocol(results, study, None)
    # the results record the shipped protocol's name and SHA-256: the shipped one is it
    assert protocol is not None and protocol.name == "erdogan2014-resonance"


def _code_strings(path: Path) -> list[tuple[int, str]]:
    """String constants of a module that are not docstrings, with their lines."""
    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    return [
        (node.lineno, node.value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant)
        and isinstance(node.value, str)
        and id(node) not in docstrings
    ]


def test_the_report_room_and_the_pipeline_name_no_task():
    names = re.compile(r"\b(" + "|".join(map(re.escape, installed())) + r")\b")
    files = [*sorted((PACKAGE / "report").rglob("*.py")), PACKAGE / "pipeline.py"]
    found = [
        f"{path.relative_to(PACKAGE)}:{line}: {text!r:.60}"
        for path in files
        for line, text in _code_strings(path)
        if names.search(text)
    ]
    assert not found, "task names in shared code:\n" + "\n".join(found)


def test_the_checker_sees_a_task_name_in_code(tmp_path):
    fake = tmp_path / "m.py"
    fake.write_text('"""About the reaching task."""\nif task == "reaching":\n    pass\n')
    assert [text for _, text in _code_strings(fake)] == ["reaching"]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__, "-q"]))
