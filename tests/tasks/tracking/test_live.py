"""Live tracking sessions: a headless mouse session under a rotation and a mirror, the refusals.

The mouse stands in for ``pygame.mouse.get_pos`` (SDL's dummy video driver, no window): a
pointer that moves the hand on a slow circle; what the files record is compared with what
the plant makes of the recorded hand.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from tasks.tracking._pointer import Pointer

from motorlab.errors import SessionError
from motorlab.recording import StudyLayout, read_trial
from motorlab.session.live import LiveOptions
from motorlab.tasks import loads_protocol
from motorlab.tasks.tracking.live import (
    check_tracking_options,
    claim_session,
    plan_live,
    run_tracking_session,
)

# Short trials (the sessions run in real time): T = 1 s (base 1 Hz, the shortest period a
# protocol may have), a lead-in of one period of the lowest frequency (2 Hz), 1.5 s in all; a
# lenient watchdog, as the in-process mouse loop runs without real-time priority on a loaded
# machine.
DOC = """\
format_version: 1
task: tracking
name: live
seed: 4
trial_s: 1.5
target:
  period_s: 1.0
  lead_in_s: 0.5
  x_frequencies_hz: [2.0]
  y_frequencies_hz: [3.0]
  peak_speed_m_s: 0.1
phases:
  - {{name: baseline, trials: 1, plant: {{kind: direct}}}}
  - {{name: exposure, trials: 1, plant: {plant}}}
rates: {{haptic_hz: {rate}, display_hz: 60}}
safety: {{force_limit_n: 10.0, watchdog_period_s: 1.0}}
"""


def _session(tmp_path, monkeypatch, plant: str):
    import pygame

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    protocol = loads_protocol(DOC.format(plant=plant, rate=500), filename="live.yaml")
    d = protocol.display
    pointer = Pointer(500.0, width_px=d.width_px, height_px=d.height_px,
                      pixels_per_m=d.pixels_per_m)  # fmt: skip
    monkeypatch.setattr(pygame.mouse, "get_pos", pointer)
    options = LiveOptions(device="mouse", headless=True, snapshot=tmp_path / "frame.png")
    plan, notes = plan_live(protocol, "P01", seed=0, options=options)
    with claim_session(tmp_path / "study", protocol, plan, device="mouse") as recorder:
        outcome = run_tracking_session(protocol, recorder, options, notes=notes,
                                       out=open(tmp_path / "operator.txt", "a"))  # fmt: skip
    files = [f.path for f in StudyLayout(tmp_path / "study").iter_trial_files()]
    return protocol, outcome, [read_trial(f) for f in files]


@pytest.mark.parametrize(
    "plant, matrix",
    [
        ("{kind: rotation, angle_deg: 45}",
         [[math.cos(math.pi / 4), -math.sin(math.pi / 4)],
          [math.sin(math.pi / 4), math.cos(math.pi / 4)]]),
        ("{kind: mirror, axis_deg: 90}", [[-1.0, 0.0], [0.0, 1.0]]),
    ],
    ids=["rotation", "mirror"],
)  # fmt: skip
def test_a_headless_mouse_session_records_the_cursor_the_plant_makes(tmp_path, monkeypatch,
                                                                    plant, matrix):  # fmt: skip
    _protocol, outcome, records = _session(tmp_path, monkeypatch, plant)
    assert outcome.status == "complete" and outcome.trials_recorded == 2
    assert len(records) == 2
    for record, m in zip(records, (np.eye(2), np.asarray(matrix)), strict=True):
        s = record.samples
        hand = np.column_stack([s["hand_x_m"], s["hand_y_m"]])
        cursor = np.column_stack([s["cursor_x_m"], s["cursor_y_m"]])
        np.testing.assert_allclose(cursor, hand @ m.T, rtol=0, atol=1e-12)
        assert np.hypot(*hand.T).max() > 0.015  # the pointer really moved the hand
        assert len(s) == 750 and record.metadata["device"] == "mouse"
        assert not np.column_stack([s["force_x_n"], s["force_y_n"]]).any()  # no motors
        assert math.isfinite(record.metadata["rms_error_m"])
    manifest = json.loads((tmp_path / "study/sub-P01/ses-tracking/session.json").read_text())
    assert manifest["status"] == "complete" and manifest["task"] == "tracking"
    assert (tmp_path / "frame.png").stat().st_size > 1000
    assert "error" in (tmp_path / "operator.txt").read_text()


def test_a_system_plant_is_refused_on_the_mouse_before_anything_is_written(tmp_path):
    protocol = loads_protocol(DOC.format(plant="{kind: system, m: 1.0, b: 5.0, k: 60.0}", rate=500),
                              filename="live.yaml")  # fmt: skip
    with pytest.raises(SessionError) as info:
        check_tracking_options(protocol, LiveOptions(device="mouse", headless=True))
    assert "renders no force" in str(info.value) and "system plant" in str(info.value)
    assert not (tmp_path / "study").exists()


def test_a_session_reports_its_progress_to_a_monitor(tmp_path):
    # The console asks every live session for its progress; a tracking trial lasts the
    # protocol's trial length (here 1.5 s), so the time left is the trials left times that.
    from motorlab.tasks.tracking.live import TrackingSession

    protocol = loads_protocol(DOC.format(plant="{kind: rotation, angle_deg: 30}", rate=500),
                              filename="live.yaml")  # fmt: skip
    options = LiveOptions(device="mouse", headless=True)
    plan, notes = plan_live(protocol, "P01", seed=0, options=options)
    with claim_session(tmp_path / "study", protocol, plan, device="mouse") as recorder:
        session = TrackingSession(protocol, recorder, options, notes=notes,
                                  out=open(tmp_path / "operator.txt", "a"))  # fmt: skip
        got = session.progress()
    assert got == {"planned": 2, "phase": "baseline", "time_left_s": 3.0, "criterion": None,
                   "feedback": None}  # fmt: skip
