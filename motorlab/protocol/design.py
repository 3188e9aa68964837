"""Derive equivalent-transfer-function families and write them as protocol YAML."""

from __future__ import annotations

import re
from pathlib import Path

from pydantic import ValidationError

from motorlab.errors import ProtocolError
from motorlab.protocol.models import SYSTEM_BOUNDS, SystemSpec

KEEP = ("position", "impedance")


def parse_scales(text: str) -> list[float]:
    """``"0.25, 0.5,2"`` -> ``[0.25, 0.5, 2.0]``; every scale must be a positive number."""
    out = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            value = float(part)
        except ValueError:
            raise ProtocolError(
                f"--scales: expected numbers separated by commas, found {part!r}"
            ) from None
        if not value > 0 or value != value or value == float("inf"):
            raise ProtocolError(f"--scales: expected positive finite numbers, found {part}")
        out.append(value)
    if not out:
        raise ProtocolError("--scales: expected at least one scale factor")
    return out


def resolve_system(source: str, protocol: str | Path | None = None):
    """A system given by name (looked up in ``protocol``), by a YAML file, or as inline YAML."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.protocol.loader import load_protocol

    text = None
    path = Path(source)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        try:
            text = path.read_bytes().decode("utf-8")
        except UnicodeDecodeError as exc:  # binary bytes, or another encoding
            raise ProtocolError(f"--from: {path}: not UTF-8 text (byte {exc.start})") from None
    elif source.strip().startswith("{") or ":" in source:
        text = source
    if text is None:
        loaded = load_protocol(protocol or shipped_protocol_path())
        return source, loaded.system(source)
    try:
        data = YAML(typ="safe", pure=True).load(text)
    except YAMLError as exc:
        raise ProtocolError(f"--from: not valid YAML ({' '.join(str(exc).split())})") from None
    if isinstance(data, dict) and len(data) == 1 and isinstance(next(iter(data.values())), dict):
        name, data = next(iter(data.items()))
    else:
        name = "nominal"
    try:
        spec = SystemSpec.model_validate(data)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        where = ".".join(str(p) for p in first["loc"]) or "system"
        raise ProtocolError(f"--from: {where}: {first['msg']}") from None
    return str(name), spec.to_engine(str(name))


def _check_scales(parts: list[str], factors: list[float]) -> None:
    """Refuse a factor that names a copy of the nominal (x1) or a name given twice.

    Members are named by their factor with 6 significant digits (``x{factor:g}``): two factors
    with one name would be one YAML key twice, which ``protocol validate`` refuses.
    """
    seen: dict[str, str] = {}
    for part, factor in zip(parts, factors, strict=True):
        named = f"{factor:g}"
        if named == "1":
            written = "" if factor == 1.0 else " (x1 in its name)"
            raise ProtocolError(
                f"--scales: a scale of 1 gives a copy of the nominal, found {part}{written}"
            )
        if named in seen:
            first = seen[named]
            what = f"{part} is given twice" if first == part else f"{first} and {part} name"
            what += "" if first == part else " the same system"
            raise ProtocolError(f"--scales: {what} (x{named}); give each scale once")
        seen[named] = part


def _check_member(name: str, params: dict[str, float]) -> None:
    """Refuse a member that ``protocol validate`` would refuse (SystemSpec's bounds)."""
    try:
        SystemSpec.model_validate(params)
    except ValidationError as exc:
        field = exc.errors(include_url=False)[0]["loc"][0]
        low, high = SYSTEM_BOUNDS[field]
        raise ProtocolError(
            f"--scales: {name} would have {field} = {params[field]:g}, outside {low:g} to "
            f"{high:g}; choose a scale closer to 1"
        ) from None


def equivalent_family_yaml(
    source: str, *, keep: str, scales: str, protocol: str | Path | None = None
) -> str:
    """Protocol YAML for the family of ``source`` keeping its ``keep`` TF, checked equivalent.

    Raises
    ------
    motorlab.errors.ProtocolError
        For an unknown ``keep`` or system, a scale that is not a positive number, is 1, or
        names the same member as another, and a member outside the bounds of a system.
    """
    from motorlab.engine import impedance_family, position_family, require_equivalent
    from motorlab.protocol.describe import family_yaml

    if keep not in KEEP:
        raise ProtocolError(f"--keep: expected position or impedance, found {keep!r}")
    name, nominal = resolve_system(source, protocol)
    factors = parse_scales(scales)
    _check_scales([part.strip() for part in str(scales).split(",")], factors)
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-") or "nominal"
    # Name each member by the transfer function that its factor scales (the other one is kept).
    scaled = "imp" if keep == "position" else "pos"
    names = [f"{safe}-{scaled}-x{factor:g}" for factor in factors]
    m, b, k, G = nominal.m, nominal.b, nominal.k, nominal.G
    for member, c in zip(names, factors, strict=True):
        # The families' parameters (motorlab.engine.families), checked before they are built:
        # a factor far from 1 overflows them (the engine then refuses an infinite m).
        if keep == "position":
            params = {"m": m * c, "b": b * c, "k": k * c, "G": G}
        else:
            params = {"m": m / c, "b": b / c, "k": k / c, "G": G * c}
        _check_member(member, params)
    make = position_family if keep == "position" else impedance_family
    family = list(make(nominal, factors))
    require_equivalent([nominal, *family], keep)
    return family_yaml(safe, family, keep, names)
