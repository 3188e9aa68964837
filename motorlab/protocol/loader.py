"""Read a protocol file: safe YAML, schema validation, cross-checks, one-line errors.

Every problem becomes a :class:`~motorlab.errors.ProtocolError` whose message is one line:
``FILE:LINE: field.path: what was expected, what was found[; did you mean 'x'?]``.
"""

from __future__ import annotations

import copy
import hashlib
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import MarkedYAMLError, YAMLError
from ruamel.yaml.events import (
    AliasEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
)

from motorlab import limits
from motorlab._util import read_regular_file
from motorlab.errors import EquivalenceError, ProtocolError, did_you_mean
from motorlab.protocol.models import (
    Protocol,
    ProtocolFile,
    Seating,
    SessionSettings,
)

Path_ = tuple[Any, ...]


def load_protocol(path: str | Path) -> Protocol:
    """Load, validate and resolve a protocol file.

    Parameters
    ----------
    path
        A YAML protocol file (format version 1, see ``data_schema/protocol.schema.json``).

    Returns
    -------
    Protocol
        Frozen, with every seating's settings merged from ``defaults`` and its ``overrides``.

    Raises
    ------
    ProtocolError
        On unreadable files, YAML syntax errors, unknown keys, wrong types, non-physical systems,
        levels naming unknown systems, duplicate ids, a switch time outside the trial, or
        declared equivalence groups that are not equivalent.  The message is one line naming
        file:line and the field path.
    """
    path = Path(path)
    try:
        data = read_regular_file(path, max_bytes=limits.MAX_PROTOCOL_BYTES, what="protocol file")
    except ValueError as exc:
        raise ProtocolError(f"{path}: {exc}") from None
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read protocol file ({exc.strerror or exc})") from None
    return loads_protocol(data, filename=str(path))


def loads_protocol(data: bytes | str, *, filename: str = "<protocol>") -> Protocol:
    """Like :func:`load_protocol`, from the file's contents.

    The same bounds apply: at most ``motorlab.limits.MAX_PROTOCOL_BYTES`` bytes, nesting at
    most :data:`MAX_DEPTH` deep, and at most :data:`MAX_NODES` values once YAML aliases are
    expanded, all checked before the document is built.
    """
    raw_bytes = data.encode() if isinstance(data, str) else data
    if len(raw_bytes) > limits.MAX_PROTOCOL_BYTES:
        raise ProtocolError(
            f"{filename}: expected a protocol file of at most {limits.MAX_PROTOCOL_BYTES} bytes, "
            f"found {len(raw_bytes)}"
        )
    try:
        text = raw_bytes.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ProtocolError(f"{filename}: not UTF-8 text (byte {exc.start})") from None
    root = _parse_yaml(text, filename)
    ctx = _Context(root, filename)
    if not isinstance(root, Mapping):
        ctx.fail((), f"expected a mapping of protocol fields, found {_kind(root)}")
    plain = _plain(root)

    # Defaults first, so an error there points at `defaults`, not at every seating.
    proto_file = ctx.validate(ProtocolFile, plain)
    defaults_raw = plain.get("defaults") or {}
    resolved = []
    for i, seating_raw in enumerate(plain["seatings"]):
        merged = _deep_merge(defaults_raw, seating_raw.get("overrides") or {})
        settings = ctx.validate(SessionSettings, merged, base=("seatings", i, "overrides"))
        sf = proto_file.seatings[i]
        resolved.append(
            Seating(
                id=sf.id,
                title=sf.title,
                nominal=sf.nominal,
                levels=sf.levels,
                equivalence=sf.equivalence,
                settings=settings,
            )
        )
    protocol = Protocol(
        format_version=proto_file.format_version,
        name=proto_file.name,
        title=proto_file.title,
        description=proto_file.description,
        seed=proto_file.seed,
        systems=proto_file.systems,
        defaults=proto_file.defaults,
        seating_order=proto_file.seating_order,
        seatings=tuple(resolved),
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        source_text=text,
    )
    _cross_check(protocol, plain, ctx)
    return protocol


