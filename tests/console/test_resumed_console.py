"""A resumed session's console: its counts and its learning curve include the trials the
session recorded before it stopped, each result computed from that trial's file."""

from __future__ import annotations

import json
import os
import signal
import time

import httpx2 as httpx
from console._console import environment

from motorlab.recording import read_manifest


def test_a_resumed_session_shows_its_earlier_trials(tmp_path, protocol_file, sessions):
    study = tmp_path / "study"
    manifest_path = study / "sub-P01" / "ses-A" / "session.json"
    first = sessions(protocol_file, study, "--monitor", "0", env=environment())
    deadline = time.monotonic() + 60
    while not (manifest_path.exists() and len(read_manifest(manifest_path)["trials"]) >= 2):
        assert time.monotonic() < deadline and first.proc.poll() is None
        time.sleep(0.05)
    os.killpg(first.proc.pid, signal.SIGINT)
    assert first.wait() == 130
    before = len(read_manifest(manifest_path)["trials"])
    assert 2 <= before < 6

    second = sessions(protocol_file, study, "--monitor", "0", "--resume", env=environment())
    state = httpx.get(second.url + "api/state").json()
    while state["status"] == "starting":  # served before the session is begun
        time.sleep(0.05)
        state = httpx.get(second.url + "api/state").json()
    assert state["recorded"] == before
    last = None
    while second.proc.poll() is None:  # the state as the session runs on (polled)
        try:
            last = httpx.get(second.url + "api/state").json()
        except httpx.HTTPError:
            break
        time.sleep(0.1)
    assert second.wait() == 0
    assert last is not None
    runs = sorted(r["run"] for r in last["results"])
    assert runs[:before] == list(range(1, before + 1))  # the earlier trials are on the curve
    manifest = read_manifest(manifest_path)
    assert manifest["status"] == "complete" and len(manifest["trials"]) == 6
    assert json.dumps(last["results"][0]["values"])  # computed, not a problem
    assert last["results"][0]["problem"] is None
