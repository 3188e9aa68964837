"""Studies recorded with three-digit run numbers (``run-045``) stay readable.

New trial files are named with four digits (``run-0045``); a study recorded before has
three-digit names in its folders and manifests.  The reference here is the same simulated
study under its four-digit names: renamed, it must analyse to the same trials table.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from motorlab.recording import StudyLayout, read_trial

SHORT = Path(__file__).resolve().parents[1] / "data" / "protocols" / "short.yaml"
_FOUR = re.compile(r"_run-0(\d{3})_")


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    from motorlab.session.simulate import simulate_study

    new = tmp_path_factory.mktemp("new") / "study"
    simulate_study(SHORT, new, participants=1, jobs=1)
    old = tmp_path_factory.mktemp("old") / "study"
    shutil.copytree(new, old)
    for path in sorted(old.rglob("*.mcap")):
        path.rename(path.with_name(_FOUR.sub(r"_run-\1_", path.name)))
    for manifest in old.rglob("session.json"):
        manifest.write_text(_FOUR.sub(r"_run-\1_", manifest.read_text()))
    return new, old


def test_a_study_with_three_digit_run_numbers_reads_and_analyses_as_before(studies):
    from motorlab.analysis.batch import AnalysisOptions, analyze_study

    new, old = studies
    names = sorted(p.name for p in old.rglob("*.mcap"))
    assert any("_run-005_" in n for n in names) and not any("_run-0005_" in n for n in names)
    found = list(StudyLayout(old).iter_trial_files())
    assert [f.run for f in found] == [f.run for f in StudyLayout(new).iter_trial_files()]
    assert all(read_trial(f.path).n_ticks > 0 for f in found)
    options = AnalysisOptions(bootstrap=0)
    before = analyze_study(new, options=options, jobs=1)
    after = analyze_study(old, options=options, jobs=1)
    # One participant: the statistics have problems of their own; the files have none.
    assert not after.problems["stage"].isin(["scan", "read", "trial"]).any()
    assert after.problems.drop(columns="file").equals(before.problems.drop(columns="file"))
    columns = [c for c in before.trials.columns if c != "file"]
    assert after.trials[columns].equals(before.trials[columns])
