"""The runner's observer hook, with the runner's own test hooks (``tests/session/test_runner.py``):
what an observer is told, and its requests (an abort before a trial, a pause until continued,
notes) acted on through the runner's paths; a task without the hook is refused before
anything is written."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest
from session.test_runner import CannedRunner, Hooks, Recorder, display_settings  # noqa: F401

from motorlab.errors import SessionError
from motorlab.session.live import LiveOptions

TIMING = np.dtype([("t_s", "<f8"), ("period_s", "<f8"), ("busy_s", "<f8"), ("overrun", "u1")])


class ProgressHooks(Hooks):
    def loop_config(self, *, streams):
        # An in-process session's observer is given the loop process's ring fields (the
        # resonance loop's here); nothing else of the configuration is used.
        return SimpleNamespace(ring_fields=None)

    def progress(self):
        return {"planned": self.total, "phase": "go", "time_left_s": None, "criterion": None,
                "feedback": None}  # fmt: skip


class ManifestRecorder(Recorder):
    """The test recorder with the manifest and the places an observer is told about."""

    def __init__(self) -> None:
        super().__init__()
        self.manifest = {"protocol": {"name": "p"}, "device": "mouse", "events": self.events,
                         "trials": []}  # fmt: skip
        self.plan = SimpleNamespace(participant="P01")
        self.label = "A"
        self.layout = SimpleNamespace(root="/nowhere")
        self.session_dir = None
        self.kind = SimpleNamespace(trial_kind=lambda entry: "go")

    def add_note(self, text, *, noted_utc):
        self.note({"type": "note", "noted_utc": noted_utc, "text": text})


class TimedRunner(CannedRunner):
    def _in_process(self, spec, device):
        result = super()._in_process(spec, device)
        result.data.timing = np.zeros(0, dtype=TIMING)
        return result


class Observer:
    """Keeps what it is told; its requests are a script, one per call of ``wanted``."""

    def __init__(self, wanted=(), notes=()) -> None:
        self.calls: list[tuple] = []
        self.script = list(wanted)
        self.notes = list(notes)

    def begun(self, info):
        self.calls.append(("begun", info["participant"], info["completed"]))

    def trial_started(self, spec, progress):
        self.calls.append(("started", spec.run, progress["planned"]))

    def rows(self, rows, lost):
        self.calls.append(("rows",))

    def trial_ended(self, spec, summary):
        self.calls.append(("ended", spec.run, summary["reason"], summary["completed"]))

    def ended(self, status):
        self.calls.append(("session", status))

    def paused(self, on, log):
        self.calls.append(("paused", on))

    def wanted(self):
        return self.script.pop(0) if self.script else None

    def take_notes(self):
        notes, self.notes = self.notes, []
        return notes


def run(hooks, observer):
    recorder = ManifestRecorder()
    options = LiveOptions(device="mouse", headless=True, monitor=observer)
    runner = TimedRunner(hooks, recorder, options, attended=False, out=io.StringIO())
    return runner, recorder


def test_the_observer_is_told_each_trial_and_the_notes_reach_the_manifest(display_settings):  # noqa: F811
    observer = Observer(notes=[("2026-12-24T00:00:00Z", "<b>hand slipped</b>")])
    runner, recorder = run(ProgressHooks(display_settings, 2, [None, "safety", None]), observer)
    assert runner.run() == "complete"
    assert observer.calls == [
        ("begun", "P01", 0), ("started", 1, 2), ("ended", 1, None, 1), ("started", 2, 2),
        ("ended", 2, "safety", 1), ("started", 2, 2), ("ended", 2, None, 2),
        ("session", "complete"),
    ]  # fmt: skip
    (note,) = [e for e in recorder.events if e["type"] == "note"]
    assert note["text"] == "<b>hand slipped</b>"


def test_an_abort_from_the_observer_ends_the_session_before_the_next_trial(display_settings):  # noqa: F811
    hooks = ProgressHooks(display_settings, 3, [None, None, None])
    observer = Observer(wanted=[None, "abort"])
    runner, recorder = run(hooks, observer)
    assert runner.run() == "aborted"
    assert hooks.recorded == [1] and hooks.ended == ["aborted"]
    assert recorder.events[-1] == {"type": "session_aborted",
                                   "reason": "operator abort from the console"}  # fmt: skip
    assert observer.calls[-1] == ("session", "aborted")


def test_a_pause_from_the_observer_waits_until_it_is_lifted(display_settings):  # noqa: F811
    hooks = ProgressHooks(display_settings, 2, [None, None])
    observer = Observer(wanted=[None, "pause", "pause", "pause", None])
    runner, recorder = run(hooks, observer)
    assert runner.run() == "complete"
    kinds = [e["type"] for e in recorder.events]
    assert kinds == ["console_pause", "console_continue"]
    assert ("paused", True) in observer.calls and ("paused", False) in observer.calls
    assert observer.script == []  # it asked until the pause was lifted


def test_a_task_without_progress_is_refused_before_anything_is_written(display_settings):  # noqa: F811
    runner, recorder = run(Hooks(display_settings, 1, [None]), Observer())
    with pytest.raises(SessionError, match="does not report its progress"):
        runner.run()
    assert not recorder.begun


class TitledHooks(ProgressHooks):
    """Each recorded trial is followed by a screen that waits for SPACE."""

    def record(self, spec, result, started_utc, streamed):
        super().record(spec, result, started_utc, streamed)
        return "Well done"


class AfterFirstTrial(Observer):
    """Asks for ``wanted`` (``times`` times) once the first trial has ended."""

    def __init__(self, wanted, times=1_000_000) -> None:
        super().__init__()
        self.want, self.times = wanted, times

    def wanted(self):
        if not any(c[0] == "ended" for c in self.calls) or self.times <= 0:
            return None
        self.times -= 1
        return self.want


def space_after_the_first_trial(monkeypatch, hooks, ready):
    """The keys: SPACE at the instructions; after the first trial, SPACE only once ``ready()``;
    a screen still waiting after 100 polls without it fails the test (the old wait loop never
    looked at the observer, so a request waited for SPACE)."""
    from motorlab.session.display import NEXT
    from motorlab.session.live import Screens

    polls = []

    def keys(screens):
        if not hooks.recorded or ready():
            return {NEXT}
        polls.append(1)
        if len(polls) > 100:
            raise AssertionError("the screen still waits for SPACE")
        return set()

    monkeypatch.setattr(Screens, "keys", keys)
    return polls


def attended(hooks, observer):
    recorder = ManifestRecorder()
    options = LiveOptions(device="mouse", headless=True, monitor=observer)
    return TimedRunner(hooks, recorder, options, attended=True, out=io.StringIO()), recorder


def test_an_abort_from_the_observer_ends_a_session_waiting_for_space(display_settings, monkeypatch):  # noqa: F811
    hooks = TitledHooks(display_settings, 3, [None, None, None])
    observer = AfterFirstTrial("abort")
    polls = space_after_the_first_trial(monkeypatch, hooks, ready=lambda: False)
    runner, recorder = attended(hooks, observer)
    assert runner.run() == "aborted"
    assert hooks.recorded == [1] and hooks.ended == ["aborted"] and len(polls) == 1
    assert recorder.events[-1] == {"type": "session_aborted",
                                   "reason": "operator abort from the console"}  # fmt: skip
    assert observer.calls[-1] == ("session", "aborted")


def test_a_pause_from_the_observer_holds_a_screen_waiting_for_space(display_settings, monkeypatch):  # noqa: F811
    hooks = TitledHooks(display_settings, 2, [None, None])
    observer = AfterFirstTrial("pause", times=3)
    # SPACE is pressed once the pause was lifted (the participant goes on after it)
    space_after_the_first_trial(
        monkeypatch, hooks, ready=lambda: ("paused", False) in observer.calls
    )
    runner, recorder = attended(hooks, observer)
    assert runner.run() == "complete"
    assert [e["type"] for e in recorder.events] == ["console_pause", "console_continue"]
    i = observer.calls.index(("ended", 1, None, 1))
    assert observer.calls[i + 1 : i + 4] == [("paused", True), ("paused", False), ("started", 2, 2)]
