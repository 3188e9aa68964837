"""Plain-data views of a protocol for printing: systems with derived values, seatings, plans."""

from __future__ import annotations

from pathlib import Path

from motorlab.errors import ProtocolError
from motorlab.protocol.models import Protocol

SHIPPED = Path(__file__).resolve().parents[2] / "protocols"
DEFAULT_PROTOCOL = "erdogan2014-resonance"


def shipped_protocol_path(name: str = DEFAULT_PROTOCOL) -> Path:
    """Path of a protocol shipped in the repository's ``protocols/`` folder."""
    path = SHIPPED / f"{name}.yaml"
    if not path.is_file():
        raise ProtocolError(
            f"shipped protocol '{name}' not found (looked in {SHIPPED.name}/); "
            "install motorlab from its source tree (pip install -e .) or pass a protocol file"
        )
    return path


#: Units of the values :func:`describe_systems` returns (docs/task.md §2: m kg, b N s/m, k N/m;
#: G is a ratio; |F/X1| is a force per metre of hand movement).
UNITS = {
    "m": "kg",
    "b": "N s/m",
    "k": "N/m",
    "G": "-",
    "fn_hz": "Hz",
    "zeta": "-",
    "fd_hz": "Hz",
    "position_peak_hz": "Hz",
    "impedance_peak_hz": "Hz",
    "position_gain_at_fn": "m/m",
    "impedance_gain_at_fn": "N/m",
}


def describe_systems(protocol: Protocol, seating: str | None = None) -> list[dict]:
    """Every system (or one seating's levels) with its parameters and derived values.

    Returns
    -------
    list of dict
        Keys ``name, label, m, b, k, G, fn_hz, zeta, fd_hz, position_peak_hz,
        impedance_peak_hz, position_gain_at_fn, impedance_gain_at_fn, seatings`` (the ids of the
        seatings that use the system as a level) and ``role`` where the system is the nominal,
        learning or catch-start system.  Units are in :data:`UNITS`.
    """
    names = list(protocol.seating(seating).levels) if seating else list(protocol.systems)
    rows = []
    for name in names:
        derived = protocol.system(name).derived()
        uses = [s.id for s in protocol.seatings if name in s.levels]
        roles = sorted(
            {"nominal" for s in protocol.seatings if s.nominal == name}
            | {"learning" for s in protocol.seatings if s.settings.learning_system == name}
            | {"catch start" for s in protocol.seatings if s.settings.catch_start_system == name}
        )
        rows.append({"name": name, **derived, "seatings": uses, "role": ", ".join(roles)})
    return rows


def family_yaml(nominal_name: str, systems: list, kind: str, names: list[str]) -> str:
    """Protocol YAML for an equivalent family: a ``systems:`` block and an equivalence group."""
    lines = [f"# {kind}-equivalent family of '{nominal_name}'", "systems:"]
    for name, system in zip(names, systems, strict=True):
        lines.append(
            f"  {name}: {{m: {system.m:.10g}, b: {system.b:.10g}, k: {system.k:.10g}, "
            f'G: {system.G:.10g}, label: "{system.label}"}}'
        )
    lines += [
        "# in the seating that uses them:",
        "equivalence:",
        f"  - {{kind: {kind}, systems: [{nominal_name}, {', '.join(names)}]}}",
    ]
    return "\n".join(lines) + "\n"
