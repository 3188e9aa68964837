"""`--to csv` and `--to mat`: read back with pandas and scipy.io.loadmat, every sample equal to
what read_trial gives; damaged and hostile trial files are listed problems, not a crash."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab_in_process
from export.conftest import export_study
from scipy.io import loadmat

from motorlab.errors import ExportError
from motorlab.export.tabular import matlab_name, to_matlab
from motorlab.recording import SAMPLE_DTYPE, TIMING_DTYPE, TrialRecord, read_trial, write_trial

MATLAB_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")  # MATLAB's isvarname rule


def test_csv_gives_back_every_sample_exactly(csv_export, trials):
    out, result = csv_export
    assert result.trials == len(trials) and result.problems == ()
    index = pd.read_csv(out / "trials.csv", keep_default_na=False)
    assert len(index) == len(trials)
    events = pd.read_csv(out / "events.csv", keep_default_na=False)
    for (f, record), (_, row) in zip(trials, index.iterrows(), strict=True):
        assert (row["participant"], row["seating"], row["run"], row["kind"]) == (
            f.participant, f.seating, f.run, f.kind,
        )  # fmt: skip
        assert row["source_sha256"] == hashlib.sha256(f.path.read_bytes()).hexdigest()
        table = pd.read_csv(out / row["file"])
        assert list(table.columns) == list(SAMPLE_DTYPE.names)
        for name in SAMPLE_DTYPE.names:
            assert np.array_equal(table[name].to_numpy(), record.samples[name]), name
        mine = events[(events["participant"] == f.participant) & (events["seating"] == f.seating)
                      & (events["run"] == f.run)]  # fmt: skip
        assert list(mine["type"]) == [e["type"] for e in record.events]
        assert list(mine["t_s"]) == [e["t_s"] for e in record.events]
        if f.kind == "catch":
            assert row["catch_system"] == record.metadata["systems"][1]["name"]
            assert float(row["switch_time_s"]) == record.metadata["switch_time_s"]


def test_mat_gives_back_every_sample_exactly(study, trials, tmp_path):
    out = tmp_path / "mat"
    result = export_study(study, out, to="mat", jobs=2)
    assert result.trials == len(trials) and result.problems == ()
    files = sorted(p.name for p in out.glob("*.mat"))
    assert files == ["sub-P01_ses-A.mat", "sub-P01_ses-B.mat", "sub-P02_ses-A.mat"]
    loaded = {name: loadmat(out / name, squeeze_me=False) for name in files}
    for f, record in trials:
        mat = loaded[f"sub-{f.participant}_ses-{f.seating}.mat"]
        struct = mat[f"run{f.run:04d}_{f.kind}"][0, 0]
        samples = struct["samples"][0, 0]
        for name in SAMPLE_DTYPE.names:
            column = samples[name]
            assert column.shape == (record.n_ticks, 1), name
            assert column.dtype == record.samples[name].dtype, name
            assert np.array_equal(column[:, 0], record.samples[name]), name
        timing = struct["timing"][0, 0]
        for name in TIMING_DTYPE.names:
            assert np.array_equal(timing[name].ravel(), record.timing[name]), name
        events = struct["events"].ravel()
        assert [str(e["type"][0, 0][0]) for e in events] == [e["type"] for e in record.events]
        assert [float(e["t_s"][0, 0][0, 0]) for e in events] == [e["t_s"] for e in record.events]
        meta = struct["metadata"][0, 0]
        assert int(meta["run"][0, 0]) == f.run and str(meta["kind"][0]) == f.kind
        if f.kind == "catch":
            catch = meta["systems"][0, 1][0, 0]
            assert str(catch["name"][0]) == record.metadata["systems"][1]["name"]
            assert float(meta["switch_time_s"][0, 0]) == record.metadata["switch_time_s"]
        for name in meta.dtype.names:
            assert MATLAB_NAME.fullmatch(name), name


def test_matlab_names_are_legal_and_distinct():
    keys = ["a b", "1st", "_x", "é", "x" * 80, "x" * 70, "a-b", "a_b", "", "ok"]
    taken: set[str] = set()
    names = [matlab_name(k, taken) for k in keys]
    assert all(MATLAB_NAME.fullmatch(n) for n in names), names
    assert len(set(names)) == len(keys)
    assert names[-1] == "ok" and names[0] == "a_b" and names[6:8] == ["a_b_1", "a_b_2"]
    converted = to_matlab({"sim truth": {"tau/s": None}, "list": [1, 2], "names": ["a", "b"]})
    assert set(converted) == {"sim_truth", "list", "names"}
    assert set(converted["sim_truth"]) == {"tau_s"} and converted["sim_truth"]["tau_s"].size == 0


# ------------------------------------------------------------------ damaged and hostile files


@pytest.fixture(scope="module")
def damaged(study, tmp_path_factory) -> tuple[Path, dict[str, str]]:
    """A copy of the study with five bad trial files, and what each one is."""
    copy = tmp_path_factory.mktemp("damaged") / "study"
    shutil.copytree(study, copy)
    session = copy / "sub-P02" / "ses-A"
    files = sorted(session.glob("*.mcap"))
    bad = {}
    # 1. cut short (a crash while copying)
    data = files[0].read_bytes()
    files[0].write_bytes(data[: len(data) // 2])
    bad[files[0].name] = "damaged trial file"
    # 2. a flipped byte in the middle: the chunk CRC no longer matches
    data = bytearray(files[1].read_bytes())
    data[len(data) // 2] ^= 0xFF
    files[1].write_bytes(bytes(data))
    bad[files[1].name] = "damaged trial file"
    # 3. not an MCAP file at all
    files[2].write_bytes(b"\x00" * 100)
    bad[files[2].name] = "damaged trial file"
    # 4. a valid file changed after recording (rewritten with other samples)
    record = read_trial(files[3])
    samples = record.samples.copy()
    samples["x1_m"] += 0.001
    write_trial(files[3], TrialRecord(samples, record.timing, record.events, record.metadata,
                                      record.attachments, layout=record.layout), overwrite=True)  # fmt: skip
    bad[files[3].name] = "differs from the session manifest"
    # 5. a hostile system name (a tab and a line break would break every TSV) in a file that is
    #    not in the manifest (adopted after a crash), so only its contents can stop it.
    record = read_trial(files[4])
    meta = dict(record.metadata)
    meta["systems"] = [dict(meta["systems"][0], name="low\tx\ny")]
    events = [dict(e, system="low\tx\ny") if e["type"] == "start" else e for e in record.events]
    manifest = json.loads((session / "session.json").read_text())
    manifest["trials"] = [t for t in manifest["trials"] if t["file"] != files[4].name]
    (session / "session.json").write_text(json.dumps(manifest))
    write_trial(files[4], TrialRecord(record.samples, record.timing, events, meta,
                                      record.attachments, layout=record.layout), overwrite=True)  # fmt: skip
    bad[files[4].name] = "tabs and line breaks cannot go in a TSV cell"
    return copy, bad


@pytest.mark.parametrize("to", ["bids-motion", "csv", "mat"])
def test_bad_trial_files_are_listed_not_fatal(damaged, trials, tmp_path, to):
    study, bad = damaged
    unlisted = next(name for name, why in bad.items() if "TSV" in why)
    # Allowed unverified, the trial the manifest does not list is read, so its contents count.
    # (one worker here, two for the strict export below: the problems come back either way)
    result = export_study(study, tmp_path / "out", to=to, jobs=1, allow_unverified=True)
    listed = {Path(p.file).name: p.problem for p in result.problems}
    # The hostile name only breaks TSV cells; CSV quotes it and MATLAB takes any string.
    expected = {n: why for n, why in bad.items() if to == "bids-motion" or "TSV" not in why}
    assert set(listed) == set(expected), listed
    for name, why in expected.items():
        assert why in listed[name], (name, listed[name])
        assert "\n" not in listed[name]
    assert result.trials == len(trials) - len(expected)
    exported_unverified = [Path(p.file).name for p in result.unverified]
    assert exported_unverified == ([] if to == "bids-motion" else [unlisted])
    # Not allowed, it is left out as unverified, whatever it holds.
    strict = export_study(study, tmp_path / "strict", to=to, jobs=2)
    listed = {Path(p.file).name: p.problem for p in strict.problems}
    assert set(listed) == set(bad) and strict.unverified == ()
    assert listed[unlisted] == "unverified: not listed in its session manifest"
    assert strict.trials == len(trials) - len(bad)


def test_cli_lists_bad_files_and_exits_1_unless_unverified_is_allowed(damaged, tmp_path, capsys):
    # Before: exit 0 and 4 files listed, the one the manifest does not list exported as genuine.
    # main() in this process: test_verify.py runs both exit codes' paths as processes.
    study, _ = damaged
    res = motorlab_in_process("export", study, "--to", "csv", "--out", tmp_path / "csv",
                              capsys=capsys)  # fmt: skip
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    left_out = [line for line in res.stderr.splitlines() if line.startswith("left out ")]
    assert len(left_out) == 5
    assert sum("unverified: not listed in its session manifest" in line for line in left_out) == 1
    problems = pd.read_csv(tmp_path / "csv" / "problems.csv")
    assert len(problems) == 5 and set(problems["exported"]) == {"no"}
    assert len(pd.read_csv(tmp_path / "csv" / "trials.csv")) == 29 - 5

    allowed = motorlab_in_process("export", study, "--to", "csv", "--out", tmp_path / "allowed",
                                  "--allow-unverified", capsys=capsys)  # fmt: skip
    assert allowed.returncode == 0, allowed.stderr
    lines = allowed.stderr.splitlines()
    assert len([line for line in lines if line.startswith("left out ")]) == 4
    unverified = [line for line in lines if line.startswith("unverified ")]
    assert len(unverified) == 1 and "not listed in its session manifest" in unverified[0]
    problems = pd.read_csv(tmp_path / "allowed" / "problems.csv")
    assert list(problems["exported"]).count("unverified") == 1
    index = pd.read_csv(tmp_path / "allowed" / "trials.csv")
    assert len(index) == 29 - 4 and list(index["verified"]).count(False) == 1


def test_the_export_never_writes_into_the_study(study, tmp_path):
    for out in (study, study / "sub-P01", study.parent):
        with pytest.raises(ExportError, match="must lie outside the study"):
            export_study(study, out, to="csv", force=True)
    (tmp_path / "file").write_text("x")
    with pytest.raises(ExportError, match="found a file"):
        export_study(study, tmp_path / "file", to="csv")
    with pytest.raises(ExportError, match="did you mean 'csv'"):
        export_study(study, tmp_path / "x", to="cvs")
    assert not (tmp_path / "x").exists()
    with pytest.raises(ExportError, match="no folder there"):
        export_study(tmp_path / "nothing", tmp_path / "y", to="mat")


def test_force_replaces_an_earlier_export(study, tmp_path):
    out = tmp_path / "mat"
    export_study(study, out, to="mat", jobs=1)
    with pytest.raises(ExportError, match="not empty"):
        export_study(study, out, to="mat")
    before = (out / "sub-P01_ses-A.mat").stat().st_ino
    export_study(study, out, to="mat", jobs=1, force=True)
    assert (out / "sub-P01_ses-A.mat").stat().st_ino != before
    # An export in another format replaces it whole: nothing of the MAT export is left.
    export_study(study, out, to="csv", jobs=1, force=True)
    assert not list(out.glob("*.mat")) and (out / "trials.csv").is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["mat"]  # no temporary folder left


def test_export_help_runs(capsys):
    # main() in this process: tests/cli/test_help_cli.py runs every command's --help as one
    res = motorlab_in_process("export", "--help", capsys=capsys)
    assert res.returncode == 0 and "--to" in res.stdout and "--force" in res.stdout
