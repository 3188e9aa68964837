"""A task's per-tick sample message, declared as data: :class:`SampleLayout`.

A trial file holds one sample channel, whose ros2msg schema text the file carries.  The schema
is the single source of the row: :func:`parse_ros2msg` turns a fixed-size schema into the numpy
dtype the writer packs and the reader decodes, and its constants into code names
(``uint8 PHASE_HOLD=0`` -> ``codes["phase"][0] == "hold"``).  A task declares its layout once
(its schema name, topic and text, and the fields its real-time loop streams, if any) and
passes it to the writer; the reader rebuilds the layout from the file's own schema, so it reads
any task's file without knowing the task.

Only fixed-size messages are accepted (no strings, no sequences or arrays, no nested types),
and their fields must fall on CDR's natural alignment without padding (a packed numpy row is
then exactly the CDR payload after its 4-byte header).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from types import MappingProxyType

import numpy as np

from motorlab.errors import RecordingError

#: ros2msg primitive -> little-endian numpy type.
ROS2_TYPES: dict[str, str] = {
    "float64": "<f8",
    "float32": "<f4",
    "int64": "<i8",
    "uint64": "<u8",
    "int32": "<i4",
    "uint32": "<u4",
    "int16": "<i2",
    "uint16": "<u2",
    "int8": "i1",
    "uint8": "u1",
    "byte": "u1",
    "char": "u1",
    "bool": "u1",
}
#: The widest sample row a trial file may hold (twenty float64 fields); it bounds what a
#: reader allocates for a file before trusting it.
MAX_ROW_BYTES = 160
#: Fields of one sample row at most, and characters of one schema text at most.
MAX_FIELDS = 64
MAX_TEXT_CHARS = 64 * 1024

_NAME = re.compile(r"[a-z][a-z0-9_]*\Z")
_CONSTANT = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_SCHEMA_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)+\Z")
_TOPIC = re.compile(r"/[a-z][a-z0-9_/]*\Z")


@dataclass(frozen=True)
class ParsedMsg:
    """What a fixed-size ros2msg schema declares: the row dtype and the named codes."""

    dtype: np.dtype
    #: field name -> code -> name, from constants prefixed with the field's name in capitals.
    codes: Mapping[str, Mapping[int, str]]


def parse_ros2msg(text: str, *, what: str = "schema") -> ParsedMsg:
    """The row dtype and code names of a fixed-size ros2msg schema ``text``.

    Each non-comment line is a field (``float64 x_m``) or an integer constant
    (``uint8 PHASE_HOLD=0``); a constant ``<FIELD>_<NAME>=<value>`` names the value ``value``
    of the field ``<field>`` as ``<name>`` in lower case.

    Raises
    ------
    RecordingError
        In one line naming ``what`` and the line: a string, array, sequence or nested type,
        an unknown type, a default value, a repeated name, a field off its CDR alignment, or
        more than :data:`MAX_ROW_BYTES` per row.
    """
    if not isinstance(text, str):
        raise RecordingError(f"{what}: expected ros2msg text, found {type(text).__name__}")
    return _parse(text, what)


@lru_cache(maxsize=64)
def _parse(text: str, what: str) -> ParsedMsg:
    if len(text) > MAX_TEXT_CHARS:
        raise RecordingError(
            f"{what}: {len(text)} characters of schema, more than {MAX_TEXT_CHARS}"
        )
    fields: list[tuple[str, str]] = []
    constants: list[tuple[str, int, int]] = []
    offset = 0
    seen: set[str] = set()
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        where = f"{what} line {number}"
        kind, _, rest = line.partition(" ")
        rest = rest.strip()
        if kind.startswith(("string", "wstring")) or "[" in kind or "<=" in kind:
            raise RecordingError(
                f"{where}: {kind!r} is not fixed-size (a trial's samples have no strings, "
                "arrays or sequences)"
            )
        if kind not in ROS2_TYPES:
            raise RecordingError(f"{where}: unknown type {kind!r} (known: {', '.join(ROS2_TYPES)})")
        if "=" in rest:
            name, _, value = (part.strip() for part in rest.partition("="))
            if not _CONSTANT.match(name) or kind.startswith("float"):
                raise RecordingError(f"{where}: expected an integer constant NAME=value: {line!r}")
            try:
                code = int(value, 0)
            except ValueError:
                raise RecordingError(
                    f"{where}: constant {name} is not an integer: {value!r}"
                ) from None
            constants.append((name, code, number))
            continue
        if " " in rest or not _NAME.match(rest):
            raise RecordingError(
                f"{where}: expected '<type> <lower_case_name>' (no default values), found {line!r}"
            )
        if rest in seen:
            raise RecordingError(f"{where}: field {rest!r} declared twice")
        size = np.dtype(ROS2_TYPES[kind]).itemsize
        if offset % size:
            raise RecordingError(
                f"{where}: field {rest!r} ({kind}) at byte {offset} needs CDR padding; put "
                "wider fields first"
            )
        seen.add(rest)
        fields.append((rest, ROS2_TYPES[kind]))
        offset += size
    if not fields:
        raise RecordingError(f"{what}: declares no fields")
    if len(fields) > MAX_FIELDS or offset > MAX_ROW_BYTES:
        raise RecordingError(
            f"{what}: {len(fields)} fields of {offset} bytes per row, more than a trial file "
            f"holds ({MAX_FIELDS} fields, {MAX_ROW_BYTES} bytes)"
        )
    codes: dict[str, dict[int, str]] = {}
    for name, code, number in constants:
        owner = next(
            (
                f
                for f, _ in sorted(fields, key=lambda fl: -len(fl[0]))
                if name.startswith(f.upper() + "_")
            ),
            None,
        )
        if owner is None:
            continue  # a constant of no field: documentation only
        names = codes.setdefault(owner, {})
        if code in names:
            raise RecordingError(f"{what} line {number}: {owner} code {code} named twice")
        names[code] = name[len(owner) + 1 :].lower()
    return ParsedMsg(
        dtype=np.dtype(fields),
        codes=MappingProxyType({k: MappingProxyType(v) for k, v in codes.items()}),
    )


@dataclass(frozen=True)
class SampleLayout:
    """One task's per-tick sample message: what the writer writes and the reader rebuilds.

    Parameters
    ----------
    schema_name : str
        The MCAP schema name (``motorlab_msgs/msg/Sample``); it identifies a file's task.
    topic : str
        The sample channel's topic (``/sample``).
    text : str
        The ros2msg schema text, written into every file (:func:`parse_ros2msg` reads it).
    ring_fields : tuple of (name, numpy type str), optional
        The fields the task's real-time loop streams to the display after the ring's common
        head (``motorlab.session.rtloop.ring_dtype``); None: the loop's default fields.

    Attributes
    ----------
    dtype : numpy.dtype
        The sample row, from ``text``.
    codes : mapping
        Field -> code -> name, from ``text``'s constants; :attr:`phases` is ``codes["phase"]``.
    """

    schema_name: str
    topic: str
    text: str
    ring_fields: tuple[tuple[str, str], ...] | None = field(default=None, compare=False)
    dtype: np.dtype = field(init=False, compare=False, repr=False)
    codes: Mapping[str, Mapping[int, str]] = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.schema_name, str) or not _SCHEMA_NAME.match(self.schema_name):
            raise RecordingError(
                f"sample layout: schema name must look like 'pkg/msg/Name', found "
                f"{self.schema_name!r:.80}"
            )
        if not isinstance(self.topic, str) or not _TOPIC.match(self.topic):
            raise RecordingError(
                f"{self.schema_name}: topic must look like '/lower_case', found {self.topic!r:.80}"
            )
        parsed = parse_ros2msg(self.text, what=self.schema_name)
        if "t_s" not in parsed.dtype.names or parsed.dtype["t_s"] != np.dtype("<f8"):
            raise RecordingError(f"{self.schema_name}: the first field must be 'float64 t_s'")
        if parsed.dtype.names[0] != "t_s":
            raise RecordingError(f"{self.schema_name}: the first field must be 'float64 t_s'")
        if self.ring_fields is not None:
            try:
                fields = tuple((str(n), str(t)) for n, t in self.ring_fields)
                np.dtype(list(fields))
            except (TypeError, ValueError) as exc:
                raise RecordingError(f"{self.schema_name}: ring_fields: {exc}") from None
            object.__setattr__(self, "ring_fields", fields)
        object.__setattr__(self, "dtype", parsed.dtype)
        object.__setattr__(self, "codes", parsed.codes)

    def __reduce__(self):
        # Rebuilt from the declaration (the derived row and codes are read-only mappings,
        # which do not pickle): layouts go to worker processes with their records.
        return (SampleLayout, (self.schema_name, self.topic, self.text, self.ring_fields))

    @property
    def phases(self) -> Mapping[int, str]:
        """Code -> name of the ``phase`` field (empty if the layout names none)."""
        return self.codes.get("phase", MappingProxyType({}))

    def empty(self, n: int) -> np.ndarray:
        """``n`` zeroed sample rows for a loop to fill."""
        return np.zeros(int(n), dtype=self.dtype)


@lru_cache(maxsize=64)
def layout_from_file(schema_name: str, topic: str, text: str) -> SampleLayout:
    """The layout a file declares (cached: a study's files share a handful of schemas)."""
    return SampleLayout(schema_name, topic, text)
