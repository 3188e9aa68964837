"""One trial's metadata as one frozen type, and the one pair of functions that store it.

The session builds a :class:`TrialMeta` for every trial it records; :func:`trial_meta_to_dict`
turns it into the ``trial`` metadata of the trial file, and :func:`trial_meta_from_dict` reads
it back, for the analysis and the report alike. Nothing else reads the keys of that dict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from motorlab.errors import RecordingError

__all__ = ["SystemParams", "TrialMeta", "trial_meta_from_dict", "trial_meta_to_dict"]


@dataclass(frozen=True)
class SystemParams:
    """A virtual system as recorded in a trial file: its name and parameters (SI units)."""

    name: str
    m: float
    b: float
    k: float
    G: float
    label: str = ""


@dataclass(frozen=True)
class TrialMeta:
    """Everything a trial file says about its trial, besides the samples and events.

    Attributes
    ----------
    participant, seating : str
        Who and which seating.
    run : int
        Run number within the session.
    kind : {"learning", "catch", "washout"}
    systems : tuple of SystemParams
        The systems in the order they were felt (two for a catch trial).
    duration_s, rate_hz : float
        Planned length (s) and the haptic rate (Hz).
    switch_time_s : float or None
        Time of the catch (s), None for single-system trials.
    level : str or None
        The catch system's name (catch trials only).
    block, position : int or None
        Catch block and position within it.
    feedback : bool
        Whether the participant was told the verdict.
    frequency_hz, verdict, within
        The feedback the session computed (NaN / None when there was none).
    device, method, protocol, protocol_sha256, software_version, started_utc : str
        Provenance.
    paced : bool
        Whether the loop was paced in real time.
    extra : dict
        Any further keys the file holds (kept, never interpreted here).
    """

    participant: str
    seating: str
    run: int
    kind: str
    systems: tuple[SystemParams, ...]
    duration_s: float
    rate_hz: float
    switch_time_s: float | None = None
    level: str | None = None
    block: int | None = None
    position: int | None = None
    feedback: bool = False
    frequency_hz: float | None = None
    verdict: str | None = None
    within: bool | None = None
    device: str = ""
    paced: bool = False
    method: str = ""
    protocol: str = ""
    protocol_sha256: str = ""
    software_version: str = ""
    started_utc: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def system_names(self) -> tuple[str, ...]:
        """Names of the systems, in the order they were felt."""
        return tuple(s.name for s in self.systems)

    @property
    def catch_system(self) -> SystemParams | None:
        """The system felt from ``switch_time_s`` on (None for single-system trials)."""
        return self.systems[1] if len(self.systems) > 1 else None


_SYSTEM_KEYS = ("m", "b", "k", "G")
_FIELDS = tuple(f.name for f in fields(TrialMeta) if f.name != "extra")


def trial_meta_to_dict(meta: TrialMeta) -> dict:
    """The trial file's ``trial`` metadata for ``meta`` (JSON-able; NaN becomes None)."""
    out: dict[str, Any] = {}
    for name in _FIELDS:
        value = getattr(meta, name)
        if name == "systems":
            value = [
                {"name": s.name, **{k: getattr(s, k) for k in _SYSTEM_KEYS}, "label": s.label}
                for s in value
            ]
        elif isinstance(value, float) and not math.isfinite(value):
            value = None
        out[name] = value
    for key, value in meta.extra.items():
        out.setdefault(key, value)
    return out


def _opt(d: dict, key: str, kind: type, where: str):
    value = d.get(key)
    if value is None:
        return None
    if kind is int and isinstance(value, bool):
        raise RecordingError(f"{where}.{key}: expected an integer, found {value!r}")
    try:
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise TypeError
            return float(value)
        if kind is int:
            if isinstance(value, float) and value.is_integer():
                return int(value)
            if not isinstance(value, int):
                raise TypeError
            return value
        if kind is bool:
            if not isinstance(value, bool):
                raise TypeError
            return value
        if not isinstance(value, str):
            raise TypeError
        return value
    except TypeError:
        raise RecordingError(
            f"{where}.{key}: expected {kind.__name__}, found {type(value).__name__} {value!r}"
        ) from None


def trial_meta_from_dict(d: Any, *, where: str = "trial metadata") -> TrialMeta:
    """Read a trial file's ``trial`` metadata back into a :class:`TrialMeta`.

    Parameters
    ----------
    d : dict
        As :func:`trial_meta_to_dict` wrote it (older files may lack provenance keys; those
        default to empty).
    where : str, keyword-only
        Named in error messages (e.g. the file name).

    Raises
    ------
    RecordingError
        ``d`` is not a dict, lacks participant, seating, run, kind, duration_s or rate_hz, or
        a value has the wrong type.
    """
    if not isinstance(d, dict):
        raise RecordingError(f"{where}: expected an object, found {type(d).__name__}")
    missing = [k for k in ("participant", "seating", "run", "kind", "duration_s", "rate_hz")
               if d.get(k) is None]  # fmt: skip
    if missing:
        raise RecordingError(f"{where}: missing {', '.join(missing)}")
    raw_systems = d.get("systems") or []
    if not isinstance(raw_systems, list):
        raise RecordingError(f"{where}.systems: expected a list, found {raw_systems!r}")
    systems = []
    for i, s in enumerate(raw_systems):
        at = f"{where}.systems[{i}]"
        if not isinstance(s, dict):
            raise RecordingError(f"{at}: expected an object, found {type(s).__name__}")
        params = {k: _opt(s, k, float, at) for k in _SYSTEM_KEYS}
        if any(v is None for v in params.values()):
            raise RecordingError(f"{at}: expected m, b, k and G, found {sorted(s)}")
        systems.append(
            SystemParams(
                name=str(_opt(s, "name", str, at) or ""),
                label=str(_opt(s, "label", str, at) or ""),
                **params,
            )
        )
    kinds = {f.name: f.type for f in fields(TrialMeta)}
    values: dict[str, Any] = {"systems": tuple(systems)}
    for name in _FIELDS:
        if name == "systems":
            continue
        kind = kinds[name].split(" ")[0].split("|")[0].strip()
        typ = {"str": str, "int": int, "float": float, "bool": bool}[kind]
        value = _opt(d, name, typ, where)
        if value is not None:
            values[name] = value
    values["extra"] = {k: v for k, v in d.items() if k not in _FIELDS}
    return TrialMeta(**values)
