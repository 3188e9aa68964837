"""A reaching protocol as plain data and as the lines ``motorlab protocol show`` prints."""

from __future__ import annotations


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
