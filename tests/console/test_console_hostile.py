"""Hostile input to the live console: a non-local bind without a token, forged Host and Origin
headers, controls without (or with a wrong) token, oversized and malformed bodies, clients that
never read or send garbage, and many clients at once."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat
import threading
import time

import httpx2 as httpx
import pytest
import websockets
from _cli import motorlab_here
from console._console import TOKEN, environment

from motorlab.console.hub import MAX_CLIENTS, QUEUE_FRAMES
from motorlab.console.live import MAX_BODY_BYTES, SessionConsole
from motorlab.console.web import TOKEN_HEADER, ServerThread, token_matches
from motorlab.recording import read_manifest


def test_a_non_local_bind_without_a_token_is_refused_in_one_line(tmp_path, protocol_file,
                                                                monkeypatch, capsys):  # fmt: skip
    monkeypatch.delenv("MOTORLAB_CONSOLE_TOKEN", raising=False)
    study = tmp_path / "study"
    code, _out, err = motorlab_here(
        "run", protocol_file, "-p", "P01", "-s", "A", "-d", "sim:adaptive", "--headless",
        "--data", study, "--monitor", "0.0.0.0:0", capsys=capsys,
    )  # fmt: skip
    assert code == 2
    assert err.strip().splitlines() == [
        "error: --monitor 0.0.0.0: a console reachable from other machines needs a token; set "
        "$MOTORLAB_CONSOLE_TOKEN or pass --monitor-token-file PATH (mode 600), or bind 127.0.0.1"
    ]
    assert not study.exists()  # refused before anything was written


def test_a_participant_id_with_markup_is_refused_before_anything(tmp_path, protocol_file,
                                                                 capsys):  # fmt: skip
    code, _, err = motorlab_here(
        "run", protocol_file, "-p", "<script>x</script>", "-s", "A", "-d", "sim:adaptive",
        "--headless", "--data", tmp_path / "study", "--monitor", "0", capsys=capsys,
    )  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1 and "participant id" in err
    assert not (tmp_path / "study").exists()


@pytest.mark.parametrize("address", ["nonsense", "127.0.0.1:99999", ":"])
def test_a_bad_monitor_address_is_one_line(tmp_path, protocol_file, address, capsys):
    code, _, err = motorlab_here(
        "run", protocol_file, "-p", "P01", "-s", "A", "-d", "sim:adaptive", "--headless",
        "--data", tmp_path / "study", "--monitor", address, capsys=capsys,
    )  # fmt: skip
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_a_token_file_readable_by_others_is_refused(tmp_path, protocol_file, capsys):
    token_file = tmp_path / "console.token"
    token_file.write_text(TOKEN + "\n")
    os.chmod(token_file, 0o644)
    code, _, err = motorlab_here(
        "run", protocol_file, "-p", "P01", "-s", "A", "-d", "sim:adaptive", "--headless",
        "--data", tmp_path / "study", "--monitor", "0", "--monitor-token-file", token_file,
        capsys=capsys,
    )  # fmt: skip
    assert code == 2 and "mode 600" in err and TOKEN not in err


def test_a_missing_token_file_is_made_for_its_owner_only_and_its_token_works(
    tmp_path, protocol_file, sessions
):
    token_file = tmp_path / "console.token"
    session = sessions(protocol_file, tmp_path / "study", "--monitor", "0",
                       "--monitor-token-file", str(token_file), env=environment())  # fmt: skip
    assert f"made in the fresh token file {token_file}" in session.out.read_text()
    assert stat.S_IMODE(token_file.stat().st_mode) == 0o600
    token = token_file.read_text().strip()
    assert token not in session.out.read_text()  # never printed
    base = session.url.rstrip("/")
    assert httpx.post(base + "/api/control/pause", headers={TOKEN_HEADER: TOKEN}).status_code == 403
    assert httpx.post(base + "/api/control/abort", headers={TOKEN_HEADER: token}).status_code == 204
    assert session.wait() == 1  # aborted


def test_token_compare():
    assert token_matches(TOKEN, TOKEN) and token_matches(str(int(TOKEN, 16)), TOKEN)
    for given in (None, "", "0x0", "0x00c0ffee00c0ffef", "garbage", "1" * 500, TOKEN + " x"):
        assert not token_matches(given, TOKEN), given
    assert not token_matches(TOKEN, None)  # no token set: read-only


@pytest.fixture()
def served():
    console = SessionConsole(task="resonance", protocol={"name": "p"}, traces=None,
                             sample_fields=("x1_m",), trial_result=lambda r: {}, token=TOKEN)  # fmt: skip
    server = ServerThread(console.app(), "127.0.0.1", 0).start()
    yield console, server
    server.stop()


def test_forged_host_and_origin_are_refused(served):
    _console, server = served
    base = server.url.rstrip("/")
    assert httpx.get(base + "/api/state").status_code == 200
    # DNS rebinding: a page of another name that resolves here
    assert httpx.get(base + "/api/state", headers={"Host": "evil.example"}).status_code == 403

    async def connect(origin):
        async with websockets.connect(f"ws://127.0.0.1:{server.port}/ws", origin=origin) as ws:
            return json.loads(await asyncio.wait_for(ws.recv(), 5))["type"]

    assert asyncio.run(connect(f"http://127.0.0.1:{server.port}")) == "state"
    with pytest.raises(websockets.exceptions.InvalidStatus):
        asyncio.run(connect("http://evil.example"))


def test_a_non_local_console_takes_any_host_and_only_its_own_origin():
    console = SessionConsole(task="resonance", protocol={"name": "p"}, traces=None,
                             sample_fields=("x1_m",), trial_result=lambda r: {}, token=TOKEN)  # fmt: skip
    with ServerThread(console.app(), "0.0.0.0", 0) as server:
        name = f"192.0.2.7:{server.port}"  # the lab PC as another machine names it
        url = f"http://127.0.0.1:{server.port}/api/state"
        assert httpx.get(url, headers={"Host": name}).status_code == 200

        async def connect(origin):
            # the URL names the lab PC; the socket goes to this machine
            async with websockets.connect(f"ws://{name}/ws", origin=origin, host="127.0.0.1",
                                          port=server.port) as ws:  # fmt: skip
                return json.loads(await asyncio.wait_for(ws.recv(), 5))["type"]

        assert asyncio.run(connect(f"http://{name}")) == "state"
        with pytest.raises(websockets.exceptions.InvalidStatus):
            asyncio.run(connect("http://evil.example"))


def test_controls_need_the_token_and_a_post(served):
    console, server = served
    base = server.url.rstrip("/")
    for headers in ({}, {TOKEN_HEADER: "0x1"}, {TOKEN_HEADER: "junk"}):
        assert httpx.post(base + "/api/control/abort", headers=headers).status_code == 403
    assert console.wanted() is None
    assert httpx.get(base + "/api/control/abort").status_code == 405  # no GET changes anything
    assert console.wanted() is None
    ok = {TOKEN_HEADER: TOKEN}
    assert httpx.post(base + "/api/control/reboot", headers=ok).status_code == 404
    big = json.dumps({"text": "x" * (MAX_BODY_BYTES + 1)})
    assert httpx.post(base + "/api/control/note", headers=ok, content=big).status_code == 413
    for body in (b"\xff\xfe", b"[1, 2]", b'{"text": 5}', b'{"text": "  "}'):
        assert httpx.post(base + "/api/control/note", headers=ok, content=body).status_code == 400
    assert console.take_notes() == []
    assert httpx.post(base + "/api/control/pause", headers=ok).status_code == 204
    assert console.wanted() == "pause"
    assert httpx.post(base + "/api/control/abort", headers=ok).status_code == 204
    assert httpx.post(base + "/api/control/continue", headers=ok).status_code == 204
    assert console.wanted() == "abort"  # an abort stands


def test_a_client_that_never_reads_is_dropped_frames_not_memory(served):
    console, server = served
    # A raw WebSocket handshake, then silence: the socket is never read again.
    stalled = socket.create_connection(("127.0.0.1", server.port))
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    stalled.sendall(f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nUpgrade: websocket\r\n"
                    "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                    "Sec-WebSocket-Version: 13\r\n\r\n".encode())  # fmt: skip
    deadline = time.monotonic() + 10
    while console.hub.clients < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    frame = {"type": "trace", "fields": {"x1_m": [0.123456789] * 400}}
    for _ in range(3000):  # about 30 MB in all, far beyond any socket buffer
        console.hub.publish(frame)
    time.sleep(0.5)
    (client,) = console.hub._clients
    assert len(client.frames) <= QUEUE_FRAMES and client.dropped > 2000
    # The server still serves everyone else.
    assert httpx.get(server.url + "api/state").status_code == 200
    stalled.close()


def test_garbage_frames_and_too_many_clients_leave_the_others_served(served):
    console, server = served
    url = f"ws://127.0.0.1:{server.port}/ws"

    async def scenario():
        good = await websockets.connect(url)
        assert json.loads(await good.recv())["type"] == "state"
        bad = await websockets.connect(url, max_size=None)
        await bad.send(os.urandom(1000))  # binary junk
        await bad.send("{not json" * 10)
        await bad.send("x" * 200_000)  # beyond the server's message size: it closes that one
        with pytest.raises(websockets.exceptions.ConnectionClosed):
            for _ in range(100):
                await asyncio.wait_for(bad.recv(), 5)
        crowd = [await websockets.connect(url) for _ in range(MAX_CLIENTS - 1)]
        with pytest.raises(websockets.exceptions.ConnectionClosed) as refused:
            extra = await websockets.connect(url)
            await asyncio.wait_for(extra.recv(), 5)
        assert refused.value.rcvd.code == 1013
        console.hub.publish({"type": "trace", "n": 1})
        while json.loads(await asyncio.wait_for(good.recv(), 5)).get("n") != 1:
            pass
        for ws in (good, *crowd):
            await ws.close()

    asyncio.run(scenario())


def test_fifty_clients_and_a_garbage_client_leave_a_live_session_unharmed(
    tmp_path, brief_protocol_file, sessions
):
    study = tmp_path / "study"
    session = sessions(brief_protocol_file, study, "--monitor", "0",
                       env=environment(MOTORLAB_CONSOLE_TOKEN=TOKEN))  # fmt: skip
    host = session.url.split("//")[1].rstrip("/")
    traces = [0] * 50
    stop = threading.Event()

    async def client(i):
        async with websockets.connect(f"ws://{host}/ws") as ws:
            while not stop.is_set():
                try:
                    m = json.loads(await asyncio.wait_for(ws.recv(), 1))
                except TimeoutError:
                    continue
                except websockets.exceptions.ConnectionClosed:
                    return  # the session ended
                traces[i] += m["type"] == "trace"

    async def garbage():
        while not stop.is_set():
            try:
                async with websockets.connect(f"ws://{host}/ws") as ws:
                    for _ in range(50):
                        await ws.send(os.urandom(512))
                        await asyncio.sleep(0.01)
            except (OSError, websockets.exceptions.WebSocketException):
                await asyncio.sleep(0.1)

    async def crowd():
        tasks = [asyncio.create_task(client(i)) for i in range(50)]
        tasks.append(asyncio.create_task(garbage()))
        while not stop.is_set():
            await asyncio.sleep(0.1)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)

    thread = threading.Thread(target=asyncio.run, args=(crowd(),))
    thread.start()
    try:
        assert session.wait() == 0, session.out.read_text()
    finally:
        stop.set()
        thread.join(timeout=30)
    manifest = read_manifest(study / "sub-P01" / "ses-A" / "session.json")
    assert manifest["status"] == "complete" and len(manifest["trials"]) == 4
    # nothing the clients sent stopped a trial (a loaded machine may drop one for its watchdog)
    drops = [e["reason"] for e in manifest["events"] if e["type"] == "trial_dropped"]
    assert not {"abort", "pause"} & set(drops), drops
    assert min(traces) > 0, traces  # every one of the fifty was served
