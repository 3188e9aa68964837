"""Attempts a session dropped live (no trial file) in the exports: a row of the CSV index and
an event file of BIDS, with status ``dropped`` and the session's reason, and no data file.

References: the session manifests' own ``trial_dropped`` events, read here with ``json``;
the official BIDS validator (``bids-validator-deno``) for the dataset.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest
from _reaching import SMALL
from export.conftest import export_study, nwb_findings


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    from motorlab.tasks.reaching.learner import ReachingLearnerParams
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    out = tmp_path_factory.mktemp("dropped") / "study"
    params = ReachingLearnerParams(no_start_fraction=0.15)
    simulate_reaching_study(SMALL, out, participants=2, seed=5, params=params, jobs=1)
    return out


def _manifest_dropped(study: Path) -> dict[tuple[str, int], dict]:
    """(participant, run) -> the manifest's trial_dropped event itself (one per run here)."""
    out = {}
    for path in sorted(study.glob("sub-*/ses-*/session.json")):
        m = json.loads(path.read_text())
        for e in m["events"]:
            if e.get("type") == "trial_dropped":
                out[(m["participant"], e["run"])] = e
    return out


def _dropped(study: Path) -> dict[tuple[str, int], str]:
    """(participant, run) -> the reason of every manifest trial_dropped event."""
    return {key: e["reason"] for key, e in _manifest_dropped(study).items()}


def test_the_csv_index_lists_every_dropped_attempt_without_a_file(study, tmp_path):
    dropped = _dropped(study)
    assert dropped and set(dropped.values()) == {"no_start"}
    n_files = len(list(study.rglob("*.mcap")))
    result = export_study(study, tmp_path / "csv", to="csv", jobs=1)
    assert result.complete and result.trials == n_files
    index = pd.read_csv(tmp_path / "csv" / "reaches.csv", keep_default_na=False)
    assert len(index) == n_files + len(dropped)
    rows = index[index["status"] == "dropped"]
    assert {(r.participant, r.run) for r in rows.itertuples()} == set(dropped)
    assert (rows["file"] == "").all() and (rows["source"] == "").all()
    assert rows["reason"].str.contains("no_start").all()
    assert (rows["protocol"] == index["protocol"].iloc[0]).all()
    # the task's columns the manifest event records (tests below read it as JSON)
    events = _manifest_dropped(study)
    for r in rows.itertuples():
        event = events[(r.participant, r.run)]
        assert (r.phase, r.phase_kind) == (event["phase"], event["phase_kind"])
        assert (int(r.index_in_phase), float(r.direction_deg)) == (
            event["index_in_phase"], event["direction_deg"])  # fmt: skip
    for _, group in index.groupby("participant"):
        assert list(group["run"]) == sorted(group["run"])  # in run order
    # no data file for them (a no-start's run is retried: its recorded trial has one)
    assert len(list((tmp_path / "csv").glob("sub-*/ses-*/*.csv"))) == n_files
    first = rows.index[0]
    assert index.loc[first + 1, "run"] == index.loc[first, "run"]  # its retried trial after it


