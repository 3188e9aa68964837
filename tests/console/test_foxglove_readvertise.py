"""A Foxglove client whose subscription to the live ticks the server refused still gets them.

The SDK's server can refuse the subscription of a client that connected while the channel was
being made: it logs "attempted to subscribe to unknown channel", and the client, which has
subscribed as far as it knows, waits for data that never comes (a fresh-clone run of the suite
saw a session wait its whole ``--foxglove-wait`` so, and publish no live tick).  Such a client
subscribes again only when the channel is advertised anew, which the session's wait now does
every :data:`~motorlab.console.foxglove.READVERTISE_S`.  The client here ignores the first
advertisement of the live ticks, as a refused one is in effect.
"""

from __future__ import annotations

import asyncio
import json
import threading

import numpy as np
import pytest

pytest.importorskip("foxglove")
websockets = pytest.importorskip("websockets")


def _client(url: str, topic: str, advertised: list, stop: threading.Event) -> None:
    async def run():
        async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
            while not stop.is_set():
                try:
                    message = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if not isinstance(message, str):
                    continue
                body = json.loads(message)
                if body.get("op") != "advertise":
                    continue
                for ch in body["channels"]:
                    if ch["topic"] != topic:
                        continue
                    advertised.append(ch["id"])
                    if len(advertised) >= 2:  # the first is the one the server refused
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": len(advertised), "channelId": ch["id"]}]}))  # fmt: skip

    asyncio.run(run())


def test_the_wait_advertises_the_live_ticks_again_until_a_client_subscribes():
    from motorlab.console import foxglove
    from motorlab.tasks.resonance.layout import LAYOUT

    wait_s = 10 * foxglove.READVERTISE_S
    LIVE_TOPIC, FoxgloveLive = foxglove.LIVE_TOPIC, foxglove.FoxgloveLive
    live = FoxgloveLive(LAYOUT, port=0, wait_s=wait_s)
    advertised: list[int] = []
    stop = threading.Event()
    client = threading.Thread(target=_client, args=(live.url, LIVE_TOPIC, advertised, stop))
    client.start()
    try:
        ring = np.dtype([("tick", "<i8"), ("run", "<i8"), ("clock_s", "<f8")])
        live.begun({"ring_dtype": ring})  # returns once a client is on the live ticks
        assert live._live.has_sinks(), f"no subscriber after {wait_s:g} s: {advertised}"
        assert len(advertised) >= 2 and len(set(advertised)) == len(advertised)
    finally:
        stop.set()
        client.join(timeout=30)
        live.close()
