"""Committed golden files: a format change must be a visible decision.

The inputs are rebuilt by tests/data/golden/make_golden.py; if a deliberate change breaks these
tests, regenerate with ``python tests/data/golden/make_golden.py`` and commit the new files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from motorlab.recording import encode_trial, read_trial
from motorlab.recording.schemas import SCHEMA_FILES, schema_files

REPO = Path(__file__).resolve().parents[2]
NAMES = ["catch.mcap", "learning.mcap", "aborted.mcap"]


@pytest.mark.parametrize("name", NAMES)
def test_writer_reproduces_golden_bytes(golden_module, name):
    record, chunk_ticks = golden_module.build_records()[name]
    assert encode_trial(record, chunk_ticks=chunk_ticks) == (golden_module.HERE / name).read_bytes()


@pytest.mark.parametrize("name", NAMES)
def test_golden_reads_back_to_the_inputs(golden_module, name):
    expected, _ = golden_module.build_records()[name]
    back = read_trial(golden_module.HERE / name)
    for field in expected.samples.dtype.names:
        np.testing.assert_array_equal(back.samples[field], expected.samples[field], err_msg=field)
    for field in expected.timing.dtype.names:
        np.testing.assert_array_equal(back.timing[field], expected.timing[field], err_msg=field)
    assert back.events == expected.events
    assert back.metadata == expected.metadata
    assert back.attachments == expected.attachments


def test_golden_catch_file_holds_the_switch(golden_module):
    back = read_trial(golden_module.HERE / "catch.mcap")
    # make_golden.py switches at tick 200 of 400 (t = 0.4 s at 500 Hz).
    assert np.flatnonzero(np.diff(back.samples["system"]))[0] + 1 == 200
    assert [e["type"] for e in back.events] == ["start", "switch", "end"]
    assert back.metadata["switch_time_s"] == 0.4
    aborted = read_trial(golden_module.HERE / "aborted.mcap")
    assert np.count_nonzero(aborted.samples["phase"] == 2) == 100


@pytest.mark.parametrize("name", [*NAMES, "reach-curl.mcap"])
def test_format_1_golden_files_still_read_with_no_envelope(golden_module, name):
    # Format 2 added the envelope to the sample layout; the files format 1 wrote stay readable:
    # every other field as it was written, the envelope NaN (not recorded).
    records = {**golden_module.build_records(), **golden_module.build_reach_records()}
    expected, _ = records[name]
    data = (golden_module.FORMAT_1 / name).read_bytes()
    assert b"motorlab-trial/1" in data[:64] and b"envelope" not in data
    back = read_trial(golden_module.FORMAT_1 / name)
    assert back.samples.dtype == expected.samples.dtype
    for field in expected.samples.dtype.names:
        if field == "envelope":
            assert np.isnan(back.samples[field]).all()
        else:
            np.testing.assert_array_equal(back.samples[field], expected.samples[field], field)
    for field in expected.timing.dtype.names:
        np.testing.assert_array_equal(back.timing[field], expected.timing[field], err_msg=field)
    assert back.events == expected.events and back.metadata == expected.metadata


def test_format_2_files_say_so_and_carry_the_envelope(golden_module):
    data = (golden_module.HERE / "catch.mcap").read_bytes()
    assert b"motorlab-trial/2" in data[:64] and b"float64 envelope" in data
    back = read_trial(golden_module.HERE / "catch.mcap")
    assert back.samples["envelope"][0] == 0.0 and back.samples["envelope"][50] == 1.0


def _all_schema_files() -> dict[str, str]:
    """The shared schemas and every installed task's sample message, by file name."""
    from motorlab.tasks.registry import get_task, installed

    return schema_files(get_task(name).sample_layout for name in installed())


#: Rewrites data_schema/ from the package (the tasks' layouts collected through the registry).
REGENERATE = (
    'python -c "from motorlab.recording.schemas import export_schema_files; '
    "from motorlab.tasks.registry import get_task, installed; "
    "export_schema_files('data_schema', [get_task(n).sample_layout for n in installed()])\""
)


@pytest.mark.parametrize("name", sorted(_all_schema_files()))
def test_data_schema_folder_holds_the_schemas_written_into_files(name):
    on_disk = (REPO / "data_schema" / name).read_bytes().decode("utf-8")
    assert on_disk == _all_schema_files()[name], (
        f"data_schema/{name} differs from the schema the package writes; run: {REGENERATE}"
    )


def test_data_schema_holds_both_tasks_sample_messages():
    assert {"Sample.msg", "ReachSample.msg", "LoopTiming.msg"} <= set(_all_schema_files())


def test_regenerating_data_schema_writes_what_the_test_compares(tmp_path):
    import subprocess
    import sys

    command = REGENERATE.split(" ", 2)[2].strip('"').replace("'data_schema'", repr(str(tmp_path)))
    subprocess.run([sys.executable, "-c", command], check=True, timeout=120)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == _all_schema_files()


def test_event_schema_is_valid_json_schema_and_accepts_written_events(golden_module):
    import json

    import jsonschema

    schema = json.loads(SCHEMA_FILES["event.schema.json"])
    jsonschema.Draft202012Validator.check_schema(schema)
    for record, _ in golden_module.build_records().values():
        for event in record.events:
            jsonschema.validate(event, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"type": "start"}, schema)