def test_bids_has_an_event_file_per_dropped_attempt_and_stays_valid(study, tmp_path):
    dropped = _dropped(study)
    out = tmp_path / "bids"
    result = export_study(study, out, to="bids-motion", jobs=1)
    assert result.complete
    for (participant, run), reason in dropped.items():
        files = list(
            out.glob(f"sub-{participant}/ses-reach/motion/*acq-reachdropped1_run-{run:04d}_*")
        )
        assert [f.name.endswith("_events.tsv") for f in files] == [True], files
        # the retried run's own files are untouched
        retried = out.glob(
            f"sub-{participant}/ses-reach/motion/*acq-reach_run-{run:04d}_events.tsv"
        )
        assert "trial_dropped" not in next(retried).read_text()
        table = pd.read_csv(files[0], sep="\t", keep_default_na=False)
        assert list(table["trial_type"]) == ["trial_dropped"]
        assert table["trial_status"].iloc[0] == "dropped"
        assert reason in table["trial_status_reason"].iloc[0]
    validator = shutil.which("bids-validator-deno")
    if validator is None:
        pytest.skip("bids-validator-deno is in the test extra")
    run = subprocess.run([validator, str(out), "--format", "json", "--max-rows", "-1"],
                         capture_output=True, text=True, timeout=300)  # fmt: skip
    report = json.loads(run.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [], errors[:3]


def test_junk_dropped_events_are_skipped_and_a_runs_attempts_are_numbered():
    from motorlab.export.common import StudyScan, dropped_attempts

    events = [
        {"type": "trial_dropped", "run": 3, "reason": "no_start", "ticks": 0},
        {"type": "trial_dropped", "run": 3, "reason": "stopped", "kind": "reach"},
        {"type": "trial_dropped", "run": True},  # hostile: a bool is no run
        {"type": "trial_dropped", "run": "4"},
        {"type": "trial_dropped", "run": -1},
        {"type": "trial_dropped"},
        "trial_dropped",
        None,
        {"type": "resume", "run": 5},
        {"type": "trial_dropped", "run": 1, "ticks": "many"},
    ]
    manifest = {"task": "reaching", "protocol": {"name": "p", "sha256": "ab"}, "events": events}
    raw = json.dumps(manifest).encode()
    scan = StudyScan((), {("P01", "reach"): raw, ("P02", "reach"): b"\xff not json"}, ())
    got = dropped_attempts(scan)
    assert [(d.run, d.attempt, d.cause, d.ticks) for d in got] == [
        (1, 1, "no reason recorded", 0),
        (3, 1, "no_start", 0),
        (3, 2, "stopped", 0),
    ]
    assert {d.task for d in got} == {"reaching"} and got[2].kind == "reach"
    assert got[0].kind == ""  # no trial file of the session to take a kind from
    junk = StudyScan((), {("P01", "reach"): json.dumps({"events": {"x": 1}}).encode()}, ())
    assert dropped_attempts(junk) == ()


# ------------------------------------------------------------------------- MAT and NWB


def _text(cell) -> str:
    """A MATLAB char array as loadmat gives it back (an empty one is a 0-size array)."""
    return str(cell[0]) if cell.size else ""


def test_mat_has_a_struct_array_of_every_dropped_attempt(study, tmp_path):
    from scipy.io import loadmat

    expected = _manifest_dropped(study)
    out = tmp_path / "mat"
    result = export_study(study, out, to="mat", jobs=2)
    assert result.complete and result.trials == len(list(study.rglob("*.mcap")))
    got = {}
    for path in sorted(out.glob("*.mat")):
        mat = loadmat(path)
        dropped = mat["dropped"]
        assert dropped.shape[0] == 1  # a 1 x n struct array
        for element in dropped[0]:
            got[(_text(element["participant"]), int(element["run"][0, 0]))] = element
        # the trial structs are the session's trial files, as before
        participant = path.name.split("_")[0].removeprefix("sub-")
        runs = sorted(int(k[3:7]) for k in mat if k.startswith("run"))
        files = sorted(study.glob(f"sub-{participant}/ses-reach/*.mcap"))
        assert len(runs) == len(files)
    assert set(got) == set(expected)
    for key, event in expected.items():
        element = got[key]
        assert _text(element["session"]) == "reach" and _text(element["kind"]) == "reach"
        assert _text(element["status"]) == "dropped"
        assert _text(element["cause"]) == event["reason"]
        assert event["reason"] in _text(element["reason"])
        assert _text(element["utc"]) == event["utc"]
        assert _text(element["phase"]) == event["phase"]
        assert int(element["index_in_phase"][0, 0]) == event["index_in_phase"]
        assert float(element["direction_deg"][0, 0]) == event["direction_deg"]
        assert int(element["ticks"][0, 0]) == event["ticks"] and int(element["attempt"][0, 0]) == 1
        inner = element["events"].ravel()
        assert [_text(e["type"][0, 0]) for e in inner] == [e["type"] for e in event["events"]]


def _with_subjects(study: Path, folder: Path) -> Path:
    """A copy of ``study`` whose participants.tsv has the subject columns an archive asks for
    (as tests/export/test_nwb.py does), so that nwbinspector's findings are the export's."""
    copy = folder / "study"
    shutil.copytree(study, copy)
    table = copy / "participants.tsv"
    lines = table.read_text().splitlines()
    table.write_text("\n".join([lines[0] + "\tspecies\tsex\tage",
                                *(line + "\thomo sapiens\tF\t34" for line in lines[1:])]) + "\n")  # fmt: skip
    return copy


def _serious(path: Path, *, validate: bool = False) -> list:
    return [(m.check_function_name, m.object_name, m.message)
            for m in nwb_findings(path, validate=validate)]  # fmt: skip


def _nwb_dropped(out: Path, participant: str):
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(str(out / f"sub-{participant}" / f"sub-{participant}_ses-reach_behavior.nwb"),
                   "r") as io:  # fmt: skip
        nwbfile = io.read()
        start = nwbfile.session_start_time
        return (nwbfile.processing["behavior"]["dropped_attempts"].to_dataframe(),
                nwbfile.trials.to_dataframe(), start)  # fmt: skip


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_nwb_has_a_table_of_every_dropped_attempt_and_nwbinspector_stays_clean(study, tmp_path):
    pytest.importorskip("pynwb")
    from datetime import datetime

    expected = _manifest_dropped(study)
    copy = _with_subjects(study, tmp_path)
    out = tmp_path / "nwb"
    assert export_study(copy, out, to="nwb", jobs=1).complete
    for participant in ("P01", "P02"):
        table, trials, start = _nwb_dropped(out, participant)
        mine = {run: e for (p, run), e in expected.items() if p == participant}
        assert list(table["run"]) == sorted(mine)
        for row in table.itertuples():
            event = mine[row.run]
            assert (row.status, row.cause, row.utc) == ("dropped", event["reason"], event["utc"])
            assert (row.phase, row.index_in_phase) == (event["phase"], event["index_in_phase"])
            noted = datetime.fromisoformat(event["utc"]) - start
            assert row.noted_time == pytest.approx(noted.total_seconds(), abs=1e-6)
        # no row of the trials table for them: one per trial file, none dropped
        files = list(copy.glob(f"sub-{participant}/ses-reach/*.mcap"))
        assert len(trials) == len(files) and "dropped" not in set(trials["status"])
    for path in sorted(out.rglob("*.nwb")):
        assert _serious(path, validate=True) == []


#: Trial_dropped events a session manifest should not hold (added to P01's), and the
#: reason each is given under (the MAT ``cause``).
_HOSTILE = [
    ({"run": 7, "reason": {"why": "x"}, "phase": {"a": 1}, "index_in_phase": "x",
      "utc": "not a time"}, "a reason that is not a text (dict)"),
    ({"run": 8, "reason": "two\nlines\tand a tab \u2603 \U0001f600", "phase": ["a", "b"],
      "index_in_phase": 2**70}, "two lines and a tab \u2603 \U0001f600"),  # one line
    ({"run": 9, "reason": " \n "}, "no reason recorded"),
    ({"run": 12, "reason": True, "catch": {"deep": [1, {"x": None}]}},
     "a reason that is not a text (bool)"),
    ({"run": 10, "reason": 42, "utc": "1999-01-01T00:00:00Z", "events": "not a list",
      "x/y": 1, "Phase": "capital"}, "42"),
]  # fmt: skip


@pytest.mark.filterwarnings("ignore::DeprecationWarning")
def test_hostile_dropped_events_go_into_mat_and_nwb_without_breaking_either(study, tmp_path):
    from scipy.io import loadmat

    copy = _with_subjects(study, tmp_path)
    path = copy / "sub-P01" / "ses-reach" / "session.json"
    manifest = json.loads(path.read_text())
    manifest["events"] += [{"type": "trial_dropped", **e} for e, _ in _HOSTILE]
    manifest["events"] += [{"type": "trial_dropped", "run": "11"}, {"type": "trial_dropped"}]
    path.write_text(json.dumps(manifest))
    # P02's trial files are gone: its dropped attempts still reach its MAT file.
    for f in copy.glob("sub-P02/ses-reach/*.mcap"):
        f.unlink()

    result = export_study(copy, tmp_path / "mat", to="mat", jobs=1)
    assert result.problems and all(p.file.startswith("sub-P02") for p in result.problems)
    mat = loadmat(tmp_path / "mat" / "sub-P01_ses-reach.mat")
    by_run = {}
    for element in mat["dropped"][0]:
        by_run.setdefault(int(element["run"][0, 0]), []).append(element)
    for event, cause in _HOSTILE:
        (element,) = by_run[event["run"]]
        assert _text(element["cause"]) == cause and _text(element["status"]) == "dropped"
    assert _text(by_run[7][0]["utc"]) == "not a time" and _text(by_run[9][0]["utc"]) == ""
    assert int(by_run[7][0]["phase"][0, 0]["a"][0, 0]) == 1  # an object as a struct
    assert float(by_run[8][0]["index_in_phase"][0, 0]) == 2.0**70  # beyond int64: a double
    assert by_run[9][0]["phase"].size == 0 and by_run[10][0]["events"].size == 0
    assert int(by_run[12][0]["catch"][0, 0]["deep"][0, 0][0, 0]) == 1  # MATLAB keeps it
    only = loadmat(tmp_path / "mat" / "sub-P02_ses-reach.mat")
    assert not [k for k in only if k.startswith("run")] and only["dropped"].shape[1] > 0

    out = tmp_path / "nwb"
    result = export_study(copy, out, to="nwb", jobs=1)
    assert not [p for p in result.problems if p.file.startswith("sub-P01")]
    table, _, _ = _nwb_dropped(out, "P01")
    rows = {run: row for run, row in zip(table["run"], table.itertuples(), strict=True)}
    for event, cause in _HOSTILE:
        assert rows[event["run"]].cause == cause and rows[event["run"]].status == "dropped"
    # no usable time (not one, none, before the session start): NaN, the text kept
    assert all(pd.isna(rows[run].noted_time) for run in (7, 9, 10))
    assert rows[7].utc == "not a time" and rows[9].utc == ""
    assert rows[7].phase_a == 1 and "Phase" not in table and "x/y" not in table
    assert rows[12].catch_deep == ""  # a list holding an object: no JSON dict in a cell
    assert (rows[4].phase, rows[4].index_in_phase) == ("baseline", "4")  # texts stay texts
    assert _serious(out / "sub-P01" / "sub-P01_ses-reach_behavior.nwb") == []

    # a reason with a line break or a tab once ended the whole BIDS export (a TSV cell)
    result = export_study(copy, tmp_path / "bids", to="bids-motion", jobs=1)
    assert not [p for p in result.problems if p.file.startswith("sub-P01")]
    (events,) = (tmp_path / "bids").glob("sub-P01/ses-reach/motion/*acq-reachdropped1_run-0008_*")
    assert "two lines and a tab" in events.read_text()
