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


def _perturbation_text(p) -> str:
    if p.kind == "curl":
        if p.B is not None:
            (a, b), (c, d) = p.B
            return f"curl B = [[{a:g}, {b:g}], [{c:g}, {d:g}]] N s/m"
        return f"curl {p.direction} b = {p.b_n_s_per_m:g} N s/m"
    if p.kind == "rotation":
        sense = "ccw" if p.angle_deg > 0 else "cw"
        return f"rotation {p.angle_deg:g} deg ({sense})"
    return "none"


def _channel_text(item) -> str:
    if item.type != "channel":
        return item.type
    return f"channel ({item.stiffness_n_per_m:g} N/m, {item.damping_n_s_per_m:g} N s/m)"


def _catch_text(c) -> str:
    if c.probability is not None:
        when = f"p = {c.probability:g}"
    else:
        when = (
            "at trial" + ("s " if len(c.positions) > 1 else " ") + ", ".join(map(str, c.positions))
        )
    return f"{_channel_text(c)} {when}"


def describe_reaching(protocol) -> dict:
    """A reaching protocol as plain data, with the texts ``protocol show`` prints.

    Returns
    -------
    dict
        Keys ``name, title, sha256, n_trials, needs_motors, targets, timing, rates_hz,
        phases``.  ``targets`` and ``timing`` hold the section's fields (units in
        :data:`motorlab.tasks.reaching.protocol.UNITS`) plus ``directions_deg``; every phase holds
        ``name, kind, trials, perturbation`` (its fields), ``perturbation_text``, ``catch``
        (each entry's fields and ``text``) and ``clamp`` (error-clamp phases, else None).
    """
    targets = protocol.targets.model_dump()
    targets["directions_deg"] = list(protocol.targets.angles_deg)
    phases = []
    for p in protocol.phases:
        phases.append(
            {
                "name": p.name,
                "kind": p.kind,
                "trials": p.trials,
                "perturbation": p.perturbation.model_dump(exclude_none=True),
                "perturbation_text": _perturbation_text(p.perturbation),
                "catch": [
                    {**c.model_dump(exclude_none=True), "text": _catch_text(c)} for c in p.catch
                ],
                "clamp": None
                if p.clamp is None
                else {**p.clamp.model_dump(exclude_none=True), "text": _channel_text(p.clamp)},
            }
        )
    return {
        "name": protocol.name,
        "title": protocol.title,
        "sha256": protocol.sha256,
        "n_trials": protocol.n_trials,
        "needs_motors": protocol.needs_motors,
        "targets": targets,
        "timing": {
            **protocol.timing.model_dump(),
            "go_delay_bounds_s": list(protocol.timing.go_delay_bounds_s),
        },
        "rates_hz": {"haptic": protocol.rates.haptic_hz, "display": protocol.rates.display_hz},
        "force_limit_n": protocol.safety.force_limit_n,
        "phases": phases,
    }


def reaching_lines(info: dict) -> list[str]:
    """The lines ``protocol show`` prints for :func:`describe_reaching`'s result."""
    t, tm = info["targets"], info["timing"]
    angles = ", ".join(f"{a:g}" for a in t["directions_deg"])
    lo, hi = tm["go_delay_bounds_s"]
    go = f"{lo:g} s" if lo == hi else f"{lo:g}-{hi:g} s"
    if tm["peak_speed_m_s"] is not None:
        speed = "peak speed {:g}-{:g} m/s".format(*tm["peak_speed_m_s"])
    else:
        parts = []
        if tm["too_fast_s"] is not None:
            parts.append(f"too fast < {tm['too_fast_s']:g} s")
        if tm["too_slow_s"] is not None:
            parts.append(f"too slow > {tm['too_slow_s']:g} s")
        speed = ", ".join(parts) or "no speed feedback"
    lines = [
        f"{info['name']}: {info['title']}  (sha256 {info['sha256'][:12]})",
        f"targets: {len(t['directions_deg'])} directions ({angles} deg), distance "
        f"{t['distance_m']:g} m, start radius {t['start_radius_m']:g} m, target radius "
        f"{t['target_radius_m']:g} m",
        f"timing: hold {tm['hold_s']:g} s, go cue after {go}, max movement "
        f"{tm['max_movement_s']:g} s, {speed}",
        f"rates: haptic {info['rates_hz']['haptic']:g} Hz, display "
        f"{info['rates_hz']['display']:g} Hz; force limit {info['force_limit_n']:g} N; "
        f"{'needs a device with motors' if info['needs_motors'] else 'no forces (a mouse will do)'}",
        "",
    ]
    header = f"{'phase':<16} {'kind':<16} {'trials':>6}  {'perturbation':<34} catch trials"
    lines += [header, "-" * len(header)]
    for p in info["phases"]:
        catch = "; ".join(c["text"] for c in p["catch"])
        if p["clamp"] is not None:
            catch = f"every trial: {p['clamp']['text']}"
        lines.append(
            f"{p['name']:<16} {p['kind']:<16} {p['trials']:>6}  {p['perturbation_text']:<34} "
            f"{catch or '-'}"
        )
    lines.append(f"{'total':<16} {'':<16} {info['n_trials']:>6}")
    return lines
