"""Reference device controller for the UDP bridge, with a simulated handle.

Run it as ``python -m motorlab.devices.udp_peer --port P [--token-file F] [--rate 500]``, with
the session token in ``$MOTORLAB_UDP_TOKEN`` or in the token file (never on the command line,
which every local user can read).  It plays the device side of :mod:`motorlab.devices.udp`: it
waits for motorlab's hello, then at its own rate reads the commanded force, steps a simulated
handle, and streams the hand state back.  It is also the template for wiring a real device:
replace :class:`SimulatedHandle` with the code that reads the encoders and drives the motors,
keep the rest, and above all keep :class:`HostLink`, the controller's own safety rules (one host
at a time, force norm limit, zero force on a non-finite command, and a ramp to zero force when
commands stop coming).  See
``docs/udp.md``.

The simulated handle is a mass driven by the commanded force and by a "hand": a spring-damper
pulling the handle towards a sinusoid (default 1 Hz, 5 cm), as a person shaking it would.
"""

from __future__ import annotations

import argparse
import math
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
    resolve_token,
    seq_is_next,
)
from motorlab.errors import DeviceError

#: The controller's own force limit by default, N: whatever motorlab commands, the norm of the
#: rendered force vector never exceeds it.
DEFAULT_FORCE_LIMIT_N = 10.0
#: When commands stop (motorlab gone, cable pulled), the controller ramps the force it renders
#: linearly to zero over this long, s: the same default as the session's own ``ramp_down_s``.
DEFAULT_RAMP_S = 0.05
# Scaling a vector onto the limit can land one rounding step above it; shrink by a few ulps.
_NORM_SHRINK = 1.0 - 8.0 * 2.0**-52


def limit_force(fx_n: float, fy_n: float, limit_n: float) -> tuple[float, float]:
    """The force to render for a command: zero if either component is not finite, else the
    vector scaled back (same direction) so that its norm is at most ``limit_n``."""
    if not (math.isfinite(fx_n) and math.isfinite(fy_n)):
        return 0.0, 0.0
    norm = math.hypot(fx_n, fy_n)
    if norm <= limit_n:
        return fx_n, fy_n
    if not math.isfinite(norm):  # pragma: no cover - two finite floats near the float maximum
        return 0.0, 0.0
    scale = limit_n / norm * _NORM_SHRINK
    return fx_n * scale, fy_n * scale