# ----------------------------------------------------------------------------------------------
# cross-field checks


def _cross_check(protocol: Protocol, plain: dict, ctx: _Context) -> None:
    systems = protocol.systems

    def known(name: str | None, path: Path_, what: str = "system") -> None:
        if name is not None and name not in systems:
            ctx.fail(path, f"unknown {what} '{name}'{did_you_mean(name, systems)}", value=True)

    seen: dict[str, int] = {}
    for i, seating in enumerate(protocol.seatings):
        if seating.id in seen:
            ctx.fail(
                ("seatings", i, "id"),
                f"duplicate seating id '{seating.id}' (also seatings[{seen[seating.id]}])",
            )
        seen[seating.id] = i
        for j, level in enumerate(seating.levels):
            known(level, ("seatings", i, "levels", j))
            if level in seating.levels[:j]:
                ctx.fail(("seatings", i, "levels", j), f"level '{level}' is listed twice")
        if seating.nominal not in seating.levels:
            ctx.fail(
                ("seatings", i, "nominal"),
                f"nominal '{seating.nominal}' is not one of the seating's levels "
                f"({', '.join(seating.levels)}){did_you_mean(seating.nominal, seating.levels)}",
            )
        _check_settings(seating.settings, ("seatings", i), plain["seatings"][i], ctx, known)
        _check_session_size(seating, ("seatings", i), ctx)
        for g, group in enumerate(seating.equivalence):
            for j, name in enumerate(group.systems):
                known(name, ("seatings", i, "equivalence", g, "systems", j))
            lo, hi = group.band_hz
            if not lo < hi:
                ctx.fail(
                    ("seatings", i, "equivalence", g, "band_hz"),
                    f"expected a band [low, high] with low < high, found [{lo}, {hi}]",
                )
            _check_equivalence(protocol, group, ("seatings", i, "equivalence", g), ctx)

    order = protocol.seating_order
    if order.order is not None:
        path = ("seating_order", "order")
        if order.mode != "fixed":
            ctx.fail(path, "an explicit order is only meaningful with mode: fixed")
        if sorted(order.order) != sorted(seen):
            ctx.fail(
                path,
                f"expected each seating id exactly once ({', '.join(seen)}), "
                f"found {', '.join(order.order)}",
            )


def _check_settings(settings: SessionSettings, base: Path_, raw_seating: dict, ctx, known) -> None:
    has_override = bool(raw_seating.get("overrides"))

    def where(*path: Any) -> Path_:
        # Point at the override when the seating set the value, else at the defaults.
        if has_override and _dig(raw_seating["overrides"], path) is not _MISSING:
            return (*base, "overrides", *path)
        return ("defaults", *path)

    if settings.learning.system is None:
        ctx.fail(where("learning"), "the learning system is not set (learning.system)")
    known(settings.learning.system, where("learning", "system"))
    known(settings.catch.start_system, where("catch", "start_system"))
    known(settings.catch.washout.system, where("catch", "washout", "system"))
    c = settings.learning.criterion
    if c.required > c.window:
        ctx.fail(
            where("learning", "criterion", "required"),
            f"expected at most window={c.window} trials, found {c.required}",
        )
    for key in ("trials_first_day", "trials_later_days"):
        n = getattr(settings.learning, key)
        if n < c.window:
            ctx.fail(
                where("learning", key),
                f"expected at least the criterion window ({c.window}) trials, found {n}",
            )
    catch = settings.catch
    if not 0 < catch.switch_time_s < catch.trial_duration_s:
        ctx.fail(
            where("catch", "switch_time_s"),
            f"expected a switch time inside the {catch.trial_duration_s:g} s catch trial, "
            f"found {catch.switch_time_s:g} s",
        )
    rates = settings.rates
    if rates.display_hz > rates.haptic_hz:
        ctx.fail(
            where("rates", "display_hz"),
            f"expected at most the haptic rate ({rates.haptic_hz:g} Hz), found {rates.display_hz:g}",
        )
    safety = settings.safety
    if safety.force_limit_n > limits.HIGH_FORCE_N and not safety.high_force_acknowledged:
        ctx.fail(
            where("safety", "force_limit_n"),
            f"expected at most {limits.HIGH_FORCE_N:g} N (more than desktop haptic devices "
            "render continuously) unless safety.high_force_acknowledged: true, found "
            f"{safety.force_limit_n:g} N",
        )
    ratio = rates.haptic_hz / 50.0
    if abs(ratio - round(ratio)) > 1e-9:
        ctx.fail(
            where("rates", "haptic_hz"),
            "expected a multiple of 50 Hz (the analysis decimates to 50 Hz), "
            f"found {rates.haptic_hz:g}",
        )


