"""Read a protocol file: safe YAML, schema validation, cross-checks, one-line errors.

Every problem becomes a :class:`~motorlab.errors.ProtocolError` whose message is one line:
``FILE:LINE: field.path: what was expected, what was found[; did you mean 'x'?]``.
"""

from __future__ import annotations

import copy
import hashlib
import re
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, overload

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
    MAX_RAMP_DOWN_S,
    Protocol,
    ProtocolFile,
    Seating,
    SessionSettings,
)
from motorlab.tasks.reaching.protocol import ReachingProtocol, ReachingProtocolFile

Path_ = tuple[Any, ...]

#: The tasks a protocol's ``task:`` field may name; a file without one is ``resonance``.
TASKS = ("resonance", "reaching")
TaskName = Literal["resonance", "reaching"]


@overload
def load_protocol(path: str | Path, *, task: Literal["resonance"] = ...) -> Protocol: ...
@overload
def load_protocol(path: str | Path, *, task: Literal["reaching"]) -> ReachingProtocol: ...
@overload
def load_protocol(path: str | Path, *, task: None) -> Protocol | ReachingProtocol: ...


def load_protocol(path: str | Path, *, task: TaskName | None = "resonance"):
    """Load, validate and resolve a protocol file.

    Parameters
    ----------
    path
        A YAML protocol file (format version 1, see ``data_schema/protocol.schema.json``).
    task
        The task the caller handles: ``"resonance"`` (the default, what sessions, simulation
        and analysis run), ``"reaching"``, or None for either.  A file whose ``task:`` (default
        ``resonance``) is another one is refused with a located error.

    Returns
    -------
    Protocol or ReachingProtocol
        A resonance :class:`Protocol` is frozen, with every seating's settings merged from
        ``defaults`` and its ``overrides``; a :class:`ReachingProtocol` is the file's model.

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
    return loads_protocol(data, filename=str(path), task=task)


@overload
def loads_protocol(
    data: bytes | str, *, filename: str = ..., task: Literal["resonance"] = ...
) -> Protocol: ...
@overload
def loads_protocol(
    data: bytes | str, *, filename: str = ..., task: Literal["reaching"]
) -> ReachingProtocol: ...
@overload
def loads_protocol(
    data: bytes | str, *, filename: str = ..., task: None
) -> Protocol | ReachingProtocol: ...


def loads_protocol(
    data: bytes | str, *, filename: str = "<protocol>", task: TaskName | None = "resonance"
):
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
    if _declared_task(plain, ctx, task) == "reaching":
        return _load_reaching(plain, ctx, raw_bytes, text)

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


def _declared_task(plain: dict, ctx: _Context, wanted: str | None) -> str:
    if wanted is not None and wanted not in TASKS:
        raise ProtocolError(f"task: expected one of {', '.join(TASKS)} or None, found {wanted!r}")
    declared = plain.get("task", "resonance")
    if declared not in TASKS:
        hint = did_you_mean(declared, TASKS) if isinstance(declared, str) else ""
        ctx.fail(
            ("task",),
            f"expected one of {', '.join(TASKS)}, found {_kind(declared)}{hint}",
            value=True,
        )
    if wanted is not None and declared != wanted:
        if declared == "reaching":
            why = (
                " (this reads resonance protocols only; reaching ones are run, simulated and "
                "analysed by motorlab run, simulate, analyze and demo --task reaching)"
            )
        else:
            why = " (task: reaching)"
        default = "" if "task" in plain else " (the default when no task is given)"
        ctx.fail(
            ("task",) if "task" in plain else (),
            f"expected a {wanted} protocol here{why}, found task '{declared}'{default}",
            value=True,
        )
    return declared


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
    _check_rates_and_safety(settings.rates, settings.safety, where, ctx)
    safety = settings.safety
    # The force fades in and out inside every trial: both fades must fit in the shortest.
    fades_s = safety.ramp_up_s + max(
        safety.ramp_down_s, safety.force_limit_n / safety.max_force_rate_n_per_s
    )
    shortest = min(
        settings.learning.trial_duration_s, catch.trial_duration_s, catch.washout.duration_s
    )
    if fades_s > shortest:
        ctx.fail(
            where("safety", "ramp_up_s"),
            f"expected the fade-in and the fade-out ({fades_s:g} s together) to fit in the "
            f"shortest trial ({shortest:g} s), found ramp_up_s {safety.ramp_up_s:g} s",
        )


def _check_rates_and_safety(rates, safety, where, ctx: _Context) -> None:
    """Checks of the ``rates`` and ``safety`` sections, shared by every task."""
    if rates.display_hz > rates.haptic_hz:
        ctx.fail(
            where("rates", "display_hz"),
            f"expected at most the haptic rate ({rates.haptic_hz:g} Hz), found {rates.display_hz:g}",
        )
    if safety.force_limit_n > limits.HIGH_FORCE_N and not safety.high_force_acknowledged:
        ctx.fail(
            where("safety", "force_limit_n"),
            f"expected at most {limits.HIGH_FORCE_N:g} N (more than desktop haptic devices "
            "render continuously) unless safety.high_force_acknowledged: true, found "
            f"{safety.force_limit_n:g} N",
        )
    # The ramp after a trip may not step more than the bound either, and ends within 100 ms.
    slowest = safety.force_limit_n / safety.max_force_rate_n_per_s
    if slowest > MAX_RAMP_DOWN_S * (1 + 1e-12):
        ctx.fail(
            where("safety", "max_force_rate_n_per_s"),
            f"expected at least {safety.force_limit_n / MAX_RAMP_DOWN_S:g} N/s (force_limit_n "
            f"{safety.force_limit_n:g} N to zero within {MAX_RAMP_DOWN_S * 1e3:g} ms), found "
            f"{safety.max_force_rate_n_per_s:g} N/s",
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
# reaching protocols


def _load_reaching(plain: dict, ctx: _Context, raw_bytes: bytes, text: str) -> ReachingProtocol:
    file = ctx.validate(ReachingProtocolFile, plain)
    protocol = ReachingProtocol(
        **{name: getattr(file, name) for name in ReachingProtocolFile.model_fields},
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        source_text=text,
    )
    _check_reaching(protocol, plain, ctx)
    return protocol


def _check_reaching(protocol: ReachingProtocol, plain: dict, ctx: _Context) -> None:
    """What no single field can say: geometry, timing order, and phases that make sense."""
    _check_targets(protocol, ctx)
    _check_timing(protocol, plain, ctx)
    _check_rates_and_safety(protocol.rates, protocol.safety, lambda *p: p, ctx)

    perturbed = {p.perturbation.kind for p in protocol.phases}
    seen: dict[str, int] = {}
    for i, phase in enumerate(protocol.phases):
        base = ("phases", i)
        if phase.name in seen:
            ctx.fail(
                (*base, "name"),
                f"duplicate phase name '{phase.name}' (also phases[{seen[phase.name]}])",
            )
        seen[phase.name] = i
        _check_perturbation(phase.perturbation, (*base, "perturbation"), plain, ctx)
        _check_phase_kind(protocol, i, ctx)
        if phase.kind == "error_clamp":
            if phase.clamp is None:
                ctx.fail(
                    base,
                    "an error_clamp phase needs clamp: {type: channel, stiffness_n_per_m, "
                    "damping_n_s_per_m} (force fields) or clamp: {type: clamp} (rotations)",
                )
            if phase.catch:
                ctx.fail(
                    (*base, "catch"),
                    "expected no catch trials in an error_clamp phase (every trial is a "
                    f"{phase.clamp.type} trial already)",
                )
            _check_channel_like(phase.clamp, phase, perturbed, (*base, "clamp"), ctx)
        elif phase.clamp is not None:
            ctx.fail(
                (*base, "clamp"),
                f"expected clamp only in error_clamp phases, found it in a {phase.kind} phase "
                "(use catch: for catch trials)",
            )
        _check_catch(phase, perturbed, (*base, "catch"), ctx)

    total = protocol.n_trials
    if total > limits.MAX_TRIALS_PER_SESSION:
        ctx.fail(
            ("phases",),
            f"expected a session of at most {limits.MAX_TRIALS_PER_SESSION} trials (the run "
            f"numbers of one session), found {total} over {len(protocol.phases)} phases",
        )


def _check_targets(protocol: ReachingProtocol, ctx: _Context) -> None:
    t = protocol.targets
    base = ("targets",)
    if t.first_direction_deg is not None and not isinstance(t.directions, int):
        ctx.fail(
            (*base, "first_direction_deg"),
            "expected only with a number of evenly spaced directions, found a list of angles "
            "in directions",
        )
    if not isinstance(t.directions, int):
        first_at: dict[float, int] = {}
        for j, angle in enumerate(t.directions):
            key = round(angle % 360.0, 9) % 360.0
            if key in first_at:
                ctx.fail(
                    (*base, "directions", j),
                    f"direction {angle:g} deg is listed twice (also directions[{first_at[key]}])",
                )
            first_at[key] = j
    if t.start_radius_m + t.target_radius_m >= t.distance_m:
        ctx.fail(
            (*base, "distance_m"),
            f"expected a distance larger than start_radius_m + target_radius_m "
            f"({t.start_radius_m + t.target_radius_m:g} m, so start and target do not "
            f"overlap), found {t.distance_m:g} m",
        )
    ws = protocol.safety.workspace_limit_m
    if t.distance_m + t.target_radius_m >= ws:
        ctx.fail(
            (*base, "distance_m"),
            f"expected the far edge of a target (distance_m + target_radius_m) inside "
            f"safety.workspace_limit_m ({ws:g} m), found {t.distance_m + t.target_radius_m:g} m",
        )


def _check_timing(protocol: ReachingProtocol, plain: dict, ctx: _Context) -> None:
    t = protocol.timing
    base = ("timing",)
    if t.go_delay_range_s is not None:
        if "go_delay_s" in t.model_fields_set:
            ctx.fail(
                (*base, "go_delay_range_s"),
                "expected go_delay_s or go_delay_range_s, found both",
            )
        lo, hi = t.go_delay_range_s
        if not lo < hi:
            ctx.fail(
                (*base, "go_delay_range_s"),
                f"expected [low, high] with low < high, found [{lo:g}, {hi:g}]",
            )
    for key in ("too_slow_s", "too_fast_s"):
        value = getattr(t, key)
        if value is not None and value > t.max_movement_s:
            ctx.fail(
                (*base, key),
                f"expected at most max_movement_s ({t.max_movement_s:g} s), found {value:g} s",
            )
    if t.too_slow_s is not None and t.too_fast_s is not None and not t.too_fast_s < t.too_slow_s:
        ctx.fail(
            (*base, "too_fast_s"),
            f"expected less than too_slow_s ({t.too_slow_s:g} s), found {t.too_fast_s:g} s",
        )
    if t.peak_speed_m_s is not None:
        if t.too_slow_s is not None or t.too_fast_s is not None:
            ctx.fail(
                (*base, "peak_speed_m_s"),
                "expected movement-time feedback (too_slow_s, too_fast_s) or a peak-speed "
                "window, found both",
            )
        lo, hi = t.peak_speed_m_s
        if not lo < hi:
            ctx.fail(
                (*base, "peak_speed_m_s"),
                f"expected [low, high] with low < high, found [{lo:g}, {hi:g}]",
            )
        limit = protocol.safety.velocity_limit_m_s
        if hi >= limit:
            ctx.fail(
                (*base, "peak_speed_m_s"),
                f"expected a window below safety.velocity_limit_m_s ({limit:g} m/s), found "
                f"[{lo:g}, {hi:g}] m/s",
            )


_PERTURBATION_FIELDS = {
    "none": (),
    "curl": ("b_n_s_per_m", "direction", "B"),
    "rotation": ("angle_deg",),
}


def _check_perturbation(p, path: Path_, plain: dict, ctx: _Context) -> None:
    allowed = _PERTURBATION_FIELDS[p.kind]
    for key in ("b_n_s_per_m", "direction", "B", "angle_deg"):
        if getattr(p, key) is not None and key not in allowed:
            ctx.fail(
                (*path, key),
                f"expected no {key} with kind: {p.kind} (it takes "
                f"{', '.join(allowed) or 'no parameters'})",
            )
    if p.kind == "curl":
        if p.B is not None:
            if p.b_n_s_per_m is not None or p.direction is not None:
                ctx.fail(
                    (*path, "B"),
                    "expected either B or b_n_s_per_m with direction, found both",
                )
            if not any(v != 0 for row in p.B for v in row):
                ctx.fail((*path, "B"), "expected a non-zero matrix (use kind: none)")
        elif p.b_n_s_per_m is None:
            ctx.fail(path, "a curl field needs b_n_s_per_m with direction: cw | ccw, or B")
        elif p.direction is None:
            ctx.fail(path, "a curl field with b_n_s_per_m needs direction: cw | ccw")
    if p.kind == "rotation":
        if p.angle_deg is None:
            ctx.fail(path, "a rotation needs angle_deg")
        if p.angle_deg == 0:
            ctx.fail((*path, "angle_deg"), "expected a non-zero angle (use kind: none), found 0")


_PHASE_PERTURBATION = {
    "baseline": "none",
    "washout": "none",
    "error_clamp": "none",
}


def _check_phase_kind(protocol: ReachingProtocol, i: int, ctx: _Context) -> None:
    phase = protocol.phases[i]
    kind = phase.perturbation.kind
    path = ("phases", i, "perturbation")
    if phase.kind in _PHASE_PERTURBATION and kind != "none":
        why = (
            " (every trial is a clamp trial; the clamp replaces the perturbation)"
            if phase.kind == "error_clamp"
            else ""
        )
        ctx.fail(path, f"expected no perturbation in a {phase.kind} phase{why}, found {kind}")
    if phase.kind in ("exposure", "counter_exposure") and kind == "none":
        ctx.fail(
            path, f"expected a curl or rotation perturbation in a {phase.kind} phase, found none"
        )
    if phase.kind == "counter_exposure":
        earlier = [p for p in protocol.phases[:i] if p.kind == "exposure"]
        if not earlier:
            ctx.fail(("phases", i, "kind"), "expected an exposure phase before a counter_exposure")
        exposure = earlier[-1]
        if exposure.perturbation.kind != kind:
            ctx.fail(
                (*path, "kind"),
                f"expected the kind of exposure phase '{exposure.name}' "
                f"({exposure.perturbation.kind}), found {kind}",
            )
        if phase.perturbation.sense != -exposure.perturbation.sense:
            ctx.fail(
                path,
                f"expected the opposite of exposure phase '{exposure.name}' "
                f"({_sense_name(exposure.perturbation.sense)}), found "
                f"{_sense_name(phase.perturbation.sense)}",
            )


def _sense_name(sense: int) -> str:
    return {1: "clockwise", -1: "counter-clockwise", 0: "no rotational sense"}[sense]


def _check_channel_like(item, phase, perturbed: set, path: Path_, ctx: _Context) -> None:
    """A catch trial or clamp: its type fits the phase and the protocol, channel fields."""
    here = phase.perturbation.kind
    if item.type == "channel":
        for key in ("stiffness_n_per_m", "damping_n_s_per_m"):
            if getattr(item, key) is None:
                ctx.fail(path, f"a channel needs {key}")
        if here == "rotation":
            ctx.fail(
                (*path, "type"),
                "expected clamp or null in a rotation phase (a channel probes force-field "
                "adaptation), found channel",
                value=True,
            )
        if "curl" not in perturbed:
            ctx.fail(
                (*path, "type"),
                "expected no channel trials in a protocol without a curl phase (a channel "
                "probes force-field adaptation), found channel",
                value=True,
            )
        return
    for key in ("stiffness_n_per_m", "damping_n_s_per_m"):
        if getattr(item, key) is not None:
            ctx.fail(
                (*path, key), f"expected {key} only with type: channel, found type: {item.type}"
            )
    if item.type == "clamp":
        if here == "curl":
            ctx.fail(
                (*path, "type"),
                "expected channel or null in a curl phase (clamp holds a rotation's visual "
                "error at zero), found clamp",
                value=True,
            )
        if "rotation" not in perturbed:
            ctx.fail(
                (*path, "type"),
                "expected no clamp trials in a protocol without a rotation phase, found clamp",
                value=True,
            )
    if item.type == "null" and here == "none":
        ctx.fail(
            (*path, "type"),
            f"expected channel or clamp in a phase without perturbation (a null trial turns "
            f"the perturbation off; this {phase.kind} phase has none), found null",
            value=True,
        )


def _check_catch(phase, perturbed: set, path: Path_, ctx: _Context) -> None:
    taken: dict[int, int] = {}
    total_p = 0.0
    for j, c in enumerate(phase.catch):
        here = (*path, j)
        _check_channel_like(c, phase, perturbed, here, ctx)
        if (c.probability is None) == (c.positions is None):
            ctx.fail(
                here,
                "expected either probability or positions, found "
                + ("both" if c.positions is not None else "neither"),
            )
        if c.probability is not None:
            total_p += c.probability
            if total_p > 1 + 1e-12:
                ctx.fail(
                    (*here, "probability"),
                    f"expected the catch probabilities of phase '{phase.name}' to sum to at "
                    f"most 1, found {total_p:g}",
                )
        for k, pos in enumerate(c.positions or ()):
            if pos > phase.trials:
                ctx.fail(
                    (*here, "positions", k),
                    f"expected a trial of the phase (1 to {phase.trials}), found {pos}",
                )
            if pos in taken:
                ctx.fail(
                    (*here, "positions", k),
                    f"trial {pos} is already a catch trial (catch[{taken[pos]}])",
                )
            taken[pos] = j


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
        return f"expected {ctx['expected']}, found {_kind(found)}"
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
    ctx = _Context(root, filename, error)
    if not isinstance(root, Mapping):
        ctx.fail((), f"expected a mapping of {what} fields, found {_kind(root)}")
    return ctx.validate(model, _plain(root)), ctx