class HostLink:
    """The controller's side of the link rules, without the socket: what to accept, what to
    render.

    One host at a time: a hello is accepted only while no host is served (at start, or after
    the host's bye) or from the host already served (a reconnect).  Every later packet must
    come from that host's address, with a sequence number newer than the last one accepted and
    at most :data:`~motorlab.devices.udp.SEQ_WINDOW` ahead.  Every commanded force is rendered
    through :func:`limit_force` with ``force_limit_n``; the zero-force flag and a bye render
    zero.  When no valid command comes for the command timeout, the host is taken as gone (it
    can no longer ramp the force down itself): :meth:`render` then ramps the force from the last
    one rendered linearly to zero over ``ramp_s``, never a step.

    Parameters
    ----------
    force_limit_n : float
        The largest force norm this controller renders, N.
    command_timeout_s : float
        Ramp the force to zero after this long without a valid command, s, unless the hello
        gives its own.
    ramp_s : float
        Duration of that ramp, s.
    """

    def __init__(
        self,
        *,
        force_limit_n: float = DEFAULT_FORCE_LIMIT_N,
        command_timeout_s: float = 0.05,
        ramp_s: float = DEFAULT_RAMP_S,
    ) -> None:
        if not (math.isfinite(force_limit_n) and force_limit_n > 0):
            raise DeviceError(f"force_limit_n: expected a positive number, found {force_limit_n}")
        if not (math.isfinite(ramp_s) and 0 < ramp_s <= 0.1):
            raise DeviceError(f"ramp_s: expected a duration in (0, 0.1] s, found {ramp_s}")
        self.force_limit_n = float(force_limit_n)
        self.ramp_s = float(ramp_s)
        self._ramp_from = (0.0, 0.0)
        self._ramp_t0_s = 0.0
        self.default_command_timeout_s = float(command_timeout_s)
        self.command_timeout_s = float(command_timeout_s)
        self.host = None  # the one host served, learnt from an accepted hello
        self.last_seq = 0  # the host's newest accepted sequence number
        self.last_cmd_seq = 0  # the newest command applied (reported in the states)
        self.last_cmd_s = 0.0
        self.flags = 0
        self.fx_cmd_n = self.fy_cmd_n = 0.0  # as commanded, before this controller's rules
        self.fx_n = self.fy_n = 0.0  # as rendered
        self.timed_out = False
        self.counts = {"commands": 0, "dropped": 0, "refused": 0, "limited": 0}

    def hello(self, addr, seq: int, device_timeout_s: float, now: float) -> bool:
        """A valid hello from ``addr``: True if accepted (answer it with a hello-ack)."""
        if self.host is not None and addr != self.host:
            self.counts["refused"] += 1  # another host's hello never takes the handle over
            return False
        if addr == self.host and seq <= self.last_seq:
            self.counts["dropped"] += 1  # a replayed hello of the host already served
            return False
        self.host = addr
        self.last_seq = seq
        self.last_cmd_s = now
        self.timed_out = False
        # The hello says how long motorlab tolerates (its link timeout); else our own default.
        ok = math.isfinite(device_timeout_s) and device_timeout_s > 0
        self.command_timeout_s = device_timeout_s if ok else self.default_command_timeout_s
        return True

    def _from_host(self, addr, seq: int) -> bool:
        if addr != self.host or not seq_is_next(seq, self.last_seq):
            self.counts["dropped"] += 1  # not the host we serve, late, duplicated or far ahead
            return False
        self.last_seq = seq
        return True

    def command(self, addr, seq: int, fx_n: float, fy_n: float, flags: int, now: float) -> bool:
        """A valid command: True if applied."""
        if not self._from_host(addr, seq):
            return False
        self.last_cmd_seq = seq
        self.last_cmd_s = now
        self.flags = flags
        self.fx_cmd_n, self.fy_cmd_n = fx_n, fy_n
        if flags & FLAG_ZERO_FORCE:
            self.fx_n = self.fy_n = 0.0
        else:
            self.fx_n, self.fy_n = limit_force(fx_n, fy_n, self.force_limit_n)
            if (self.fx_n, self.fy_n) != (fx_n, fy_n):
                self.counts["limited"] += 1
        self.counts["commands"] += 1
        self.timed_out = False
        return True

    def bye(self, addr, seq: int) -> bool:
        """A valid bye: True if it ends the session (force zero, no host served)."""
        if not self._from_host(addr, seq):
            return False
        self.fx_n = self.fy_n = 0.0
        self.host = None
        self.last_seq = 0
        return True

    def check_timeout(self, now: float) -> bool:
        """Start the ramp to zero when no valid command came for too long; True on the tick it
        does."""
        if self.host is None or self.timed_out or now - self.last_cmd_s <= self.command_timeout_s:
            return False
        self.timed_out = True
        self._ramp_from = (self.fx_n, self.fy_n)
        self._ramp_t0_s = now
        return True

    def render(self, now: float) -> tuple[float, float]:
        """The force to render at ``now``: as last commanded, or during a command timeout the
        ramp from the force rendered when it began down to exactly zero."""
        if self.timed_out:
            scale = max(0.0, 1.0 - (now - self._ramp_t0_s) / self.ramp_s)
            self.fx_n, self.fy_n = self._ramp_from[0] * scale, self._ramp_from[1] * scale
        return self.fx_n, self.fy_n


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

    def reference(self, t_s: float) -> tuple[float, float, float, float]:
        """The hand's planned (x, y, vx, vy) at ``t_s``."""
        # The hand's target starts at rest (sin) so a trial starts from the centre.
        x_ref = self.amplitude_m * math.sin(self.w_rad_s * t_s)
        v_ref = self.amplitude_m * self.w_rad_s * math.cos(self.w_rad_s * t_s)
        # Across the axis the hand drifts slowly (2 mm at 0.3 Hz) and the device's field holds it.
        return x_ref, 0.002 * math.sin(0.6 * math.pi * t_s), v_ref, 0.0

    def step(self, dt_s: float, fx_n: float, fy_n: float) -> tuple[float, float, float, float]:
        """Integrate one period of the handle pulled towards :meth:`reference` and pushed by the
        commanded force; returns ``(x_m, v_m_s, y_m, vy_m_s)``."""
        self.t_s += dt_s
        xr, yr, vxr, vyr = self.reference(self.t_s)
        ax = (self.k * (xr - self.x) + self.b * (vxr - self.v) + fx_n) / self.mass_kg
        ay = (self.k * (yr - self.y) + self.b * (vyr - self.vy) + fy_n) / self.mass_kg
        self.v += ax * dt_s
        self.x += self.v * dt_s
        self.vy += ay * dt_s
        self.y += self.vy * dt_s
        return (self.x, self.v, self.y, self.vy)


