"""The suite's session-end force-step check (``tests/_force_steps.py``) judges each distinct
trial file once: a shared study copied into several tests' folders is decoded once, while a
file whose bytes differ (a tampered copy) is judged on its own."""

from __future__ import annotations

import shutil
from pathlib import Path

import _force_steps

GOLDEN = Path(__file__).parent / "data" / "golden"


def test_copies_are_judged_once_and_a_changed_copy_on_its_own(tmp_path, monkeypatch):
    judged: list[Path] = []

    def judge(path: Path) -> _force_steps.StepCheck:
        judged.append(path)
        bad = path.parent.name == "changed"
        return _force_steps.StepCheck(path, 9.0 if bad else 0.0, 1.0, 0, True)

    monkeypatch.setattr(_force_steps, "check_trial", judge)
    copies = []
    for name in ("a", "b", "c"):
        (tmp_path / name).mkdir()
        copies.append(shutil.copy(GOLDEN / "learning.mcap", tmp_path / name / "trial.mcap"))
    (tmp_path / "changed").mkdir()
    changed = tmp_path / "changed" / "trial.mcap"
    changed.write_bytes((GOLDEN / "learning.mcap").read_bytes() + b"\0")

    checked, bad = _force_steps.check_all([*map(Path, copies), changed])

    assert checked == 2 and len(judged) == 2  # one of the three copies, and the changed file
    assert [r.path for r in bad] == [changed]


def test_an_unreadable_path_is_not_counted(tmp_path):
    assert _force_steps.check_all([tmp_path / "missing.mcap"]) == (0, [])


def _counting_judge(monkeypatch) -> tuple[_force_steps.Judge, list[Path], list[Path]]:
    """A judge whose decodes and digests are counted (the decode judges every file good)."""
    decoded: list[Path] = []
    hashed: list[Path] = []
    real_digest = _force_steps._digest

    def judge(path: Path) -> _force_steps.StepCheck:
        decoded.append(path)
        return _force_steps.StepCheck(path, 0.0, 1.0, 0, True)

    def digest(path: Path) -> bytes:
        hashed.append(path)
        return real_digest(path)

    monkeypatch.setattr(_force_steps, "check_trial", judge)
    monkeypatch.setattr(_force_steps, "_digest", digest)
    return _force_steps.Judge(), decoded, hashed


def test_a_file_judged_when_its_test_ended_is_not_decoded_again_unless_it_changed(
    tmp_path, monkeypatch
):
    # the session's end looks at every file again: what a test's teardown judged costs a stat
    judge, decoded, hashed = _counting_judge(monkeypatch)
    trial = Path(shutil.copy(GOLDEN / "learning.mcap", tmp_path / "trial.mcap"))
    judge.judge([trial])
    judge.judge([trial])
    assert decoded == [trial] and hashed == [] and judge.checked == 1
    # rewritten in place (other bytes, the same size): judged again
    data = bytearray(trial.read_bytes())
    data[-20] ^= 0xFF
    trial.write_bytes(bytes(data))
    judge.judge([trial])
    assert decoded == [trial, trial] and judge.checked == 2


def test_only_files_of_a_size_already_judged_are_hashed(tmp_path, monkeypatch):
    judge, decoded, hashed = _counting_judge(monkeypatch)
    names = ("learning", "catch", "aborted")  # three sizes
    files = [Path(shutil.copy(GOLDEN / f"{n}.mcap", tmp_path / f"{n}.mcap")) for n in names]
    judge.judge(files)
    assert decoded == files and hashed == []  # no two alike in size: nothing to compare
    (tmp_path / "copy").mkdir()
    copy = Path(shutil.copy(files[0], tmp_path / "copy" / "learning.mcap"))
    judge.judge([copy])
    assert decoded == files and sorted(hashed) == sorted([copy, files[0]])
    assert judge.checked == 3


def test_the_folders_a_module_left_are_judged_once_and_links_are_not_followed(
    tmp_path, monkeypatch
):
    judge, decoded, _ = _counting_judge(monkeypatch)
    monkeypatch.setattr(_force_steps, "recorded_trials", lambda folder: sorted(folder.glob("*")))
    for name in ("study0", "tmp-of-a-test0"):
        (tmp_path / name).mkdir()
        shutil.copy(GOLDEN / f"{'catch' if name == 'study0' else 'learning'}.mcap",
                    tmp_path / name / "trial.mcap")  # fmt: skip
    (tmp_path / "studycurrent").symlink_to(tmp_path / "study0")
    judge.judge_folder(tmp_path / "tmp-of-a-test0")  # a test's own, when it ended
    judge.judge_new_folders(tmp_path)
    judge.judge_new_folders(tmp_path)
    assert decoded == [
        tmp_path / "tmp-of-a-test0" / "trial.mcap",
        tmp_path / "study0" / "trial.mcap",
    ]
