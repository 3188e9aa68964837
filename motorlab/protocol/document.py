"""A protocol file as a located document: safe YAML, bounds, and one-line errors.

Every task's protocol goes through here first: :func:`read_protocol_document` checks the size,
the encoding, the nesting and the alias expansion, and returns a :class:`ProtocolDocument` whose
``fail`` and ``validate`` raise a :class:`~motorlab.errors.ProtocolError` in one line,
``FILE:LINE: field.path: what was expected, what was found[; did you mean 'x'?]``.  The task
named by the document's ``task:`` field then builds its own protocol from it
(:mod:`motorlab.tasks.registry` picks the task).
"""

from __future__ import annotations

import copy
import re
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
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
from motorlab.errors import ProtocolError, did_you_mean

Path_ = tuple[Any, ...]


@dataclass(frozen=True, eq=False)
class ProtocolDocument:
    """A parsed protocol file before any task has read it.

    Attributes
    ----------
    plain : dict
        The document as plain Python values (mappings, lists, scalars).
    context : Context
        Maps field paths back to lines; its ``fail`` raises the one-line error.
    raw_bytes, text : bytes, str
        The file's contents (for the protocol's ``sha256`` and ``source_text``).
    filename : str
        The name errors start with.
    """

    plain: dict
    context: Context
    raw_bytes: bytes
    text: str
    filename: str

    def fail(self, path: Path_, message: str, *, value: bool = False) -> typing.NoReturn:
        """Raise the one-line error about ``path`` (a tuple of keys and indices)."""
        self.context.fail(path, message, value=value)
        raise AssertionError("unreachable")  # pragma: no cover

    def validate(self, model: type[BaseModel], data: Any = None, *, base: Path_ = ()) -> Any:
        """``data`` (default: the whole document) validated into ``model``, errors located."""
        return self.context.validate(model, self.plain if data is None else data, base=base)

    @property
    def declared_task(self) -> object | None:
        """The document's ``task:`` value as written, or None when it has none."""
        return self.plain.get("task")


def read_protocol_file(path: str | Path) -> bytes:
    """The bytes of the protocol file ``path`` (a regular file of bounded size), or one line."""
    path = Path(path)
    try:
        return read_regular_file(path, max_bytes=limits.MAX_PROTOCOL_BYTES, what="protocol file")
    except ValueError as exc:
        raise ProtocolError(f"{path}: {exc}") from None
    except OSError as exc:
        raise ProtocolError(f"{path}: cannot read protocol file ({exc.strerror or exc})") from None


