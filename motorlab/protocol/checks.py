"""Checks every task's protocol shares: the haptic and display rates, and the safety limits."""

from __future__ import annotations

from motorlab import limits
from motorlab.protocol.document import Context
from motorlab.protocol.models import MAX_RAMP_DOWN_S


def check_rates_and_safety(rates, safety, where, ctx: Context) -> None:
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
