"""``motorlab simulate --resume`` keeps or continues only sessions of the same protocol and
settings; refusals (another protocol or setting, ``-o`` a file, ``-j 0``) are one line, exit
2, before the plan is printed and before anything is written."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
from _cli import motorlab_in_process, one_line_error

ROOT = Path(__file__).resolve().parents[2]
MINIMAL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
#: The study of the template: participant P01, seating A only (seating B is left to a resume).
BASE = ("-n", "1", "-j", "1")


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    """A study simulated once (P01, seating A, default settings), copied by each test."""
    study = tmp_path_factory.mktemp("template") / "study"
    done = motorlab_in_process("simulate", MINIMAL, *BASE, "--seating", "A", "-o", study)
    assert done.returncode == 0, done.stdout + done.stderr
    assert (study / "sub-P01" / "ses-A" / "session.json").exists()
    assert not (study / "sub-P01" / "ses-B").exists()
    return study


@pytest.fixture
def study(template, tmp_path) -> Path:
    copy = tmp_path / "study"
    shutil.copytree(template, copy)
    return copy


def hashes(folder: Path) -> dict[str, str]:
    """Every file below ``folder`` (hidden ones too): its SHA-256."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() or p.is_symlink()
    }


def refused(tmp_path: Path, *args, capsys) -> str:
    """The one error line of ``motorlab simulate ARGS``, which must change no file below
    ``tmp_path``, add none, and print no plan."""
    before = hashes(tmp_path)
    done = motorlab_in_process("simulate", *args, capsys=capsys)
    line = one_line_error(done)  # exit 2, no traceback, exactly one "error: " line
    assert "simulating" not in done.stdout and "wrote" not in done.stdout, done.stdout
    assert hashes(tmp_path) == before
    return line


@pytest.mark.parametrize(
    ("options", "words"),
    [
        pytest.param(
            (SHORT,),
            ("recorded under protocol 'minimal' (SHA-256 ", "not 'short' (SHA-256 "),
            id="other-protocol",
        ),
        pytest.param((MINIMAL, "--seed", "5"), ("--seed 0, not 5",), id="seed"),
        pytest.param(
            (MINIMAL, "--model", "adaptive"),
            ("--model phenomenological, not --model adaptive",),
            id="model",
        ),
        pytest.param((MINIMAL, "--blocks", "4"), ("2 catch blocks", "not 4"), id="blocks"),
        pytest.param(
            (MINIMAL, "--seed", "5", "--blocks", "1"),
            ("--seed 0, not 5", "2 catch blocks", "not 1"),
            id="seed-and-blocks",
        ),
    ],
)
def test_resume_refuses_a_session_of_another_protocol_or_setting(
    study, tmp_path, capsys, options, words
):
    line = refused(tmp_path, *options, *BASE, "-o", study, "--resume", capsys=capsys)
    assert "sub-P01/ses-A: " in line
    for word in words:
        assert word in line, line
    assert "kept" not in line


def test_resume_refuses_another_version_of_the_protocol_file(study, tmp_path, capsys):
    edited = tmp_path / "minimal.yaml"
    edited.write_text(MINIMAL.read_text() + "# edited\n")
    line = refused(tmp_path, edited, *BASE, "-o", study, "--resume", capsys=capsys)
    assert "sub-P01/ses-A: recorded under another version of protocol 'minimal'" in line


def test_resume_refuses_other_participant_model_parameters(study, tmp_path, capsys):
    params = tmp_path / "params.yaml"
    params.write_text("tau_ref_per_s: 1.5\n")
    line = refused(
        tmp_path, MINIMAL, *BASE, "-o", study, "--resume", "--params", params, capsys=capsys
    )
    assert "sub-P01/ses-A: " in line and "participant-model parameters" in line
    assert "tau_ref_per_s" in line


def test_resume_refuses_a_session_folder_without_its_manifest(study, tmp_path, capsys):
    stray = study / "sub-P01" / "ses-B"
    stray.mkdir()
    (stray / "notes.txt").write_text("kept by hand\n")
    line = refused(tmp_path, MINIMAL, *BASE, "-o", study, "--resume", capsys=capsys)
    assert "sub-P01/ses-B: has files but no session.json" in line


@pytest.mark.parametrize("where", ["afile", "afile/study"])
def test_out_that_is_a_file_is_refused_before_the_plan(tmp_path, capsys, where):
    (tmp_path / "afile").write_text("x\n")
    line = refused(tmp_path, MINIMAL, *BASE, "-o", tmp_path / where, capsys=capsys)
    assert "--out: " in line and "afile exists and is not a folder" in line


@pytest.mark.parametrize("jobs", ["0", "-2"])
def test_jobs_below_one_is_refused_like_analyze(tmp_path, capsys, jobs):
    line = refused(tmp_path, MINIMAL, "-n", "1", "-o", tmp_path / "new", "-j", jobs, capsys=capsys)
    assert line == f"error: --jobs: expected at least 1, found {jobs}"
    assert not (tmp_path / "new").exists()


def _completes_the_study(study: Path, capsys, *extra) -> None:
    kept = hashes(study / "sub-P01" / "ses-A")
    done = motorlab_in_process(
        "simulate", MINIMAL, *BASE, "-o", study, "--resume", *extra, capsys=capsys
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 sessions already complete were kept" in done.stdout
    assert hashes(study / "sub-P01" / "ses-A") == kept
    manifest = json.loads((study / "sub-P01" / "ses-B" / "session.json").read_text())
    assert manifest["status"] == "complete"
    assert manifest["protocol"]["name"] == "minimal"
    assert manifest["extra"]["model_params"]["tau_ref_per_s"] > 0


def test_resume_with_the_same_protocol_and_settings_completes_the_study(study, capsys):
    _completes_the_study(study, capsys)


def test_resume_of_a_study_whose_manifests_do_not_record_the_parameters(study, capsys):
    """Sessions simulated before the model parameters were recorded still resume."""
    path = study / "sub-P01" / "ses-A" / "session.json"
    manifest = json.loads(path.read_text())
    assert "model_params" in manifest.pop("extra")
    path.write_text(json.dumps(manifest, indent=1))
    _completes_the_study(study, capsys)
