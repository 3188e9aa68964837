"""Reaching trials in trial files: the ReachSample message, round trips, both readers, inspect.

The reaches are minimum-jerk (Flash & Hogan 1985, J. Neurosci. 5(7): 1688-1703:
x(tau) = D (10 tau^3 - 15 tau^4 + 6 tau^5)), written here with numpy; the curl field
F = B (v_y, -v_x) and the channel F_x = -K x - b v_x are the textbook formulas (Shadmehr &
Mussa-Ivaldi 1994; Scheidt et al. 2000), also written here, not taken from motorlab.engine.
The official ``mcap`` reader with ``mcap-ros2-support`` is the reference decoder.
"""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest
from recording.conftest import load_make_golden, official_read
from typer.testing import CliRunner

from motorlab.cli.main import app
from motorlab.errors import CorruptFileError, RecordingError
from motorlab.recording import (
    SAMPLE_DTYPE,
    SAMPLE_LAYOUT,
    TIMING_DTYPE,
    TrialRecord,
    empty_timing,
    encode_trial,
    read_trial,
    salvage_trial,
    schemas,
    summarize_trial,
    write_trial,
)
from motorlab.recording import writer as writer_module
from motorlab.tasks.reaching import layout as reach_layout
from motorlab.tasks.reaching.layout import (
    LAYOUT,
    REACH_PHASES,
    REACH_SAMPLE_DTYPE,
    REACH_STATES,
    ReachPhase,
    ReachState,
    empty_reach_samples,
)
from motorlab.tasks.registry import task_for_schema

RATE_HZ = 1000.0


