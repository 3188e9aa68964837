"""A stand-in Haply Inverse Service for tests (a test double, not vendor code).

A ``websockets`` server on 127.0.0.1 (a free port; :attr:`HaplyService.url`) that keeps the
service's own cadence rules: on connect it sends the device inventory, then exactly one state
reply per message it receives, never a reply without a message.  It simulates the handle as the
simulated vendor libraries do (tests/devices/vendor/simhand.h): a point mass with damping to
ground, driven by the last force received (held until the next) plus a scripted hand, a
spring-damper pulling the handle towards a target moving as ``amplitude_i * sin(2 pi f t)``,
integrated in sub-steps of 0.25 ms (longer after a pause, 400 at most) up to each message's
arrival.  Every force received
is logged (:attr:`HaplyService.forces`).

Faults, scripted once, ``fault_after_s`` into a stretch of non-zero force commands (a trial is
pushing the handle, however long opening took on a loaded machine; a zero force, as a trial's
start and end send, ends the stretch):
``restart`` (the connection is dropped, as when the service restarts; the next connection is a
new session), ``leave`` (the device is no longer in the replies), ``late`` (one reply ``late_s``
late, 5 ms by default), ``never`` (no reply from then on, on that connection; forces are still
received and logged), ``malformed`` (one reply is not JSON), ``nan`` (one reply with a NaN
position).  :attr:`HaplyService.fault_index` is the index in :attr:`forces` of the message whose
reply was the fault.  A sequence of faults fires one per stretch, in turn, each in the first
stretch that starts once ``armed(k)`` (k: how many have fired) says so: one session can carry
several faults, each in a trial of its own.

Fields, against Haply's documentation of the Inverse Service (WebSocket protocol, simulation
channel, control commands, device configuration pages, versions 3.4 and 3.5):

* documented: the URL ``ws://localhost:10001``; the inventory first, then one state reply per
  message; ``session_id``; ``inverse3`` as a list of devices with ``device_id``, ``config``,
  ``state``, ``status``; ``config.gravity_compensation.enabled`` / ``scaling_factor``,
  ``config.filters.force_gate.gain`` and ``config.filters.damping.scalar``, ``config.basis``,
  ``config.preset``, ``config.handedness``; ``state.cursor_position`` / ``cursor_velocity`` /
  ``current_cursor_force`` as ``{x, y, z}`` in m, m/s, N; ``status.calibrated`` / ``ready`` /
  ``power_supply`` / ``in_use`` / ``started``; the command message
  ``{"inverse3": [{"device_id", "commands": {"set_cursor_force": {"vector": {x, y, z}}}}]}``,
  ``probe_position``, the per-device ``configure`` map (``damping``) and
  ``session.configure.profile.name``.
* guesses: that a state reply carries the same ``inverse3`` list with ``state`` and ``status``
  of every device and its ``session_id`` (the documentation says "the state and status of all
  devices" without a full example); that a reply always carries ``cursor_position`` and
  ``cursor_velocity`` (the documented partial updates concern ``transform``); how a real
  service fails (it closes the connection on a restart; a device that leaves is missing from
  the list); that a reply leaves with the device's next update, at 4 kHz (the documentation
  says "multi-kHz"); the mass, damping and hand of the simulated handle.
"""

from __future__ import annotations

import json
import math
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.server import serve

FAULTS = ("restart", "leave", "late", "never", "malformed", "nan")
SUBSTEP_S = 2.5e-4
#: The most sub-steps one message integrates (a longer pause takes longer ones; the handle's
#: own period, 2 pi sqrt(m / k) = 0.4 s, stays well resolved for pauses up to a minute).
MAX_SUBSTEPS = 400
#: The longest the service waits, when it stops, for its connections' threads to finish, s.
HANDLERS_TIMEOUT_S = 60.0


class Handle:
    """The simulated handle (SI units), integrated up to each message's arrival."""

    def __init__(self, amplitude_m=(0.02, 0.01, 0.0), freq_hz=0.5, mass_kg=0.2,
                 damping_ns_m=1.0, hand_k=50.0, hand_b=2.0, centre_m=(0.0, 0.0, 0.0)) -> None:  # fmt: skip
        self.amp = tuple(float(a) for a in amplitude_m)
        self.centre = tuple(float(c) for c in centre_m)
        self.freq_hz, self.mass, self.damping = freq_hz, mass_kg, damping_ns_m
        self.hand_k, self.hand_b = hand_k, hand_b
        self.t0 = self.t = time.monotonic()
        self.hand_t = 0.0  # the target's clock, s
        self.pos = list(self.centre)
        self.vel = [0.0, 0.0, 0.0]
        self.force = [0.0, 0.0, 0.0]

    def advance(self, now: float, *, hand_moves: bool = True) -> None:
        # At most MAX_SUBSTEPS sub-steps, however long since the last message: a real service
        # answers within its cycle after any pause.  Between trials (seconds without a
        # message) 0.25 ms sub-steps were tens of thousands of Python steps, which a loaded
        # machine took more than a second over, so the reply to the next trial's first
        # command came late and the trial was dropped (at run 2 of every loaded session).
        step = max(SUBSTEP_S, (now - self.t) / MAX_SUBSTEPS)
        while self.t < now:
            h = min(step, now - self.t)
            if hand_moves:
                self.hand_t += h
            w = 2 * math.pi * self.freq_hz * self.hand_t
            for i in range(3):
                target = self.centre[i] + self.amp[i] * math.sin(w)
                target_v = self.amp[i] * 2 * math.pi * self.freq_hz * math.cos(w)
                hand = self.hand_k * (target - self.pos[i]) + self.hand_b * (
                    target_v - self.vel[i])  # fmt: skip
                acc = (self.force[i] + hand - self.damping * self.vel[i]) / self.mass
                self.vel[i] += h * acc
                self.pos[i] += h * self.vel[i]
            self.t += h


