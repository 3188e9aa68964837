"""`motorlab run --lsl`: a headless real-time session streams every tick and every trial event,
received by pylsl inlets in another process; marker times agree with the trial files' event
times (after each file's recorded LSL clock offset) within 2 ms."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _cli import motorlab, motorlab_in_process
from _protocols import short_protocol

from motorlab.recording import StudyLayout, read_manifest, read_trial

pylsl = pytest.importorskip("pylsl")

ROOT = Path(__file__).resolve().parents[2]
SHORT = ROOT / "tests" / "data" / "protocols" / "short.yaml"
INLET = Path(__file__).with_name("lsl_inlet.py")
#: The issue's bound on marker vs trial-file event time.
MARKER_TOLERANCE_S = 0.002
CHANNELS = ["x1_m", "v1_m_s", "y_m", "x2_m", "force_n", "force_cmd_n", "system", "safety"]


def _env() -> dict:
    return {**os.environ, "SDL_VIDEODRIVER": "dummy", "SDL_AUDIODRIVER": "dummy"}


@pytest.fixture(scope="module")
def streamed(tmp_path_factory):
    """Run one live session with --lsl while another process records both streams (four 1 s
    trials: the streams are checked tick by tick and event by event, whatever a trial lasts or
    how many there are)."""
    tmp = tmp_path_factory.mktemp("lsl")
    study = tmp / "study"
    got = tmp / "got"
    got.mkdir()
    # A participant id of its own: LSL streams are visible machine-wide.
    participant = f"L{os.getpid()}x{time.monotonic_ns() % 100000}"
    prefix = f"motorlab-short-{participant}-A"
    inlet = subprocess.Popen(
        [sys.executable, str(INLET), prefix, str(got)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        session = motorlab(
            "run", short_protocol(tmp), "--participant", participant, "--seating", "A",
            "--device", "sim:adaptive", "--headless", "--lsl", "--lsl-wait", "60", "--blocks", "1",
            "--data", study, env=_env(), timeout=240,
        )  # fmt: skip
        (got / "stop").write_text("stop")
        _, err = inlet.communicate(timeout=60)
    finally:
        if inlet.poll() is None:
            inlet.kill()
            inlet.wait()
    assert session.returncode == 0, session.stdout + session.stderr
    assert inlet.returncode == 0, err
    assert (got / "ready").exists()
    haptic = np.load(got / "haptic.npz")
    markers = [(json.loads(text), stamp) for text, stamp in json.loads((got / "markers.json")
                                                                       .read_text())]  # fmt: skip
    trials = [read_trial(f.path) for f in StudyLayout(study).iter_trial_files(participant)]
    trials.sort(key=lambda r: r.metadata["run"])
    manifest = read_manifest(StudyLayout(study).manifest_path(participant, "A"))
    return {"haptic": haptic, "markers": markers, "trials": trials, "manifest": manifest,
            "stdout": session.stdout}  # fmt: skip


def _dropped(streamed) -> list[dict]:
    """Trials the session dropped (a watchdog trip when the shared machine stalls, ...): they
    were streamed too, but have no trial file."""
    return [e for e in streamed["manifest"]["events"] if e.get("type") == "trial_dropped"]


def test_every_tick_arrives_with_monotonic_timestamps(streamed):
    haptic, trials = streamed["haptic"], streamed["trials"]
    assert list(haptic["labels"]) == CHANNELS
    assert list(haptic["units"]) == ["m", "m/s", "m", "m", "N", "N", "code", "code"]
    assert float(haptic["nominal_srate"]) == 500.0  # short.yaml's haptic rate
    assert len(trials) == 4  # 2 learning, 1 catch block of 2 (--blocks 1: no wash-out)
    values, stamps = haptic["values"], haptic["stamps"]
    ticks = [r.n_ticks for r in trials]
    # Every tick of every trial, recorded or dropped, and no more.
    assert values.shape == (sum(ticks) + sum(e["ticks"] for e in _dropped(streamed)), 8)
    assert np.all(np.diff(stamps) > 0)
    for record, n in zip(trials, ticks, strict=True):
        lsl = record.metadata["lsl"]
        assert lsl["samples_pushed"] == lsl["ticks"] == n == lsl["ticks_stamped"]
        # The sample of tick 0 is stamped with the recorded offset itself.
        start = int(np.searchsorted(stamps, lsl["clock_offset_s"]))
        assert stamps[start] == lsl["clock_offset_s"]
        mine = values[start : start + n]
        for j, name in enumerate(CHANNELS[:-1]):
            assert np.array_equal(mine[:, j], record.samples[name].astype(float)), name
        # The safety state: 2 exactly where the recorded phase is ramp-down (Phase 2).
        assert np.array_equal(mine[:, -1], np.where(record.samples["phase"] == 2, 2.0, 0.0))
        # Tick times are the loop's own: one period apart, give or take the pacing jitter.
        assert abs(float(np.median(np.diff(stamps[start : start + n]))) - 0.002) < 1e-4


def test_markers_agree_with_the_trial_files_within_2_ms(streamed):
    markers, trials = streamed["markers"], streamed["trials"]
    stamps = [s for _, s in markers]
    assert stamps == sorted(stamps)
    starts = [m for m, _ in markers if m["type"] == "start"]
    assert len(starts) == len(trials) + len(_dropped(streamed))
    for record in trials:
        run = record.metadata["run"]
        offset = record.metadata["lsl"]["clock_offset_s"]
        # This trial's markers: from its start (stamped with the offset itself) to its end.
        first = next(i for i, (m, s) in enumerate(markers) if m["type"] == "start"
                     and m["run"] == run and s == offset)  # fmt: skip
        mine = [(m, s) for m, s in markers[first:] if m["type"] != "feedback"]
        mine = mine[: len(record.events)]
        assert [m["type"] for m, _ in mine] == [e["type"] for e in record.events]
        assert all(m["run"] == run for m, _ in mine)
        # A marker carries the time its event's tick really ran, which the file records too:
        # tick k started sum(period_s[1..k]) after tick 0.  (Not t_s itself: after a stall the
        # paced loop resynchronises, so on a loaded machine late ticks run a few ms after
        # their nominal t_s.)
        ran = np.concatenate([[0.0], np.cumsum(record.timing["period_s"][1:])])
        rate = 1.0 / record.metadata["loop"]["nominal_period_s"]
        for (marker, stamp), event in zip(mine, record.events, strict=True):
            tick = min(round(event["t_s"] * rate), len(ran) - 1)
            assert abs(stamp - (offset + ran[tick])) < MARKER_TOLERANCE_S, (marker, event)
        start = mine[0][0]
        assert (start["kind"], start["system"]) == (
            record.metadata["kind"], record.metadata["systems"][0]["name"],
        )  # fmt: skip
        if record.metadata["kind"] == "catch":
            switch = next(m for m, _ in mine if m["type"] == "switch")
            assert switch["to"] == record.metadata["level"]
    feedback = [m for m, _ in markers if m["type"] == "feedback"]
    shown = [r for r in trials if r.metadata["feedback"] and r.metadata["verdict"] is not None]
    # The last trial's feedback is never shown (the session ends); the others' are.
    assert {m["run"] for m in feedback} == {
        r.metadata["run"] for r in shown if r.metadata["run"] != trials[-1].metadata["run"]
    }
    for dropped in _dropped(streamed):
        # A dropped trial's markers say why it stopped (watchdog, safety, pause...).
        assert any(m["type"] == "stopped" and m["run"] == dropped["run"] for m, _ in markers)


def test_mouse_refuses_lsl_in_one_line(tmp_path, capsys):
    # main() in this process: the refusal comes before anything starts
    res = motorlab_in_process(
        "run", SHORT, "--participant", "P01", "--seating", "A", "--device", "mouse",
        "--headless", "--lsl", "--data", tmp_path / "study", capsys=capsys,
    )  # fmt: skip
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "lsl:" in lines[0] and "mouse" in lines[0]
    assert not (tmp_path / "study").exists()


def test_a_lost_row_is_a_session_error():
    from motorlab.errors import SessionError
    from motorlab.session.lsl import check_complete

    check_complete({"ticks": 10, "samples_pushed": 10, "ticks_stamped": 10})
    with pytest.raises(SessionError, match="1 of 10 ticks"):
        check_complete({"ticks": 10, "samples_pushed": 9, "ticks_stamped": 9})


def test_the_ring_carries_what_the_streams_need():
    """The loop's ring rows hold the hand velocity, y, the force, the system and the tick's
    clock, equal to the recorded samples (run in process, unpaced)."""
    from motorlab.devices.registry import open_device
    from motorlab.protocol import compile_schedule, load_protocol
    from motorlab.session.constraint import YConstraint
    from motorlab.session.machine import SessionMachine
    from motorlab.session.ring import SharedRing
    from motorlab.session.rtloop import RING_DTYPE, run_paced_trial
    from motorlab.session.safety import SafetyGuard

    protocol = load_protocol(SHORT)
    plan = compile_schedule(protocol, "P01", "A")
    machine = SessionMachine(protocol, plan)
    spec = machine.next_trial()
    settings = machine.seating.settings
    device = open_device("sim:adaptive", participant="P01", seed=1)
    with SharedRing.create(RING_DTYPE, spec.n_ticks) as ring:
        before = time.perf_counter()
        result = run_paced_trial(
            spec, device, guard=SafetyGuard(settings.safety, spec.rate_hz),
            constraint=YConstraint(settings.y_constraint), paced=False, ring=ring,
        )  # fmt: skip
        rows = ring.pop_available()
        assert ring.lost == 0
    device.close()
    samples = result.data.samples
    assert rows.size == len(samples)
    for name in ("x1_m", "v1_m_s", "y_m", "x2_m", "force_n"):
        assert np.array_equal(rows[name], samples[name]), name
    assert np.array_equal(rows["system"], samples["system"])
    assert np.all(np.diff(rows["clock_s"]) > 0) and rows["clock_s"][0] >= before


def test_without_pylsl_lsl_is_one_line_and_touches_nothing(tmp_path):
    code = (
        "import sys; sys.modules['pylsl'] = None\n"  # as if pylsl were not installed
        "from motorlab.cli.main import main\n"
        f"sys.argv = ['motorlab', 'run', {str(SHORT)!r}, '-p', 'P01', '-s', 'A', '-d',"
        f" 'sim:adaptive', '--headless', '--lsl', '--data', {str(tmp_path / 'study')!r}]\n"
        "main()\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=_env(), timeout=120)  # fmt: skip
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'motorlab[lsl]'" in lines[0]
    assert not (tmp_path / "study").exists()