def _check_session_size(seating: Seating, path: Path_, ctx: _Context) -> None:
    """A seating's session, at its longest, must fit the run numbers of one session folder."""
    learn, catch = seating.settings.learning, seating.settings.catch
    learning = max(learn.trials_first_day, learn.trials_later_days)
    extensions = learn.extension_trials * learn.max_extensions
    catches = catch.blocks * len(seating.levels)
    washouts = (catch.blocks - 1) * catch.washout.trials
    total = learning + extensions + catches + washouts
    if total > limits.MAX_TRIALS_PER_SESSION:
        ctx.fail(
            path,
            f"expected a session of at most {limits.MAX_TRIALS_PER_SESSION} trials (the run "
            f"numbers of one session), found up to {total}: {learning} learning + "
            f"{learn.extension_trials} x {learn.max_extensions} extension + {catch.blocks} "
            f"blocks x {len(seating.levels)} catch + {catch.blocks - 1} x "
            f"{catch.washout.trials} wash-out",
        )


def _check_equivalence(protocol: Protocol, group, path: Path_, ctx: _Context) -> None:
    from motorlab.engine import require_equivalent

    systems = [protocol.system(name) for name in group.systems]
    try:
        require_equivalent(systems, group.kind, band_hz=tuple(group.band_hz), rtol=group.rtol)
    except EquivalenceError as exc:
        ctx.fail(path, f"declared {group.kind}-equivalent but not: {exc}")


# ----------------------------------------------------------------------------------------------
# YAML and error plumbing


class _Missing:
    pass


_MISSING = _Missing()


#: Mappings and lists nested deeper than this are refused (a protocol needs about 6 levels).
MAX_DEPTH = 32
#: Values (scalars, mappings, lists) a protocol may hold once its aliases are expanded.
MAX_NODES = 10_000


def _check_structure(yaml: YAML, text: str, filename: str) -> None:
    """Refuse deep nesting and alias expansion beyond the caps, from the event stream alone.

    The parser's events neither recurse nor expand aliases, so this costs time in proportion
    to the text and stops at the first breach; building the document afterwards cannot blow up.
    """
    open_nodes: list[tuple[str | None, int]] = []  # anchor, node count when opened
    expanded: dict[str, int] = {}  # anchor -> node count of its expanded value
    nodes = 0
    for event in yaml.parse(text):
        if isinstance(event, MappingStartEvent | SequenceStartEvent):
            nodes += 1
            open_nodes.append((event.anchor, nodes))
            if len(open_nodes) > MAX_DEPTH:
                raise ProtocolError(
                    f"{filename}:{event.start_mark.line + 1}: expected mappings and lists "
                    f"nested at most {MAX_DEPTH} deep, found deeper nesting"
                )
        elif isinstance(event, MappingEndEvent | SequenceEndEvent):
            anchor, first = open_nodes.pop()
            if anchor is not None:
                expanded[anchor] = nodes - first + 1
        elif isinstance(event, ScalarEvent):
            nodes += 1
            if event.anchor is not None:
                expanded[event.anchor] = 1
        elif isinstance(event, AliasEvent):
            nodes += expanded.get(event.anchor, 1)
        if nodes > MAX_NODES:
            raise ProtocolError(
                f"{filename}:{event.start_mark.line + 1}: expected at most {MAX_NODES} values "
                "with aliases expanded, found more (an alias bomb, or a file that is not a "
                "protocol)"
            )


