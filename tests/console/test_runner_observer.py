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
