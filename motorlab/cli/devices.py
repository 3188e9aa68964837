"""`motorlab devices`: every device kind, and whether it can run on this machine."""

from __future__ import annotations

import typer


def devices() -> None:
    """List every device kind with whether it can run here and, if not, why (doctor style)."""
    from motorlab.devices.registry import device_report

    for kind, ok, note in device_report():
        typer.echo(f"{'ok ' if ok else 'no '} {kind:<22} {note}")
