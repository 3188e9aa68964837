"""Every export writes each trial's validity status and reason from its task's
``ExportView.status``; a task that declares none leaves them empty, and a status that cannot
be decided leaves that trial out, named, never the export.

Reference: the status the test's own view gives (a function of the trial's run written here),
compared cell by cell with what each format wrote.
"""

from __future__ import annotations

import dataclasses
import json

import pandas as pd
import pytest
from export.conftest import export_study
from scipy.io import loadmat

from motorlab.analysis.validity import TrialStatus
from motorlab.tasks.reaching.export import VIEW
from motorlab.tasks.reaching.layout import LAYOUT


def _views(status):
    return {LAYOUT.schema_name: dataclasses.replace(VIEW, status=status)}


def _by_run(record):
    """Odd runs 'odd' with a reason naming the run, even runs valid."""
    run = record.metadata["run"]
    return TrialStatus("odd", f"run {run} is odd") if run % 2 else TrialStatus()


def test_the_reaching_view_declares_a_status():
    assert VIEW.status is not None


def test_each_format_writes_the_views_status(reaching_study, tmp_path):
    views = _views(_by_run)
    for to in ("csv", "mat", "bids-motion", "nwb"):
        result = export_study(reaching_study, tmp_path / to.split("-")[0], to=to, jobs=1,
                              views=views)  # fmt: skip
        assert result.complete and result.trials == 7, result.problems
    index = pd.read_csv(tmp_path / "csv" / "reaches.csv", keep_default_na=False)
    for r in index.itertuples():
        assert (r.status, r.reason) == (("odd", f"run {r.run} is odd") if r.run % 2
                                        else ("valid", ""))  # fmt: skip
    mat = loadmat(tmp_path / "mat" / "sub-P01_ses-reach.mat")
    assert str(mat["run0003_reach"]["status_reason"][0, 0][0]) == "run 3 is odd"
    assert str(mat["run0002_reach"]["status"][0, 0][0]) == "valid"
    for events in (tmp_path / "bids").glob("sub-*/ses-*/motion/*_events.tsv"):
        run = int(events.name.split("_run-")[1].split("_")[0])
        table = pd.read_csv(events, sep="\t", keep_default_na=False)
        assert set(table["trial_status"]) == {"odd" if run % 2 else "valid"}
        assert set(table["trial_status_reason"]) == {f"run {run} is odd" if run % 2 else "n/a"}
    sidecar = json.loads(next((tmp_path / "bids").glob("task-*_events.json")).read_text())
    assert {"trial_status", "trial_status_reason"} <= set(sidecar)
    from pynwb import NWBHDF5IO

    path = next((tmp_path / "nwb").rglob("*.nwb"))
    with NWBHDF5IO(str(path), "r") as io:
        trials = io.read().trials.to_dataframe()
    assert list(trials["status"]) == ["odd" if r % 2 else "valid" for r in trials["run"]]
    assert trials["status_reason"].iloc[0] == "run 1 is odd"


def test_a_task_without_a_status_leaves_the_columns_empty(reaching_study, tmp_path):
    views = _views(None)
    export_study(reaching_study, tmp_path / "csv", to="csv", jobs=1, views=views)
    export_study(reaching_study, tmp_path / "bids", to="bids-motion", jobs=1, views=views)
    index = pd.read_csv(tmp_path / "csv" / "reaches.csv", keep_default_na=False)
    assert index["status"].eq("").all() and index["reason"].eq("").all()
    events = next((tmp_path / "bids").glob("sub-*/ses-*/motion/*_events.tsv"))
    table = pd.read_csv(events, sep="\t", keep_default_na=False)
    assert set(table["trial_status"]) == {"n/a"} == set(table["trial_status_reason"])


@pytest.mark.parametrize(
    "status",
    [
        lambda record: 1 / 0 if record.metadata["run"] == 2 else TrialStatus(),  # raises
        lambda record: None if record.metadata["run"] == 2 else TrialStatus(),  # junk
    ],
)
def test_a_status_that_cannot_be_decided_leaves_that_trial_out_named(
    reaching_study, tmp_path, status
):
    status_of = status

    def hostile(record):
        try:
            return status_of(record)
        except ZeroDivisionError as exc:
            raise ValueError(str(exc)) from None

    result = export_study(reaching_study, tmp_path / "csv", to="csv", jobs=1,
                          views=_views(hostile))  # fmt: skip
    assert result.trials == 6
    assert len(result.problems) == 1 and "run-0002" in result.problems[0].file
    assert "validity status cannot be decided" in result.problems[0].problem


def test_a_tab_in_a_reason_is_refused_for_bids_only(reaching_study, tmp_path):
    views = _views(lambda record: TrialStatus("odd", "a\treason"))
    csv = export_study(reaching_study, tmp_path / "csv", to="csv", jobs=1, views=views)
    assert csv.trials == 7
    index = pd.read_csv(tmp_path / "csv" / "reaches.csv", keep_default_na=False)
    assert index["reason"].eq("a\treason").all()
    bids = export_study(reaching_study, tmp_path / "bids", to="bids-motion", jobs=1, views=views)
    assert bids.trials == 0 and len(bids.problems) == 7
    assert all("status reason" in p.problem for p in bids.problems)
