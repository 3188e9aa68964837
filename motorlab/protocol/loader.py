"""Read a resonance protocol: schema validation, defaults merged per seating, cross-checks.

The file is parsed and bounded by :mod:`motorlab.protocol.document`; every problem becomes a
:class:`~motorlab.errors.ProtocolError` whose message is one line:
``FILE:LINE: field.path: what was expected, what was found[; did you mean 'x'?]``.  A protocol
of another task is read by that task (``motorlab.tasks``), never by :func:`load_protocol`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

from motorlab import limits
from motorlab.errors import EquivalenceError, did_you_mean
from motorlab.protocol.checks import check_rates_and_safety
from motorlab.protocol.document import (
    MAX_DEPTH,
    MAX_NODES,
    MISSING,
    Context,
    Path_,
    ProtocolDocument,
    deep_merge,
    dig,
    kind_of,
    loads_located,
    read_protocol_document,
    read_protocol_file,
    read_small_file,
)
from motorlab.protocol.models import Protocol, ProtocolFile, Seating, SessionSettings

__all__ = [
    "MAX_DEPTH",
    "MAX_NODES",
    "RESONANCE",
    "load_protocol",
    "load_resonance_document",
    "loads_located",
    "loads_protocol",
    "read_small_file",
]

#: The task whose protocols this module reads (the value of ``task:``; a file without one is
#: one of these).
RESONANCE = "resonance"


def load_protocol(path: str | Path) -> Protocol:
    """Load, validate and resolve a resonance protocol file.

    Parameters
    ----------
    path
        A YAML protocol file (format version 1, see ``data_schema/protocol.schema.json``).
        A protocol of any installed task is read by :func:`motorlab.tasks.load_protocol`.

    Returns
    -------
    Protocol
        Frozen, with every seating's settings merged from ``defaults`` and its ``overrides``.

    Raises
    ------
    ProtocolError
        On unreadable files, YAML syntax errors, unknown keys, wrong types, non-physical systems,
        levels naming unknown systems, duplicate ids, a switch time outside the trial, declared
        equivalence groups that are not equivalent, or a file of another task.  The message is
        one line naming file:line and the field path.
    """
    return loads_protocol(read_protocol_file(path), filename=str(path))


def loads_protocol(data: bytes | str, *, filename: str = "<protocol>") -> Protocol:
    """Like :func:`load_protocol`, from the file's contents (with the same bounds)."""
    document = read_protocol_document(data, filename=filename)
    declared = document.declared_task
    if declared is not None and declared != RESONANCE:
        found = f"task '{declared}'" if isinstance(declared, str) else kind_of(declared)
        document.fail(
            ("task",),
            f"expected a {RESONANCE} protocol here, found {found} (motorlab protocol, run, "
            "simulate, analyze and demo read a protocol of any installed task)",
            value=True,
        )
    return load_resonance_document(document)


def load_resonance_document(document: ProtocolDocument) -> Protocol:
    """The resonance :class:`Protocol` of a parsed document (defaults merged, cross-checked)."""
    plain, ctx = document.plain, document.context
    # Defaults first, so an error there points at `defaults`, not at every seating.
    proto_file = ctx.validate(ProtocolFile, plain)
    defaults_raw = plain.get("defaults") or {}
    resolved = []
    for i, seating_raw in enumerate(plain["seatings"]):
        merged = deep_merge(defaults_raw, seating_raw.get("overrides") or {})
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
        validity=proto_file.validity,
        sha256=hashlib.sha256(document.raw_bytes).hexdigest(),
        source_text=document.text,
    )
    _cross_check(protocol, plain, ctx)
    return protocol


# ----------------------------------------------------------------------------------------------
# cross-field checks


def _cross_check(protocol: Protocol, plain: dict, ctx: Context) -> None:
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
        if has_override and dig(raw_seating["overrides"], path) is not MISSING:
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
    check_rates_and_safety(settings.rates, settings.safety, where, ctx)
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


def _check_session_size(seating: Seating, path: Path_, ctx: Context) -> None:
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


def _check_equivalence(protocol: Protocol, group, path: Path_, ctx: Context) -> None:
    from motorlab.engine import require_equivalent

    systems = [protocol.system(name) for name in group.systems]
    try:
        require_equivalent(systems, group.kind, band_hz=tuple(group.band_hz), rtol=group.rtol)
    except EquivalenceError as exc:
        ctx.fail(path, f"declared {group.kind}-equivalent but not: {exc}")
