"""UDP bridge to an external real-time device controller.

The controller (for a real device: the program that talks to its amplifiers and encoders; in
the tests: :mod:`motorlab.devices.udp_peer`) streams the hand state to motorlab and renders the
force motorlab sends back.  ``docs/udp.md`` documents the packets, the handshake, the timing and
the link-loss rules; the constants and ``pack_*`` / :func:`decode_packet` helpers of
:mod:`.udp_wire` are the single definition of the format, shared with the reference peer, and
the session token is read by :mod:`.udp_token`; this module is the host's side and gathers the
public names of the three.

Every packet is little-endian, fixed size, and starts with a 32-byte header::

    magic b"MLHP" | version u16 | type u16 | token u64 | seq u64 | t_send_s f64

A packet is dropped (and counted) when its size, magic, version, token or type is wrong, when
it comes from anywhere but the controller's address (pinned at the handshake, and the socket
``connect``-ed to it so the kernel drops other sources), or when its sequence number is not newer
than the last accepted one, or further ahead of it than the sender can have counted (see
:data:`SEQ_WINDOW`).
"""

from __future__ import annotations

import ipaddress
import math
import select
import socket
import time

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.udp_token import (
    TOKEN_ENV,
    create_token_file,
    new_token,
    parse_token,
    read_token_file,
    resolve_token,
)
from motorlab.devices.udp_wire import (
    BYE,
    BYE_PACKET,
    COMMAND,
    COMMAND_PACKET,
    DEFAULT_PORT,
    DROP_REASONS,
    FLAG_LINK_LOST,
    FLAG_PAUSE,
    FLAG_ZERO_FORCE,
    HEADER,
    HELLO,
    HELLO_ACK,
    HELLO_ACK_PACKET,
    HELLO_PACKET,
    MAGIC,
    MAX_DEVICE_RATE_HZ,
    MAX_PACKET,
    PACKETS,
    SEQ_WINDOW,
    STATE,
    STATE_PACKET,
    STATUS_COMMAND_TIMEOUT,
    STATUS_ESTOP,
    STATUS_FAULT,
    STATUS_FORCE_ENABLED,
    TYPE_NAMES,
    VERSION,
    decode_packet,
    pack_bye,
    pack_command,
    pack_hello,
    pack_hello_ack,
    pack_state,
    seq_is_next,
)
from motorlab.errors import DeviceError

__all__ = [
    "BYE",
    "BYE_PACKET",
    "COMMAND",
    "COMMAND_PACKET",
    "DEFAULT_PORT",
    "DROP_REASONS",
    "FLAG_LINK_LOST",
    "FLAG_PAUSE",
    "FLAG_ZERO_FORCE",
    "HEADER",
    "HELLO",
    "HELLO_ACK",
    "HELLO_ACK_PACKET",
    "HELLO_PACKET",
    "MAGIC",
    "MAX_DEVICE_RATE_HZ",
    "MAX_PACKET",
    "PACKETS",
    "SEQ_WINDOW",
    "STATE",
    "STATE_PACKET",
    "STATUS_COMMAND_TIMEOUT",
    "STATUS_ESTOP",
    "STATUS_FAULT",
    "STATUS_FORCE_ENABLED",
    "TOKEN_ENV",
    "TYPE_NAMES",
    "VERSION",
    "UdpDevice",
    "create_token_file",
    "decode_packet",
    "is_loopback",
    "new_token",
    "pack_bye",
    "pack_command",
    "pack_hello",
    "pack_hello_ack",
    "pack_state",
    "parse_token",
    "read_token_file",
    "resolve_token",
    "seq_is_next",
]


def is_loopback(host: str) -> bool:
    """True if ``host`` (a name or address) resolves only to loopback addresses."""
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except socket.gaierror:
        return False
    return bool(infos) and all(ipaddress.ip_address(info[4][0]).is_loopback for info in infos)


def _readable_check(sock: socket.socket):
    # A zero-timeout poll tells whether a datagram is waiting, so the receive loop never relies
    # on BlockingIOError (an exception per tick) to find out that the socket is empty.
    if hasattr(select, "poll"):
        poller = select.poll()
        poller.register(sock, select.POLLIN)
        return lambda: poller.poll(0)
    return lambda: select.select([sock], [], [], 0)[0]  # pragma: no cover - Windows