class ReachingHandle(SimulatedHandle):
    """A handle of mass ``mass_kg`` held by a hand making centre-out reaches in the plane.

    The hand rests on the start (the origin) for ``rest_s``, reaches ``distance_m`` along a
    minimum-jerk path in ``move_s``, holds for ``hold_s``, comes back in ``move_s`` and starts
    again, each time in the next of ``directions`` evenly spaced directions.  It pulls the
    handle towards that path through a spring-damper, so the commanded force deflects it as a
    force field deflects a real hand (:meth:`SimulatedHandle.step` integrates it).
    """

    def __init__(
        self,
        *,
        distance_m: float = 0.08,
        directions: int = 8,
        rest_s: float = 1.2,
        move_s: float = 0.45,
        hold_s: float = 0.4,
        mass_kg: float = 1.0,
        hand_stiffness_n_per_m: float = 400.0,
        hand_damping_n_s_per_m: float = 40.0,
    ) -> None:
        super().__init__(
            amplitude_m=0.0,
            mass_kg=mass_kg,
            hand_stiffness_n_per_m=hand_stiffness_n_per_m,
            hand_damping_n_s_per_m=hand_damping_n_s_per_m,
        )
        self.distance_m = distance_m
        self.directions = max(1, int(directions))
        self.rest_s, self.move_s, self.hold_s = rest_s, move_s, hold_s
        self.cycle_s = rest_s + 2.0 * move_s + hold_s

    def reference(self, t_s: float) -> tuple[float, float, float, float]:
        """The hand's planned (x, y, vx, vy) at ``t_s``."""
        n, t = divmod(t_s, self.cycle_s)
        a = 2.0 * math.pi * (int(n) % self.directions) / self.directions
        out = t - self.rest_s
        back = out - self.move_s - self.hold_s
        if out <= 0.0:
            s = ds = 0.0
        elif out < self.move_s:
            s, ds = _minimum_jerk(out, self.move_s)
        elif back <= 0.0:
            s, ds = 1.0, 0.0
        elif back < self.move_s:
            s, ds = _minimum_jerk(back, self.move_s)
            s, ds = 1.0 - s, -ds
        else:
            s = ds = 0.0
        d = self.distance_m
        return (d * s * math.cos(a), d * s * math.sin(a), d * ds * math.cos(a),
                d * ds * math.sin(a))  # fmt: skip