def read_protocol_document(data: bytes | str, *, filename: str = "<protocol>") -> ProtocolDocument:
    """Parse a protocol's contents into a :class:`ProtocolDocument`.

    The bounds are checked before the document is built: at most
    ``motorlab.limits.MAX_PROTOCOL_BYTES`` bytes, nesting at most :data:`MAX_DEPTH` deep, and at
    most :data:`MAX_NODES` values once YAML aliases are expanded.  The top level must be a
    mapping.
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
    ctx = Context(root, filename)
    if not isinstance(root, Mapping):
        ctx.fail((), f"expected a mapping of protocol fields, found {kind_of(root)}")
    return ProtocolDocument(_plain(root), ctx, raw_bytes, text, filename)


# ----------------------------------------------------------------------------------------------
# YAML and error plumbing


class Missing:
    pass


MISSING = Missing()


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
        # The check reads the events of the plain (safe) parser: the same events, without the
        # round-trip scanner's comment bookkeeping, which doubles the cost of a refused file.
        _check_structure(YAML(typ="safe", pure=True), text, filename)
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


def deep_merge(base: Any, over: Any) -> Any:
    if isinstance(base, dict) and isinstance(over, dict):
        out = copy.deepcopy(base)
        for key, value in over.items():
            out[key] = deep_merge(base.get(key), value) if key in base else copy.deepcopy(value)
        return out
    return copy.deepcopy(over)


def dig(node: Any, path: Sequence[Any]) -> Any:
    for part in path:
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        else:
            return MISSING
    return node


def kind_of(value: Any) -> str:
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


class Context:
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
    errors = _collapse_unions(exc.errors(include_url=False))
    # Report the error on the field nearest the top of the file's structure first.
    return min(errors, key=lambda e: (len(e["loc"]) > 0 and e["type"] == "missing", 0))


_UNION_LABEL = re.compile(r"^(constrained-\w+|int|float|str|bool|\w+\[.*\])$")
_UNION_NAMES = {
    "int": "a whole number",
    "float": "a number",
    "str": "text",
    "bool": "true or false",
}


def _union_label(part: Any) -> bool:
    return isinstance(part, str) and bool(_UNION_LABEL.match(part))


def _collapse_unions(errors: list[dict]) -> list[dict]:
    """One error per union field, without pydantic's member labels in its location.

    A field typed ``int | tuple[float, ...]`` fails once per member, at ``(field, 'int')`` and
    ``(field, 'tuple[...]', 1)``.  Keep the member whose error lies deeper than its type (the
    input had that member's shape); if every member refused the type, say what was expected.
    """
    while any(_union_label(p) for e in errors for p in e["loc"]):
        order: list[Any] = []
        groups: dict[tuple, list] = {}
        for e in errors:
            loc = tuple(e["loc"])
            i = next((k for k, part in enumerate(loc) if _union_label(part)), None)
            if i is None:
                order.append(e)
                continue
            prefix = loc[:i]
            if prefix not in groups:
                groups[prefix] = []
                order.append(prefix)
            groups[prefix].append((loc[i], loc[i + 1 :], e))
        out = []
        for item in order:
            if isinstance(item, dict):
                out.append(item)
                continue
            members = groups[item]
            shaped = [
                (rest, e)
                for _, rest, e in members
                if rest or not (e["type"].endswith(("_type", "_parsing")))
            ]
            if shaped:
                rest, e = shaped[0]
                out.append({**e, "loc": (*item, *rest)})
                continue
            names = []
            for label, _, _ in members:
                bare = label.removeprefix("constrained-")
                name = "a list" if "[" in bare else _UNION_NAMES.get(bare, bare)
                if name not in names:
                    names.append(name)
            out.append(
                {
                    "type": "union_type",
                    "loc": item,
                    "input": members[0][2].get("input"),
                    "msg": "no member of the union matched",
                    "ctx": {"expected": " or ".join(names)},
                }
            )
        errors = out
    return errors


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
    if kind == "union_type":
        return f"expected {ctx['expected']}, found {kind_of(found)}"
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {
            "greater_than": ">",
            "greater_than_equal": ">=",
            "less_than": "<",
            "less_than_equal": "<=",
        }[kind]
        bound = next(iter(ctx.values())) if ctx else "?"
        if isinstance(bound, float):
            bound = f"{bound:g}"  # 1.0 -> 1, as written in the field's declaration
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
        if found is None and "'null'" in str(expected):
            hint = " (write 'null' in quotes: a bare null is YAML's empty value)"
        return f"expected {expected}, found {kind_of(found)}{hint}"
    if kind == "string_pattern_mismatch":
        return (
            f"expected an identifier (letters, digits{', _ . -' if 'A-Za-z_' in str(ctx) else ' and -'}), "
            f"found {kind_of(found)}"
        )
    if kind in ("too_short", "too_long"):
        return f"{err['msg'].lower()}, found {kind_of(found)}"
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
        return f"expected {expected.get(name, name)}, found {kind_of(found)}"
    if kind == "finite_number":
        return f"expected a finite number, found {found!r}"
    return f"{err['msg']}, found {kind_of(found)}"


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


def read_small_file(
    path: str | Path, *, what: str, error: type[Exception], max_bytes: int
) -> bytes:
    """The bytes of the regular file ``path`` of at most ``max_bytes`` bytes, or one-line ``error``.

    A FIFO, a device, a folder or a larger file is refused before anything is read
    (:func:`motorlab._util.read_regular_file`).
    """
    try:
        return read_regular_file(path, max_bytes=max_bytes, what=f"{what} file")
    except ValueError as exc:
        raise error(f"{path}: {exc}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read {what} file ({exc.strerror or exc})") from None


def loads_located(
    data: bytes, model: type[BaseModel], *, filename: str, what: str,
    error: type[Exception] = ProtocolError,
) -> Any:  # fmt: skip
    """Validate a small YAML file other than a protocol into ``model``, with the protocol's errors.

    ``data`` is the file's contents, read with :func:`read_small_file`.  Every problem raises
    ``error`` in one line naming ``FILE:LINE: field.path`` (the same machinery as
    :func:`load_protocol`: bounded, safe YAML, unknown keys with a near match, types).  ``what``
    names the kind of file in messages (``"device configuration"``).  Returns the model and the
    located context (for checks of the caller's own, in the same form).
    """
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{filename}: not UTF-8 text (byte {exc.start})") from None
    try:
        root = _parse_yaml(text, filename)
    except ProtocolError as exc:
        raise error(str(exc)) from None
    ctx = Context(root, filename, error)
    if not isinstance(root, Mapping):
        ctx.fail((), f"expected a mapping of {what} fields, found {kind_of(root)}")
    return ctx.validate(model, _plain(root)), ctx
