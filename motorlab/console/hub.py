"""Fan-out of the console's messages to its WebSocket clients, in bounded memory.

The session's thread publishes (:meth:`Hub.publish`): the message is serialised once and handed
to the server's event loop, which appends it to every client's queue.  A queue holds at most
:data:`QUEUE_FRAMES` trace frames; a client that reads slower than they come (or never reads)
loses the oldest, counted in its ``dropped``, and the session never waits for it.  The latest
state message is kept apart (one slot per client, replaced), so a slow client still gets the
newest state as soon as it reads again.  Whatever a client sends is read and thrown away
(uvicorn closes a connection whose message is larger than the server's ``ws_max_size``).
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from collections import deque

#: Trace frames a client's queue holds before the oldest are dropped (about 1 s at 50 Hz).
QUEUE_FRAMES = 64
#: Clients served at once; more are turned away (close code 1013, "try again later").
MAX_CLIENTS = 64


def to_json(message: dict) -> str:
    """Strict JSON (non-finite floats as null): what a browser's ``JSON.parse`` reads."""
    return json.dumps(plain(message), separators=(",", ":"), allow_nan=False)


def plain(value):
    """``value`` with non-finite floats as None and numpy scalars as Python numbers."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if hasattr(value, "item"):  # a numpy scalar
        return plain(value.item())
    return value


class _Client:
    def __init__(self) -> None:
        self.frames: deque[str] = deque(maxlen=QUEUE_FRAMES)
        self.state: str | None = None
        self.ready = asyncio.Event()
        self.dropped = 0
        self.sending = False  # a message taken from the queue and not yet sent


class Hub:
    """The clients of one console and what is published to them."""

    def __init__(self) -> None:
        self._clients: set[_Client] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._lock = threading.Lock()
        self.state_text: str | None = None  # the newest state, for a client that connects
        self._handed = 0  # published and handed to the server's loop, not yet queued

    @property
    def clients(self) -> int:
        return len(self._clients)

    def publish(self, message: dict, *, state: bool = False) -> None:
        """Send ``message`` to every client (from any thread; never waits).

        ``state``: the message replaces the client's pending state instead of queueing.
        """
        text = to_json(message)
        if state:
            self.state_text = text
        with self._lock:
            loop = self._loop
            if loop is None or not self._clients:
                return
            self._handed += 1
        try:
            loop.call_soon_threadsafe(self._deliver, text, state)
        except RuntimeError:  # the server's loop has closed
            with self._lock:
                self._handed -= 1

    def drain(self, timeout_s: float = 1.0) -> None:
        """Wait (at most ``timeout_s``) until every client has been sent what was published:
        the last state of a session that ends reaches its pages before the server stops.  A
        message counts once its send has returned, not once it is taken for sending, nor
        while it waits for the server's loop to queue it: on a loaded machine the server
        stopped between those steps, and the page never showed the session's end."""
        import time

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and (
            self._handed
            or any(c.frames or c.state is not None or c.sending for c in list(self._clients))
        ):
            time.sleep(0.02)

    def _deliver(self, text: str, state: bool) -> None:
        try:
            for client in self._clients:
                if state:
                    client.state = text
                else:
                    if len(client.frames) == QUEUE_FRAMES:
                        client.dropped += 1
                    client.frames.append(text)
                client.ready.set()
        finally:
            with self._lock:
                self._handed -= 1

    async def serve(self, websocket) -> None:
        """One client's connection, until it closes (a starlette ``WebSocket``)."""
        from starlette.websockets import WebSocketDisconnect

        with self._lock:
            self._loop = asyncio.get_running_loop()
        await websocket.accept()
        if len(self._clients) >= MAX_CLIENTS:
            await websocket.close(code=1013)  # try again later
            return
        client = _Client()
        # Joined first, then handed the newest state: a state the session publishes in
        # between is either the one taken here or delivered to this client (taken before
        # joining, it went to no one, and the page showed the older state until the next).
        self._clients.add(client)
        client.state = self.state_text
        client.ready.set()
        reader = asyncio.create_task(self._discard(websocket))
        try:
            while not reader.done():
                waiter = asyncio.create_task(client.ready.wait())
                await asyncio.wait({waiter, reader}, return_when=asyncio.FIRST_COMPLETED)
                waiter.cancel()
                client.ready.clear()
                client.sending = True
                if client.state is not None:
                    text, client.state = client.state, None
                    await websocket.send_text(text)
                while client.frames:
                    await websocket.send_text(client.frames.popleft())
                client.sending = False
        except (WebSocketDisconnect, RuntimeError, OSError):
            pass
        finally:
            self._clients.discard(client)
            reader.cancel()

    @staticmethod
    async def _discard(websocket) -> None:
        from starlette.websockets import WebSocketDisconnect

        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return
        except (WebSocketDisconnect, RuntimeError, OSError):
            return
