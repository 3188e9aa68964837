"""A live session over the Foxglove WebSocket protocol (``motorlab run ... --foxglove PORT``).

:class:`FoxgloveLive` is a session observer
(:class:`~motorlab.session.runner.SessionObserver`) that serves, through the ``foxglove-sdk``
server (``pip install 'motorlab[console]'``), on 127.0.0.1:

- **the trial files' channels, with the same schemas**: the task's samples (its sample layout's
  topic, ros2msg schema and CDR messages), ``/loop_timing`` and ``/events`` (JSON), each trial's
  messages as soon as the trial is recorded (read back from its file), stamped with their ticks' times, so that the
  panels made for the files show the session as it goes;
- **the ticks, live**: ``/motorlab/live/ticks``, one CDR message per ring row as the session
  takes it (schema ``motorlab_msgs/msg/LiveTick``, written from the ring's own fields: the loop's
  head and the task's ring fields), while the trial runs.

The server is the SDK's own (its threads, its per-client backlog of
:data:`BACKLOG_MESSAGES`, beyond which a slow client loses messages, never the session); the
session's thread only hands it bytes, and only for channels someone subscribed to.
"""

from __future__ import annotations

import queue
import threading
import time

import numpy as np

#: The CDR encapsulation header of a little-endian message (kind CDR_LE, no options).
CDR_HEADER = b"\x00\x01\x00\x00"
#: Messages the server keeps per client before it drops the oldest.
BACKLOG_MESSAGES = 20000
#: How long the end of a session waits for the last trials' file channels to be published, s.
DRAIN_S = 5.0
#: While the session waits for a client on the live ticks, the channel is advertised anew after
#: this long, then after twice as long each time, s: the server can refuse the subscription of a
#: client that connected while the channel was being made ("attempted to subscribe to unknown
#: channel"), and such a client subscribes again only to a new advertisement (the growing
#: interval leaves a slow client time to answer one).
READVERTISE_S = 2.0
LIVE_TOPIC = "/motorlab/live/ticks"
LIVE_SCHEMA = "motorlab_msgs/msg/LiveTick"
_ROS_TYPES = {("f", 8): "float64", ("i", 8): "int64", ("u", 1): "uint8", ("i", 4): "int32",
              ("u", 8): "uint64", ("f", 4): "float32"}  # fmt: skip


def ros2msg_of(dtype: np.dtype) -> str:
    """The ros2msg text of a packed structured dtype (one field per line, in order)."""
    lines = []
    for name in dtype.names:
        field = dtype.fields[name][0]
        lines.append(f"{_ROS_TYPES[(field.kind, field.itemsize)]} {name}")
    return "\n".join(lines) + "\n"


def dtype_of(ros2msg: str) -> np.dtype:
    """The packed dtype of a ros2msg text of fixed-size fields (what a client decodes with)."""
    codes = {v: f"<{k[0]}{k[1]}" for k, v in _ROS_TYPES.items()}
    fields = []
    for line in ros2msg.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line or "=" in line:  # blank, comment, constant
            continue
        kind, name = line.split()[:2]
        fields.append((name, codes[kind]))
    return np.dtype(fields)


