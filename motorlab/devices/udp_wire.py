"""The wire format of the UDP bridge: packet types, flags, layouts, ``pack_*`` and decoding.

The single definition of the format, shared by the host (:class:`~.udp.UdpDevice`) and the
reference controller (:mod:`.udp_peer`); ``docs/udp.md`` documents it.  Every packet is
little-endian, fixed size, and starts with a 32-byte header::

    magic b"MLHP" | version u16 | type u16 | token u64 | seq u64 | t_send_s f64
"""

from __future__ import annotations

import struct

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
    "TYPE_NAMES",
    "VERSION",
    "decode_packet",
    "pack_bye",
    "pack_command",
    "pack_hello",
    "pack_hello_ack",
    "pack_state",
    "seq_is_next",
]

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


def seq_is_next(seq: int, last: int, window: int = SEQ_WINDOW) -> bool:
    """True if ``seq`` is newer than ``last`` and at most ``window`` ahead of it."""
    return last < seq <= last + window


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
