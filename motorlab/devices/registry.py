"""Open a device from its name on the command line: ``sim:phenomenological``, ``sim:adaptive``,
``mouse``, ``udp`` or ``udp:HOST:PORT``, ``forcedimension[:INDEX]``, ``openhaptics[:NAME]``,
``haply[:ID][@URL]``.

:func:`capabilities_of` tells what a named device is without opening it (the session chooses
how to run trials from that); :func:`open_device` opens it.
"""

from __future__ import annotations

from motorlab.devices.base import Capabilities, Device
from motorlab.errors import DeviceError, did_you_mean

SIMULATED = ("sim:phenomenological", "sim:adaptive")
#: Every device kind, as ``motorlab devices`` lists them.
KINDS = (*SIMULATED, "mouse", "udp", "forcedimension", "openhaptics", "haply")
DEVICES = KINDS
#: Kinds that need a device configuration file (``--device-config``).
CONFIGURED = ("forcedimension", "openhaptics", "haply")
#: The shipped example configuration of each configured kind (devices/NAME.yaml).
EXAMPLE_CONFIG = {"forcedimension": "omega3", "openhaptics": "touch", "haply": "inverse3"}


def kind_of(spec: str) -> str:
    """The kind named by ``spec`` (``udp:HOST:PORT`` -> ``udp``, ``forcedimension:1`` -> ...).

    Raises
    ------
    DeviceError
        Not a known device, with a near match where there is one.
    """
    if spec in SIMULATED or spec == "mouse":
        return spec
    head = spec.split(":", 1)[0]
    if head in ("udp", "forcedimension", "openhaptics"):
        return head
    head = spec.split("@", 1)[0].split(":", 1)[0]
    if head == "haply":
        return head
    raise DeviceError(
        f"unknown device {spec!r}: expected one of {', '.join(KINDS)}{did_you_mean(spec, KINDS)}"
    )


def is_simulated(spec: str) -> bool:
    return spec in SIMULATED


def is_udp(spec: str) -> bool:
    return spec == "udp" or spec.startswith("udp:")


def parse_udp(spec: str) -> tuple[str, int]:
    """``udp`` -> the default loopback address; ``udp:HOST:PORT`` -> (HOST, PORT)."""
    from motorlab.devices.udp import DEFAULT_PORT

    parts = spec.split(":")
    if parts == ["udp"]:
        return "127.0.0.1", DEFAULT_PORT
    if len(parts) != 3 or parts[0] != "udp" or not parts[2].isdigit():
        raise DeviceError(f"device {spec!r}: expected udp or udp:HOST:PORT")
    return parts[1], int(parts[2])


def capabilities_of(spec: str) -> Capabilities:
    """What the device named by ``spec`` is, without opening it (nor importing a vendor binding)."""
    kind = kind_of(spec)
    if kind == "sim:phenomenological":
        from motorlab.devices.phenomenological import PhenomenologicalParticipant as cls
    elif kind == "sim:adaptive":
        from motorlab.devices.adaptive import AdaptiveParticipant as cls
    elif kind == "mouse":
        from motorlab.devices.mouse import MouseDevice as cls
    elif kind == "udp":
        from motorlab.devices.udp import UdpDevice as cls
    elif kind == "forcedimension":
        from motorlab.devices.forcedimension import CAPABILITIES

        return CAPABILITIES
    elif kind == "haply":
        from motorlab.devices.haply import CAPABILITIES

        return CAPABILITIES
    else:
        from motorlab.devices.openhaptics import CAPABILITIES

        return CAPABILITIES
    return cls.capabilities


