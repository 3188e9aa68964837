"""What ``motorlab protocol show`` and ``schedule`` print for a resonance protocol."""

from __future__ import annotations

import json
import math


def show_lines(protocol, seating: str | None = None, *, as_json: bool = False) -> str:
    """The systems with m, b, k, G and their derived frequencies and gains, and the seatings.

    The text shows an infinite gain at fn (an undamped system, b = 0) as ``inf`` and a value
    that does not exist (fd for zeta >= 1, the |F/X1| peak above its damping limit) as
    ``none``.  JSON has no infinity: there both are ``null`` (see ``VirtualSystem.derived``),
    and a ``null`` gain at fn is infinite, since the gains at fn always exist.
    """
    from motorlab.protocol.describe import UNITS as U
    from motorlab.protocol.describe import describe_systems

    rows = describe_systems(protocol, seating)
    if as_json:
        return json.dumps(rows, indent=2)
    lines = [f"{protocol.name}: {protocol.title}  (sha256 {protocol.sha256[:12]})"]
    header = (
        f"{'system':<16} {'m':>5} {'b':>5} {'k':>5} {'G':>6} {'fn':>7} {'zeta':>6} "
        f"{'fd':>7} {'|X2/X1| pk':>10} {'|F/X1| pk':>9} {'|X2/X1|@fn':>10} "
        f"{'|F/X1|@fn':>9}  seatings"
    )
    units = (
        f"{'':<16} {U['m']:>5} {U['b']:>5} {U['k']:>5} {U['G']:>6} {U['fn_hz']:>7} "
        f"{U['zeta']:>6} {U['fd_hz']:>7} {U['position_peak_hz']:>10} "
        f"{U['impedance_peak_hz']:>9} {U['position_gain_at_fn']:>10} "
        f"{U['impedance_gain_at_fn']:>9}"
    )
    lines += [header, units, "-" * len(header)]

    def num(value, width, digits):
        # none: does not exist; inf: infinite; 1e7 and above in 6 significant digits (a gain
        # of 1e300 would otherwise print 300 digits).
        if value is None:
            return f"{'none':>{width}}"
        if math.isfinite(value) and abs(value) >= 1e7:
            return f"{value:>{width}.6g}"
        return f"{value:>{width}.{digits}f}"

    for r in rows:
        # The gains at fn from the system itself: the JSON-ready row has None for infinity.
        system = protocol.system(r["name"])
        lines.append(
            f"{r['name']:<16} {r['m']:>5g} {r['b']:>5g} {r['k']:>5g} {r['G']:>6g} "
            f"{num(r['fn_hz'], 7, 4)} {num(r['zeta'], 6, 4)} {num(r['fd_hz'], 7, 4)} "
            f"{num(r['position_peak_hz'], 10, 4)} {num(r['impedance_peak_hz'], 9, 4)} "
            f"{num(system.position_gain_at_fn, 10, 4)} {num(system.impedance_gain_at_fn, 9, 3)}  "
            f"{','.join(r['seatings']) or r['role']}"
        )
    if seating is None:
        lines.append("")
        for s in protocol.seatings:
            lines.append(f"{s.id}: {s.title} — levels {', '.join(s.levels)} (nominal {s.nominal})")
    return "\n".join(lines)


def schedule_lines(protocol, participant: str, *, seating: str, seed: int, as_json: bool) -> str:
    """One participant's deterministic plan of one seating."""
    from motorlab.protocol import compile_schedule

    plan = compile_schedule(protocol, participant, seating, seed=seed)
    if as_json:
        return json.dumps(plan.to_dict(), indent=2)
    lines = [
        f"participant {plan.participant}, seating {plan.seating} (day {plan.day} of "
        f"{len(plan.seating_order)}; order {' '.join(plan.seating_order)}, {plan.order_mode})",
        f"learning: {len(plan.learning)} x {plan.learning[0].duration_s:g} s on "
        f"{plan.learning[0].systems[0]}, +{plan.extension_trials} per extension "
        f"(at most {plan.max_extensions})",
    ]
    for b, order in enumerate(plan.block_orders, 1):
        lines.append(f"catch block {b:>2}: {'  '.join(order)}")
    washouts = sum(t.kind == "washout" for t in plan.catch)
    lines.append(f"{plan.n_catch} catch trials, {washouts} wash-out trials between blocks")
    return "\n".join(lines)
