"""What ``motorlab protocol show`` and ``schedule`` print for a resonance protocol."""

from __future__ import annotations

import json


def show_lines(protocol, seating: str | None = None, *, as_json: bool = False) -> str:
    """The systems with m, b, k, G and their derived frequencies and gains, and the seatings."""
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

    def num(value, fmt):
        return "none" if value is None else format(value, fmt)

    for r in rows:
        lines.append(
            f"{r['name']:<16} {r['m']:>5g} {r['b']:>5g} {r['k']:>5g} {r['G']:>6g} "
            f"{r['fn_hz']:>7.4f} {r['zeta']:>6.4f} {num(r['fd_hz'], '>7.4f')} "
            f"{num(r['position_peak_hz'], '>10.4f')} {num(r['impedance_peak_hz'], '>9.4f')} "
            f"{r['position_gain_at_fn']:>10.4f} {r['impedance_gain_at_fn']:>9.3f}  "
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