def open_device(
    spec: str,
    *,
    participant: str,
    seed: int = 0,
    display=None,
    params=None,
    device_config=None,
    rate_hz: float | None = None,
    planar: bool = False,
) -> Device:
    """Create the device named by ``spec``.

    Parameters
    ----------
    spec
        ``sim:phenomenological`` / ``sim:adaptive`` (simulated participants), ``mouse`` (the
        pygame pointer, no force; needs ``display`` settings), ``udp`` or ``udp:HOST:PORT``
        (the bridge to an external device controller), ``forcedimension[:INDEX]`` or
        ``openhaptics[:NAME]``, ``haply[:ID][@URL]`` (need ``device_config``; OpenHaptics and
        Haply also ``rate_hz``).
    participant, seed
        Seed the simulated participants.
    params
        Model parameters for a simulated participant (its defaults otherwise).
    device_config
        A :class:`~motorlab.devices.config.DeviceConfig` or the path of one.
    rate_hz
        The protocol's haptic rate (the OpenHaptics scheduler is set to it; the Force
        Dimension firmware watchdog is armed to a few of its periods).
    planar
        The mouse reports the pointer's vertical position as y too (the reaching task).
    """
    kind = kind_of(spec)
    if kind == "sim:phenomenological":
        from motorlab.devices.phenomenological import PhenomenologicalParticipant

        return PhenomenologicalParticipant(params, participant=participant, seed=seed)
    if kind == "sim:adaptive":
        from motorlab.devices.adaptive import AdaptiveParticipant

        return AdaptiveParticipant(params, participant=participant, seed=seed)
    if kind == "mouse":
        from motorlab.devices.mouse import MouseDevice

        if display is None:
            raise DeviceError("mouse: needs the protocol's display settings")
        return MouseDevice(display, planar=planar)
    if kind == "udp":
        from motorlab.devices.udp import UdpDevice

        host, port = parse_udp(spec)
        return UdpDevice(host=host, port=port)
    config = _device_config(kind, device_config)
    if kind in ("openhaptics", "haply") and rate_hz is None:
        raise DeviceError(f"{kind}: needs the protocol's haptic rate (rate_hz)")
    # A vendor device is driven by one process at a time, for as long as that process holds
    # it (a resumed session, another session or a device check must not drive the device of
    # a loop process still stuck in it): the adapter keeps the lock until it is closed.
    lock = hold_device(spec)
    try:
        if kind == "forcedimension":
            from motorlab.devices.forcedimension import ForceDimensionDevice as adapter
            from motorlab.devices.forcedimension import parse_index

            where = {"index": parse_index(spec)}
        elif kind == "haply":
            from motorlab.devices.haply import HaplyDevice as adapter
            from motorlab.devices.haply import parse_spec

            device_id, url = parse_spec(spec)
            where = {"device_id": device_id, "url": url}
        else:
            from motorlab.devices.openhaptics import OpenHapticsDevice as adapter
            from motorlab.devices.openhaptics import parse_name

            where = {"device_name": parse_name(spec)}
    except BaseException:
        release_device(lock)
        raise
    # From here the adapter owns the lock: it releases it when it closes, or fails to open.
    return adapter(config, rate_hz=rate_hz, lock_fd=lock, **where)


def _device_config(kind: str, device_config):
    from motorlab.devices.config import DeviceConfig, load_device_config

    if device_config is None:
        raise DeviceError(
            f"{kind}: needs a device configuration file (device_config), e.g. the shipped "
            f"devices/{EXAMPLE_CONFIG[kind]}.yaml"
        )
    if isinstance(device_config, DeviceConfig):
        if device_config.kind != kind:
            raise DeviceError(f"{kind}: the device configuration is for {device_config.kind}")
        return device_config
    return load_device_config(device_config, kind=kind)


def binding_status(kind: str) -> tuple[bool, str]:
    """For a vendor kind: (True, "") if its binding and library load here, else (False, why)."""
    if kind == "forcedimension":
        from motorlab.devices.forcedimension import binding_status as status
    elif kind == "openhaptics":
        from motorlab.devices.openhaptics import binding_status as status
    elif kind == "haply":
        from motorlab.devices.haply import binding_status as status
    else:
        return True, ""
    return status()


def require_binding(kind: str) -> None:
    """Raise :class:`DeviceError` naming what to install or set when ``kind`` cannot load here."""
    ok, why = binding_status(kind)
    if not ok:
        raise DeviceError(f"{kind}: {why}")


def device_report(probe_timeout_s: float | None = None) -> list[tuple[str, bool, str]]:
    """Every device kind with whether it can run here and why not: ``(kind, ok, note)``.

    Vendor kinds are checked in order: the binding, the vendor library, a connected device (the
    device is opened and closed again, without enabling force).  The last step runs in a child
    process given ``probe_timeout_s`` (default :data:`PROBE_TIMEOUT_S`): a vendor call that
    never returns, or a library that misbehaves in any other way, gives a "no" row in bounded
    time, never a hang.
    """
    import os

    rows: list[tuple[str, bool, str]] = []
    for kind in SIMULATED:
        rows.append((kind, True, "simulated participant"))
    shown = any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"))
    rows.append(("mouse", shown, "needs the participant's window" if shown else "no display found"))
    rows.append(("udp", True, "needs a device controller answering (docs/udp.md)"))
    for kind in CONFIGURED:
        ok, why = binding_status(kind)
        if ok:
            ok, why = probe_connected(kind, probe_timeout_s or PROBE_TIMEOUT_S)
        rows.append((kind, ok, why))
    return rows


