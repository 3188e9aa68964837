"""Open a device from its name on the command line: ``sim:phenomenological``, ``sim:adaptive``,
``mouse``, ``udp`` or ``udp:HOST:PORT``."""

from __future__ import annotations

from motorlab.devices.base import Device
from motorlab.errors import DeviceError, did_you_mean

SIMULATED = ("sim:phenomenological", "sim:adaptive")
DEVICES = (*SIMULATED, "mouse", "udp")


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


def open_device(spec: str, *, participant: str, seed: int = 0, display=None, params=None) -> Device:
    """Create the device named by ``spec``.

    Parameters
    ----------
    spec
        ``sim:phenomenological`` / ``sim:adaptive`` (simulated participants), ``mouse`` (the
        pygame pointer, no force; needs ``display`` settings), ``udp`` or ``udp:HOST:PORT``
        (the bridge to an external device controller).
    participant, seed
        Seed the simulated participants.
    params
        Model parameters for a simulated participant (its defaults otherwise).
    """
    if spec == "sim:phenomenological":
        from motorlab.devices.phenomenological import PhenomenologicalParticipant

        return PhenomenologicalParticipant(params, participant=participant, seed=seed)
    if spec == "sim:adaptive":
        from motorlab.devices.adaptive import AdaptiveParticipant

        return AdaptiveParticipant(params, participant=participant, seed=seed)
    if spec == "mouse":
        from motorlab.devices.mouse import MouseDevice

        if display is None:
            raise DeviceError("mouse: needs the protocol's display settings")
        return MouseDevice(display)
    if is_udp(spec):
        from motorlab.devices.udp import UdpDevice

        host, port = parse_udp(spec)
        return UdpDevice(host=host, port=port)
    raise DeviceError(
        f"unknown device {spec!r}: expected one of {', '.join(DEVICES)}{did_you_mean(spec, DEVICES)}"
    )