def minimum_jerk_reach(
    perturbation: str, *, n_hold: int = 300, n_move: int = 600, n_after: int = 400, seed: int = 1
) -> TrialRecord:
    """A 12 cm reach at 45 degrees with hand noise, under a curl field, a channel or a rotation."""
    rng = np.random.default_rng(seed)
    n = n_hold + n_move + n_after
    t = np.arange(n) / RATE_HZ
    tau = np.clip((np.arange(n) - n_hold) / n_move, 0.0, 1.0)
    shape = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    rate = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / (n_move / RATE_HZ)
    direction = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4)])
    hand = 0.12 * shape[:, None] * direction + rng.normal(scale=2e-4, size=(n, 2))
    vel = 0.12 * rate[:, None] * direction + rng.normal(scale=1e-3, size=(n, 2))
    samples = empty_reach_samples(n)
    samples["t_s"] = t
    samples["x_m"], samples["y_m"] = hand.T
    samples["vx_m_s"], samples["vy_m_s"] = vel.T
    cursor = hand.copy()
    if perturbation == "curl":
        field = 15.0 * np.column_stack([vel[:, 1], -vel[:, 0]])
    elif perturbation == "channel":
        normal = np.array([-direction[1], direction[0]])
        off = hand @ normal
        speed = vel @ normal
        field = (-2000.0 * off - 50.0 * speed)[:, None] * normal
    elif perturbation == "rotation":
        field = np.zeros((n, 2))
        c, s = np.cos(np.radians(-30.0)), np.sin(np.radians(-30.0))
        cursor = hand @ np.array([[c, s], [-s, c]])
    else:
        raise ValueError(perturbation)
    samples["cursor_x_m"], samples["cursor_y_m"] = cursor.T
    samples["field_x_n"], samples["field_y_n"] = field.T
    forces = np.clip(field, -3.0, 3.0)
    samples["force_x_n"], samples["force_y_n"] = forces.T
    phase = np.full(n, ReachPhase.MOVEMENT, dtype=np.uint8)
    phase[:n_hold] = ReachPhase.HOLD
    phase[-50:] = ReachPhase.RETURN
    samples["phase"] = phase
    state = np.full(n, ReachState.MOVING, dtype=np.uint8)
    state[: n_hold // 2] = ReachState.WAITING
    state[n_hold // 2 : n_hold] = ReachState.GO
    state[n_hold + n_move :] = ReachState.IN_TARGET
    samples["state"] = state
    timing = empty_timing(n)
    timing["t_s"] = t
    timing["period_s"][1:] = 1e-3 + rng.normal(scale=1e-6, size=n - 1)
    timing["busy_s"] = rng.uniform(1e-4, 3e-4, size=n)
    timing["overrun"] = rng.random(n) < 0.01
    events = [
        {"t_s": 0.0, "type": "start"},
        {"t_s": float(t[n_hold // 2]), "type": "go", "target": [0.0849, 0.0849]},
        {"t_s": float(t[n_hold + n_move]), "type": "in_target", "movement_s": n_move / RATE_HZ},
        {"t_s": float(t[-1]), "type": "end"},
    ]
    metadata = {
        "participant": "P11",
        "seating": "2",
        "run": 31,
        "kind": "exposure" if perturbation != "channel" else "catch",
        "perturbation": perturbation,
        "direction_deg": 45.0,
        "rate_hz": RATE_HZ,
    }
    attachments = {"protocol.yaml": b"name: reach\ntask: reaching\n"}
    return TrialRecord(samples, timing, events, metadata, attachments, layout=LAYOUT)


def _same_arrays(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


# ------------------------------------------------------------------------- the message


def _msg_fields(text: str) -> tuple[list[tuple[str, str]], dict[str, int]]:
    fields, constants = [], {}
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        kind, rest = line.split(None, 1)
        if "=" in rest:
            name, value = rest.split("=")
            constants[name.strip()] = int(value)
        else:
            fields.append((rest.strip(), kind))
    return fields, constants


def test_reach_dtype_and_constants_follow_the_msg_text():
    fields, constants = _msg_fields(reach_layout.REACH_SAMPLE_MSG)
    types = {"float64": np.dtype("<f8"), "uint8": np.dtype("u1")}
    assert [name for name, _ in fields] == list(REACH_SAMPLE_DTYPE.names)
    assert all(types[kind] == REACH_SAMPLE_DTYPE[name] for name, kind in fields)
    assert {k[6:]: v for k, v in constants.items() if k.startswith("PHASE_")} == {
        p.name: int(p) for p in ReachPhase
    }
    assert {k[6:]: v for k, v in constants.items() if k.startswith("STATE_")} == {
        s.name: int(s) for s in ReachState
    }
    assert REACH_PHASES == {0: "hold", 1: "movement", 2: "return", 3: "ramp_down"}
    assert REACH_STATES == {0: "waiting", 1: "go", 2: "moving", 3: "in_target", 4: "timeout"}
    # 9-byte record prefix + 22-byte message head + 4-byte CDR header + 12 float64 (format 2:
    # the envelope) + 2 uint8; float64 fields before uint8 fields: CDR adds no padding.
    assert writer_module._sample_record_dtype(REACH_SAMPLE_DTYPE).itemsize == 9 + 22 + 4 + 98
    assert schemas.schema_files([LAYOUT])["ReachSample.msg"] == reach_layout.REACH_SAMPLE_MSG


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("perturbation", ["curl", "channel", "rotation"])
@pytest.mark.parametrize("chunk_ticks", [1, 7, 1000])
def test_minimum_jerk_reach_round_trips_exactly(tmp_path, perturbation, chunk_ticks):
    record = minimum_jerk_reach(perturbation)
    assert record.layout == LAYOUT
    path = tmp_path / "reach.mcap"
    write_trial(path, record, chunk_ticks=chunk_ticks)
    back = read_trial(path)
    assert back.layout == LAYOUT and back.samples.dtype == REACH_SAMPLE_DTYPE
    _same_arrays(back.samples, record.samples)
    _same_arrays(back.timing, record.timing)
    assert back.events == record.events
    assert back.metadata == record.metadata
    assert back.attachments == record.attachments
    assert not back.salvaged
    assert encode_trial(back, chunk_ticks=chunk_ticks) == path.read_bytes()


def test_a_reaching_file_holds_only_the_reaching_sample_schema(tmp_path):
    data = encode_trial(minimum_jerk_reach("curl"))
    assert b"motorlab_msgs/msg/ReachSample" in data and b"/reach_sample" in data
    assert b"motorlab_msgs/msg/Sample" not in data and b"\x07\x00\x00\x00/sample" not in data


def test_empty_reaching_trial_stays_a_reaching_trial(tmp_path):
    path = tmp_path / "empty.mcap"
    write_trial(path, TrialRecord(empty_reach_samples(0), layout=LAYOUT))
    back = read_trial(path)
    assert back.n_ticks == 0 and back.schema_name == "motorlab_msgs/msg/ReachSample"
    assert back.samples.dtype == REACH_SAMPLE_DTYPE


def test_record_samples_take_the_layout_the_task_gives():
    rows = np.zeros(3, dtype=[*REACH_SAMPLE_DTYPE.descr, ("extra", "f4")])
    rows["state"] = ReachState.TIMEOUT
    record = TrialRecord(rows, layout=LAYOUT)
    assert record.layout == LAYOUT and record.samples.dtype == REACH_SAMPLE_DTYPE
    assert list(record.samples["state"]) == [4, 4, 4]
    # Without a layout a record is the default Sample message: reaching rows lack its fields.
    with pytest.raises(RecordingError, match=r"missing fields \['x1_m'"):
        TrialRecord(rows)
    with pytest.raises(RecordingError, match=r"missing fields \['state'\]"):
        TrialRecord(np.zeros(2, dtype=REACH_SAMPLE_DTYPE.descr[:-1]), layout=LAYOUT)


# --------------------------------------------------------------------------- both readers


def test_official_reader_decodes_the_reach_samples(tmp_path):
    record = minimum_jerk_reach("channel")
    path = tmp_path / "reach.mcap"
    write_trial(path, record, chunk_ticks=333)
    ref = official_read(path)
    assert "/sample" not in ref
    samples = ref["/reach_sample"]
    assert len(samples) == record.n_ticks
    for name in REACH_SAMPLE_DTYPE.names:
        got = [getattr(msg, name) for _, msg in samples]
        np.testing.assert_array_equal(got, record.samples[name], err_msg=name)
    np.testing.assert_array_equal(
        [t for t, _ in samples], np.rint(record.samples["t_s"] * 1e9).astype(np.uint64)
    )
    for name in TIMING_DTYPE.names:
        got = [getattr(msg, name) for _, msg in ref["/loop_timing"]]
        np.testing.assert_array_equal(got, record.timing[name], err_msg=name)
    assert [msg for _, msg in ref["/events"]] == read_trial(path).events
    assert ref["metadata"]["trial"]["perturbation"] == "channel"
    assert ref["statistics"].schema_count == 3 and ref["statistics"].channel_count == 3


def _foreign_file(path, record, schema_text=None, payload=None, extra_sample_channel=False):
    """``record`` written by the official writer: channels interleaved in 4 kB chunks."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        w.start(profile="ros2", library="other")
        ids = {}
        for _, name, enc, text in writer_module.schemas_for(LAYOUT):
            if name == LAYOUT.schema_name and schema_text is not None:
                text = schema_text
            ids[name] = w.register_schema(name, enc, text.encode())
        ch_r = w.register_channel(LAYOUT.topic, "cdr", ids[LAYOUT.schema_name])
        ch_t = w.register_channel(schemas.TIMING_TOPIC, "cdr", ids[schemas.TIMING_SCHEMA_NAME])
        if extra_sample_channel:
            sid = w.register_schema(
                schemas.SAMPLE_SCHEMA_NAME, "ros2msg", schemas.SAMPLE_MSG.encode()
            )
            w.register_channel(schemas.SAMPLE_TOPIC, "cdr", sid)
        for i in range(record.n_ticks):
            t = round(float(record.samples["t_s"][i]) * 1e9)
            row = record.samples[i : i + 1].tobytes() if payload is None else payload
            w.add_message(ch_r, t, b"\0\1\0\0" + row, t)
            w.add_message(ch_t, t, b"\0\1\0\0" + record.timing[i : i + 1].tobytes(), t)
        w.finish()
    return path


def test_files_rechunked_by_other_tools_take_the_fallback_and_read_the_same(tmp_path):
    record = minimum_jerk_reach("curl", n_hold=40, n_move=200, n_after=60)
    back = read_trial(_foreign_file(tmp_path / "foreign.mcap", record))
    assert back.layout == LAYOUT
    _same_arrays(back.samples, record.samples)
    _same_arrays(back.timing, record.timing)


# --------------------------------------------------------------------------- golden files


def test_reaching_golden_file_is_reproduced_and_reads_back():
    golden = load_make_golden()
    for name, (record, chunk_ticks) in golden.build_reach_records().items():
        path = golden.HERE / name
        assert encode_trial(record, chunk_ticks=chunk_ticks) == path.read_bytes(), name
        back = read_trial(path)
        _same_arrays(back.samples, record.samples)
        _same_arrays(back.timing, record.timing)
        assert back.events == record.events and back.metadata == record.metadata
        ref = official_read(path)
        for field in REACH_SAMPLE_DTYPE.names:
            got = [getattr(msg, field) for _, msg in ref["/reach_sample"]]
            np.testing.assert_array_equal(got, back.samples[field], err_msg=field)


def test_resonance_golden_files_are_unchanged():
    golden = load_make_golden()
    for name, (record, chunk_ticks) in golden.build_records().items():
        data = (golden.HERE / name).read_bytes()
        assert record.layout == SAMPLE_LAYOUT
        assert encode_trial(record, chunk_ticks=chunk_ticks) == data, name
        assert b"ReachSample" not in data and b"/reach_sample" not in data
        assert data[8 + 9 : 8 + 9 + 4 + 4 + 4 + 16] == b"\4\0\0\0ros2\x10\0\0\0motorlab-trial/2"
        back = read_trial(golden.HERE / name)
        assert back.layout == SAMPLE_LAYOUT and back.samples.dtype == SAMPLE_DTYPE


# ------------------------------------------------------------------------------- inspect


def _golden_reach_path():
    golden = load_make_golden()
    return golden.HERE / "reach-curl.mcap"


def test_inspect_summarises_a_reaching_file():
    path = _golden_reach_path()
    result = CliRunner().invoke(app, ["inspect", str(path)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "participant: P03" in out and "kind: exposure" in out
    assert "ticks:       400 over 0.798 s at 500.0 Hz" in out
    assert "task:        reaching" in out
    # make_golden.py: 25 waiting, 25 go, 300 moving, 50 in the target; hold 50, movement 350.
    assert "states:      waiting 25, go 25, moving 300, in_target 50" in out
    assert "phases:      hold 50, movement 350" in out
    assert "channels:    /reach_sample 400, /loop_timing 400, /events 3" in out
    assert "start@0.000s, go@0.050s, end@0.798s" in out
    assert "y_m [0, 0.1]" in out and "systems:" not in out
    summary = summarize_trial(path, find_task=task_for_schema)
    assert summary.task == "reaching" and summary.codes["state"]["moving"] == 300
    # Peak speed of a minimum-jerk reach: 1.875 D / T, D = |(0.01, 0.1)| m, T = 0.6 s.
    peak = float(re.search(r"peak speed ([0-9.]+) m/s", out)[1])
    assert peak == pytest.approx(1.875 * np.hypot(0.01, 0.1) / 0.6, rel=2e-3)
    assert summary.ranges["field_x_n"][1] == pytest.approx(15.0 * 1.875 * 0.1 / 0.6, rel=1e-4)
    assert summary.ranges["force_x_n"] == (0.0, 1.2)  # clipped to the stand-in limit


def _run_inspect(path, capsys=None) -> subprocess.CompletedProcess:
    """``motorlab inspect PATH`` as a real process, or by ``main()`` in this process when the
    test's ``capsys`` is given (the truncated file's test runs the process)."""
    if capsys is not None:
        from _cli import motorlab_in_process

        return motorlab_in_process("inspect", path, capsys=capsys)
    return subprocess.run(
        [sys.executable, "-m", "motorlab.cli.main", "inspect", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def _one_error_line(done: subprocess.CompletedProcess, path) -> str:
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(path) in lines[0]
    assert "Traceback" not in done.stderr
    return lines[0]


def test_truncated_reaching_file_is_one_line_and_salvages_a_prefix(tmp_path):
    record = minimum_jerk_reach("curl")
    full = tmp_path / "full.mcap"
    write_trial(full, record, chunk_ticks=250)
    path = tmp_path / "cut.mcap"
    path.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.6)])
    with pytest.raises(CorruptFileError, match="end magic is missing") as info:
        read_trial(path)
    assert info.value.salvageable and "\n" not in str(info.value)
    back = salvage_trial(path)
    assert back.salvaged and back.layout == LAYOUT and back.n_ticks % 250 == 0
    assert back.n_ticks >= 500
    np.testing.assert_array_equal(back.samples, record.samples[: back.n_ticks])
    line = _one_error_line(_run_inspect(path), path)
    assert re.search(r"salvage can recover \d+ ticks", line)
    result = CliRunner().invoke(app, ["inspect", "--salvage", str(path)])
    assert result.exit_code == 0 and "SALVAGED" in result.output and "reaching" in result.output


def test_reaching_file_with_another_schema_text_is_refused_in_one_line(tmp_path, capsys):
    changed = reach_layout.REACH_SAMPLE_MSG.replace("uint8 state ", "uint16 state ")
    path = _foreign_file(tmp_path / "wrong.mcap", minimum_jerk_reach("curl"), changed)
    with pytest.raises(RecordingError, match="ReachSample schema this version of motorlab"):
        read_trial(path)
    _one_error_line(_run_inspect(path, capsys), path)


def test_reach_messages_of_the_wrong_size_are_damage(tmp_path, capsys):
    record = minimum_jerk_reach("curl", n_hold=10, n_move=50, n_after=10)
    path = _foreign_file(tmp_path / "short.mcap", record, payload=b"\0" * 82)
    with pytest.raises(CorruptFileError, match=r"ReachSample messages? of 86 bytes, expected 102"):
        read_trial(path)
    assert "expected 102" in _one_error_line(_run_inspect(path, capsys), path)


def test_a_file_with_sample_channels_of_both_tasks_is_refused(tmp_path, capsys):
    record = minimum_jerk_reach("curl", n_hold=10, n_move=50, n_after=10)
    path = _foreign_file(tmp_path / "both.mcap", record, extra_sample_channel=True)
    with pytest.raises(CorruptFileError, match="sample channels of two tasks"):
        read_trial(path)
    _one_error_line(_run_inspect(path, capsys), path)
