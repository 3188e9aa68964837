"""A session whose attempts were all dropped live has no trial file, so no NWB file can hold
its dropped-attempts table: the export says so in a problem line instead of leaving them out
without a word.  The study is the shared export study with one session turned into such a
session by hand (its trial files removed, its manifest's trials turned into ``trial_dropped``
events as a session writes them)."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import pytest
from export.conftest import export_study

pytest.importorskip("pynwb")


def _drop_every_trial(study: Path, participant: str, seating: str) -> int:
    folder = study / f"sub-{participant}" / f"ses-{seating}"
    manifest_path = folder / "session.json"
    manifest = json.loads(manifest_path.read_text())
    for entry in manifest["trials"]:
        (folder / entry["file"]).unlink()
        manifest["events"].append({"type": "trial_dropped", "run": entry["run"],
                                   "kind": entry["kind"], "ticks": 12, "reason": "safety"})  # fmt: skip
    n = len(manifest["trials"])
    manifest["trials"] = []
    manifest_path.write_text(json.dumps(manifest, indent=2))
    return n


def test_a_session_of_dropped_attempts_only_is_a_problem_line(study, tmp_path):
    copy = tmp_path / "study"
    shutil.copytree(study, copy)
    n = _drop_every_trial(copy, "P02", "A")
    out = tmp_path / "nwb"
    result = export_study(copy, out, to="nwb", jobs=1)
    assert not (out / "sub-P02" / "sub-P02_ses-A_behavior.nwb").exists()
    assert (out / "sub-P01" / "sub-P01_ses-A_behavior.nwb").exists()
    with (out / "problems.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    mine = [r for r in rows if r["file"] == "sub-P02/ses-A/session.json"]
    assert len(mine) == 1, rows
    assert mine[0]["problem"].startswith(f"{n} dropped attempts in no NWB file"), mine
    assert any(p.file == "sub-P02/ses-A/session.json" for p in result.problems)
