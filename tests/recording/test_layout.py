"""Study layout, id validation and participants.tsv."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from motorlab.errors import RecordingError
from motorlab.recording import (
    StudyLayout,
    parse_trial_name,
    read_participants,
    update_participant,
    validate_label,
)
from motorlab.recording.layout import run_files


@pytest.mark.parametrize("good", ["P01", "a", "sub-7", "S1-high-G", "x" * 64, "007"])
def test_valid_labels_pass_unchanged(good):
    assert validate_label(good, "participant id") == good


@pytest.mark.parametrize(
    "bad",
    [
        "../x",
        "a/b",
        "a\\b",
        "",
        "a b",
        ".",
        "..",
        "-rf",
        "a_b",
        "x" * 65,
        "P01\n",
        "P0\u0661",  # Arabic-Indic digit one: isdigit() is True
        "P\uff101",  # fullwidth digit zero
        "\u044001",  # Cyrillic er, looks like a Latin p
        "P01\u200b",  # zero-width space
        "P\u202e10",  # right-to-left override
        "é",
        "P01\x00",
    ],
)
def test_unsafe_labels_are_refused_with_what_named(bad):
    with pytest.raises(RecordingError, match="participant id"):
        validate_label(bad, "participant id")


def test_non_strings_are_refused():
    with pytest.raises(RecordingError, match="expected a string, found int"):
        validate_label(7, "seating label")


@given(st.text(max_size=80))
def test_any_accepted_label_stays_one_plain_path_component(text):
    try:
        label = validate_label(text, "id")
    except RecordingError:
        return
    assert Path(label).name == label and label not in (".", "..")
    assert label.isascii() and "/" not in label and "\\" not in label


def test_paths_follow_the_documented_pattern(tmp_path):
    layout = StudyLayout(tmp_path)
    assert layout.session_dir("P01", "2") == tmp_path / "sub-P01" / "ses-2"
    assert layout.trial_path("P01", "2", 7, "catch") == (
        tmp_path / "sub-P01" / "ses-2" / "sub-P01_ses-2_run-0007_catch.mcap"
    )
    assert layout.manifest_path("P01", "2") == tmp_path / "sub-P01" / "ses-2" / "session.json"
    assert layout.participants_path == tmp_path / "participants.tsv"
    assert parse_trial_name("sub-P01_ses-2_run-0007_catch.mcap") == ("P01", "2", 7, "catch")
    assert parse_trial_name(".sub-P01_ses-2_run-0007_catch.mcap.1a2b3c4d.tmp") is None


def test_run_numbers_have_four_digits_up_to_the_session_bound(tmp_path):
    # Issue: a session died after trial 999 because names had three digits.
    layout = StudyLayout(tmp_path)
    assert layout.trial_name("P01", "2", 1000, "learning") == "sub-P01_ses-2_run-1000_learning.mcap"
    assert layout.trial_name("P01", "2", 9999, "catch").endswith("_run-9999_catch.mcap")
    assert parse_trial_name("sub-P01_ses-2_run-9999_catch.mcap")[2] == 9999
    assert parse_trial_name("sub-P01_ses-2_run-00001_catch.mcap") is None


def test_three_digit_names_of_existing_studies_still_read(tmp_path):
    assert parse_trial_name("sub-P01_ses-S1_run-045_catch.mcap") == ("P01", "S1", 45, "catch")
    session = tmp_path / "sub-P01" / "ses-S1"
    session.mkdir(parents=True)
    for name in ("sub-P01_ses-S1_run-045_catch.mcap", "sub-P01_ses-S1_run-0046_catch.mcap"):
        (session / name).write_bytes(b"")
    found = list(StudyLayout(tmp_path).iter_trial_files())
    assert [(f.run, f.path.name) for f in found] == [
        (45, "sub-P01_ses-S1_run-045_catch.mcap"),
        (46, "sub-P01_ses-S1_run-0046_catch.mcap"),
    ]
    assert run_files(session, 45) == [session / "sub-P01_ses-S1_run-045_catch.mcap"]
    assert run_files(session, 46) == [session / "sub-P01_ses-S1_run-0046_catch.mcap"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("../P", "1", 1, "catch"), "participant id"),
        (("P", "1/2", 1, "catch"), "seating label"),
        (("P", "1", 10000, "catch"), "run: expected an integer from 0 to 9999"),
        (("P", "1", -1, "catch"), "run"),
        (("P", "1", True, "catch"), "run"),
        (("P", "1", 1, "Catch"), "trial kind: expected a lower-case word"),
    ],
)
def test_bad_trial_path_arguments(tmp_path, args, message):
    with pytest.raises(RecordingError, match=message):
        StudyLayout(tmp_path).trial_path(*args)


def test_scans_find_sessions_and_trials_and_skip_strays(tmp_path):
    layout = StudyLayout(tmp_path)
    wanted = [
        layout.trial_path("P02", "1", 1, "learning"),
        layout.trial_path("P01", "2", 3, "washout"),
        layout.trial_path("P01", "1", 10, "catch"),
        layout.trial_path("P01", "1", 2, "catch"),
    ]
    for path in wanted:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    session = layout.session_dir("P01", "1")
    (session / ".sub-P01_ses-1_run-004_catch.mcap.deadbeef.tmp").write_bytes(b"")
    (session / "sub-P01_ses-1_run-005_catch.mcap.bak").write_bytes(b"")
    (session / "sub-P09_ses-1_run-001_catch.mcap").write_bytes(b"")  # misplaced
    (session / "notes.txt").write_text("x")
    (tmp_path / "sub-bad_label").mkdir()
    (tmp_path / "derivatives").mkdir()

    found = list(layout.iter_trial_files())
    assert [(f.participant, f.seating, f.run, f.kind) for f in found] == [
        ("P01", "1", 2, "catch"),
        ("P01", "1", 10, "catch"),
        ("P01", "2", 3, "washout"),
        ("P02", "1", 1, "learning"),
    ]
    assert [f.run for f in layout.iter_trial_files(participant="P01", seating="1")] == [2, 10]
    assert [(s.participant, s.seating) for s in layout.find_sessions()] == [
        ("P01", "1"),
        ("P01", "2"),
        ("P02", "1"),
    ]
    assert layout.find_sessions()[0].manifest_path == session / "session.json"
    assert len(list(layout.iter_temp_files())) == 1
    assert list(StudyLayout(tmp_path / "missing").iter_trial_files()) == []


def test_participants_tsv_add_update_keep_others(tmp_path):
    path = StudyLayout(tmp_path).participants_path
    update_participant(path, "P01", {"age": 31, "hand": "right"})
    update_participant(path, "P02", {"hand": "left", "order": "latin-2"})
    update_participant(path, "P01", {"age": 32, "order": None})
    assert path.read_text().splitlines() == [
        "participant_id\tage\thand\torder",
        "sub-P01\t32\tright\tn/a",
        "sub-P02\tn/a\tleft\tlatin-2",
    ]
    assert read_participants(path) == {
        "P01": {"age": "32", "hand": "right", "order": "n/a"},
        "P02": {"age": "n/a", "hand": "left", "order": "latin-2"},
    }
    assert [p.name for p in tmp_path.iterdir()] == ["participants.tsv"]


def test_participants_tsv_errors(tmp_path):
    path = tmp_path / "participants.tsv"
    assert read_participants(path) == {}
    with pytest.raises(RecordingError, match="tabs and line breaks"):
        update_participant(path, "P01", {"note": "a\tb"})
    with pytest.raises(RecordingError, match="participant id"):
        update_participant(path, "../P01", {})
    with pytest.raises(RecordingError, match="invalid column name"):
        update_participant(path, "P01", {"participant_id": "x"})
    path.write_text("participant_id\tage\nsub-P01\t3\t4\n")
    with pytest.raises(RecordingError, match=r"participants.tsv:2: expected 2"):
        read_participants(path)
    path.write_text("id\tage\n")
    with pytest.raises(RecordingError, match=r":1: expected a header"):
        read_participants(path)


def test_participants_tsv_two_processes_lose_no_rows(tmp_path):
    # Two sessions of one study registering at the same moment: each process adds 150 rows; an
    # unlocked read-modify-write loses rows (167 of 300 before the study lock).
    path = StudyLayout(tmp_path).participants_path
    code = textwrap.dedent(
        """
        import sys
        from motorlab.recording import update_participant
        prefix, path = sys.argv[1], sys.argv[2]
        sys.stdin.readline()  # start together
        for i in range(150):
            update_participant(path, f"{prefix}{i:03d}", {"device": "sim:adaptive"})
        """
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code, prefix, str(path)], stdin=subprocess.PIPE)
        for prefix in ("A", "B")
    ]
    for proc in procs:
        proc.stdin.write(b"go\n")
        proc.stdin.flush()
    for proc in procs:
        proc.stdin.close()
        assert proc.wait(timeout=120) == 0
    rows = read_participants(path)
    assert len(rows) == 300
    assert sorted(rows) == [f"{p}{i:03d}" for p in "AB" for i in range(150)]
    assert [p.name for p in tmp_path.iterdir()] == ["participants.tsv"]  # no lock file, no temp
