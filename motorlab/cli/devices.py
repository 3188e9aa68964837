"""`motorlab devices`: every device kind, and whether it can run on this machine."""

from __future__ import annotations

import math

import typer

#: The longest ``--probe-timeout`` may be, s.
MAX_PROBE_TIMEOUT_S = 600.0


def devices(
    probe_timeout: float | None = typer.Option(None, "--probe-timeout", metavar="S", hidden=True),
) -> None:
    """List every device kind with whether it can run here and, if not, why (doctor style)."""
    from motorlab.devices.registry import device_report
    from motorlab.errors import UsageError

    # How long each vendor library is given to answer (default the registry's own).
    if probe_timeout is not None and not (
        math.isfinite(probe_timeout) and 0 < probe_timeout <= MAX_PROBE_TIMEOUT_S
    ):
        raise UsageError(
            f"--probe-timeout: expected seconds in (0, {MAX_PROBE_TIMEOUT_S:g}], found "
            f"{probe_timeout:g}"
        )
    for kind, ok, note in device_report(probe_timeout_s=probe_timeout):
        typer.echo(f"{'ok ' if ok else 'no '} {kind:<22} {note}")
