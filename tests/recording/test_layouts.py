"""A task's sample message is data (SampleLayout): any task's trial file records and reads.

The reference decoder is the official ``mcap`` reader with ``mcap-ros2-support``, which reads
the message from the file's own schema text as the ROS 2 tooling does; the dtypes written out
by hand below are the ROS 2 primitive sizes (design.ros2.org, "Interface definition":
float64 8 bytes, float32 4, int16 2, uint8 1).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from recording.conftest import official_read

from motorlab.errors import CorruptFileError, RecordingError
from motorlab.recording import (
    SAMPLE_DTYPE,
    SAMPLE_LAYOUT,
    SampleLayout,
    TrialRecord,
    empty_timing,
    encode_trial,
    parse_ros2msg,
    read_trial,
    schemas,
    summarize_trial,
    write_trial,
)
from motorlab.recording import writer as writer_module

#: A lab's own task, unknown to motorlab: a grip-and-hold message with mixed widths.
HOLD_MSG = """\
# lab_msgs/msg/HoldSample: one tick of a grip-and-hold task.
uint8 PHASE_REST=0
uint8 PHASE_HOLD=1   # holding the target force
uint8 PHASE_RELEASE=2
float64 t_s          # time since the trial start (s)
float64 x_m          # handle position (m)
float32 grip_n       # grip force (N)
int16 level          # target level index
uint8 phase
"""
HOLD = SampleLayout("lab_msgs/msg/HoldSample", "/hold_sample", HOLD_MSG)


def _hold_record(n: int = 700) -> TrialRecord:
    rng = np.random.default_rng(4)
    samples = HOLD.empty(n)
    samples["t_s"] = np.arange(n) / 500.0
    samples["x_m"] = rng.normal(scale=0.01, size=n)
    samples["grip_n"] = rng.uniform(0, 20, size=n).astype(np.float32)
    samples["level"] = rng.integers(-3, 4, size=n)
    samples["phase"] = np.repeat([0, 1, 2], [100, 500, n - 600])
    timing = empty_timing(n)
    timing["t_s"] = samples["t_s"]
    events = [{"t_s": 0.0, "type": "start"}, {"t_s": 0.2, "type": "hold", "level": 2}]
    return TrialRecord(samples, timing, events, {"participant": "L1", "run": 3}, layout=HOLD)


def test_the_row_and_the_codes_come_from_the_message_text():
    assert HOLD.dtype == np.dtype(
        [("t_s", "<f8"), ("x_m", "<f8"), ("grip_n", "<f4"), ("level", "<i2"), ("phase", "u1")]
    )
    assert dict(HOLD.phases) == {0: "rest", 1: "hold", 2: "release"}
    # The resonance message, parsed: the dtype format 2 wrote by hand (eleven float64, then
    # system and phase as uint8), with the codes its constants name.
    assert SAMPLE_DTYPE == np.dtype(
        [(name, "<f8") for name in ("t_s", "x1_m", "v1_m_s", "x2_m", "v2_m_s", "a2_m_s2",
                                    "force_n", "force_cmd_n", "y_m", "force_y_n", "envelope")]
        + [("system", "u1"), ("phase", "u1")]
    )  # fmt: skip
    assert dict(SAMPLE_LAYOUT.codes["phase"]) == {
        0: "before_switch",
        1: "after_switch",
        2: "ramp_down",
    }
    assert dict(SAMPLE_LAYOUT.codes["system"]) == {0: "first", 1: "second"}


@pytest.mark.parametrize("chunk_ticks", [1, 64, 1000])
def test_a_lab_task_records_and_reads_its_own_trials(tmp_path, chunk_ticks):
    # Before SampleLayout the writer knew two tasks and the reader refused this file ("not a
    # motorlab trial file (no channel with schema motorlab_msgs/msg/Sample or ...)").
    record = _hold_record()
    path = tmp_path / "hold.mcap"
    write_trial(path, record, chunk_ticks=chunk_ticks)
    back = read_trial(path)
    assert back.layout == HOLD and back.schema_name == "lab_msgs/msg/HoldSample"
    assert back.samples.dtype == HOLD.dtype
    for name in HOLD.dtype.names:
        np.testing.assert_array_equal(back.samples[name], record.samples[name], err_msg=name)
    assert back.events == record.events and back.metadata == record.metadata
    assert encode_trial(back, chunk_ticks=chunk_ticks) == path.read_bytes()
    ref = official_read(path)
    assert "/sample" not in ref and len(ref["/hold_sample"]) == record.n_ticks
    for name in HOLD.dtype.names:
        got = np.array([getattr(msg, name) for _, msg in ref["/hold_sample"]])
        np.testing.assert_array_equal(got, record.samples[name], err_msg=name)


def test_a_trial_of_no_installed_task_is_summarised_from_its_layout(tmp_path):
    path = tmp_path / "hold.mcap"
    write_trial(path, _hold_record())
    summary = summarize_trial(path, find_task=lambda schema: None)
    assert summary.task is None and summary.schema == "lab_msgs/msg/HoldSample"
    assert summary.phases == {"rest": 100, "hold": 500, "release": 100}
    assert summary.channels == {"/hold_sample": 700, "/loop_timing": 700, "/events": 2}
    assert "samples:     lab_msgs/msg/HoldSample (no installed task records it)" in (
        summary.to_text()
    )
    done = subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "inspect", str(path)],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "lab_msgs/msg/HoldSample" in done.stdout and "phases:      rest 100" in done.stdout


# ------------------------------------------------------------------------- hostile schemas

HOSTILE = {
    "a string": ("float64 t_s\nstring name\n", "is not fixed-size"),
    "a bounded string": ("float64 t_s\nstring<=8 name\n", "is not fixed-size"),
    "an array": ("float64 t_s\nfloat64[3] xyz\n", "is not fixed-size"),
    "a sequence": ("float64 t_s\nfloat64[] trace\n", "is not fixed-size"),
    "a nested type": ("float64 t_s\ngeometry_msgs/Point p\n", "unknown type 'geometry_msgs/Point'"),
    "an unknown type": ("float64 t_s\nfloat16 x\n", "unknown type 'float16'"),
    "a default value": ("float64 t_s\nfloat64 x 1.5\n", "no default values"),
    "a repeated field": ("float64 t_s\nfloat64 x\nfloat64 x\n", "field 'x' declared twice"),
    "padding": ("float64 t_s\nuint8 a\nfloat64 b\n", "needs CDR padding"),
    "a float constant": ("float64 t_s\nfloat64 LIMIT=2.0\n", "integer constant"),
    "a text constant": ("float64 t_s\nuint8 PHASE_A=one\n", "is not an integer"),
    "a code named twice": ("float64 t_s\nuint8 PHASE_A=0\nuint8 PHASE_B=0\nuint8 phase\n",
                           "phase code 0 named twice"),
    "too wide a row": ("".join(f"float64 f{i}\n" for i in range(21)), "more than a trial file"),
    "no fields": ("# nothing\nuint8 PHASE_A=0\n", "declares no fields"),
    "no t_s first": ("float64 x\nfloat64 t_s\n", "the first field must be 'float64 t_s'"),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_a_schema_that_is_not_a_fixed_size_row_is_refused_in_one_line(name):
    text, expected = HOSTILE[name]
    with pytest.raises(RecordingError, match=expected) as info:
        SampleLayout("lab_msgs/msg/Bad", "/bad", text)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("schema_name", "topic"),
    [("Bad", "/bad"), ("lab_msgs/msg/../x", "/bad"), ("lab_msgs/msg/B", "bad"), ("a/b", "/x y")],
)
def test_a_layout_names_its_schema_and_topic_plainly(schema_name, topic):
    with pytest.raises(RecordingError):
        SampleLayout(schema_name, topic, "float64 t_s\n")


def test_parse_refuses_what_is_not_text():
    with pytest.raises(RecordingError, match="expected ros2msg text"):
        parse_ros2msg(b"float64 t_s\n")


def _foreign_file(path, text: str, *, library: str = "other", n: int = 5, row: bytes | None = None):
    """A file written by the official writer whose sample schema is ``text``."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library=library)
        sid = w.register_schema("lab_msgs/msg/Bad", "ros2msg", text.encode())
        cid = w.register_channel("/bad", "cdr", sid)
        tid = w.register_schema(schemas.TIMING_SCHEMA_NAME, "ros2msg",
                                schemas.LOOP_TIMING_MSG.encode())  # fmt: skip
        w.register_channel(schemas.TIMING_TOPIC, "cdr", tid)
        for i in range(n):
            payload = row if row is not None else np.float64(i / 500).tobytes()
            w.add_message(cid, i * 2_000_000, b"\0\1\0\0" + payload, i * 2_000_000)
        w.finish()
    return path