def _minimum_jerk(t_s: float, duration_s: float) -> tuple[float, float]:
    """Progress 0 -> 1 of a minimum-jerk movement and its rate, 1/s (Flash & Hogan 1985)."""
    u = min(max(t_s / duration_s, 0.0), 1.0)
    return u**3 * (10.0 - 15.0 * u + 6.0 * u * u), 30.0 * u * u * (1.0 - u) ** 2 / duration_s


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
    handle: SimulatedHandle | ReachingHandle,
    command_timeout_s: float = 0.05,
    force_limit_n: float = DEFAULT_FORCE_LIMIT_N,
    ramp_s: float = DEFAULT_RAMP_S,
    duration_s: float = 0.0,
    exit_on_bye: bool = True,
    status_every_s: float = 1.0,
    quiet: bool = False,
    force_log: str | None = None,
) -> int:
    """Serve one motorlab host at ``rate_hz`` until it says bye (or ``duration_s`` passes).

    The rules of :class:`HostLink` decide what is accepted and what force is rendered
    (``force_limit_n``, N, on the norm).  ``force_log``, if given, is a CSV file written with
    one row per device tick: ``t_s`` (the controller's monotonic time since start), the force
    motorlab commanded (``fx_cmd_n``, ``fy_cmd_n``) and the force rendered after the
    controller's own rules (``fx_n``, ``fy_n``).  It is flushed at least every 0.1 s and on
    exit (SIGTERM and SIGINT stop the loop cleanly), so another process can follow it.
    """
    link = HostLink(force_limit_n=force_limit_n, command_timeout_s=command_timeout_s, ramp_s=ramp_s)
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    sock.setblocking(False)
    buf = bytearray(512)
    period_s = 1.0 / rate_hz
    _say(quiet, f"udp peer: listening on {host}:{port} at {rate_hz:g} Hz, "
         f"force limit {link.force_limit_n:g} N")  # fmt: skip
    seq = 0
    counts = link.counts
    counts["states"] = 0
    next_refusal_note = 0.0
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
                elif ptype == HELLO:
                    was_timed_out = link.timed_out
                    served = link.host
                    if link.hello(addr, f[4], f[7], now):
                        if served != addr:
                            _say(quiet, f"hello from {addr[0]}:{addr[1]}: host rate {f[6]:g} Hz, "
                                 "connected")  # fmt: skip
                        elif was_timed_out:
                            _say(quiet, "host reconnected")
                        seq += 1
                        sock.sendto(pack_hello_ack(token, seq, now, rate_hz, f[4]), addr)
                    elif served != addr and now >= next_refusal_note:
                        next_refusal_note = now + 1.0  # at most one line a second
                        _say(quiet, f"hello from {addr[0]}:{addr[1]} refused: serving "
                             f"{served[0]}:{served[1]} until it says bye")  # fmt: skip
                elif ptype == COMMAND:
                    was_timed_out = link.timed_out
                    if link.command(addr, f[4], f[6], f[7], f[8], now) and was_timed_out:
                        _say(quiet, "commands resumed: force enabled")
                elif ptype == BYE:
                    if link.bye(addr, f[4]):
                        _say(quiet, "bye from host: force zero")
                        if exit_on_bye:
                            stop = True
                            break
                else:
                    counts["dropped"] += 1  # a state or hello-ack sent to a controller
            # 2. Device-side link rule: no valid command for too long -> ramp the force to zero.
            if link.check_timeout(now):
                _say(quiet, f"command timeout after {link.command_timeout_s:g} s: force ramps "
                     f"to zero over {link.ramp_s:g} s")  # fmt: skip
            # 3. Render the force and sample the handle (a real device: write DACs, read encoders).
            fx, fy = link.render(now)
            x, v, y, vy = handle.step(period_s, fx, fy)
            if log is not None:
                log.row(now - t0, link.fx_cmd_n, link.fy_cmd_n, fx, fy)
            # 4. Stream the state to the host.
            if link.host is not None:
                status = STATUS_COMMAND_TIMEOUT if link.timed_out else STATUS_FORCE_ENABLED
                seq += 1
                packet = pack_state(token, seq, now, handle.t_s, x, v, y, vy, fx, fy, status,
                                    link.last_cmd_seq)  # fmt: skip
                try:
                    sock.sendto(packet, link.host)
                    counts["states"] += 1
                except OSError:
                    counts["dropped"] += 1
            if now >= next_status:
                next_status += status_every_s
                _say(quiet, f"t={now - t0:7.2f} s x={x:+.4f} m fx={fx:+7.3f} N "
                     f"flags=0x{link.flags:x} states={counts['states']} "
                     f"commands={counts['commands']} dropped={counts['dropped']} "
                     f"refused={counts['refused']} limited={counts['limited']}")  # fmt: skip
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
        description="Reference motorlab UDP device controller with a simulated handle. The "
        "session token comes from --token-file or $MOTORLAB_UDP_TOKEN, never the command line.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT)
    parser.add_argument(
        "--token-file",
        metavar="PATH",
        help="file holding the session token, mode 600 (default: $MOTORLAB_UDP_TOKEN)",
    )
    # Kept only to refuse it with a reason: argv is readable by every user (ps, /proc).
    parser.add_argument("--token", help=argparse.SUPPRESS)
    parser.add_argument("--rate", type=float, default=500.0, help="device loop rate, Hz")
    parser.add_argument(
        "--force-limit",
        type=float,
        default=DEFAULT_FORCE_LIMIT_N,
        help="largest force norm rendered, N (default %(default)g)",
    )
    parser.add_argument("--amplitude", type=float, default=0.05, help="hand amplitude, m")
    parser.add_argument("--frequency", type=float, default=1.0, help="hand frequency, Hz")
    parser.add_argument(
        "--reach",
        type=float,
        metavar="DISTANCE",
        default=0.0,
        help="make centre-out reaches of this length (m) in 8 directions instead of shaking",
    )
    parser.add_argument("--command-timeout", type=float, default=0.05, help="s")
    parser.add_argument(
        "--ramp",
        type=float,
        default=DEFAULT_RAMP_S,
        help="after a command timeout, ramp the force to zero over this long, s (at most 0.1)",
    )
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
    if args.token is not None:
        parser.error(
            "--token: a token on the command line is visible to every user of this machine; "
            "set $MOTORLAB_UDP_TOKEN or pass --token-file PATH (mode 600)"
        )
    try:
        token, _source = resolve_token(args.token_file)
    except DeviceError as exc:
        parser.error(str(exc).replace("(token_file)", "(--token-file)"))
    if not args.allow_remote and not is_loopback(args.host):
        parser.error(f"--host {args.host}: not a loopback address (pass --allow-remote)")
    if not (args.rate > 0 and math.isfinite(args.rate)):
        parser.error(f"--rate: expected a positive number, found {args.rate}")
    if not (args.force_limit > 0 and math.isfinite(args.force_limit)):
        parser.error(f"--force-limit: expected a positive number of newtons, found "
                     f"{args.force_limit}")  # fmt: skip
    if not (math.isfinite(args.ramp) and 0 < args.ramp <= 0.1):
        parser.error(f"--ramp: expected a duration in (0, 0.1] s, found {args.ramp}")
    if not (math.isfinite(args.reach) and 0.0 <= args.reach <= 0.5):
        parser.error(f"--reach: expected a distance in [0, 0.5] m, found {args.reach}")
    if args.reach:
        handle = ReachingHandle(distance_m=args.reach)
    else:
        handle = SimulatedHandle(amplitude_m=args.amplitude, frequency_hz=args.frequency)
    return run_peer(
        host=args.host,
        port=args.port,
        token=token,
        rate_hz=args.rate,
        handle=handle,
        command_timeout_s=args.command_timeout,
        force_limit_n=args.force_limit,
        ramp_s=args.ramp,
        duration_s=args.duration,
        exit_on_bye=not args.stay,
        quiet=args.quiet,
        force_log=args.force_log,
    )


if __name__ == "__main__":
    sys.exit(main())