def _vec(v) -> dict:
    return {"x": v[0], "y": v[1], "z": v[2]}


class HaplyService:
    """The stand-in service, running in a thread while used as a context manager.

    Parameters
    ----------
    device_ids
        The Inverse3 in the inventory.
    fault, fault_after_s, late_s
        One scripted fault (see the module docstring), a sequence of them, or None.
    armed
        ``armed(k)``: whether the fault after the k first ones may fire in a stretch of force
        starting now (always, by default); :attr:`fired` lists those that did.
    gravity_compensation, calibrated
        What the inventory reports.
    amplitude_m, freq_hz, centre_m
        The scripted hand's target (per cursor axis, m; Hz), about ``centre_m`` (where the
        handle starts; the shipped devices/inverse3.yaml's centre by default).
    cycle_hz
        The device's own update rate: a reply leaves at the next update, never sooner.
    opening_delay_s
        How late the inventory and the reply to a connection's first message (the client's
        handshake) leave: a service on a loaded machine.
    hand_when_watched
        The target moves only from a ``probe_position`` (a client that only watches the
        handle) to the next non-zero force, and holds still otherwise: a hand that traces
        the workspace when asked and holds the handle lightly under a force pulse, so a
        device check's outcome does not depend on this machine's timing.
    """

    def __init__(self, device_ids=("049D",), *, fault=None, fault_after_s=1.0, late_s=0.005,
                 armed=None, gravity_compensation=True, calibrated=True,
                 amplitude_m=(0.03, 0.004, 0.0), freq_hz=0.5, centre_m=(0.0, -0.15, 0.15),
                 hand_when_watched=False, cycle_hz=4000.0, opening_delay_s=0.0) -> None:  # fmt: skip
        script = [] if fault is None else [fault] if isinstance(fault, str) else list(fault)
        for one in script:
            if one not in FAULTS:
                raise ValueError(f"fault: expected one of {FAULTS}, found {one!r}")
        self.device_ids = list(device_ids)
        self.script, self.fault_after_s, self.late_s = script, fault_after_s, late_s
        self.armed = armed or (lambda k: True)
        self.gravity_compensation, self.calibrated = gravity_compensation, calibrated
        self.handle = Handle(amplitude_m, freq_hz, centre_m=centre_m)
        self.hand_when_watched = hand_when_watched
        self.cycle_s = 1.0 / cycle_hz
        self.opening_delay_s = opening_delay_s
        self._watched = False
        self.lock = threading.Lock()
        #: every force received: (t_monotonic, connection, device_id, fx, fy, fz)
        self.forces: list[tuple] = []
        #: every state replied: (connection, message index in it, position, velocity)
        self.states: list[tuple] = []
        self.configures: list[dict] = []
        self.profiles: list[str] = []
        self.connections = 0
        self.messages = 0
        self.replies = 0
        self.fault_index: int | None = None
        self.fault_connection: int | None = None
        #: the faults that fired, in turn: (fault, the index of the command whose reply was the
        #: fault among its connection's forces (:meth:`force_rows`), the connection)
        self.fired: list[tuple[str, int, int]] = []
        self._stretch_s: float | None = None  # when the current stretch of force began
        self._stretch_armed = False  # whether the next fault may fire in it
        self._gone: set[str] = set()
        self._server = None
        self._thread = None
        self._live = 0  # connections being served
        self._handlers = threading.Condition()

    def _hand_moves(self) -> bool:
        return self._watched or not self.hand_when_watched

    # -- the frames -------------------------------------------------------------------------

    def _device(self, ident: str, *, full: bool, nan: bool = False) -> dict:
        h = self.handle
        pos = [math.nan, h.pos[1], h.pos[2]] if nan else list(h.pos)
        entry = {
            "device_id": ident,
            "state": {"cursor_position": _vec(pos), "cursor_velocity": _vec(h.vel),
                      "current_cursor_force": _vec(h.force), "control_mode": "cursor_force"},
            "status": {"calibrated": self.calibrated, "in_use": True, "power_supply": True,
                       "ready": True, "started": True},
        }  # fmt: skip
        if full:
            entry["config"] = {
                "type": "inverse3", "port": "ttyACM0", "handedness": "right",
                "device_info": {"id": ident, "major_version": 7, "minor_version": 4},
                "extended_firmware_version": "stand-in",
                "gravity_compensation": {"enabled": self.gravity_compensation,
                                         "scaling_factor": 1.0},
                "torque_scaling": {"enabled": True}, "preset": "defaults",
                "basis": {"permutation": "XYZ"},
                "filters": {"force_gate": {"gain": 0.3}, "damping": {"scalar": 0.0}},
            }  # fmt: skip
        return entry

    def _frame(self, session: int, *, full: bool, nan: bool = False) -> str:
        devices = [self._device(i, full=full, nan=nan) for i in self.device_ids
                   if i not in self._gone]  # fmt: skip
        return json.dumps({"session_id": session, "inverse3": devices, "verse_grip": []})

    # -- one connection ---------------------------------------------------------------------

    def _serve(self, ws) -> None:
        with self._handlers:
            self._live += 1
        try:
            self._serve_one(ws)
        finally:
            with self._handlers:
                self._live -= 1
                self._handlers.notify_all()

    def _serve_one(self, ws) -> None:
        with self.lock:
            self.connections += 1
            session = self.connections
            self.handle.advance(time.monotonic(), hand_moves=self._hand_moves())
            inventory = self._frame(session, full=True)
        time.sleep(self.opening_delay_s)  # a slow or loaded machine's service
        ws.send(inventory)
        silent = False
        index = 0  # of the messages of this connection
        try:
            for text in ws:
                now = time.monotonic()
                fault = None
                with self.lock:
                    self.messages += 1
                    self.handle.advance(now, hand_moves=self._hand_moves())
                    try:
                        message = json.loads(text)
                    except ValueError:
                        message = {}
                    profile = (message.get("session") or {}).get("configure", {}).get("profile")
                    if profile:
                        self.profiles.append(profile.get("name"))
                    for entry in message.get("inverse3") or []:
                        ident = entry.get("device_id")
                        if "probe_position" in (entry.get("commands") or {}):
                            self._watched = True
                        if entry.get("configure"):
                            self.configures.append(entry["configure"])
                        vector = (entry.get("commands") or {}).get("set_cursor_force", {}).get(
                            "vector")  # fmt: skip
                        if vector is None or ident not in self.device_ids:
                            continue
                        f = (float(vector["x"]), float(vector["y"]), float(vector["z"]))
                        self.forces.append((now, session, ident, *f))
                        if ident not in self._gone:
                            self.handle.force = list(f)
                        if any(f):
                            self._watched = False
                            if self._stretch_s is None:
                                self._stretch_s = now
                                k = len(self.fired)
                                self._stretch_armed = k < len(self.script) and self.armed(k)
                        else:
                            self._stretch_s = None
                    if (self._stretch_armed and self._stretch_s is not None
                            and now - self._stretch_s >= self.fault_after_s):  # fmt: skip
                        self._stretch_armed = False
                        fault = self.script[len(self.fired)]
                        mine = sum(1 for r in self.forces if r[1] == session)
                        self.fired.append((fault, mine - 1, session))
                        if self.fault_index is None:
                            self.fault_index = len(self.forces) - 1
                            self.fault_connection = session
                        if fault == "leave":
                            self._gone.update(self.device_ids)
                    reply = self._frame(session, full=False, nan=fault == "nan")
                    state = (session, index, tuple(self.handle.pos), tuple(self.handle.vel))
                    index += 1
                if fault == "restart":
                    ws.close()  # the service went down; it listens again at once
                    return
                if fault == "never":
                    silent = True
                if silent:
                    continue
                # the device's own cycle: a reply leaves with the next device update
                wait = self.cycle_s - (time.monotonic() - self.handle.t0) % self.cycle_s
                time.sleep(wait + (self.late_s if fault == "late" else 0.0)
                           + (self.opening_delay_s if state[1] == 0 else 0.0))  # fmt: skip
                if fault == "malformed":
                    reply = reply[: len(reply) // 2]
                ws.send(reply)
                with self.lock:
                    self.replies += 1
                    self.states.append(state)
        except ConnectionClosed:
            return

    # -- running ----------------------------------------------------------------------------

    def __enter__(self) -> HaplyService:
        self._server = serve(self._serve, "127.0.0.1", 0, compression=None, ping_interval=None)
        self.port = self._server.socket.getsockname()[1]
        self.url = f"ws://127.0.0.1:{self.port}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        # Every connection's thread finishes first (the client closed it): on a loaded machine
        # a thread could still be between sending its last reply and counting it when the test
        # read the counts (messages 5110, replies 5109).  Bounded against a client left open.
        with self._handlers:
            self._handlers.wait_for(lambda: self._live == 0, timeout=HANDLERS_TIMEOUT_S)
        self._server.shutdown()
        self._thread.join(timeout=5)

    def force_rows(self, connection: int | None = None) -> list[tuple]:
        """The logged forces (fx, fy, fz) of one connection (all when None)."""
        with self.lock:
            return [r[3:] for r in self.forces if connection is None or r[1] == connection]

    def replied(self, connection: int) -> dict[int, tuple]:
        """{message index: (position, velocity)} of the replies sent on one connection."""
        with self.lock:
            return {s[1]: (s[2], s[3]) for s in self.states if s[0] == connection}