class UdpDevice:
    """The hand of an external real-time controller, reached over UDP.

    Parameters
    ----------
    host, port : str, int
        Address of the device controller (the peer); loopback by default.
    token : int, optional
        The per-session 64-bit token every packet carries; a random one
        (:func:`new_token`) by default.  The controller must be given the same token, never on
        a command line (see :func:`resolve_token`); read it back from :attr:`token`.
    timeout_s : float
        Link loss: no valid state packet for this long, s.
    lost_after_ticks : int, optional
        Link loss also after this many consecutive :meth:`read` calls without a valid state
        packet (off by default: a controller slower than the loop skips ticks legitimately).
    allow_remote : bool
        Refuse a non-loopback controller address unless this is True.
    connect_timeout_s : float
        How long :meth:`connect` waits for the handshake and the first state packet, s.
    device_timeout_s : float
        Told to the controller in the hello: it must zero its force if no valid command arrives
        for this long, s.

    Notes
    -----
    The handshake pins the controller: only a hello-ack from ``(host, port)`` itself is
    accepted, and the socket is then ``connect``-ed to that address, so the kernel drops
    datagrams from any other source before they reach the socket buffer (a flood from
    elsewhere cannot crowd out the real state packets); a source check in :meth:`read` drops
    anything that was queued before.  States and byes count only with a sequence number newer
    than the last accepted one and not further ahead than the controller can have counted
    since (:data:`SEQ_WINDOW`).

    :meth:`read` drains every waiting datagram and keeps the newest valid state.  Once the link
    is lost, ``link_lost`` latches (an event ``{"type": "link_lost", ...}`` is queued), every
    later :meth:`write` carries ``FLAG_PAUSE | FLAG_LINK_LOST``, and :meth:`read` returns the
    last position with zero velocity.  The loop trips its guard on the loss, so what is written
    from then on is the guard's ramp to zero: if the commands still reach the controller (the
    loss was on the way back) the hand feels the same ramp as after an abort, and if they do
    not, the controller ramps by itself after its command timeout.  The session pauses;
    :meth:`start_trial` (or :meth:`connect`) shakes hands again.
    """

    name = "udp"
    capabilities = Capabilities(
        realtime=True, has_motors=True, has_link=True, has_events=True, has_stats=True
    )

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        token: int | None = None,
        timeout_s: float = 0.05,
        *,
        lost_after_ticks: int | None = None,
        allow_remote: bool = False,
        connect_timeout_s: float = 2.0,
        device_timeout_s: float = 0.05,
    ) -> None:
        if not (0 < int(port) < 65536):
            raise DeviceError(f"udp port: expected 1..65535, found {port}")
        if not (timeout_s > 0 and math.isfinite(timeout_s)):
            raise DeviceError(f"udp timeout_s: expected a positive number, found {timeout_s}")
        loopback = is_loopback(host)
        if not loopback and not allow_remote:
            raise DeviceError(
                f"udp host {host!r} is not a loopback address; the bridge only talks to a "
                "controller on this machine unless allow_remote=True"
            )
        try:
            family, _, _, _, addr = socket.getaddrinfo(host, int(port), type=socket.SOCK_DGRAM)[0]
        except socket.gaierror as exc:
            raise DeviceError(f"udp host {host!r}: cannot resolve ({exc})") from exc
        self.token = new_token() if token is None else int(token)
        if not (0 <= self.token < 2**64):
            raise DeviceError(f"udp token: expected a 64-bit unsigned integer, found {token}")
        self.address = addr
        self.timeout_s = float(timeout_s)
        self.lost_after_ticks = lost_after_ticks
        self.connect_timeout_s = float(connect_timeout_s)
        self.device_timeout_s = float(device_timeout_s)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        # Bind to loopback when the controller is local, so nothing off-machine can reach us.
        if loopback:
            self._sock.bind(("::1" if family == socket.AF_INET6 else "127.0.0.1", 0))
        else:
            self._sock.bind(("::" if family == socket.AF_INET6 else "0.0.0.0", 0))
        self._sock.setblocking(False)
        self.local_address = self._sock.getsockname()
        self._readable = _readable_check(self._sock)
        self._rx = bytearray(MAX_PACKET)
        self._tx = bytearray(COMMAND_PACKET.size)
        self._pack_command = COMMAND_PACKET.pack_into
        self._closed = False
        self._pinned = False  # the socket is connect()-ed to the controller's address
        self.connected = False
        self.link_lost = False
        self.paused = False
        self.zero_force = False
        self.device_rate_hz = math.nan
        self.drops = dict.fromkeys(DROP_REASONS, 0)
        self.accepted = 0
        self.send_errors = 0
        self._events: list[dict] = []
        self._seq = 0
        self._reset_link_state()

    def _reset_link_state(self) -> None:
        self._last_state_seq = 0
        self._last_accept_s = time.perf_counter()
        self._window = SEQ_WINDOW
        self._last_rx_s = time.perf_counter()
        self._ticks_without = 0
        self._x = self._v = self._y = self._vy = 0.0
        self._nonfinite = False
        self.device_fx_n = self.device_fy_n = 0.0
        self.device_status = 0
        self.device_t_s = math.nan
        self.last_command_seq_seen = 0
        self.sent_fx_n = self.sent_fy_n = 0.0
        self.sent_flags = 0
        self.t_s = 0.0

    # -- session interface ------------------------------------------------------------------

    def connect(self, timeout_s: float | None = None, *, rate_hz: float = 0.0) -> None:
        """Shake hands with the controller and wait for its first state packet (blocking).

        Raises
        ------
        DeviceError
            No valid hello-ack and state arrived within ``timeout_s`` (default
            ``connect_timeout_s``).
        """
        self._check_open()
        timeout_s = self.connect_timeout_s if timeout_s is None else float(timeout_s)
        deadline = time.perf_counter() + timeout_s
        self.connected = False
        self._reset_link_state()
        hello_seq = 0
        next_hello = 0.0
        acked = False
        accepted_before = self.accepted
        while time.perf_counter() < deadline:
            now = time.perf_counter()
            if not acked and now >= next_hello:
                self._seq += 1
                hello_seq = self._seq
                self._send(pack_hello(self.token, hello_seq, now, rate_hz, self.device_timeout_s))
                next_hello = now + 0.1
            select.select([self._sock], [], [], 0.01)
            while self._readable():
                n = self._recv()
                if n < 0:
                    continue
                reason, ptype, fields = decode_packet(self._rx, self.token, n)
                if reason:
                    self.drops[reason] += 1
                elif ptype == HELLO_ACK and fields[7] == hello_seq:
                    acked = True
                    self.device_rate_hz = fields[6]
                    self._last_accept_s = time.perf_counter()
                    # The controller numbers its ack and its states with one counter.
                    self._last_state_seq = fields[4]
                    self._pin()
                elif ptype == STATE and acked:
                    self._handle_state(fields)
            if acked and self.accepted > accepted_before:
                self.connected = True
                self.link_lost = False
                self._last_rx_s = time.perf_counter()
                return
        host, port = self.address[:2]
        what = "a state packet" if acked else "an answer to its hello"
        raise DeviceError(
            f"udp device at {host}:{port}: expected {what} within {timeout_s:g} s, found none "
            "(is the controller running, was it given this session's token, and is it free? "
            "a controller still serving an earlier session refuses others until restarted)"
        )

    def start_trial(self, info: TrialInfo) -> None:
        """Reconnect if needed (first trial, or after a link loss) and clear the pause."""
        if not self.connected or self.link_lost:
            self.connect(rate_hz=float(getattr(info, "rate_hz", 0.0) or 0.0))
        self.paused = False
        self._ticks_without = 0
        self._last_rx_s = time.perf_counter()

    def read(self, t_s: float) -> HandState:
        """Drain the socket, check the link, and return the newest hand state.

        A non-finite state among the packets drained is returned in place of the newest one,
        whatever came after it in the same drain: a host that fell a tick behind must still see
        the device's glitch (the guard trips on it), not only the last, finite, packet.
        """
        self.t_s = t_s
        got = False
        self._nonfinite = False
        self._window = self._seq_window(time.perf_counter())
        while self._readable():
            n = self._recv()
            if n >= 0 and self._handle(n):
                got = True
        now = time.perf_counter()
        if got:
            self._last_accept_s = now
            self._last_rx_s = now
            self._ticks_without = 0
        else:
            self._ticks_without += 1
            if not self.link_lost and (
                now - self._last_rx_s > self.timeout_s
                or (
                    self.lost_after_ticks is not None
                    and self._ticks_without >= self.lost_after_ticks
                )
            ):
                self._lose_link(t_s, "no valid state packet", now - self._last_rx_s)
        if self.link_lost:
            return HandState(self._x, 0.0, self._y, 0.0)
        if self._nonfinite:
            return HandState(math.nan, math.nan, math.nan, math.nan)
        return HandState(self._x, self._v, self._y, self._vy)

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Send the force to render (once the link is lost: the guard's ramp, flagged)."""
        flags = 0
        if self.link_lost:
            flags = FLAG_PAUSE | FLAG_LINK_LOST
            if force_x_n == 0.0 and force_y_n == 0.0:
                flags |= FLAG_ZERO_FORCE
        elif self.zero_force or self.paused:
            force_x_n = force_y_n = 0.0
            flags = FLAG_ZERO_FORCE | (FLAG_PAUSE if self.paused else 0)
        self._seq += 1
        self._pack_command(
            self._tx, 0, MAGIC, VERSION, COMMAND, self.token, self._seq, time.perf_counter(),
            force_x_n, force_y_n, flags, 0, self._last_state_seq,
        )  # fmt: skip
        self.sent_fx_n = force_x_n
        self.sent_fy_n = force_y_n
        self.sent_flags = flags
        self._send(self._tx)

    def end_trial(self) -> None:
        """Hold zero force between trials (pause flag set until the next ``start_trial``)."""
        self.paused = True
        if not self._closed:
            self.write(0.0, 0.0)

    def close(self) -> None:
        """Say goodbye to the controller and close the socket (safe to call twice)."""
        if self._closed:
            return
        for _ in range(3):  # UDP may lose one; the controller's own timeout covers the rest
            self._seq += 1
            self._send(pack_bye(self.token, self._seq, time.perf_counter()))
        self._sock.close()
        self._closed = True
        self.connected = False

    def set_paused(self, paused: bool) -> None:
        """Flag the commands as paused (the session is paused); the force sent is zero."""
        self.paused = bool(paused)

    def drain_events(self) -> list[dict]:
        """Return and clear the device's events (``t_s``, ``type``, ``reason``, ``value``)."""
        out, self._events = self._events, []
        return out

    @property
    def stats(self) -> dict:
        """Counters: accepted state packets, drops by reason, send errors, link state."""
        return {
            "accepted": self.accepted,
            **{f"dropped_{k}": v for k, v in self.drops.items()},
            "send_errors": self.send_errors,
            "link_lost": self.link_lost,
        }

    # -- internals --------------------------------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError("udp device: expected an open device, found it closed")

    def _pin(self) -> None:
        # From now on the kernel delivers only the controller's datagrams to this socket.
        if not self._pinned:
            self._sock.connect(self.address)
            self._pinned = True

    def _recv(self) -> int:
        """Receive one datagram into the buffer: its length, or -1 (none, or not the peer's)."""
        try:
            n, source = self._sock.recvfrom_into(self._rx)
        except (BlockingIOError, InterruptedError):
            return -1
        except (ConnectionResetError, ConnectionRefusedError):
            # An ICMP port-unreachable (the controller is gone): the link-loss rules apply.
            return -1
        if source[:2] != self.address[:2]:
            # Queued before the socket was connected, or the handshake's stray traffic.
            self.drops["source"] += 1
            return -1
        return n

    def _send(self, data) -> None:
        try:
            if self._pinned:
                self._sock.send(data)
            else:
                self._sock.sendto(data, self.address)
        except OSError:
            # A full buffer or an unreachable peer: the link-loss rules handle the consequences.
            self.send_errors += 1

    def _handle(self, n: int) -> bool:
        reason, ptype, fields = decode_packet(self._rx, self.token, n)
        if reason:
            self.drops[reason] += 1
            return False
        if ptype == STATE:
            return self._handle_state(fields)
        if ptype == BYE:
            if not self._next_seq(fields[4]):
                return False  # a replayed (or forged far-ahead) bye ends nothing
            self._last_state_seq = fields[4]
            if not self.link_lost:
                self._lose_link(self.t_s, "controller said bye", math.nan)
            return False
        if ptype == HELLO_ACK:  # a late duplicate of the handshake: harmless
            return False
        self.drops["type"] += 1
        return False

    def _seq_window(self, now: float) -> int:
        # Twice what the controller can have sent since the last accepted packet, and the
        # fixed slack: a real gap (packets lost while nobody read) always fits, 2**62 never.
        rate = self.device_rate_hz
        if not (rate > 0.0 and rate <= MAX_DEVICE_RATE_HZ):  # NaN, absurd or unknown
            rate = MAX_DEVICE_RATE_HZ
        return SEQ_WINDOW + int(2.0 * rate * max(0.0, now - self._last_accept_s))

    def _next_seq(self, seq: int) -> bool:
        if seq_is_next(seq, self._last_state_seq, self._window):
            return True
        self.drops["stale" if seq <= self._last_state_seq else "seq_jump"] += 1
        return False

    def _handle_state(self, fields: tuple) -> bool:
        if not self._next_seq(fields[4]):
            return False
        self._accept_state(fields)
        return True

    def _accept_state(self, f: tuple) -> None:
        self._last_state_seq = f[4]
        self.device_t_s = f[6]
        self._x, self._v, self._y, self._vy = f[7], f[8], f[9], f[10]
        # x - x is 0.0 for a finite x and NaN for NaN or an infinity: one test for four fields.
        if (f[7] - f[7]) + (f[8] - f[8]) + (f[9] - f[9]) + (f[10] - f[10]) != 0.0:
            self._nonfinite = True
        self.device_fx_n, self.device_fy_n = f[11], f[12]
        self.device_status = f[13]
        self.last_command_seq_seen = f[15]
        self.accepted += 1

    def _lose_link(self, t_s: float, reason: str, value: float) -> None:
        self.link_lost = True
        self.connected = False
        self._events.append({"t_s": t_s, "type": "link_lost", "reason": reason, "value": value})
