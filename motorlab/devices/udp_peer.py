"""Reference device controller for the UDP bridge, with a simulated handle.

Run it as ``python -m motorlab.devices.udp_peer --port P --token T [--rate 500]``.  It plays the
device side of :mod:`motorlab.devices.udp`: it waits for motorlab's hello, then at its own rate
reads the commanded force, steps a simulated handle, and streams the hand state back.  It is
also the template for wiring a real device: replace :class:`SimulatedHandle` with the code that
reads the encoders and drives the motors (``read_state`` / ``render_force``), keep the rest.
See ``docs/udp.md``.

The simulated handle is a mass driven by the commanded force and by a "hand": a spring-damper
pulling the handle towards a sinusoid (default 1 Hz, 5 cm), as a person shaking it would.
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import socket
import sys
import time

from motorlab.devices.udp import (
    BYE,
    COMMAND,
    DEFAULT_PORT,
    FLAG_ZERO_FORCE,
    HELLO,
    STATUS_COMMAND_TIMEOUT,
    STATUS_FORCE_ENABLED,
    decode_packet,
    is_loopback,
    pack_hello_ack,
    pack_state,
)


class SimulatedHandle:
    """A handle of mass ``mass_kg`` held by a hand that tracks a sinusoid; y held near zero.

    ``step(dt_s, fx_n, fy_n)`` integrates one period (semi-implicit Euler) and returns
    ``(x_m, v_m_s, y_m, vy_m_s)``.
    """

    def __init__(
        self,
        *,
        amplitude_m: float = 0.05,
        frequency_hz: float = 1.0,
        mass_kg: float = 1.0,
        hand_stiffness_n_per_m: float = 400.0,
        hand_damping_n_s_per_m: float = 40.0,
    ) -> None:
        self.amplitude_m = amplitude_m
        self.w_rad_s = 2.0 * math.pi * frequency_hz
        self.mass_kg = mass_kg
        self.k = hand_stiffness_n_per_m
        self.b = hand_damping_n_s_per_m
        self.t_s = 0.0
        self.x = self.v = self.y = self.vy = 0.0

    def step(self, dt_s: float, fx_n: float, fy_n: float) -> tuple[float, float, float, float]:
        self.t_s += dt_s
        # The hand's target starts at rest (sin) so a trial starts from the centre.
        x_ref = self.amplitude_m * math.sin(self.w_rad_s * self.t_s)
        v_ref = self.amplitude_m * self.w_rad_s * math.cos(self.w_rad_s * self.t_s)
        ax = (self.k * (x_ref - self.x) + self.b * (v_ref - self.v) + fx_n) / self.mass_kg
        # Across the axis the hand drifts slowly (2 mm at 0.3 Hz) and the device's field holds it.
        y_ref = 0.002 * math.sin(0.6 * math.pi * self.t_s)
        ay = (self.k * (y_ref - self.y) - self.b * self.vy + fy_n) / self.mass_kg
        self.v += ax * dt_s
        self.x += self.v * dt_s
        self.vy += ay * dt_s
        self.y += self.vy * dt_s
        return (self.x, self.v, self.y, self.vy)


def _parse_token(text: str) -> int:
    value = int(text, 0)  # decimal or 0x-prefixed hex
    if not 0 < value < 2**64:
        raise argparse.ArgumentTypeError(f"expected a 64-bit token, found {text!r}")
    return value


class _ForceLog:
    """CSV of the commanded and rendered force, one row per tick, flushed every 0.1 s."""

    FLUSH_EVERY_S = 0.1

    def __init__(self, path: str) -> None:
        self._file = open(path, "w", encoding="utf-8", newline="")
        self._file.write("t_s,fx_cmd_n,fy_cmd_n,fx_n,fy_n\n")
        self._file.flush()
        self._next_flush = time.perf_counter() + self.FLUSH_EVERY_S

    def row(self, t_s: float, fx_cmd: float, fy_cmd: float, fx: float, fy: float) -> None:
        self._file.write(f"{t_s:.6f},{fx_cmd!r},{fy_cmd!r},{fx!r},{fy!r}\n")
        now = time.perf_counter()
        if now >= self._next_flush:
            self._file.flush()
            self._next_flush = now + self.FLUSH_EVERY_S

    def close(self) -> None:
        self._file.close()


def _say(quiet: bool, message: str) -> None:
    if not quiet:
        print(message, flush=True)


def run_peer(
    *,
    host: str,
    port: int,
    token: int,
    rate_hz: float,
    handle: SimulatedHandle,
    command_timeout_s: float = 0.05,
    duration_s: float = 0.0,
    exit_on_bye: bool = True,
    status_every_s: float = 1.0,
    quiet: bool = False,
    force_log: str | None = None,
) -> int:
    """Serve one motorlab host at ``rate_hz`` until it says bye (or ``duration_s`` passes).

    ``force_log``, if given, is a CSV file written with one row per device tick: ``t_s`` (the
    controller's monotonic time since start), the force motorlab commanded (``fx_cmd_n``,
    ``fy_cmd_n``) and the force rendered after the controller's own rules (``fx_n``,
    ``fy_n``).  It is flushed at least every 0.1 s and on exit, so another process can follow it.
    """
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sock.setblocking(False)
    buf = bytearray(512)
    period_s = 1.0 / rate_hz
    _say(quiet, f"udp peer: listening on {host}:{port} at {rate_hz:g} Hz")

    host_addr = None  # the one host this controller serves, learnt from a valid hello
    seq = 0
    last_cmd_seq = 0
    last_cmd_s = 0.0
    fx = fy = 0.0
    fx_cmd = fy_cmd = 0.0  # the last force commanded, before the controller's own rules
    flags = 0
    timed_out = False
    counts = {"states": 0, "commands": 0, "dropped": 0}
    stop = False

    def _stop(*_args: object) -> None:
        nonlocal stop
        stop = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    t0 = time.perf_counter()
    next_tick = t0
    next_status = t0 + status_every_s
    log = _ForceLog(force_log) if force_log else None
    try:
        while not stop:
            now = time.perf_counter()
            if duration_s and now - t0 > duration_s:
                break
            # 1. Read every waiting datagram: hellos open a session, commands set the force.
            while select.select([sock], [], [], 0)[0]:
                try:
                    n, addr = sock.recvfrom_into(buf)
                except OSError:
                    break
                reason, ptype, f = decode_packet(buf, token, n)
                if reason:
                    counts["dropped"] += 1
                    continue
                if ptype == HELLO:
                    if host_addr != addr:
                        _say(
                            quiet,
                            f"hello from {addr[0]}:{addr[1]}: host rate {f[6]:g} Hz, connected",
                        )
                    host_addr = addr
                    last_cmd_seq = 0
                    last_cmd_s = now
                    command_timeout_s = f[7] if f[7] > 0 else command_timeout_s
                    seq += 1
                    sock.sendto(pack_hello_ack(token, seq, now, rate_hz, f[4]), addr)
                elif addr != host_addr:
                    counts["dropped"] += 1  # valid token but not the host we serve
                elif ptype == COMMAND:
                    if f[4] <= last_cmd_seq:
                        counts["dropped"] += 1  # stale: late or duplicated
                        continue
                    last_cmd_seq = f[4]
                    last_cmd_s = now
                    flags = f[8]
                    fx_cmd, fy_cmd = f[6], f[7]
                    fx, fy = (0.0, 0.0) if flags & FLAG_ZERO_FORCE else (fx_cmd, fy_cmd)
                    counts["commands"] += 1
                    if timed_out:
                        timed_out = False
                        _say(quiet, "commands resumed: force enabled")
                elif ptype == BYE:
                    _say(quiet, "bye from host: force zero")
                    fx = fy = 0.0
                    host_addr = None
                    if exit_on_bye:
                        stop = True
                        break
            # 2. Device-side link rule: no valid command for too long -> zero force at once.
            if host_addr is not None and not timed_out and now - last_cmd_s > command_timeout_s:
                timed_out = True
                fx = fy = 0.0
                _say(quiet, f"command timeout after {command_timeout_s:g} s: force zero")
            # 3. Render the force and sample the handle (a real device: write DACs, read encoders).
            x, v, y, vy = handle.step(period_s, fx, fy)
            if log is not None:
                log.row(now - t0, fx_cmd, fy_cmd, fx, fy)
            # 4. Stream the state to the host.
            if host_addr is not None:
                status = STATUS_COMMAND_TIMEOUT if timed_out else STATUS_FORCE_ENABLED
                seq += 1
                packet = pack_state(token, seq, now, handle.t_s, x, v, y, vy, fx, fy, status,
                                    last_cmd_seq)  # fmt: skip
                try:
                    sock.sendto(packet, host_addr)
                    counts["states"] += 1
                except OSError:
                    counts["dropped"] += 1
            if now >= next_status:
                next_status += status_every_s
                _say(quiet, f"t={now - t0:7.2f} s x={x:+.4f} m fx={fx:+7.3f} N flags=0x{flags:x} "
                     f"states={counts['states']} commands={counts['commands']} "
                     f"dropped={counts['dropped']}")  # fmt: skip
            # 5. Wait for the next tick on an absolute schedule (no drift); resync after a stall.
            next_tick += period_s
            delay = next_tick - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -10 * period_s:
                next_tick = time.perf_counter()
    finally:
        if log is not None:
            log.close()
        sock.close()
    _say(quiet, "udp peer: stopped")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    parser = argparse.ArgumentParser(
        prog="python -m motorlab.devices.udp_peer",
        description="Reference motorlab UDP device controller with a simulated handle.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT)
    parser.add_argument(
        "--token",
        type=_parse_token,
        default=os.environ.get("MOTORLAB_UDP_TOKEN"),
        help="the session token (decimal or 0x hex; default $MOTORLAB_UDP_TOKEN)",
    )
    parser.add_argument("--rate", type=float, default=500.0, help="device loop rate, Hz")
    parser.add_argument("--amplitude", type=float, default=0.05, help="hand amplitude, m")
    parser.add_argument("--frequency", type=float, default=1.0, help="hand frequency, Hz")
    parser.add_argument("--command-timeout", type=float, default=0.05, help="s")
    parser.add_argument("--duration", type=float, default=0.0, help="stop after, s (0: never)")
    parser.add_argument("--stay", action="store_true", help="keep serving after a bye")
    parser.add_argument("--allow-remote", action="store_true", help="listen off loopback")
    parser.add_argument("--quiet", action="store_true")
    parser.add_argument(
        "--force-log",
        metavar="PATH",
        help="write the commanded and rendered force of every tick to this CSV file",
    )
    args = parser.parse_args(argv)
    if args.token is None:
        parser.error("a session token is required (--token or $MOTORLAB_UDP_TOKEN)")
    token = args.token if isinstance(args.token, int) else _parse_token(args.token)
    if not args.allow_remote and not is_loopback(args.host):
        parser.error(f"--host {args.host}: not a loopback address (pass --allow-remote)")
    if not (args.rate > 0 and math.isfinite(args.rate)):
        parser.error(f"--rate: expected a positive number, found {args.rate}")
    handle = SimulatedHandle(amplitude_m=args.amplitude, frequency_hz=args.frequency)
    try:
        return run_peer(
            host=args.host,
            port=args.port,
            token=token,
            rate_hz=args.rate,
            handle=handle,
            command_timeout_s=args.command_timeout,
            duration_s=args.duration,
            exit_on_bye=not args.stay,
            quiet=args.quiet,
            force_log=args.force_log,
        )
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
