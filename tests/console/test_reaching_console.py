"""The console of a reaching session (udp, the reference peer's reaching hand): the same page
through the task interface, with the reaching task's traces and per-trial results (reach error,
channel adaptation index) equal to what ``motorlab analyze`` writes for the same trials."""

from __future__ import annotations

import asyncio
import csv
import json
import subprocess
import sys
import threading

import numpy as np
import websockets
from _cli import motorlab
from cli.test_run_reaching import udp_protocol
from console._console import environment
from devices.realtime_peer import raised_priority
from session.test_interrupt import free_port

from motorlab.recording import read_manifest, read_trial


def watch(host: str, done: threading.Event, seen: dict) -> None:
    """Keep the newest state and every run's last trace sample until the connection closes
    or, once ``done`` is set, nothing has come for 0.5 s: a client behind a loaded machine's
    session still reads the last state it was sent (stopping at ``done`` could lose it)."""

    async def run():
        async with websockets.connect(f"ws://{host}/ws") as ws:
            while True:
                try:
                    m = json.loads(await asyncio.wait_for(ws.recv(), 0.5))
                except TimeoutError:
                    if done.is_set():
                        return
                    continue
                except websockets.exceptions.ConnectionClosed:
                    return
                if m["type"] == "state":
                    seen["state"] = m
                else:
                    seen["last"][m["run"]] = (
                        m["tick"][-1],
                        {k: v[-1] for k, v in m["fields"].items()},
                    )

    asyncio.run(run())


def test_a_reaching_session_shows_its_reaches_and_their_results(tmp_path, sessions):
    port = free_port()
    env = environment(MOTORLAB_UDP_TOKEN="0x00c0ffee12345678")
    peer = subprocess.Popen(
        [sys.executable, "-m", "motorlab.devices.udp_peer", "--port", str(port), "--rate", "1000",
         "--quiet", "--reach", "0.1"], env=env, preexec_fn=raised_priority,
    )  # fmt: skip
    study = tmp_path / "study"
    seen, done = {"state": None, "last": {}}, threading.Event()
    try:
        session = sessions(udp_protocol(tmp_path), study, "--monitor", "0", "--device-damping",
                           "60", device=f"udp:127.0.0.1:{port}", seating=None, env=env)  # fmt: skip
        client = threading.Thread(target=watch, args=(session.url.split("//")[1].rstrip("/"),
                                                      done, seen))  # fmt: skip
        client.start()
        assert session.wait(timeout_s=240) == 0, session.out.read_text()
    finally:
        done.set()
        peer.kill()
        peer.wait()
    client.join(timeout=30)
    state = seen["state"]
    assert state["status"] == "complete" and state["session"]["task"] == "reaching"
    assert state["session"]["traces"][:3] == ["force_cmd_n", "x_m", "y_m"]
    assert state["progress"]["planned"] == 4
    assert [r["run"] for r in state["results"]] == [1, 2, 3, 4]
    manifest = read_manifest(study / "sub-P01" / "ses-reach" / "session.json")
    # Every reach's last trace sample is the file's at that tick.
    for entry in manifest["trials"]:
        tick, values = seen["last"][entry["run"]]
        record = read_trial(study / "sub-P01" / "ses-reach" / entry["file"])
        assert tick == record.n_ticks - 1
        for field in ("x_m", "y_m", "cursor_x_m", "cursor_y_m"):
            assert values[field] == float(record.samples[field][tick]), field
    # The results are the analysis's, trial by trial.
    analysed = motorlab("analyze", study, "--out", tmp_path / "results", "--bootstrap", "5")
    assert analysed.returncode == 0, analysed.stderr
    with (tmp_path / "results" / "trials.csv").open() as fh:
        table = {int(r["run"]): r for r in csv.DictReader(fh)}
    for result in state["results"]:
        row = table[result["run"]]
        for key, column in (("reach_error_m", "max_perpendicular_error_m"),
                            ("adaptation_index", "adaptation_index")):  # fmt: skip
            want = float(row[column]) if row[column] not in ("", "nan") else None
            got = result["values"][key]
            assert (got is None and (want is None or np.isnan(want))) or np.isclose(got, want)
    assert any(r["values"]["adaptation_index"] is not None for r in state["results"])
