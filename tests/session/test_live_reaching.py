"""Live reaching sessions: a headless mouse rotation session, the refusals, resume and replace."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _reaching import ROOT, live_protocol

from motorlab.errors import DataExistsError, SessionError
from motorlab.recording import StudyLayout, read_trial
from motorlab.session.live import LiveOptions
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.engine import clamp_cursor, rotate_cursor
from motorlab.tasks.reaching.live import (
    ReachSession,
    check_reaching_options,
    claim_session,
    feedback_message,
    run_reaching_session,
)
from motorlab.tasks.reaching.schedule import compile_reaching_schedule

ROTATION = ROOT / "protocols" / "reaching-rotation.yaml"
SPEC = ReachSession.spec  # before any test wraps it
CURL = ROOT / "protocols" / "reaching-curl-channel.yaml"


def quick(source: Path, folder: Path, lengths, **timing) -> Path:
    """``source`` cut to ``lengths`` trials per phase, with a short hold and go delay.  The
    in-process mouse loop runs without real-time priority, so the watchdog is the most lenient
    a protocol allows (1 s): these tests check the cursor and the session's flow, and a loaded
    test machine stalls a loop by more than 0.25 s now and then."""
    timing = {"hold_s": 0.1, "go_delay_s": 0.05, "max_movement_s": 2.0,
              "peak_speed_m_s": [0.15, 0.6], **timing}  # fmt: skip
    return live_protocol(source, folder, lengths, timing=timing, watchdog_s=1.0)


class Pointer:
    """Stands in for ``pygame.mouse.get_pos``: the hand rests on the start for ``rest_s``, then
    reaches ``aim(spec)`` along a minimum-jerk path over ``move_s``.

    Its clock is the loop's: the mouse device reads the pointer once per tick, so the n-th read
    since :meth:`begin` is at n / ``rate_hz``.  A wall clock would start at ``begin``, before
    the loop's set-up, and a loaded machine's slow set-up (or a stall in the hold) would move
    the hand out of the start before the hold was done.
    """

    def __init__(self, display, aim, rate_hz, *, rest_s=0.35, move_s=0.25):
        self.display = display
        self.aim = aim
        self.rate_hz = float(rate_hz)
        self.rest_s, self.move_s = rest_s, move_s
        self.spec = None
        self.reads = 0

    def begin(self, spec) -> None:
        self.spec, self.reads = spec, 0

    def __call__(self):
        d = self.display
        if self.spec is None:
            return (d.width_px // 2, d.height_px // 2)
        t = self.reads / self.rate_hz
        self.reads += 1
        u = min(max((t - self.rest_s) / self.move_s, 0.0), 1.0)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        x, y = s * np.asarray(self.aim(self.spec))
        return (
            round(d.width_px / 2 + x * d.pixels_per_m),
            round(d.height_px / 2 - y * d.pixels_per_m),
        )


def mouse_session(tmp_path, monkeypatch, protocol_path, aim, *, resume=False, stop_after=None):
    import pygame

    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    proto = load_protocol(protocol_path, task="reaching")
    plan = compile_reaching_schedule(proto, "P01", seed=0)
    pointer = Pointer(proto.display, aim, proto.rates.haptic_hz)
    monkeypatch.setattr(pygame.mouse, "get_pos", pointer)

    def spec(self, run, trial):
        made = SPEC(self, run, trial)
        if stop_after is not None and run > stop_after:
            self.signals.received = "SIGINT"
        pointer.begin(made)
        return made

    monkeypatch.setattr(ReachSession, "spec", spec)
    options = LiveOptions(device="mouse", headless=True, snapshot=tmp_path / "frame.png")
    notes = check_reaching_options(proto, plan, options)
    with claim_session(tmp_path / "study", proto, plan, device="mouse", resume=resume) as rec:
        return proto, plan, run_reaching_session(proto, rec, options, passivity_lines=notes,
                                                 out=open(tmp_path / "operator.txt", "a"))  # fmt: skip


def counter_rotated(spec):
    """The hand aim that lands the cursor in the target: the target turned back by the rotation
    (straight at the target on trials without one)."""
    t = spec.trial
    angle = t.perturbation.angle_deg if t.rendered == "rotation" else 0.0
    a = math.radians(t.direction_deg - angle)
    return (0.08 * math.cos(a), 0.08 * math.sin(a))


def test_a_headless_mouse_rotation_session_records_the_rotated_cursor(tmp_path, monkeypatch):
    # 3 baseline trials (one a clamp catch), 4 rotation trials, 2 clamp-block trials
    path = quick(ROTATION, tmp_path, [3, 4, 2], max_movement_s=0.8)
    proto, plan, outcome = mouse_session(tmp_path, monkeypatch, path, counter_rotated)
    assert outcome.status == "complete" and outcome.trials_recorded == len(plan.trials) == 9
    files = [f.path for f in StudyLayout(tmp_path / "study").iter_trial_files()]
    assert len(files) == 9
    kinds = set()
    for f, trial in zip(files, plan.trials, strict=True):
        rec = read_trial(f)
        s = rec.samples
        assert rec.metadata["rendered"] == trial.rendered and rec.metadata["device"] == "mouse"
        hand = np.column_stack([s["x_m"], s["y_m"]])
        cursor = np.column_stack([s["cursor_x_m"], s["cursor_y_m"]])
        if trial.rendered == "rotation":
            expected = rotate_cursor(hand, rec.metadata["start_m"], math.radians(30.0))
            # the hand went 30 deg clockwise of the target, the cursor straight at it
            assert any(e["type"] == "reached" for e in rec.events)
        elif trial.rendered == "clamp":
            expected = clamp_cursor(hand, rec.metadata["start_m"], rec.metadata["target_m"])
        else:
            expected = hand
        np.testing.assert_allclose(cursor, expected, rtol=0, atol=1e-12)
        kinds.add(trial.rendered)
        moving = s["phase"] == 1
        assert np.hypot(*hand[moving].T).max() > 0.06  # the pointer really reached
        assert rec.metadata["loop"]["nominal_period_s"] == 1 / proto.rates.haptic_hz
        assert not np.column_stack([s["force_x_n"], s["force_y_n"]]).any()  # no motors
    assert kinds == {"none", "rotation", "clamp"}
    manifest = json.loads((tmp_path / "study/sub-P01/ses-reach/session.json").read_text())
    assert manifest["status"] == "complete" and manifest["format"] == "motorlab-reach-session/1"
    assert (tmp_path / "frame.png").stat().st_size > 1000
    said = (tmp_path / "operator.txt").read_text()
    assert "session complete: 9 reaches" in said


def test_an_interrupted_session_resumes_at_the_next_reach_and_is_never_overwritten(
    tmp_path, monkeypatch
):
    from motorlab.session.signals import Interrupted

    path = quick(ROTATION, tmp_path, [2, 3], max_movement_s=0.6)
    with pytest.raises(Interrupted):
        mouse_session(tmp_path, monkeypatch, path, counter_rotated, stop_after=2)
    manifest_path = tmp_path / "study/sub-P01/ses-reach/session.json"
    manifest = json.loads(manifest_path.read_text())
    assert manifest["status"] == "interrupted" and len(manifest["trials"]) == 2
    kept = {t["file"]: t["sha256"] for t in manifest["trials"]}
    proto = load_protocol(path, task="reaching")
    plan = compile_reaching_schedule(proto, "P01", seed=0)
    with pytest.raises(DataExistsError, match="--resume"):
        claim_session(tmp_path / "study", proto, plan, device="mouse")
    _, _, outcome = mouse_session(tmp_path, monkeypatch, path, counter_rotated, resume=True)
    assert outcome.status == "complete" and outcome.trials_recorded == 3
    after = json.loads(manifest_path.read_text())
    assert [t["run"] for t in after["trials"]] == [1, 2, 3, 4, 5]
    assert {t["file"]: t["sha256"] for t in after["trials"][:2]} == kept
    # --force moves the old session aside; a resume with another seed is refused
    other = compile_reaching_schedule(proto, "P01", seed=1)
    with pytest.raises(SessionError, match="seed"):
        claim_session(tmp_path / "study", proto, other, device="mouse", resume=True)
    with claim_session(tmp_path / "study", proto, plan, device="mouse", force=True):
        pass
    assert list((tmp_path / "study/sub-P01/.replaced").iterdir())


def options(device="mouse", **kw):
    return LiveOptions(device=device, headless=True, **kw)


def test_force_protocols_are_refused_on_a_device_without_motors(tmp_path):
    proto = load_protocol(CURL, task="reaching")
    plan = compile_reaching_schedule(proto, "P01")
    with pytest.raises(SessionError, match=r"renders no force.*force channels \(phase .baseline"):
        check_reaching_options(proto, plan, options())


@pytest.mark.parametrize("damping, ok", [(None, False), (10.0, False), (51.0, False), (60.0, True)])
def test_force_channels_need_a_passive_wall_with_the_devices_damping(damping, ok, monkeypatch):
    proto = load_protocol(CURL, task="reaching")
    plan = compile_reaching_schedule(proto, "P01")
    monkeypatch.setenv("MOTORLAB_UDP_TOKEN", "0x1")
    opts = options("udp:127.0.0.1:5000", device_damping_n_s_per_m=damping)
    if ok:
        # 2000 N/m at 1 kHz with 50 N s/m of wall damping needs more than 51 N s/m
        (line,) = check_reaching_options(proto, plan, opts)
        assert line.startswith("channel passive") and "51 N s/m" in line
        return
    match = "damping_n_s_per_m" if damping is None else "not passive"
    with pytest.raises(SessionError, match=match):
        check_reaching_options(proto, plan, opts)


@pytest.mark.parametrize(
    "device, kw, match",
    [("sim:adaptive", {}, "resonance-task participant"), ("mouse", {"lsl": True}, "lsl")],
)
def test_devices_and_options_a_reach_cannot_use_are_refused(device, kw, match):
    proto = load_protocol(ROTATION, task="reaching")
    plan = compile_reaching_schedule(proto, "P01")
    with pytest.raises(SessionError, match=match):
        check_reaching_options(proto, plan, options(device, **kw))


def test_speed_feedback_follows_the_protocols_window():
    from motorlab.tasks.reaching.layout import empty_reach_samples

    proto = load_protocol(CURL, task="reaching")  # too fast below 0.35 s, too slow above 0.6 s
    s = empty_reach_samples(1000)
    s["phase"][100:] = 1
    for arrive, message in ((300, "Too fast"), (550, "Good"), (800, "Too slow")):
        s["state"][:] = 2
        s["state"][arrive:] = 3
        assert feedback_message(proto, s, 1000.0) == message
    s["state"][:] = 2
    assert feedback_message(proto, s, 1000.0) == "Time out"
    rotation = load_protocol(ROTATION, task="reaching")  # peak speed window 0.15-0.6 m/s
    s["state"][500:] = 3
    for peak, message in ((0.1, "Too slow"), (0.3, "Good"), (0.9, "Too fast")):
        s["vx_m_s"][:] = 0.0
        s["vx_m_s"][300] = peak
        assert feedback_message(rotation, s, 500.0) == message
