"""The exports take what differs per task from the task's view, found by the file's schema."""

from __future__ import annotations

import json
import shutil

import numpy as np
from export.conftest import export_study

from motorlab.recording import SampleLayout, TrialRecord, read_trial, sha256_file, write_trial

LAB = SampleLayout(
    "lab_msgs/msg/HoldSample", "/hold_sample", "float64 t_s\nfloat64 x_m\nuint8 phase\n"
)


def _with_a_lab_trial(study, folder):
    """A copy of ``study`` whose first trial is rewritten as a lab task's (same metadata,
    listed with its new checksum): a trial of a task no installed package declares."""
    out = folder / "study"
    shutil.copytree(study, out, symlinks=True)
    session = sorted(out.glob("sub-*/ses-*"))[0]
    manifest = json.loads((session / "session.json").read_text())
    entry = manifest["trials"][0]
    path = session / entry["file"]
    record = read_trial(path)
    samples = LAB.empty(record.n_ticks)
    samples["t_s"] = record.samples["t_s"]
    samples["x_m"] = record.samples["x1_m"]
    write_trial(path, TrialRecord(samples, record.timing, record.events, record.metadata,
                                  record.attachments, layout=LAB), overwrite=True)  # fmt: skip
    entry["sha256"] = sha256_file(path)
    (session / "session.json").write_text(json.dumps(manifest))
    return out, path.relative_to(out).as_posix()


def test_a_trial_of_no_installed_task_is_left_out_named(study, tmp_path):
    copy, name = _with_a_lab_trial(study, tmp_path)
    for to in ("bids-motion", "csv", "nwb"):
        result = export_study(copy, tmp_path / to, to=to, jobs=1)
        why = {p.file: p.problem for p in result.problems}
        assert why == {
            name: "samples of 'lab_msgs/msg/HoldSample': no installed task records them "
            "(known: motorlab_msgs/msg/ReachSample, motorlab_msgs/msg/Sample, "
            "motorlab_msgs/msg/TrackingSample)"
        }, to
    assert np.all(read_trial(copy / name).samples["phase"] == 0)


def test_no_views_means_every_trial_is_left_out_and_said_so(study, tmp_path):
    result = export_study(study, tmp_path / "csv", to="csv", jobs=1, views={})
    assert result.trials == 0 and result.problems
    assert all("no installed task records them (known: none)" in p.problem
               for p in result.problems)  # fmt: skip


def test_the_command_collects_the_views_of_the_tasks_that_declare_them():
    from motorlab.recording import SAMPLE_LAYOUT
    from motorlab.tasks.reaching.layout import LAYOUT as REACH
    from motorlab.tasks.registry import export_views, task_for_schema
    from motorlab.tasks.tracking.layout import LAYOUT as TRACKING

    views = export_views()
    assert {k: v.task for k, v in views.items()} == {
        SAMPLE_LAYOUT.schema_name: "resonance",
        REACH.schema_name: "reaching",
        TRACKING.schema_name: "tracking",
    }
    assert task_for_schema(REACH.schema_name).name == "reaching"
    assert task_for_schema("lab_msgs/msg/HoldSample") is None


def test_a_task_without_a_view_of_a_format_has_its_trials_left_out_of_it(study, tmp_path):
    import dataclasses

    from motorlab.tasks.registry import export_views

    views = {k: dataclasses.replace(v, bids=None, nwb=None, csv=None)
             for k, v in export_views().items()}  # fmt: skip
    for to, word in (("bids-motion", "BIDS"), ("csv", "CSV"), ("nwb", "NWB")):
        result = export_study(study, tmp_path / to, to=to, jobs=1, views=views)
        assert result.trials == 0 and result.problems, to
        assert all(f"task declares no {word} export" in p.problem for p in result.problems), to
    assert export_study(study, tmp_path / "mat", to="mat", jobs=1, views=views).complete