#: Which environment variable finds each vendor kind's library (part of a device lock's name).
LIBRARY_VARIABLE = {
    "forcedimension": "FDSDK",
    "openhaptics": "LD_LIBRARY_PATH",
    "haply": "MOTORLAB_HAPLY_URL",  # the Inverse Service, not a library
}


def device_lock_path(spec: str):
    """The lock file of the vendor device named by ``spec`` (None for other kinds).

    One file per kind, device (index or name; the default device counts as index 0 / the
    default name) and vendor library installation (the variable that finds it), in
    ``$XDG_RUNTIME_DIR`` or the temporary folder.
    """
    import hashlib
    import os
    import tempfile
    from pathlib import Path

    kind = kind_of(spec)
    if kind not in CONFIGURED:
        return None
    _, _, ident = spec.partition(":")
    ident = ident or ("0" if kind == "forcedimension" else "default")
    where = os.environ.get(LIBRARY_VARIABLE[kind], "")
    digest = hashlib.sha256(f"{kind}\0{ident}\0{where}".encode()).hexdigest()[:16]
    folder = Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir())
    return folder / f"motorlab-device-{kind}-{digest}.lock"


def hold_device(spec: str) -> int | None:
    """Lock the vendor device named by ``spec`` for this process; returns the lock's descriptor
    (keep it open as long as the device is held: the lock ends with it, or with the process).

    Raises
    ------
    DeviceError
        Another process holds the device (a session's loop process, stuck or not).
    """
    import os

    path = device_lock_path(spec)
    if path is None:
        return None
    try:
        import fcntl
    except ImportError:  # pragma: no cover - no flock: the SDK's own refusal remains
        return None
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
    except OSError as exc:
        raise DeviceError(f"device {spec!r}: cannot create its lock file {path}: "
                          f"{exc.strerror}") from None  # fmt: skip
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        try:
            holder = os.read(fd, 32).decode("ascii", errors="replace").strip() or "?"
        except OSError:
            holder = "?"
        os.close(fd)
        raise DeviceError(
            f"device {spec!r} is held by another motorlab process (pid {holder}); end that "
            "session first"
        ) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def release_device(lock_fd: int | None) -> None:
    """Release a lock of :func:`hold_device` (None: nothing to release; safe to call twice
    only with None)."""
    import os

    if lock_fd is not None:
        os.close(lock_fd)


#: How long ``motorlab devices`` waits for a vendor library to say whether a device is there, s.
PROBE_TIMEOUT_S = 10.0


def _probe_child(conn, kind: str) -> None:
    try:
        conn.send(_connected(kind))
    except Exception as exc:  # any misbehaviour of the library is the answer
        conn.send((False, f"the vendor library failed: {type(exc).__name__}: {exc}"))


def probe_connected(kind: str, timeout_s: float = PROBE_TIMEOUT_S) -> tuple[bool, str]:
    """``(connected, note)`` for a vendor kind, asked in a child process that is given
    ``timeout_s`` and then ended (SIGKILL: a thread stuck in a C call answers nothing else)."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    here, child = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_probe_child, args=(child, kind), daemon=True)
    process.start()
    child.close()
    try:
        if here.poll(timeout_s):
            try:
                return here.recv()
            except EOFError:
                pass
        elif process.is_alive():
            return False, f"the vendor library did not answer within {timeout_s:g} s"
        return False, f"the vendor library ended the probe (exit code {process.exitcode})"
    finally:
        if process.is_alive():
            process.kill()
        process.join(5.0)
        here.close()


def _connected(kind: str) -> tuple[bool, str]:
    if kind == "forcedimension":
        from motorlab.devices.forcedimension import connected_count

        try:
            n = connected_count()
        except DeviceError as exc:
            return False, str(exc).removeprefix(f"{kind}: ")
        return (n > 0, f"{n} device(s) connected" if n else "no device connected")
    if kind == "haply":
        from motorlab.devices.haply import probe_service

        return probe_service()
    from motorlab.devices.openhaptics import probe_default_device

    return probe_default_device()
