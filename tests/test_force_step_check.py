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
