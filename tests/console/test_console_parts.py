"""The console's parts against references outside them: the operator's note in the manifest,
the resonance task's per-trial results against the analysis and the engine's definitions, and
the Foxglove schemas against the recording's own parser."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time

import numpy as np
import pytest
from console._console import protocol_text

from motorlab.analysis.learning import excitation_frequency
from motorlab.console.foxglove import dtype_of, ros2msg_of
from motorlab.console.hub import Hub
from motorlab.protocol import compile_schedule, load_protocol
from motorlab.recording import StudyLayout, read_manifest, read_trial
from motorlab.session.recorder import NOTE_MAX_CHARS
from motorlab.session.rtloop import ring_dtype
from motorlab.session.seating import SeatingRecorder
from motorlab.session.simulate import simulate_study
from motorlab.tasks.reaching.layout import LAYOUT as REACH_LAYOUT
from motorlab.tasks.reaching.layout import RING_FIELDS as REACH_RING
from motorlab.tasks.resonance.layout import LAYOUT
from motorlab.tasks.resonance.live import planned_trials, trial_result


def test_a_note_goes_into_the_manifest_with_its_time_as_text(tmp_path, protocol_file):
    protocol = load_protocol(protocol_file)
    recorder = SeatingRecorder.open(tmp_path / "study", protocol,
                                    compile_schedule(protocol, "P01", "A"), device="sim:adaptive")  # fmt: skip
    with recorder:
        recorder.begin()
        recorder.add_note("<b>x</b>" + "y" * 3000, noted_utc="2026-12-24T00:00:01.5Z")
    (event,) = [e for e in read_manifest(recorder.manifest_path)["events"] if e["type"] == "note"]
    assert event["noted_utc"] == "2026-12-24T00:00:01.5Z" and event["utc"]
    assert event["text"] == ("<b>x</b>" + "y" * 3000)[:NOTE_MAX_CHARS]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    base = tmp_path_factory.mktemp("parts")
    protocol = base / "p.yaml"
    protocol.write_text(protocol_text(learning=3, learning_s=4.0))
    # in this process: what is checked is the results of a simulated study's trials
    simulate_study(protocol, base / "study", participants=1, jobs=1)
    return base / "study"


def test_resonance_results_are_the_analysis_frequency_and_its_error_from_fn(simulated):
    files = sorted(f.path for f in StudyLayout(simulated).iter_trial_files())
    learning = [read_trial(p) for p in files if "learning" in p.name]
    assert learning
    for record in learning:
        s = record.metadata["systems"][0]
        fn_hz = math.sqrt(s["k"] / s["m"]) / (2 * math.pi)  # the undamped natural frequency
        f_hz = excitation_frequency(record.samples["x1_m"], record.metadata["rate_hz"])
        result = trial_result(record)
        assert result["frequency_hz"] == pytest.approx(f_hz, rel=1e-12)
        assert result["error_hz"] == pytest.approx(f_hz - fn_hz, rel=1e-9)
    catch = read_trial(next(p for p in files if "catch" in p.name))
    assert trial_result(catch) == {"frequency_hz": None, "error_hz": None}
    (manifest,) = [read_manifest(p) for p in simulated.glob("sub-*/ses-*/session.json")]
    assert planned_trials(manifest) == len(manifest["trials"])
    assert planned_trials({"schedule": "junk"}) is None and planned_trials({}) is None


@pytest.mark.parametrize("dtype", [ring_dtype(), ring_dtype(REACH_RING)])
def test_the_live_schema_round_trips_the_ring_row(dtype):
    assert dtype_of(ros2msg_of(dtype)) == dtype


@pytest.mark.parametrize("layout", [LAYOUT, REACH_LAYOUT])
def test_a_client_decoding_the_file_schema_gets_the_recordings_rows(layout):
    # the recording room's own parser of the same ros2msg text is the reference
    assert dtype_of(layout.text) == layout.dtype
    rows = np.zeros(3, dtype=layout.dtype)
    assert np.frombuffer(rows.tobytes(), dtype=dtype_of(layout.text)).tobytes() == rows.tobytes()


class RacingHub(Hub):
    """A hub whose session publishes a new state at the very moment a connecting page takes the
    newest one: the session's thread running between the steps of the page's connection (a
    loaded machine's interleaving, made certain)."""

    race = True

    @property
    def state_text(self):
        taken = self.__dict__.get("_state_text")
        if self.race and taken is not None:
            self.race = False
            self.publish({"type": "state", "n": 2}, state=True)
        return taken

    @state_text.setter
    def state_text(self, text):
        self.__dict__["_state_text"] = text


def test_a_state_published_while_a_page_connects_reaches_the_page():
    # The newest state went to no page when it came between the page taking the state and
    # joining the clients: a page connecting to a session on a screen waiting for SPACE (which
    # publishes nothing more) showed the older state until the session ended.
    from starlette.applications import Starlette
    from starlette.routing import WebSocketRoute
    from starlette.testclient import TestClient

    hub = RacingHub()
    hub.publish({"type": "state", "n": 1}, state=True)
    app = Starlette(routes=[WebSocketRoute("/ws", hub.serve)])
    with TestClient(app) as client, client.websocket_connect("/ws") as ws:
        states = [json.loads(ws.receive_text())]
        assert not hub.race
        hub.publish({"type": "trace", "n": 3})  # after the states, on the same connection
        while (message := json.loads(ws.receive_text()))["type"] == "state":
            states.append(message)
    assert message == {"type": "trace", "n": 3}
    assert states[-1] == {"type": "state", "n": 2}, states


class Clock:
    """``time`` for :mod:`motorlab.console.live`: each sleep moves the clock on by what was
    asked (and lets the other threads run), and at ``at_s`` sets ``release``."""

    def __init__(self, at_s: float, release: threading.Event) -> None:
        self.now_s, self.at_s, self.release = 0.0, at_s, release

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.now_s += seconds
        if self.now_s >= self.at_s:
            self.release.set()
        time.sleep(0.001)


def test_the_end_of_a_session_waits_for_a_last_result_a_loaded_machine_makes_slow(monkeypatch):
    # The end waited 5 s for the last results; the first result imports the analysis, 8 s at
    # load 24, so the pages of a short session never showed its last trials' results.
    from motorlab.console import live

    release = threading.Event()

    def slow_result(record):
        release.wait()
        return {"frequency_hz": 1.0}

    monkeypatch.setattr("motorlab.recording.read_trial", lambda path: path)
    monkeypatch.setattr(live, "time", Clock(8.0, release))
    console = live.SessionConsole(task="resonance", protocol={"name": "p"}, traces=None,
                                  sample_fields=(), trial_result=slow_result, token=None)  # fmt: skip
    console.begun({"participant": "P01", "session": "A", "device": "sim", "rate_hz": 500.0,
                   "ring_fields": [], "progress": {}, "log": [], "completed": 1,
                   "recorded": [(1, "learning", "run-1.mcap")]})  # fmt: skip
    try:
        console.finish()
    finally:
        release.set()  # the old code's worker, still waiting
    assert console.snapshot()["results"] == [
        {"run": 1, "kind": "learning", "values": {"frequency_hz": 1.0}, "problem": None}
    ]


class SlowPage:
    """A websocket whose sends block until ``go`` is set: a page's connection on a loaded
    machine, where the server's send of a taken message has not returned yet."""

    def __init__(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop, self.go, self.entered, self.sent = loop, asyncio.Event(), threading.Event(), []

    async def accept(self) -> None:
        pass

    async def receive(self) -> dict:
        await asyncio.Event().wait()  # the page sends nothing

    async def send_text(self, text: str) -> None:
        self.entered.set()
        await self.go.wait()
        self.sent.append(text)


@contextlib.contextmanager
def served(hub: Hub):
    """A page (:class:`SlowPage`) connected to ``hub`` on a server loop in its own thread: (the
    loop, the page), after the page has been sent the state it connected to."""
    loop = asyncio.new_event_loop()
    server = threading.Thread(target=loop.run_forever, daemon=True)
    server.start()
    try:
        page = SlowPage(loop)
        asyncio.run_coroutine_threadsafe(hub.serve(page), loop)
        assert page.entered.wait(30)  # the state the page connected to, being sent
        loop.call_soon_threadsafe(page.go.set)
        while not page.sent:  # the first send has returned
            time.sleep(0.01)
        yield loop, page
    finally:

        async def close() -> None:  # the page's connection ends with the test
            for task in asyncio.all_tasks():
                if task is not asyncio.current_task():
                    task.cancel()

        asyncio.run_coroutine_threadsafe(close(), loop).result(10)
        loop.call_soon_threadsafe(loop.stop)
        server.join(10)
        loop.close()


def test_the_end_of_a_session_waits_until_the_last_state_is_sent_not_only_taken():
    # drain() counted a state as delivered once the server had taken it for sending; the
    # console's server then stopped, and on a loaded machine a page of a session aborted at
    # its waiting screen never showed "aborted" (180 s).
    hub = Hub()
    hub.publish({"type": "state", "status": "running"}, state=True)
    with served(hub) as (loop, page):
        loop.call_soon_threadsafe(page.go.clear)
        page.entered.clear()
        hub.publish({"type": "state", "status": "aborted"}, state=True)
        assert page.entered.wait(30)  # taken for sending, the send not returned
        drained = threading.Thread(target=hub.drain, args=(60.0,))
        drained.start()
        drained.join(0.5)
        assert drained.is_alive()  # the old drain had returned: nothing queued any more
        loop.call_soon_threadsafe(page.go.set)
        drained.join(30)
        assert not drained.is_alive()
        assert json.loads(page.sent[-1]) == {"type": "state", "status": "aborted"}


def test_the_end_of_a_session_waits_for_a_state_the_servers_loop_has_not_queued_yet():
    # publish() hands a message to the server's loop, which queues it for the pages when it
    # next runs; drain() looked only at the pages' queues, so a state published while the loop
    # was held (a loaded machine: three test workers on two cores) was neither queued nor
    # sending, drain returned at once, the server stopped, and the page of a session aborted at
    # its waiting screen never showed "aborted" (180 s).
    hub = Hub()
    hub.publish({"type": "state", "status": "running"}, state=True)
    with served(hub) as (loop, page):
        held, holding = threading.Event(), threading.Event()

        def hold() -> None:  # the loop's thread, kept from running for a while
            holding.set()
            held.wait(30)

        loop.call_soon_threadsafe(hold)
        try:
            assert holding.wait(30)
            hub.publish({"type": "state", "status": "aborted"}, state=True)
            drained = threading.Thread(target=hub.drain, args=(60.0,))
            drained.start()
            drained.join(0.5)
            assert drained.is_alive()  # the old drain had returned: no page had anything queued
        finally:
            held.set()
        drained.join(30)
        assert not drained.is_alive()
        assert json.loads(page.sent[-1]) == {"type": "state", "status": "aborted"}