def _parse_yaml(text: str, filename: str) -> Any:
    # The round-trip loader keeps line numbers; it constructs only plain mappings, sequences
    # and scalars (no arbitrary Python objects), i.e. it is a safe loader.
    yaml = YAML(typ="rt", pure=True)
    yaml.allow_duplicate_keys = False
    try:
        _check_structure(yaml, text, filename)
        return yaml.load(text)
    except MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        problem = " ".join(str(exc.problem or exc.context or "invalid YAML").split())
        if "duplicate key" in str(exc).lower():
            problem = "duplicate key " + problem.split("duplicate key", 1)[-1].strip()
        raise ProtocolError(f"{filename}{line}: YAML syntax error: {problem}") from None
    except YAMLError as exc:
        raise ProtocolError(f"{filename}: YAML error: {' '.join(str(exc).split())}") from None


def _plain(node: Any) -> Any:
    if isinstance(node, Mapping):
        return {str(k) if not isinstance(k, str) else k: _plain(v) for k, v in node.items()}
    if isinstance(node, list | tuple):
        return [_plain(v) for v in node]
    return node


def _deep_merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = copy.deepcopy(base)
        for key, value in over.items():
            out[key] = _deep_merge(base.get(key), value) if key in base else copy.deepcopy(value)
        return out
    return copy.deepcopy(over)


def _dig(node: Any, path: Sequence[Any]) -> Any:
    for part in path:
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            return _MISSING
    return node


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int | float):
        return f"the number {value!r}"
    if isinstance(value, str):
        return f"the text {value!r}"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return type(value).__name__


def format_path(path: Path_) -> str:
    """``("seatings", 2, "levels", 1)`` -> ``seatings[2].levels[1]``."""
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "(top level)"


class _Context:
    """Maps field paths to lines of the YAML source and raises one-line errors (``error``)."""

    def __init__(self, root: Any, filename: str, error: type[Exception] = ProtocolError) -> None:
        self.root = root
        self.filename = filename
        self.error = error

    def line(self, path: Path_, *, value: bool = False) -> int | None:
        node, line = self.root, None
        for part in path:
            try:
                if isinstance(node, CommentedMap) and part in node:
                    pos = node.lc.value(part) if value else node.lc.key(part)
                    line = pos[0] + 1
                    node = node[part]
                elif isinstance(node, CommentedSeq) and isinstance(part, int) and part < len(node):
                    line = node.lc.item(part)[0] + 1
                    node = node[part]
                else:
                    break
            except (KeyError, TypeError, AttributeError, IndexError):
                break
        if line is None and isinstance(self.root, CommentedMap | CommentedSeq):
            line = self.root.lc.line + 1
        return line

    def fail(self, path: Path_, message: str, *, value: bool = False) -> None:
        line = self.line(path, value=value)
        where = f"{self.filename}:{line}" if line else self.filename
        raise self.error(f"{where}: {format_path(path)}: {message}")

    def validate(self, model: type[BaseModel], data: Any, *, base: Path_ = ()) -> Any:
        try:
            return model.model_validate(data)
        except ValidationError as exc:
            err = _first_error(exc)
            loc = tuple(err["loc"])
            self.fail((*base, *loc), _describe(err, model, loc))


def _first_error(exc: ValidationError) -> dict:
    errors = exc.errors(include_url=False)
    # Report the error on the field nearest the top of the file's structure first.
    return min(errors, key=lambda e: (len(e["loc"]) > 0 and e["type"] == "missing", 0))


