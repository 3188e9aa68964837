"""``--foxglove``: a client speaking the Foxglove WebSocket protocol (``websockets`` and the
protocol's own framing, not motorlab's code) follows a real-time session, on the simulated
participant's loop process and on the mouse, whose loop runs in the session's process.  It subscribes to the
live tick channel and to the trial files' sample channel, decodes the CDR messages with the
schemas the server advertises, and compares them with the trial files."""

from __future__ import annotations

import asyncio
import json
import re
import struct
import threading
import time

import numpy as np
import pytest
import websockets
from console._console import environment

from motorlab.recording import read_manifest, read_trial

#: ros2msg type -> numpy type (the fixed-size types motorlab's schemas use).
ROS = {"float64": "<f8", "int64": "<i8", "uint8": "u1"}


def decoder(schema: str) -> np.dtype:
    """A packed dtype from a ros2msg text (comments and constants skipped)."""
    fields = []
    for line in schema.splitlines():
        line = line.split("#")[0].strip()
        if line and "=" not in line:
            kind, name = line.split()
            fields.append((name, ROS[kind]))
    return np.dtype(fields)


def follow(url: str, topics: tuple[str, ...], done: threading.Event, out: dict) -> None:
    """Subscribe to ``topics`` as they are advertised; keep every message's payload, until the
    connection closes or, once ``done`` is set, nothing has come for 0.5 s (a client behind a
    loaded machine's session still reads what the server sent it)."""

    async def run():
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
            subscribed: dict[int, str] = {}
            channels: set[int] = set()
            while True:
                try:
                    message = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    if done.is_set():  # the session has ended and nothing came for 0.5 s
                        return
                    continue
                except websockets.exceptions.ConnectionClosed:
                    return
                if isinstance(message, str):
                    body = json.loads(message)
                    if body["op"] != "advertise":
                        continue
                    for ch in body["channels"]:
                        # every advertisement, as Foxglove's app does: a channel advertised
                        # anew (the session's wait does, in case a subscription was refused)
                        # is subscribed again
                        if ch["topic"] in topics and ch["id"] not in channels:
                            channels.add(ch["id"])
                            out["schemas"][ch["topic"]] = (ch["schemaName"], ch["schema"])
                            sub = len(subscribed) + 1
                            subscribed[sub] = ch["topic"]
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": sub, "channelId": ch["id"]}]}))  # fmt: skip
                elif message[0] == 0x01:  # message data: op, u32 subscription, u64 log time
                    sub, _stamp = struct.unpack_from("<IQ", message, 1)
                    out["payloads"].setdefault(subscribed[sub], []).append(message[13:])

    asyncio.run(run())


@pytest.mark.parametrize(
    "device",
    [
        "sim:adaptive",  # the loop process's ring, read by the session's thread
        "mouse",  # the loop in the session's process beside the window (headless), its rows
        # handed over from the loop's own thread between ticks
    ],
)
def test_a_foxglove_client_decodes_the_ticks_live_and_the_trial_files_channels(
    tmp_path, brief_protocol_file, sessions, device
):
    pytest.importorskip("foxglove")
    if device == "mouse":
        pytest.importorskip("pygame")
    from motorlab.tasks.resonance.layout import LAYOUT

    study = tmp_path / "study"
    # --foxglove-wait: the first trial waits for this client's subscription to the live ticks,
    # however long a loaded machine takes to run the client's thread
    session = sessions(brief_protocol_file, study, "--foxglove", "0", "--foxglove-wait", "60",
                       "--monitor", "0", device=device, env=environment())  # fmt: skip
    deadline = time.monotonic() + 30
    while not (found := re.search(r"foxglove: (ws://\S+)", session.out.read_text())):
        assert time.monotonic() < deadline and session.proc.poll() is None
        time.sleep(0.05)
    out, done = {"schemas": {}, "payloads": {}}, threading.Event()
    live_topic = "/motorlab/live/ticks"
    topics = (live_topic, LAYOUT.topic, "/events")
    client = threading.Thread(target=follow, args=(found.group(1), topics, done, out))
    client.start()
    try:
        assert session.wait() == 0, session.out.read_text()
    finally:
        done.set()  # the client reads on until the server closes or falls silent
        client.join(timeout=30)

    # The file channel has the file's own schema, and its messages are the file's samples.
    assert out["schemas"][LAYOUT.topic] == (LAYOUT.schema_name, LAYOUT.text)
    file_rows = decoder(LAYOUT.text)
    assert all(p[:4] == b"\x00\x01\x00\x00" for p in out["payloads"][LAYOUT.topic])
    published = np.frombuffer(b"".join(p[4:] for p in out["payloads"][LAYOUT.topic]),
                              dtype=file_rows)  # fmt: skip
    manifest = read_manifest(study / "sub-P01" / "ses-A" / "session.json")
    records = [read_trial(study / "sub-P01" / "ses-A" / t["file"]) for t in manifest["trials"]]
    expected = np.concatenate([r.samples for r in records])
    assert published.tobytes() == expected.astype(file_rows).tobytes()
    events = [json.loads(p) for p in out["payloads"]["/events"]]
    assert events == [e for r in records for e in r.events]

    # The live ticks: at least 99 % of every trial's ticks (the subscription starts with the
    # first trial), equal to the file's samples at the same tick.
    ticks = np.frombuffer(b"".join(p[4:] for p in out["payloads"][live_topic]),
                          dtype=decoder(out["schemas"][live_topic][1]))  # fmt: skip
    for entry, record in zip(manifest["trials"], records, strict=True):
        rows = ticks[ticks["run"] == entry["run"]]
        assert len(np.unique(rows["tick"])) >= 0.99 * record.n_ticks, entry["run"]
        for field in ("x1_m", "x2_m", "force_n", "force_cmd_n"):
            np.testing.assert_array_equal(rows[field], record.samples[field][rows["tick"]])


@pytest.mark.parametrize("wait", ["-1", "nan", "1e9"])
def test_a_bad_foxglove_wait_is_one_line(tmp_path, protocol_file, wait, capsys):
    from _cli import motorlab_in_process

    # main() in this process: the refusal comes before anything starts
    done = motorlab_in_process("run", protocol_file, "-p", "P01", "-s", "A", "--device",
                               "sim:adaptive", "--data", tmp_path / "study", "--headless",
                               "--foxglove", "0", "--foxglove-wait", wait,
                               capsys=capsys)  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--foxglove-wait" in lines[0], done.stderr
    assert not (tmp_path / "study").exists()
