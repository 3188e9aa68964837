"""`--to bids-motion`: the files the BIDS 1.9 motion datatype asks for, with every sample equal
to what read_trial gives, and no error from the official schema-based validator.

Expectations about file names, columns and channel types come from the BIDS specification
(1.9.0, "Motion" modality page: motion.tsv has no header; channels.tsv needs name, component,
type, tracked_point, units; non-motion channels are MISC), not from the exporter.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process
from export.conftest import export_study

from motorlab.recording import SAMPLE_DTYPE

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "export.md"


@pytest.fixture(scope="module")
def bids(study, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bids") / "ds"
    result = export_study(study, out, to="bids-motion", jobs=2)
    assert result.problems == () and result.trials == 29
    return out


def _stem(f, task):
    return f"sub-{f.participant}_ses-{f.seating}_task-{task}"


def _motion_path(bids, f, task):
    return (
        bids / f"sub-{f.participant}" / f"ses-{f.seating}" / "motion"
        / f"{_stem(f, task)}_tracksys-haptic_acq-{f.kind}_run-{f.run:04d}"
    )  # fmt: skip


def test_every_trial_is_a_run_with_motion_channels_sidecar_and_events(bids, trials):
    for f, record in trials:
        task = record.metadata["protocol"]
        base = _motion_path(bids, f, task)
        # No header row: the first line is numbers, one column per channels.tsv row.
        motion = pd.read_csv(f"{base}_motion.tsv", sep="\t", header=None)
        channels = pd.read_csv(f"{base}_channels.tsv", sep="\t", dtype=str, keep_default_na=False)
        assert list(channels.columns[:5]) == ["name", "component", "type", "tracked_point", "units"]
        assert list(channels["name"]) == list(SAMPLE_DTYPE.names)
        assert motion.shape == (record.n_ticks, len(channels))
        for i, name in enumerate(SAMPLE_DTYPE.names):
            if name == "t_s":  # LATENCY: BIDS allows at most microseconds
                np.testing.assert_allclose(motion[i], record.samples[name], rtol=0, atol=5e-7)
            else:
                assert np.array_equal(motion[i].to_numpy(), record.samples[name]), name
        sidecar = json.loads(Path(f"{base}_motion.json").read_text())
        assert sidecar["SamplingFrequency"] == record.metadata["rate_hz"]
        assert sidecar["TaskName"] == task and sidecar["TrialKind"] == f.kind
        systems = record.metadata["systems"]
        if f.kind == "catch":
            assert sidecar["CatchSystem"]["Name"] == systems[1]["name"] == record.metadata["level"]
            assert sidecar["CatchSwitchTime"] == record.metadata["switch_time_s"]
            assert sidecar["CatchSystem"]["G"] == systems[1]["G"]
        else:
            assert "CatchSystem" not in sidecar
        events = pd.read_csv(
            bids / f"sub-{f.participant}" / f"ses-{f.seating}" / "motion"
            / f"{_stem(f, task)}_acq-{f.kind}_run-{f.run:04d}_events.tsv",
            sep="\t", keep_default_na=False,
        )  # fmt: skip
        assert list(events["trial_type"]) == [e["type"] for e in record.events]
        assert list(events["onset"]) == [e["t_s"] for e in record.events]
        assert set(events["trial_kind"]) == {f.kind}
        switch = events[events["trial_type"] == "switch"]
        assert list(switch["system"]) == ([systems[1]["name"]] if f.kind == "catch" else [])


def test_channel_types_follow_the_motion_datatype(bids, trials):
    f, record = trials[0]
    base = _motion_path(bids, f, record.metadata["protocol"])
    channels = pd.read_csv(f"{base}_channels.tsv", sep="\t", dtype=str, keep_default_na=False)
    by_name = channels.set_index("name")
    assert by_name.loc["x1_m", ["component", "type", "units"]].tolist() == ["x", "POS", "m"]
    assert by_name.loc["v1_m_s", ["component", "type", "units"]].tolist() == ["x", "VEL", "m/s"]
    assert by_name.loc["y_m", ["component", "type"]].tolist() == ["y", "POS"]
    assert by_name.loc["t_s", ["type", "units"]].tolist() == ["LATENCY", "s"]
    for name in ("x2_m", "v2_m_s", "a2_m_s2", "force_n", "force_cmd_n", "force_y_n", "system",
                 "phase"):  # fmt: skip
        assert by_name.loc[name, "type"] == "MISC", name
    assert (channels["units"] != "").all() and (channels["tracked_point"] != "").all()


def test_dataset_files_and_provenance(bids, study, trials):
    description = json.loads((bids / "dataset_description.json").read_text())
    assert description["BIDSVersion"] == "1.9.0" and description["DatasetType"] == "raw"
    assert description["GeneratedBy"][0]["Name"] == "motorlab"
    participants = pd.read_csv(bids / "participants.tsv", sep="\t")
    assert list(participants["participant_id"]) == ["sub-P01", "sub-P02"]
    assert set(json.loads((bids / "participants.json").read_text())) >= set(participants.columns)
    # The protocols, byte for byte, under code/, named by their SHA-256.
    for f, record in trials:
        sha = record.metadata["protocol_sha256"]
        task = record.metadata["protocol"]
        copy = bids / "code" / f"protocol-{task}-{sha[:12]}.yaml"
        assert hashlib.sha256(copy.read_bytes()).hexdigest() == sha
        sidecar = json.loads(Path(f"{_motion_path(bids, f, task)}_motion.json").read_text())
        assert copy.relative_to(bids).as_posix() in sidecar["TaskDescription"]
    # Every source file's checksum, computed here from the study itself.
    checksums = pd.read_csv(bids / "sourcedata" / "motorlab" / "checksums.tsv", sep="\t")
    listed = dict(zip(checksums["path"], checksums["sha256"], strict=True))
    for f, _ in trials:
        name = f.path.relative_to(study).as_posix()
        assert listed[name] == hashlib.sha256(f.path.read_bytes()).hexdigest()
    for manifest in study.glob("sub-*/ses-*/session.json"):
        name = manifest.relative_to(study).as_posix()
        assert listed[name] == hashlib.sha256(manifest.read_bytes()).hexdigest()
    assert set(json.loads((bids / "task-short_events.json").read_text())) >= {
        "onset", "duration", "trial_type", "system", "trial_kind",
    }  # fmt: skip


def test_parallel_and_serial_exports_are_identical(study, bids, tmp_path):
    serial = tmp_path / "serial"
    export_study(study, serial, to="bids-motion", jobs=1)
    a = sorted(p.relative_to(bids) for p in bids.rglob("*") if p.is_file())
    b = sorted(p.relative_to(serial) for p in serial.rglob("*") if p.is_file())
    assert a == b
    for rel in a:
        assert (bids / rel).read_bytes() == (serial / rel).read_bytes(), rel


def _validator() -> str | None:
    return shutil.which("bids-validator-deno")


def _documented_warnings() -> set[str]:
    """The warning codes docs/export.md lists (rows of its validator table)."""
    text = DOCS.read_text()
    section = text.split("## What the BIDS validator says", 1)[1].split("\n## ", 1)[0]
    return {
        line.split("|")[1].strip().strip("`")
        for line in section.splitlines()
        if line.startswith("| `")
    }


@pytest.mark.skipif(_validator() is None, reason="bids-validator-deno is in the test extra")
def test_the_official_validator_reports_no_error(bids):
    # Every row of every TSV (the default checks only the first 1000).
    run = subprocess.run(
        [_validator(), str(bids), "--format", "json", "--max-rows", "-1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    report = json.loads(run.stdout)
    issues = report["issues"]["issues"]
    errors = [i for i in issues if i["severity"] == "error"]
    assert errors == [], errors[:3]
    assert run.returncode == 0
    assert report["summary"]["modalities"] == ["motion"]
    assert sorted(report["summary"]["tasks"]) == ["minimal", "short"]
    warnings = {i.get("subCode") or i["code"] for i in issues if i["severity"] == "warning"}
    # docs/export.md explains each warning; a new one must be explained there too.
    assert warnings == _documented_warnings()


@pytest.mark.skipif(_validator() is None, reason="bids-validator-deno is in the test extra")
def test_the_validator_catches_what_the_motion_datatype_requires(bids, tmp_path):
    # The check above can fail: without a channel's tracked_point or the sampling frequency,
    # the validator reports errors.  (It does not notice a header row in _motion.tsv; the
    # read-back test above does: a header would not parse as numbers.)
    broken = tmp_path / "ds"
    shutil.copytree(bids, broken)
    channels = next(broken.rglob("*_channels.tsv"))
    rows = [line.split("\t") for line in channels.read_text().splitlines()]
    channels.write_text("".join("\t".join(r[:3] + r[4:]) + "\n" for r in rows))
    sidecar = next(broken.rglob("*_motion.json"))
    data = json.loads(sidecar.read_text())
    del data["SamplingFrequency"]
    sidecar.write_text(json.dumps(data))
    run = subprocess.run(
        [_validator(), str(broken), "--format", "json", "--max-rows", "-1"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    errors = {
        (i["code"], i.get("subCode"))
        for i in json.loads(run.stdout)["issues"]["issues"]
        if i["severity"] == "error"
    }
    assert ("TSV_COLUMN_MISSING", "tracked_point") in errors
    assert ("SIDECAR_KEY_REQUIRED", "SamplingFrequency") in errors
    assert run.returncode != 0


def test_cli_exports_and_refuses_a_non_empty_folder(study, tmp_path, capsys):
    out = tmp_path / "ds"
    res = motorlab("export", study, "--to", "bids-motion", "--out", out, "--jobs", "2")
    assert res.returncode == 0, res.stderr
    assert f"exported 29 trials of {study} as bids-motion" in res.stdout
    # refused before anything is written: main() in this process, between two real commands
    again = motorlab_in_process("export", study, "--to", "bids-motion", "--out", out, capsys=capsys)
    assert again.returncode == 2
    assert again.stderr.strip().splitlines() == [
        f"error: {out}: the export folder is not empty; choose another one or pass --force "
        "to write over it"
    ]
    # main() in this process: test_verify.py runs --force as a process (on a full disk)
    forced = motorlab_in_process("export", study, "--to", "bids-motion", "--out", out, "--force",
                                 capsys=capsys)  # fmt: skip
    assert forced.returncode == 0, forced.stderr


def test_ids_become_bids_labels_and_collisions_are_refused(tmp_path):
    from motorlab.errors import ExportError
    from motorlab.export.bids import _labels, bids_label
    from motorlab.export.common import TrialSource

    # BIDS labels are alphanumeric (specification, "Common principles": label).
    assert bids_label("erdogan2014-resonance") == "erdogan2014resonance"
    assert bids_label("S-1") == "S1"

    def source(participant, seating):
        return TrialSource(participant, seating, 1, "catch", "x", "x")

    labels = _labels((source("P-01", "S-1"), source("P02", "S2")))
    assert labels == {"participant": {"P-01": "P01", "P02": "P02"},
                      "seating": {"S-1": "S1", "S2": "S2"}}  # fmt: skip
    with pytest.raises(ExportError, match="'P-1' and 'P1' both become the BIDS label 'P1'"):
        _labels((source("P-1", "A"), source("P1", "A")))