@pytest.mark.parametrize("name", ["a string", "a sequence", "padding", "too wide a row"])
def test_a_file_with_a_hostile_sample_schema_is_refused_in_one_line(tmp_path, capsys, name):
    # ``inspect`` by its main() in this process: the test above runs it as a process, and
    # tests/hostile/test_corpus.py runs its refusals as one
    from _cli import motorlab_here

    text, expected = HOSTILE[name]
    path = _foreign_file(tmp_path / "bad.mcap", text)
    with pytest.raises(RecordingError, match=expected) as info:
        read_trial(path)
    message = str(info.value)
    assert message.startswith(f"{path}: channel /bad uses a lab_msgs/msg/Bad schema")
    assert "\n" not in message
    code, _out, err = motorlab_here("inspect", path, capsys=capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "Traceback" not in err and expected in err, err


def test_messages_shorter_than_the_schema_declares_are_damage(tmp_path):
    path = _foreign_file(tmp_path / "short.mcap", "float64 t_s\nfloat64 x_m\n")
    with pytest.raises(CorruptFileError, match=r"messages? of 12 bytes, expected 20"):
        read_trial(path)


def test_a_file_of_a_newer_format_is_refused_in_one_line(tmp_path):
    path = _foreign_file(tmp_path / "new.mcap", "float64 t_s\n", library="motorlab-trial/3")
    with pytest.raises(RecordingError, match="written by a newer motorlab") as info:
        read_trial(path)
    assert "motorlab-trial/2" in str(info.value) and "\n" not in str(info.value)


def test_a_format_1_file_of_any_layout_gets_a_nan_envelope_after_its_last_float64(tmp_path):
    path = _foreign_file(
        tmp_path / "old.mcap", "float64 t_s\nfloat64 x_m\nuint8 phase\n",
        library="motorlab-trial/1", row=np.zeros(1, "<f8,<f8,u1").tobytes(),
    )  # fmt: skip
    back = read_trial(path)
    assert back.samples.dtype.names == ("t_s", "x_m", "envelope", "phase")
    assert np.isnan(back.samples["envelope"]).all() and back.n_ticks == 5
    # The record is a format 2 record of that layout: written again, it reads back the same.
    again = tmp_path / "again.mcap"
    write_trial(again, back)
    assert read_trial(again).layout == back.layout


def test_the_ring_row_comes_from_the_layout():
    from motorlab.session.rtloop import RING_DTYPE, ring_dtype
    from motorlab.tasks.reaching.layout import LAYOUT

    # The reaching ring row as rtloop.REACH_RING_DTYPE declared it before the layouts: the
    # common head, then hand, cursor, y force, state and whether the target is shown.
    head = RING_DTYPE.descr[:10]
    tail = [("x_m", "<f8"), ("y_m", "<f8"), ("cursor_x_m", "<f8"), ("cursor_y_m", "<f8"),
            ("force_y_cmd_n", "<f8"), ("state", "<i8"), ("target_shown", "<i8")]  # fmt: skip
    assert ring_dtype(LAYOUT.ring_fields) == np.dtype(head + tail)
    assert [n for n, _ in head][-1] == "clock_s"


def test_a_record_writes_the_layout_it_carries():
    assert writer_module.schemas_for(HOLD)[0] == (1, HOLD.schema_name, "ros2msg", HOLD_MSG)
    assert writer_module.channels_for(HOLD)[0] == (1, "/hold_sample", "cdr", 1)
    with pytest.raises(RecordingError, match="expected a SampleLayout"):
        TrialRecord(HOLD.empty(1), layout="lab_msgs/msg/HoldSample")


# --------------------------------------------------------------------------- trial kinds


def test_a_task_of_its_own_names_its_trial_files_with_its_own_kind(tmp_path):
    from motorlab.recording import StudyLayout, parse_trial_name

    study = StudyLayout(tmp_path)
    path = study.trial_path("L1", "1", 3, "hold")
    assert path.name == "sub-L1_ses-1_run-0003_hold.mcap"
    write_trial(path, _hold_record())
    assert [(f.kind, f.run) for f in study.iter_trial_files()] == [("hold", 3)]
    assert parse_trial_name("sub-L1_ses-1_run-003_grip2.mcap") == ("L1", "1", 3, "grip2")


@pytest.mark.parametrize("kind", ["", "Hold", "../x", "a_b", "a-b", "1st", "x" * 33, None, 3])
def test_a_kind_that_is_not_a_plain_word_is_refused(tmp_path, kind):
    from motorlab.recording import StudyLayout, parse_trial_name

    with pytest.raises(RecordingError, match="trial kind: expected a lower-case word"):
        StudyLayout(tmp_path).trial_path("L1", "1", 3, kind)
    if isinstance(kind, str):
        assert parse_trial_name(f"sub-L1_ses-1_run-0003_{kind}.mcap") is None


def test_layouts_and_records_go_to_worker_processes():
    import pickle

    from motorlab.tasks.reaching.layout import LAYOUT

    back = pickle.loads(pickle.dumps(LAYOUT))
    assert back == LAYOUT and back.ring_fields == LAYOUT.ring_fields
    assert dict(back.codes["state"]) == dict(LAYOUT.codes["state"])
    record = pickle.loads(pickle.dumps(_hold_record()))
    assert record.layout == HOLD and record.samples.dtype == HOLD.dtype
