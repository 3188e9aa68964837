"""Reaching studies export in every format with their own channels, and the BIDS export passes
the official validator.

Before this change a reaching study exported 0 trials with exit 0 (every trial "does not
match its name": the reaching metadata names a session, not a seating), and its BIDS output
failed the validator.  Channel types follow the BIDS 1.9.0 motion datatype (POS and VEL for
the tracked point, MISC for everything else); every sample is compared with what read_trial
gives.
"""

from __future__ import annotations

import json
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab
from export.conftest import export_study
from scipy.io import loadmat

from motorlab.recording import StudyLayout, read_trial
from motorlab.tasks.reaching.layout import REACH_SAMPLE_DTYPE


@pytest.fixture(scope="module")
def reaches(reaching_study):
    return [(f, read_trial(f.path)) for f in StudyLayout(reaching_study).iter_trial_files()]


def test_reaching_csv_gives_back_every_sample(reaching_study, reaches, tmp_path):
    out = tmp_path / "csv"
    result = export_study(reaching_study, out, to="csv", jobs=1)
    assert result.complete and result.trials == len(reaches) == 7
    index = pd.read_csv(out / "reaches.csv", keep_default_na=False)
    assert not (out / "trials.csv").exists()  # no resonance trial, no resonance index
    events = pd.read_csv(out / "events.csv", keep_default_na=False)
    for (f, record), (_, row) in zip(reaches, index.iterrows(), strict=True):
        meta = record.metadata
        assert (row["participant"], row["session"], row["run"], row["kind"]) == (
            f.participant, "reach", f.run, "reach",
        )  # fmt: skip
        assert row["phase"] == meta["phase"] and row["direction_deg"] == meta["direction_deg"]
        assert [row["target_x_m"], row["target_y_m"]] == meta["target_m"]
        assert str(row["verified"]) == "True"
        table = pd.read_csv(out / row["file"])
        assert list(table.columns) == list(REACH_SAMPLE_DTYPE.names)
        for name in REACH_SAMPLE_DTYPE.names:
            assert np.array_equal(table[name].to_numpy(), record.samples[name], equal_nan=True), (
                name
            )
        mine = events[events["run"] == f.run]
        assert list(mine["type"]) == [e["type"] for e in record.events]


def test_reaching_mat_gives_back_every_sample(reaching_study, reaches, tmp_path):
    out = tmp_path / "mat"
    result = export_study(reaching_study, out, to="mat", jobs=1)
    assert result.complete and result.trials == 7
    mat = loadmat(out / "sub-P01_ses-reach.mat")
    for f, record in reaches:
        struct = mat[f"run{f.run:04d}_reach"][0, 0]
        samples = struct["samples"][0, 0]
        for name in REACH_SAMPLE_DTYPE.names:
            assert samples[name].dtype == record.samples[name].dtype, name
            assert np.array_equal(samples[name][:, 0], record.samples[name], equal_nan=True), name
        assert str(struct["metadata"][0, 0]["phase"][0]) == record.metadata["phase"]


@pytest.fixture(scope="module")
def reach_bids(reaching_study, tmp_path_factory):
    out = tmp_path_factory.mktemp("reach-bids") / "ds"
    result = export_study(reaching_study, out, to="bids-motion", jobs=2)
    assert result.complete and result.trials == 7
    return out


def test_reaching_bids_has_the_reaching_channels(reach_bids, reaches):
    for f, record in reaches:
        base = next(reach_bids.rglob(f"*_acq-reach_run-{f.run:04d}_motion.tsv"))
        stem = str(base)[: -len("_motion.tsv")]
        channels = pd.read_csv(f"{stem}_channels.tsv", sep="\t", dtype=str, keep_default_na=False)
        assert list(channels["name"]) == list(REACH_SAMPLE_DTYPE.names)
        by_name = channels.set_index("name")
        assert by_name.loc["x_m", ["component", "type", "units"]].tolist() == ["x", "POS", "m"]
        assert by_name.loc["y_m", ["component", "type", "units"]].tolist() == ["y", "POS", "m"]
        assert by_name.loc["vx_m_s", ["component", "type"]].tolist() == ["x", "VEL"]
        assert by_name.loc["vy_m_s", ["component", "type"]].tolist() == ["y", "VEL"]
        for name in ("cursor_x_m", "force_x_n", "field_y_n", "phase", "state"):
            assert by_name.loc[name, "type"] == "MISC", name
        motion = pd.read_csv(base, sep="\t", header=None)
        assert motion.shape == (record.n_ticks, len(REACH_SAMPLE_DTYPE.names))
        for i, name in enumerate(REACH_SAMPLE_DTYPE.names):
            if name == "t_s":
                np.testing.assert_allclose(motion[i], record.samples[name], rtol=0, atol=5e-7)
            else:
                assert np.array_equal(motion[i].to_numpy(), record.samples[name], equal_nan=True), (
                    name
                )
        sidecar = json.loads(open(f"{stem}_motion.json").read())
        assert sidecar["POSChannelCount"] == 2 and sidecar["VELChannelCount"] == 2
        assert sidecar["Phase"] == record.metadata["phase"]
        assert sidecar["TargetPosition"] == record.metadata["target_m"]
        assert sidecar["SourceVerified"] is True and "InitialSystem" not in sidecar
        events = pd.read_csv(next(reach_bids.rglob(f"*_acq-reach_run-{f.run:04d}_events.tsv")),
                             sep="\t", keep_default_na=False)  # fmt: skip
        assert list(events["trial_type"]) == [e["type"] for e in record.events]
        assert set(events["phase"]) == {record.metadata["phase"]}
    described = json.loads(next(reach_bids.glob("task-*_events.json")).read_text())
    assert "go" in described["trial_type"]["Levels"] and "phase" in described


@pytest.mark.skipif(shutil.which("bids-validator-deno") is None,
                    reason="bids-validator-deno is in the test extra")  # fmt: skip
def test_the_validator_passes_the_reaching_export(reach_bids):
    run = subprocess.run(
        [shutil.which("bids-validator-deno"), str(reach_bids), "--format", "json",
         "--max-rows", "-1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    report = json.loads(run.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [], errors[:3]
    assert run.returncode == 0
    assert report["summary"]["modalities"] == ["motion"]
    assert report["summary"]["tasks"] == ["reachingsmall"]


def test_a_study_of_both_tasks_exports_both(study, reaching_study, tmp_path):
    both = tmp_path / "both"
    shutil.copytree(study, both)
    shutil.copytree(reaching_study / "sub-P01" / "ses-reach", both / "sub-P01" / "ses-reach")
    out = tmp_path / "csv"
    result = export_study(both, out, to="csv", jobs=1)
    assert result.complete and result.trials == 29 + 7
    assert len(pd.read_csv(out / "trials.csv")) == 29
    assert len(pd.read_csv(out / "reaches.csv")) == 7


def test_the_cli_exports_a_reaching_study(reaching_study, tmp_path):
    res = motorlab("export", reaching_study, "--to", "bids-motion", "--out", tmp_path / "ds")
    assert res.returncode == 0, res.stderr
    assert f"exported 7 trials of {reaching_study} as bids-motion" in res.stdout
    assert res.stderr == ""
