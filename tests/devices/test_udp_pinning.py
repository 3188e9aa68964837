"""motorlab's side of the bridge pins the controller: address, port and sequence numbers.

A scripted controller (plain sockets in this process) plays the device side, and a second
socket on another address plays a local process that knows the session token.  The real-process
versions of these attacks, against ``motorlab run``, are in ``test_udp_attacks.py``.
"""

from __future__ import annotations

import socket
import time

import pytest

from motorlab.devices.udp import (
    HELLO,
    SEQ_WINDOW,
    UdpDevice,
    decode_packet,
    new_token,
    pack_bye,
    pack_hello_ack,
    pack_state,
)


def _udp(host: str = "127.0.0.1") -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.settimeout(5.0)
    return sock


def _state(token: int, seq: int, x: float) -> bytes:
    return pack_state(token, seq, 0.0, 0.0, x, 0.0, 0.0, 0.0, 0.0, 0.0, 1, 0)


def _settle(dev: UdpDevice, t_s: float = 0.0):
    time.sleep(0.05)  # loopback delivers within microseconds; leave the scheduler some room
    return dev.read(t_s)


@pytest.fixture
def link():
    """A UdpDevice and its scripted controller, before the handshake."""
    token = new_token()
    controller = _udp()
    attacker = _udp()
    dev = UdpDevice(port=controller.getsockname()[1], token=token, timeout_s=5.0)
    yield dev, controller, attacker, token
    dev.close()
    controller.close()
    attacker.close()


def _handshake(dev, controller, token, *, before_ack=None):
    """Connect ``dev``: the controller answers the first hello (after ``before_ack()``)."""
    import threading

    def answer():
        data, host = controller.recvfrom(512)
        reason, ptype, f = decode_packet(data, token)
        assert (reason, ptype) == ("", HELLO)
        if before_ack is not None:
            before_ack(host, f[4])
        controller.sendto(pack_hello_ack(token, 1, 0.0, 500.0, f[4]), host)
        controller.sendto(_state(token, 2, 0.001), host)
        return host

    result = {}
    thread = threading.Thread(target=lambda: result.setdefault("host", answer()), daemon=True)
    thread.start()
    dev.connect(timeout_s=5.0)
    thread.join(5)
    return result["host"]


def test_a_forged_hello_ack_from_another_address_is_dropped(link):
    dev, controller, attacker, token = link

    def forge(host, hello_seq):
        # A local process with the token answers first, from its own address, and then
        # streams its own trajectory (its sequence number far ahead of the real one).
        attacker.sendto(pack_hello_ack(token, 1, 0.0, 500.0, hello_seq), host)
        attacker.sendto(_state(token, 2**62, 0.0777), host)
        time.sleep(0.05)

    _handshake(dev, controller, token, before_ack=forge)
    # before: the forged ack was taken, and the forged state (seq 2**62) made every real one stale
    assert dev.read(0.0).x_m == 0.001
    assert dev.drops["source"] == 2
    assert dev._sock.getpeername() == controller.getsockname()


def test_after_the_handshake_other_sources_never_reach_the_socket(link):
    dev, controller, attacker, token = link
    host = _handshake(dev, controller, token)
    for seq in (3, 2**62):
        attacker.sendto(_state(token, seq, 0.0777), host)
    attacker.sendto(pack_bye(token, 2**62 + 1, 0.0), host)
    controller.sendto(_state(token, 3, 0.002), host)
    assert _settle(dev).x_m == 0.002
    assert not dev.link_lost
    # the kernel dropped them (the socket is connected), so nothing was even counted
    assert dev.drops["source"] == 0 and dev.accepted == 2


def test_a_sequence_jump_far_ahead_does_not_make_the_real_stream_stale(link):
    dev, controller, _attacker, token = link
    host = _handshake(dev, controller, token)
    # From the controller's own address (a corrupted counter, or a forger who can spoof it):
    # The ack declared 500 Hz: within a second, the controller cannot count 2 * 500 + 4096
    # packets further; 2**62 never.
    controller.sendto(_state(token, 2**62, 0.0777), host)
    controller.sendto(_state(token, 2 + SEQ_WINDOW + 1000, 0.0778), host)
    controller.sendto(_state(token, 3, 0.003), host)
    assert _settle(dev).x_m == 0.003
    assert dev.drops["seq_jump"] == 2
    controller.sendto(_state(token, 3 + SEQ_WINDOW, 0.004), host)  # a jump inside the window
    assert _settle(dev).x_m == 0.004


def test_a_long_gap_while_nobody_reads_is_not_a_jump(link):
    dev, controller, _attacker, token = link
    host = _handshake(dev, controller, token)
    # Between trials motorlab does not read: the socket buffer overflows, and the next state
    # read is as far ahead as the controller (500 Hz) counted meanwhile, 0.8 s here.
    time.sleep(0.8)
    controller.sendto(_state(token, 2 + SEQ_WINDOW + 700, 0.005), host)
    assert _settle(dev).x_m == 0.005 and dev.drops["seq_jump"] == 0


def test_a_bye_counts_only_with_a_valid_sequence_number(link):
    dev, controller, _attacker, token = link
    host = _handshake(dev, controller, token)
    controller.sendto(_state(token, 10, 0.01), host)
    for seq in (1, 2, 10, 10 + SEQ_WINDOW + 1000, 2**62):  # replayed, duplicated, far ahead
        controller.sendto(pack_bye(token, seq, 0.0), host)
    assert _settle(dev).x_m == 0.01
    assert not dev.link_lost and not dev.drain_events()
    assert dev.drops["stale"] == 3 and dev.drops["seq_jump"] == 2
    controller.sendto(pack_bye(token, 11, 0.0), host)
    _settle(dev, 0.1)
    assert dev.link_lost
    assert [e["reason"] for e in dev.drain_events()] == ["controller said bye"]
