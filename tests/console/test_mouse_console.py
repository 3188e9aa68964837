"""The console of a mouse session, whose loop runs in the session's process beside the window
(headless, the pointer fed as the live reaching tests feed it): trace frames arrive during each
trial, handed over from the loop's own thread, and each trial's last shown sample is its file's
at the same tick."""

from __future__ import annotations

from functools import partial

import pytest

pytest.importorskip("pygame")

from session.test_live_reaching import ROTATION, counter_rotated, quick

from motorlab.console.live import SessionConsole
from motorlab.recording import read_manifest, read_trial
from motorlab.session.live import LiveOptions
from motorlab.tasks.registry import get_task

TOKEN = "0x00c0ffee12345678"


def reaching_console() -> tuple[SessionConsole, list[dict]]:
    """The reaching task's console (as ``run --monitor`` makes it, without its server) and the
    trace frames it publishes."""
    task = get_task("reaching")
    console = SessionConsole(task="reaching", protocol={"name": "r", "title": "", "description": ""},
                             traces=task.console_traces, sample_fields=task.sample_layout.dtype.names,
                             trial_result=task.trial_result, token=TOKEN)  # fmt: skip
    frames: list[dict] = []
    publish = console.hub.publish

    def keep(message, *, state=False):
        if message.get("type") == "trace":
            frames.append(message)
        publish(message, state=state)

    console.hub.publish = keep
    return console, frames


def watched_mouse_session(tmp_path, monkeypatch, console, lengths):
    """The live reaching tests' headless mouse session (their pointer), watched by ``console``."""
    import session.test_live_reaching as live_reaching

    monkeypatch.setattr(live_reaching, "LiveOptions", partial(LiveOptions, monitor=console))
    path = quick(ROTATION, tmp_path, lengths, max_movement_s=0.8)
    return live_reaching.mouse_session(tmp_path, monkeypatch, path, counter_rotated)[2]


def test_a_mouse_session_shows_its_traces_and_the_last_sample_is_the_files(tmp_path, monkeypatch):
    console, frames = reaching_console()
    outcome = watched_mouse_session(tmp_path, monkeypatch, console, [2, 1])
    assert outcome.status == "complete"
    session = tmp_path / "study" / "sub-P01" / "ses-reach"
    manifest = read_manifest(session / "session.json")
    assert console.snapshot()["session"]["traces"][:3] == ["force_cmd_n", "x_m", "y_m"]
    for entry in manifest["trials"]:
        record = read_trial(session / entry["file"])
        mine = [f for f in frames if f["run"] == entry["run"]]
        # Frames during the trial, not only its end (a reach of about 1 s at the window's rate).
        assert len(mine) >= 5, len(mine)
        ticks = [t for f in mine for t in f["tick"]]
        assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
        last = mine[-1]
        assert last["tick"][-1] == record.n_ticks - 1
        for field in ("x_m", "y_m", "cursor_x_m", "cursor_y_m"):
            assert last["fields"][field][-1] == float(record.samples[field][-1]), field
        # every shown sample is the file's at its tick
        for f in mine:
            for tick, x in zip(f["tick"], f["fields"]["x_m"], strict=True):
                assert x == float(record.samples["x_m"][tick])


def test_an_abort_from_the_console_stops_a_running_mouse_trial_through_the_ramp(
    tmp_path, monkeypatch
):
    console, _ = reaching_console()
    publish = console.hub.publish

    def abort_in_run_2(message, *, state=False):
        publish(message, state=state)
        trial = message.get("trial") or {}
        if state and trial.get("run") == 2 and console.wanted() is None:
            assert console.request("abort", TOKEN) == 204  # the page's abort button, run 2 on

    console.hub.publish = abort_in_run_2
    outcome = watched_mouse_session(tmp_path, monkeypatch, console, [3, 1])
    assert outcome.status == "aborted"
    manifest = read_manifest(tmp_path / "study" / "sub-P01" / "ses-reach" / "session.json")
    assert [t["run"] for t in manifest["trials"]] == [1]  # run 2 stopped, never recorded
    (dropped,) = [e for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert dropped["run"] == 2 and dropped["reason"] == "abort"
    # the guard's abort (the ESC key's), then its ramp to zero before the loop stopped
    (abort,) = [e for e in dropped["events"] if e.get("reason") == "operator abort"]
    ended = [e for e in dropped["events"] if e["type"] == "abort" and "ticks" in e]
    assert ended and ended[0]["t_s"] > abort["t_s"] and dropped["ticks"] == ended[0]["ticks"]
    assert manifest["events"][-1]["type"] == "session_aborted"
    assert console.snapshot()["dropped"][0]["force_end"] == "ramped"
