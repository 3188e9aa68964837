"""UDP bridge to an external real-time device controller.

The controller (for a real device: the program that talks to its amplifiers and encoders; in
the tests: :mod:`motorlab.devices.udp_peer`) streams the hand state to motorlab and renders the
force motorlab sends back.  ``docs/udp.md`` documents the packets, the handshake, the timing and
the link-loss rules; the constants and ``pack_*`` / :func:`decode_packet` helpers below are the
single definition of the format, shared with the reference peer.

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
import os
import secrets
import select
import socket
import stat
import struct
import time
from collections.abc import Mapping
from pathlib import Path

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.errors import DeviceError

MAGIC = b"MLHP"
VERSION = 1
DEFAULT_PORT = 47810

# packet types
HELLO = 1
HELLO_ACK = 2
STATE = 3
COMMAND = 4
BYE = 5
TYPE_NAMES = {
    HELLO: "hello",
    HELLO_ACK: "hello_ack",
    STATE: "state",
    COMMAND: "command",
    BYE: "bye",
}

# host -> device command flags
FLAG_ZERO_FORCE = 0x1  # render zero force whatever fx, fy say (they are zero too)
FLAG_PAUSE = 0x2  # the session is paused (between trials, operator pause, link trouble)
FLAG_LINK_LOST = 0x4  # the host has declared the link lost (informative)

# device -> host status bits
STATUS_FORCE_ENABLED = 0x1  # the device renders the commanded force
STATUS_COMMAND_TIMEOUT = 0x2  # the device zeroed its force: no valid command for too long
STATUS_ESTOP = 0x4  # a hardware emergency stop is engaged
STATUS_FAULT = 0x8  # the device controller reports a fault

_HEADER_FMT = "<4sHHQQd"
HEADER = struct.Struct(_HEADER_FMT)  # 32 bytes
HELLO_PACKET = struct.Struct(_HEADER_FMT + "dd")  # + host_rate_hz, device_timeout_s: 48
HELLO_ACK_PACKET = struct.Struct(_HEADER_FMT + "dQ")  # + device_rate_hz, hello_seq: 48
# + t_sample_s, x, v, y, vy, fx_applied, fy_applied, status, reserved, last_command_seq: 104
STATE_PACKET = struct.Struct(_HEADER_FMT + "dddddddIIQ")
# + fx, fy, flags, reserved, last_state_seq: 64
COMMAND_PACKET = struct.Struct(_HEADER_FMT + "ddIIQ")
BYE_PACKET = HEADER  # header only: 32
PACKETS = {
    HELLO: HELLO_PACKET,
    HELLO_ACK: HELLO_ACK_PACKET,
    STATE: STATE_PACKET,
    COMMAND: COMMAND_PACKET,
    BYE: BYE_PACKET,
}
MAX_PACKET = 512  # receive buffer; anything longer than a known packet is dropped as "size"

#: Why a packet was dropped (the keys of the drop counters): the first five from
#: :func:`decode_packet`; ``source``: not from the pinned controller address; ``stale``: a
#: sequence number not newer than the last accepted one; ``seq_jump``: one further ahead of it
#: than the sender can have counted (:data:`SEQ_WINDOW`).
DROP_REASONS = ("size", "magic", "version", "token", "type", "source", "stale", "seq_jump")

#: How far a sequence number may run ahead of the last accepted one.  A packet beyond it is
#: dropped, so one forged (or corrupted) packet with a huge ``seq`` cannot make every later
#: real packet look stale.  The controller reads every command as it arrives, so a fixed window
#: suffices there: 4096 lost packets is 0.4 s at 10 kHz, long past any link timeout.  motorlab
#: does not read between trials, when the socket buffer overflows and a real gap grows with
#: the time: its window adds twice the packets the controller can have sent since the last
#: accepted one, at the rate its hello-ack declared (:data:`MAX_DEVICE_RATE_HZ` at most).
SEQ_WINDOW = 4096
#: The highest controller rate the sequence window believes (a hello-ack may say anything).
MAX_DEVICE_RATE_HZ = 100_000.0

#: The environment variable both sides read the session token from.
TOKEN_ENV = "MOTORLAB_UDP_TOKEN"
#: Largest token file read (a token is at most 20 decimal digits; comments are not allowed).
_TOKEN_FILE_MAX = 128


def new_token() -> int:
    """A fresh random 64-bit session token (never 0, which peers may treat as unset)."""
    return secrets.randbits(64) or 1


def seq_is_next(seq: int, last: int, window: int = SEQ_WINDOW) -> bool:
    """True if ``seq`` is newer than ``last`` and at most ``window`` ahead of it."""
    return last < seq <= last + window


def parse_token(text: str, *, where: str = "token") -> int:
    """A session token written as text: decimal or ``0x`` hex, 1 .. 2**64 - 1.

    Raises
    ------
    DeviceError
        Not a number, or out of range; the message starts with ``where`` and never repeats
        the text itself (it may be a token).
    """
    try:
        value = int(text.strip(), 0)
    except ValueError:
        raise DeviceError(
            f"{where}: expected a 64-bit number (decimal or 0x hex), found something else"
        ) from None
    if not 0 < value < 2**64:
        raise DeviceError(f"{where}: expected a 64-bit token (1 .. 2**64 - 1), found {value}")
    return value


def read_token_file(path: str | Path) -> int:
    """The token held in a token file, which only its owner may read.

    Raises
    ------
    DeviceError
        The file is missing, not a regular file, readable or writable by group or others
        (``chmod 600`` it), or does not hold one token.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: a FIFO put where the token file should be must not hang the start.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise DeviceError(f"token file {path}: cannot open ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise DeviceError(f"token file {path}: expected a regular file, found something else")
        if info.st_mode & 0o077:
            raise DeviceError(
                f"token file {path}: expected access for its owner only (mode 600), found mode "
                f"{stat.S_IMODE(info.st_mode):o}; run: chmod 600 {path}"
            )
        data = os.read(fd, _TOKEN_FILE_MAX + 1)
    finally:
        os.close(fd)
    if len(data) > _TOKEN_FILE_MAX:
        raise DeviceError(f"token file {path}: expected one token, found {len(data)}+ bytes")
    return parse_token(data.decode("ascii", "replace"), where=f"token file {path}")


def create_token_file(path: str | Path) -> int:
    """Write a fresh token to a new file readable by its owner only (mode 600); return it.

    Raises
    ------
    DeviceError
        The file exists already (never overwritten) or cannot be created.
    """
    path = Path(path)
    token = new_token()
    try:
        fd = os.open(
            path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600
        )
    except OSError as exc:
        raise DeviceError(f"token file {path}: cannot create ({exc.strerror})") from None
    try:
        os.write(fd, f"0x{token:016x}\n".encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    return token


def resolve_token(
    token_file: str | Path | None = None,
    *,
    environ: Mapping[str, str] | None = None,
    create: bool = False,
) -> tuple[int, str]:
    """The session token and where it came from: the token file, else ``$MOTORLAB_UDP_TOKEN``.

    Parameters
    ----------
    token_file : path-like, optional
        A file holding the token (mode 600, see :func:`read_token_file`).
    environ : mapping, optional
        The environment to read :data:`TOKEN_ENV` from (default ``os.environ``).
    create : bool
        Create ``token_file`` with a fresh token when it does not exist (motorlab's side;
        the controller only reads it).

    Returns
    -------
    (token, source)
        ``source`` is ``"file"``, ``"new file"`` or ``"environment"``.

    Raises
    ------
    DeviceError
        No token anywhere, or an unusable one.  A token is never taken from a command line:
        every user of the machine can read those.
    """
    if token_file is not None:
        if create and not os.path.lexists(token_file):
            return create_token_file(token_file), "new file"
        return read_token_file(token_file), "file"
    text = (os.environ if environ is None else environ).get(TOKEN_ENV)
    if text is None:
        raise DeviceError(
            f"udp session token: expected a token file (token_file) or ${TOKEN_ENV} in the "
            "environment, found neither"
        )
    return parse_token(text, where=f"${TOKEN_ENV}"), "environment"


def pack_hello(token, seq, t_send_s, host_rate_hz, device_timeout_s) -> bytes:
    """Host -> device: open (or reopen) a session."""
    return HELLO_PACKET.pack(
        MAGIC, VERSION, HELLO, token, seq, t_send_s, host_rate_hz, device_timeout_s
    )


def pack_hello_ack(token, seq, t_send_s, device_rate_hz, hello_seq) -> bytes:
    """Device -> host: accept the hello whose sequence number is ``hello_seq``."""
    return HELLO_ACK_PACKET.pack(
        MAGIC, VERSION, HELLO_ACK, token, seq, t_send_s, device_rate_hz, hello_seq
    )


def pack_state(
    token, seq, t_send_s, t_sample_s, x_m, v_m_s, y_m, vy_m_s, fx_n, fy_n, status, last_cmd_seq
) -> bytes:
    """Device -> host: one hand-state sample and the force the device is rendering."""
    return STATE_PACKET.pack(
        MAGIC, VERSION, STATE, token, seq, t_send_s, t_sample_s,
        x_m, v_m_s, y_m, vy_m_s, fx_n, fy_n, status, 0, last_cmd_seq,
    )  # fmt: skip


def pack_command(token, seq, t_send_s, fx_n, fy_n, flags, last_state_seq) -> bytes:
    """Host -> device: the force to render now."""
    return COMMAND_PACKET.pack(
        MAGIC, VERSION, COMMAND, token, seq, t_send_s, fx_n, fy_n, flags, 0, last_state_seq
    )


def pack_bye(token, seq, t_send_s) -> bytes:
    """Either side: the session is over."""
    return BYE_PACKET.pack(MAGIC, VERSION, BYE, token, seq, t_send_s)


def decode_packet(data, token: int, nbytes: int | None = None) -> tuple[str, int, tuple]:
    """Validate and unpack one datagram.

    Parameters
    ----------
    data : bytes-like
        The datagram (or a receive buffer holding it).
    token : int
        The session token every valid packet must carry.
    nbytes : int, optional
        Length of the datagram in ``data`` (default: all of it).

    Returns
    -------
    (reason, type, fields)
        ``reason`` is ``""`` for a valid packet, else one of ``"size"``, ``"magic"``,
        ``"version"``, ``"token"``, ``"type"``; ``fields`` is the whole unpacked packet (header
        fields first: magic, version, type, token, seq, t_send_s, then the body) or ``()``.
        Sequence numbers are the caller's business (``"stale"``).
    """
    n = len(data) if nbytes is None else nbytes
    if n < HEADER.size:
        return ("size", 0, ())
    magic, version, ptype, ptoken, _seq, _t = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        return ("magic", ptype, ())
    if version != VERSION:
        return ("version", ptype, ())
    if ptoken != token:
        return ("token", ptype, ())
    layout = PACKETS.get(ptype)
    if layout is None:
        return ("type", ptype, ())
    if n != layout.size:
        return ("size", ptype, ())
    return ("", ptype, layout.unpack_from(data, 0))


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
