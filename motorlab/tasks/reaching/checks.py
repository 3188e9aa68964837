"""Reading a reaching protocol: the checks no single field of the file can make.

Geometry (targets inside the workspace), timing order, and phases whose perturbations,
channels and catch trials make sense together.  Every problem is one located line
(:class:`~motorlab.protocol.document.ProtocolDocument`).
"""

from __future__ import annotations

import hashlib

from motorlab import limits
from motorlab.protocol.checks import check_rates_and_safety
from motorlab.protocol.document import Context, Path_, ProtocolDocument
from motorlab.tasks.reaching.protocol import ReachingProtocol, ReachingProtocolFile


def load_reaching_document(document: ProtocolDocument) -> ReachingProtocol:
    """The reaching protocol of a parsed document, checked beyond what each field says."""
    plain, ctx, raw_bytes, text = (
        document.plain,
        document.context,
        document.raw_bytes,
        document.text,
    )
    file = ctx.validate(ReachingProtocolFile, plain)
    protocol = ReachingProtocol(
        **{name: getattr(file, name) for name in ReachingProtocolFile.model_fields},
        sha256=hashlib.sha256(raw_bytes).hexdigest(),
        source_text=text,
    )
    _check_reaching(protocol, plain, ctx)
    return protocol


def _check_reaching(protocol: ReachingProtocol, plain: dict, ctx: Context) -> None:
    """What no single field can say: geometry, timing order, and phases that make sense."""
    _check_targets(protocol, ctx)
    _check_timing(protocol, plain, ctx)
    check_rates_and_safety(protocol.rates, protocol.safety, lambda *p: p, ctx)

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


def _check_targets(protocol: ReachingProtocol, ctx: Context) -> None:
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


def _check_timing(protocol: ReachingProtocol, plain: dict, ctx: Context) -> None:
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


def _check_perturbation(p, path: Path_, plain: dict, ctx: Context) -> None:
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


def _check_phase_kind(protocol: ReachingProtocol, i: int, ctx: Context) -> None:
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


def _check_channel_like(item, phase, perturbed: set, path: Path_, ctx: Context) -> None:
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


def _check_catch(phase, perturbed: set, path: Path_, ctx: Context) -> None:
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
