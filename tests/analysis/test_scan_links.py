"""Symbolic links in a study folder: which trial files the scan refuses, and why.

The scan resolves a session folder's real path once and a file's own only when the file is a
link (a study of 15,000 trials was scanned in about a second when every file's path was
resolved part by part).  Here every trial path of a study holding each kind of link is checked
against the rule applied to that path alone: ``os.path.realpath`` of the file, inside the
study folder or not (``_refusal`` without its folder).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from motorlab.analysis.study import _refusal, scan_study
from motorlab.recording import parse_trial_name


def _name(participant: str, run: int) -> str:
    return f"sub-{participant}_ses-A_run-{run:04d}_learning.mcap"


def _session(folder: Path, participant: str, listed: list[int], files: dict[int, object]) -> None:
    """A session folder: ``files`` run -> "file" (a regular file) or a Path to link to."""
    folder.mkdir(parents=True)
    for run, what in files.items():
        path = folder / _name(participant, run)
        if what == "file":
            path.write_bytes(b"not read by the scan")
        elif what == "fifo":
            os.mkfifo(path)
        else:
            path.symlink_to(what)
    trials = [{"file": _name(participant, run), "run": run, "kind": "learning"} for run in listed]
    manifest = {"format": "motorlab-session/1", "participant": participant, "seating": "A",
                "protocol": {"name": "short", "sha256": "0" * 64}, "trials": trials}  # fmt: skip
    (folder / "session.json").write_text(json.dumps(manifest))


@pytest.fixture
def linked_study(tmp_path):
    study, outside = tmp_path / "study", tmp_path / "elsewhere"
    outside.mkdir()
    (outside / "stray.mcap").write_bytes(b"outside")
    study.mkdir()
    (study / "participants.tsv").write_text("participant_id\nsub-P01\nsub-P02\nsub-P03\n")
    p01 = study / "sub-P01" / "ses-A"
    # A real folder: a file, a link to it, a link leaving the study, an unlisted file, a link
    # to nothing and a FIFO.
    _session(p01, "P01", [1, 2, 3, 5, 6],
             {1: "file", 2: p01 / _name("P01", 1), 3: outside / "stray.mcap", 4: "file",
              5: outside / "gone.mcap", 6: "fifo"})  # fmt: skip
    # A folder linked from outside the study: its files, and a link back into the study.
    _session(outside / "ses-A", "P02", [1],
             {1: "file", 2: "file", 3: p01 / _name("P01", 1)})  # fmt: skip
    (study / "sub-P02").mkdir()
    (study / "sub-P02" / "ses-A").symlink_to(outside / "ses-A")
    # A folder linked from inside the study.
    _session(study / "store" / "P03", "P03", [1, 2], {1: "file", 2: "file"})
    (study / "sub-P03").mkdir()
    (study / "sub-P03" / "ses-A").symlink_to(study / "store" / "P03")
    return study


@pytest.mark.parametrize("follow_links", [False, True])
def test_every_trial_path_is_refused_exactly_as_its_own_real_path_says(linked_study, follow_links):
    scan = scan_study(linked_study, follow_links=follow_links)
    by_file = {p["file"]: p["problem"] for p in scan.problems}
    root_real = Path(os.path.realpath(linked_study))
    checked = 0
    for session in sorted(linked_study.glob("sub-*/ses-*")):
        for path in sorted(session.iterdir()):
            if parse_trial_name(path.name) is None:
                continue
            rel = path.relative_to(linked_study).as_posix()
            expected = _refusal(path, root_real, follow_links=follow_links)
            problem = by_file.get(rel)
            if expected is None:
                assert problem is None or problem.startswith("not listed"), (rel, problem)
                assert rel in {t.file for t in scan.tasks}, rel
            else:
                assert problem == expected, rel
                assert rel not in {t.file for t in scan.tasks}, rel
            checked += 1
    assert checked == 11


def test_a_session_folder_linked_from_outside_is_refused_file_by_file(linked_study, tmp_path):
    scan = scan_study(linked_study)
    by_file = {p["file"]: p["problem"] for p in scan.problems}
    outside = Path(os.path.realpath(tmp_path / "elsewhere" / "ses-A"))
    for run in (1, 2):
        assert by_file[f"sub-P02/ses-A/{_name('P02', run)}"] == (
            "sits in a linked folder leading outside the study folder "
            f"(to {outside / _name('P02', run)}); not read (follow_links allows it)"
        )
    assert by_file["sub-P02/ses-A/session.json"].startswith("session manifest sits in a linked")
    # The link back into the study is a link: its own target decides, and that is inside.
    assert f"sub-P02/ses-A/{_name('P02', 3)}" in {t.file for t in scan.tasks}
    assert by_file[f"sub-P01/ses-A/{_name('P01', 3)}"].startswith("is a symbolic link leading")
    assert by_file[f"sub-P01/ses-A/{_name('P01', 5)}"] == "is a broken symbolic link; not read"
    assert "never opened" in by_file[f"sub-P01/ses-A/{_name('P01', 6)}"]
    assert not [f for f in by_file if f.startswith("sub-P03/")]  # linked from inside: read
    assert {t.file for t in scan.tasks if t.participant == "P03"} == {
        f"sub-P03/ses-A/{_name('P03', 1)}",
        f"sub-P03/ses-A/{_name('P03', 2)}",
    }