def _describe(err: dict, model: type[BaseModel], loc: Path_) -> str:
    kind, found, ctx = err["type"], err.get("input"), err.get("ctx") or {}
    if kind == "extra_forbidden":
        allowed = _allowed_keys(model, loc[:-1])
        key = loc[-1]
        hint = did_you_mean(str(key), allowed)
        listing = f" (expected one of: {', '.join(allowed)})" if allowed and not hint else ""
        return f"unknown key '{key}'{hint}{listing}"
    if kind == "missing":
        return "required field is missing"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {
            "greater_than": ">",
            "greater_than_equal": ">=",
            "less_than": "<",
            "less_than_equal": "<=",
        }[kind]
        bound = next(iter(ctx.values())) if ctx else "?"
        extra = ""
        if loc and loc[-1] in ("m", "b", "k", "G"):
            extra = " (a non-physical system)"
        return f"expected a number {op} {bound}, found {found!r}{extra}"
    if kind == "literal_error":
        expected = ctx.get("expected", "")
        hint = ""
        if isinstance(found, str):
            options = [
                o.strip().strip("'\"") for o in str(expected).replace(" or ", ",").split(",")
            ]
            hint = did_you_mean(found, [o for o in options if o])
        return f"expected {expected}, found {_kind(found)}{hint}"
    if kind == "string_pattern_mismatch":
        return (
            f"expected an identifier (letters, digits{', _ . -' if 'A-Za-z_' in str(ctx) else ' and -'}), "
            f"found {_kind(found)}"
        )
    if kind in ("too_short", "too_long"):
        return f"{err['msg'].lower()}, found {_kind(found)}"
    if kind.endswith("_type") or kind.endswith("_parsing") or kind == "model_type":
        expected = {
            "float": "a number",
            "int": "a whole number",
            "bool": "true or false",
            "string": "text",
            "dict": "a mapping",
            "model": "a mapping",
            "tuple": "a list",
            "list": "a list",
        }
        name = kind.split("_")[0]
        return f"expected {expected.get(name, name)}, found {_kind(found)}"
    if kind == "finite_number":
        return f"expected a finite number, found {found!r}"
    return f"{err['msg']}, found {_kind(found)}"


def _allowed_keys(model: type[BaseModel], loc: Path_) -> list[str]:
    """The field names of the (sub-)model at ``loc``, for 'did you mean' suggestions."""
    annotation: Any = model
    skip_key = False
    for part in loc:
        if skip_key or isinstance(part, int):
            skip_key = False
            annotation = _unwrap(annotation)
            continue
        inner = _unwrap(annotation)
        if not (isinstance(inner, type) and issubclass(inner, BaseModel)):
            return []
        field = inner.model_fields.get(part)
        if field is None:
            return []
        annotation = field.annotation
        skip_key = typing.get_origin(_strip_optional(annotation)) is dict
    inner = _unwrap(annotation)
    if isinstance(inner, type) and issubclass(inner, BaseModel):
        return list(inner.model_fields)
    return []


def _strip_optional(annotation: Any) -> Any:
    args = [a for a in typing.get_args(annotation) if a is not type(None)]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return annotation


def _unwrap(annotation: Any) -> Any:
    """The model class inside ``X | None``, ``tuple[X, ...]``, ``dict[str, X]``, or itself."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _unwrap(arg)
        if isinstance(found, type) and issubclass(found, BaseModel):
            return found
    return annotation


def load_located(
    path: str | Path, model: type[BaseModel], *, what: str, error: type[Exception] = ProtocolError
) -> Any:
    """Read a small YAML file other than a protocol into ``model``, with the protocol's errors.

    Every problem raises ``error`` in one line naming ``FILE:LINE: field.path`` (the same
    machinery as :func:`load_protocol`: safe YAML, unknown keys with a near match, types).
    ``what`` names the kind of file in messages (``"device configuration"``).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read {what} file ({exc.strerror or exc})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        root = _parse_yaml(text, str(path))
    except ProtocolError as exc:
        raise error(str(exc)) from None
    ctx = _Context(root, str(path), error)
    if not isinstance(root, Mapping):
        ctx.fail((), f"expected a mapping of {what} fields, found {_kind(root)}")
    return ctx.validate(model, _plain(root)), ctx
