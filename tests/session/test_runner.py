"""The shared live runner's flow, with a task's hooks that keep count and trials handed back as
the loop would hand them (the real-time paths are the live tests': test_live*.py)."""

from __future__ import annotations

import io
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pygame")

from _reaching import ROOT

from motorlab.errors import DeviceError
from motorlab.session.live import MAX_UNATTENDED_DROPS, LiveOptions
from motorlab.session.runner import LiveRunner
from motorlab.tasks import load_protocol

RATE_HZ = 500.0


@pytest.fixture(scope="module")
def display_settings():
    return load_protocol(ROOT / "protocols" / "reaching-rotation.yaml", task="reaching").display


class Recorder:
    """The recorder's side the runner touches: begin, note (the manifest's events)."""

    def __init__(self) -> None:
        self.begun = False
        self.events: list[dict] = []

    def begin(self) -> None:
        self.begun = True

    def note(self, event: dict) -> None:
        assert self.begun, "an event before the session was begun"
        self.events.append(event)


class Hooks:
    """A task whose trials end as ``outcomes`` says, one per attempt (None: recorded)."""

    rate_hz = RATE_HZ
    display_hz = 50.0
    in_process = True
    instructions = ("Press SPACE.",)
    trial_word = "go"
    trials_word = "goes"
    pause_titles = {"no_start": "Hold still"}  # noqa: RUF012

    def __init__(self, display_settings, total: int, outcomes, *, device=None) -> None:
        self.display_settings = display_settings
        self.total = total
        self.outcomes = list(outcomes)
        self.device = device
        self.recorded: list[int] = []
        self.ended: list[str] = []
        self.calls: list[str] = []

    def open_device(self):
        if isinstance(self.device, Exception):
            raise self.device
        return self.device or SimpleNamespace(close=lambda: self.calls.append("device closed"))

    def loop_config(self, *, streams):
        raise AssertionError("an in-process task has no loop process")

    def lsl_streams(self):
        raise AssertionError("no --lsl here")

    def done(self):
        return len(self.recorded) >= self.total

    def fresh(self):
        return not self.recorded

    def next_spec(self):
        return SimpleNamespace(run=len(self.recorded) + 1)

    def before_trial(self, spec):
        self.calls.append(f"before {spec.run}")

    def follow_rows(self, spec, rows):
        raise AssertionError("in process")

    def follow_frame(self, spec, lost):
        raise AssertionError("in process")

    def in_process_guard(self, device):
        return None, None

    def tick_frame(self, spec, tick, samples, loop):
        pass

    def after_trial(self, spec, result):
        self.calls.append(f"after {spec.run}")

    def drop_reason(self, result):
        return result.stop

    def record(self, spec, result, started_utc, streamed):
        self.recorded.append(spec.run)
        return None

    def dropped(self, spec):
        return {"task_field": spec.run}

    def completed_count(self):
        return len(self.recorded)

    def end(self, status):
        self.ended.append(status)

    def outcome(self, status):
        return status


class CannedRunner(LiveRunner):
    """Each trial ends as its hooks' next outcome says, 0.2 s in, without a device loop."""

    def _in_process(self, spec, device):
        stop = self.hooks.outcomes.pop(0)
        samples = np.zeros(int(0.2 * RATE_HZ))
        data = SimpleNamespace(samples=samples, events=[{"type": "start"}, {"type": "end"}])
        return SimpleNamespace(data=data, stop=stop, force_end="ramped", extra={},
                               clock_start_s=float("nan"))  # fmt: skip


def run(hooks, *, attended=False):
    out = io.StringIO()
    recorder = Recorder()
    options = LiveOptions(device="mouse", headless=True, attended=attended)
    runner = CannedRunner(hooks, recorder, options, attended=attended, notes=("a note",), out=out)
    return runner, recorder, out


def test_unattended_drops_in_a_row_abort_and_each_is_noted(display_settings):
    hooks = Hooks(display_settings, 5, ["safety"] * MAX_UNATTENDED_DROPS)
    runner, recorder, out = run(hooks)
    assert runner.run() == "aborted"
    dropped = [e for e in recorder.events if e["type"] == "trial_dropped"]
    assert [(e["run"], e["reason"], e["task_field"]) for e in dropped] == [(1, "safety", 1)] * 3
    assert recorder.events[-1] == {
        "type": "session_aborted",
        "reason": f"{MAX_UNATTENDED_DROPS} trials in a row stopped early (safety)",
    }
    assert hooks.ended == ["aborted"]
    assert (runner.recorded, runner.dropped) == (0, MAX_UNATTENDED_DROPS)
    lines = out.getvalue().splitlines()
    assert lines[0] == "a note"  # said once the session is begun
    assert lines[1] == "run 1: dropped (safety) after 0.20 s; force ramped to zero"
    assert "device closed" in hooks.calls


def test_a_recorded_trial_resets_the_count_of_drops_in_a_row(display_settings):
    # two drops, a trial, two drops, a trial: never three in a row, so the session completes
    outcomes = ["no_start", "watchdog", None, "pause", "link_lost", None]
    hooks = Hooks(display_settings, 2, outcomes)
    runner, recorder, out = run(hooks)
    assert runner.run() == "complete"
    assert hooks.recorded == [1, 2]
    assert hooks.ended == ["complete"]
    assert [e["run"] for e in recorder.events] == [1, 1, 2, 2]
    assert out.getvalue().splitlines()[-1] == "session complete: 2 goes (2 this run, 4 dropped)"
    # every attempt is drawn from its start and closed after it, in order
    assert hooks.calls[:4] == ["before 1", "after 1", "before 1", "after 1"]


def test_an_operator_abort_mid_trial_ends_the_session_at_its_first_drop(display_settings):
    hooks = Hooks(display_settings, 3, [None, "abort", None])
    runner, recorder, _ = run(hooks)
    assert runner.run() == "aborted"
    assert hooks.recorded == [1]
    assert runner.dropped == 1
    assert recorder.events[-1] == {"type": "session_aborted",
                                   "reason": "operator abort during a trial"}  # fmt: skip


def test_a_device_that_does_not_open_leaves_the_session_unwritten(display_settings):
    hooks = Hooks(display_settings, 3, [], device=DeviceError("device 'mouse': no answer"))
    runner, recorder, out = run(hooks)
    with pytest.raises(DeviceError, match="no answer"):
        runner.run()
    assert not recorder.begun
    assert hooks.ended == []
    assert "a note" not in out.getvalue()


def test_a_session_with_nothing_left_ends_complete_without_a_trial(display_settings):
    hooks = Hooks(display_settings, 0, [])
    runner, recorder, out = run(hooks)
    assert runner.run() == "complete"
    assert hooks.calls == ["device closed"]
    assert recorder.events == []
    assert "session complete: 0 goes (0 this run, 0 dropped)" in out.getvalue()
