"""`motorlab participant STUDY ID`: the subject columns of participants.tsv, checked, written
atomically, never replaced without --force, and read by the NWB export's Subject."""

from __future__ import annotations

import subprocess
import sys

import pytest

from motorlab.cli.main import main
from motorlab.recording.layout import read_participants, subject_cell, update_participant


def _study(tmp_path):
    study = tmp_path / "study"
    (study / "sub-P01").mkdir(parents=True)
    update_participant(study / "participants.tsv", "P01", {"device": "sim"})
    return study


class Done:
    def __init__(self, exit_code: int, output: str):
        self.exit_code, self.output = exit_code, output


def _run(*args):
    """``motorlab participant ARGS`` through the CLI's own entry point (errors: one line on
    stderr, exit 2), in this process."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["motorlab", "participant", *map(str, args)]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    finally:
        sys.argv = argv
    return Done(code, out.getvalue() + err.getvalue())


def test_the_subject_columns_are_written_in_their_bids_spelling(tmp_path):
    study = _study(tmp_path)
    done = _run(study, "sub-P01", "--species", "Homo sapiens", "--sex", "female", "--age", "34.5",
                "--handedness", "left")  # fmt: skip
    assert done.exit_code == 0, done.output
    row = read_participants(study / "participants.tsv")["P01"]
    assert row == {"device": "sim", "species": "homo sapiens", "sex": "F", "age": "34.5",
                   "handedness": "L"}  # fmt: skip
    assert "sex=F" in done.output
    # what the NWB export makes of them (nwbinspector's subject checks ask for these)
    from motorlab.export.nwb import subject_fields

    got = subject_fields("P01", row)
    assert (got["species"], got["sex"], got["age"]) == ("Homo sapiens", "F", "P34.5Y")


def test_a_value_already_held_is_replaced_only_with_force(tmp_path):
    study = _study(tmp_path)
    assert _run(study, "P01", "--sex", "M").exit_code == 0
    done = _run(study, "P01", "--sex", "F")
    assert done.exit_code == 2
    assert "already has sex 'M'; --force replaces it" in done.output
    assert read_participants(study / "participants.tsv")["P01"]["sex"] == "M"
    assert _run(study, "P01", "--sex", "M").exit_code == 0  # the same value is no change
    assert _run(study, "P01", "--sex", "F", "--force").exit_code == 0
    assert read_participants(study / "participants.tsv")["P01"]["sex"] == "F"


@pytest.mark.parametrize(
    "column, value, cell",
    [("age", "89", "89+"), ("age", "120", "89+"), ("age", "89+", "89+"), ("age", "0", "0"),
     ("age", "N/A", "n/a"), ("sex", " o ", "O"), ("sex", "n/a", "n/a"),
     ("handedness", "Ambidextrous", "A"), ("species", "Mus musculus", "mus musculus")],
)  # fmt: skip
def test_cells_are_normalised(column, value, cell):
    # BIDS de-identifies ages of 89 and over as 89+ (BIDS specification, participants.tsv)
    assert subject_cell(column, value) == cell


@pytest.mark.parametrize(
    "option, value, words",
    [("--age", "151", "years"), ("--age", "-3", "years"), ("--age", "nan", "years"),
     ("--age", "1e400", "years"), ("--age", "3" * 5000, "years"), ("--sex", "yes", "M, F, O"),
     ("--handedness", "up", "R, L, A"), ("--species", "a\tb", "Latin binomial"),
     ("--species", "x" * 10_000, "Latin binomial"), ("--species", "<script>", "Latin binomial"),
     ("--species", "", "Latin binomial")],
)  # fmt: skip
def test_a_hostile_value_is_one_line_and_changes_nothing(tmp_path, option, value, words):
    study = _study(tmp_path)
    before = (study / "participants.tsv").read_bytes()
    done = _run(study, "P01", option, value)
    assert done.exit_code == 2
    assert words in done.output and len(done.output.strip().splitlines()) == 1
    assert len(done.output) < 300
    assert (study / "participants.tsv").read_bytes() == before


@pytest.mark.parametrize("pid", ["P02", "../P01", "sub-", "P 1"])
def test_an_unknown_or_bad_participant_is_refused(tmp_path, pid):
    study = _study(tmp_path)
    before = (study / "participants.tsv").read_bytes()
    done = _run(study, pid, "--age", "30")
    assert done.exit_code == 2 and len(done.output.strip().splitlines()) == 1
    assert (study / "participants.tsv").read_bytes() == before


def test_a_missing_study_and_the_real_process(tmp_path):
    done = subprocess.run([sys.executable, "-m", "motorlab.cli.main", "participant",
                           str(tmp_path / "none"), "P01", "--age", "30"],
                          capture_output=True, text=True, timeout=60)  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"error: {tmp_path / 'none'}: no such study folder"]
    assert "Traceback" not in done.stderr
