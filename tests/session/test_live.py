"""The live session in real time, headless, with a simulated participant in the loop process."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from _protocols import short_protocol

from motorlab.errors import SessionError
from motorlab.protocol import compile_schedule, load_protocol
from motorlab.recording import StudyLayout, read_trial
from motorlab.session.live import LiveOptions, check_options
from motorlab.session.seating import SeatingRecorder
from motorlab.tasks.resonance.live import FrequencyEstimate, run_live_session


@pytest.fixture(scope="module")
def realtime_session(tmp_path_factory):
    """One real-time session of the short protocol with 1 s trials (4 trials at 500 Hz), run
    once: the recording and its loop timing are checked tick by tick, whatever a trial lasts."""
    pytest.importorskip("pygame")
    study = tmp_path_factory.mktemp("study")
    protocol = load_protocol(short_protocol(tmp_path_factory.mktemp("protocol")))
    plan = compile_schedule(protocol, "P01", "A", blocks=1)
    recorder = SeatingRecorder.open(study, protocol, plan, device="sim:adaptive")
    out = io.StringIO()
    png = study / "frame.png"
    options = LiveOptions(device="sim:adaptive", headless=True, snapshot=png)
    outcome = run_live_session(protocol, recorder, options, out=out)
    return study, plan, outcome, out.getvalue(), png


def test_realtime_session_records_every_trial_with_its_loop_timing(realtime_session):
    study, _plan, outcome, text, _ = realtime_session
    assert outcome.status == "complete"
    files = list(StudyLayout(study).iter_trial_files())
    # 2 learning trials + one catch block of the seating's 2 levels (short.yaml, --blocks 1)
    assert [f.kind for f in files] == ["learning", "learning", "catch", "catch"]
    manifest = json.loads((study / "sub-P01" / "ses-A" / "session.json").read_text())
    assert manifest["status"] == "complete"
    assert [t["run"] for t in manifest["trials"]] == [1, 2, 3, 4]
    for f in files:
        record = read_trial(f.path)
        assert record.n_ticks == 500  # 1 s at 500 Hz
        assert record.metadata["paced"] is True
        # every tick's period was measured; the paced loop's median sits at 1/500 s
        period = record.timing["period_s"][1:]
        assert record.timing.shape[0] == record.n_ticks
        assert np.all(period > 0)
        assert abs(np.median(period) - 0.002) < 0.0002
    # the operator saw one line per trial with the loop timing
    assert text.count("recorded (500 ticks)") == 4
    assert "loop period median" in text


def test_headless_session_saves_a_display_frame(realtime_session):
    pygame = pytest.importorskip("pygame")
    *_, png = realtime_session
    image = pygame.image.load(str(png))
    assert image.get_size() == (640, 360)  # short.yaml display settings


def test_fast_is_refused_for_real_devices():
    for device in ("mouse", "udp", "udp:127.0.0.1:47810"):
        with pytest.raises(SessionError, match="--fast"):
            check_options(LiveOptions(device=device, fast=True))
    check_options(LiveOptions(device="sim:adaptive", fast=True))


def test_zero_crossing_estimate_of_a_sinusoid():
    # 1.3 Hz sinusoid sampled at 500 Hz: the estimate is the true frequency (to interpolation).
    t = np.arange(0, 5, 0.002)
    est = FrequencyEstimate()
    for chunk in np.array_split(np.arange(t.size), 50):
        est.update(t[chunk], 0.03 * np.sin(2 * np.pi * 1.3 * t[chunk]))
    assert est.hz == pytest.approx(1.3, rel=1e-3)
    assert np.isnan(FrequencyEstimate().hz)