class FoxgloveLive:
    """The session's Foxglove server and channels; see the module docstring.

    Parameters
    ----------
    layout : SampleLayout
        The task's sample layout (the trial files' topic, schema name and text).
    port : int
        Port on 127.0.0.1 (0: any free one).
    wait_s : float
        How long :meth:`begun` waits, before the first trial, for a client subscribed to the
        live ticks (0: not at all); ``say`` tells the operator.
    """

    def __init__(self, layout, *, port: int, wait_s: float = 0.0, say=None) -> None:
        from motorlab.errors import UsageError

        try:
            import foxglove
        except ImportError as exc:
            raise UsageError(
                f"--foxglove: needs the foxglove-sdk package (pip install 'motorlab[console]'): "
                f"{exc}"
            ) from None
        from motorlab.recording import schemas

        self._foxglove = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="motorlab", host="127.0.0.1", port=port, context=self._context,
                message_backlog_size=BACKLOG_MESSAGES,
            )  # fmt: skip
        except Exception as exc:  # the SDK raises its own error types for a busy port
            raise UsageError(f"--foxglove {port}: cannot listen ({exc})") from None
        self.port = self._server.port
        self._samples = self._channel(layout.topic, layout.schema_name, layout.text)
        self._timing = self._channel(schemas.TIMING_TOPIC, schemas.TIMING_SCHEMA_NAME,
                                     schemas.LOOP_TIMING_MSG)  # fmt: skip
        self._events = foxglove.Channel(
            schemas.EVENT_TOPIC, message_encoding="json", context=self._context,
            schema=foxglove.Schema(name=schemas.EVENT_SCHEMA_NAME, encoding="jsonschema",
                                   data=schemas.EVENT_SCHEMA_JSON.encode("utf-8")),
        )  # fmt: skip
        self._live = None
        self._wait_s, self._say = float(wait_s), say
        self._offset_ns = time.time_ns() - time.perf_counter_ns()
        self._trial_start_ns: dict[int, int] = {}
        self._jobs: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="motorlab-foxglove", daemon=True)
        self._worker.start()

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def _channel(self, topic: str, name: str, text: str):
        schema = self._foxglove.Schema(name=name, encoding="ros2msg", data=text.encode("utf-8"))
        return self._foxglove.Channel(topic, schema=schema, message_encoding="cdr",
                                      context=self._context)  # fmt: skip

    # -- the observer ------------------------------------------------------------------------

    def begun(self, info: dict) -> None:
        # Advertised now, so that a client subscribes before the first tick.
        if info.get("ring_dtype") is not None:
            self._live_text = ros2msg_of(info["ring_dtype"])
            self._live = self._channel(LIVE_TOPIC, LIVE_SCHEMA, self._live_text)
            self._wait_for_a_subscriber()

    def _wait_for_a_subscriber(self) -> None:
        """Up to ``wait_s`` for a client on the live ticks (the one wait an observer makes:
        before the first trial, as ``--lsl-wait`` does for LSL consumers)."""
        if self._wait_s <= 0 or self._live.has_sinks():
            return
        if self._say is not None:
            self._say(f"foxglove: waiting up to {self._wait_s:g} s for a client on {LIVE_TOPIC}")
        now = time.monotonic()
        deadline, every = now + self._wait_s, READVERTISE_S
        readvertise = now + every
        while not self._live.has_sinks() and (now := time.monotonic()) < deadline:
            if now >= readvertise:
                self._live.close()
                self._live = self._channel(LIVE_TOPIC, LIVE_SCHEMA, self._live_text)
                every *= 2.0
                readvertise = now + every
            time.sleep(0.02)
        if self._say is not None and not self._live.has_sinks():
            self._say(f"foxglove: no client after {self._wait_s:g} s; going on")

    def trial_started(self, spec, progress: dict) -> None:
        pass

    def rows(self, rows: np.ndarray, lost: int) -> None:
        if not rows.size:
            return
        if self._live is None:
            self._live = self._channel(LIVE_TOPIC, LIVE_SCHEMA, ros2msg_of(rows.dtype))
        first = rows[rows["tick"] == 0]
        if first.size:
            self._trial_start_ns[int(first["run"][0])] = self._stamp_ns(float(first["clock_s"][0]))
        if not self._live.has_sinks():
            return
        raw = np.ascontiguousarray(rows).tobytes()
        size = rows.dtype.itemsize
        log = self._live.log
        for i, clock_s in enumerate(rows["clock_s"].tolist()):
            log(CDR_HEADER + raw[i * size : (i + 1) * size], log_time=self._stamp_ns(clock_s))

    def _stamp_ns(self, clock_s: float) -> int:
        return int(clock_s * 1e9) + self._offset_ns

    def trial_ended(self, spec, summary: dict) -> None:
        if summary.get("recorded"):
            start = self._trial_start_ns.pop(int(summary["run"]), time.time_ns())
            self._jobs.put((summary["recorded"], start))

    def _work(self) -> None:
        """Each recorded trial's file channels, read back from the file."""
        from motorlab.errors import MotorlabError
        from motorlab.recording import read_trial
        from motorlab.recording.model import to_json

        while (job := self._jobs.get()) is not None:
            path, start_ns = job
            try:
                record = read_trial(path)
            except (MotorlabError, OSError):
                continue
            for channel, rows in ((self._samples, record.samples), (self._timing, record.timing)):
                if not channel.has_sinks() or not rows.size:
                    continue
                raw = np.ascontiguousarray(rows).tobytes()
                size = rows.dtype.itemsize
                stamps = (start_ns + np.round(rows["t_s"] * 1e9)).astype(np.int64).tolist()
                for i, stamp in enumerate(stamps):
                    channel.log(CDR_HEADER + raw[i * size : (i + 1) * size], log_time=stamp)
            if self._events.has_sinks():
                for event in record.events:
                    stamp = start_ns + round(float(event.get("t_s") or 0.0) * 1e9)
                    self._events.log(to_json(event).encode("utf-8"), log_time=stamp)

    def ended(self, status: str) -> None:
        pass

    def paused(self, on: bool, log: list[dict]) -> None:
        pass

    def wanted(self) -> str | None:
        return None

    def take_notes(self) -> list[tuple[str, str]]:
        return []

    def close(self) -> None:
        """Publish the trials still queued (the last trial's file channels: at most
        :data:`DRAIN_S`), then stop the server."""
        self._jobs.put(None)
        self._worker.join(timeout=DRAIN_S)
        self._server.stop()


class Observers:
    """Several observers as one: every call goes to each; the requests are the first one's
    (the console's; Foxglove has no controls)."""

    def __init__(self, *observers) -> None:
        self.observers = observers

    def begun(self, info: dict) -> None:
        for observer in self.observers:
            observer.begun(info)

    def trial_started(self, spec, progress: dict) -> None:
        for observer in self.observers:
            observer.trial_started(spec, progress)

    def rows(self, rows: np.ndarray, lost: int) -> None:
        for observer in self.observers:
            observer.rows(rows, lost)

    def trial_ended(self, spec, summary: dict) -> None:
        for observer in self.observers:
            observer.trial_ended(spec, summary)

    def ended(self, status: str) -> None:
        for observer in self.observers:
            observer.ended(status)

    def paused(self, on: bool, log: list[dict]) -> None:
        for observer in self.observers:
            observer.paused(on, log)

    def wanted(self) -> str | None:
        return self.observers[0].wanted()

    def take_notes(self) -> list[tuple[str, str]]:
        return self.observers[0].take_notes()
