"""`motorlab device check`: the first-session hardware check with the operator."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from motorlab import limits
from motorlab.cli._common import TYPER_STYLE, Command

app = typer.Typer(**TYPER_STYLE, help="Check a haptic device with the operator.")


@app.command(cls=Command)
def check(
    device: str = typer.Option(
        ...,
        "--device",
        metavar="DEVICE",
        help="forcedimension[:INDEX], openhaptics[:NAME] or haply[:ID][@URL].",
    ),
    config: Path = typer.Option(
        ..., "--config", metavar="FILE", help="The device configuration file (YAML)."
    ),
    report: Path | None = typer.Option(
        None,
        "--report",
        metavar="FILE",
        help="Where to write the report (JSON); default device-check-KIND.json here.",
    ),
    rate: float = typer.Option(
        1000.0,
        "--rate",
        metavar="HZ",
        help=f"Loop rate of the check, {limits.MIN_CHECK_RATE_HZ:g} to {limits.MAX_HAPTIC_HZ:g} Hz.",
    ),
    force: float = typer.Option(
        0.3,
        "--force",
        metavar="N",
        help=f"Peak force of the pulses, N (at most {limits.MAX_CHECK_FORCE_N:g} N, and at "
        "most a quarter of the device's limit).",
    ),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing report file."),
) -> None:
    """Force pulses along +x and +y, the workspace traced by hand, the abort key: pass/fail each.

    Every option and the configuration are checked before the device opens; the report is
    written under a temporary name and linked into place.
    """
    from motorlab.devices.registry import kind_of
    from motorlab.errors import DataExistsError, UsageError
    from motorlab.session.devicecheck import CheckSettings, TerminalOperator, device_check

    try:
        settings = CheckSettings(rate_hz=rate, pulse_force_n=force, realtime_priority=True)
    except UsageError as exc:
        raise UsageError(_flags(str(exc))) from None
    path = report or Path(f"device-check-{kind_of(device)}.json")
    operator = TerminalOperator(sys.stdin.fileno(), typer.echo)
    try:
        result = device_check(device, config, operator=operator, report_path=path,
                              settings=settings, overwrite=overwrite)  # fmt: skip
    except DataExistsError as exc:
        raise UsageError(_flags(str(exc))) from None
    finally:
        operator.close()
    typer.echo(f"device check {'passed' if result.passed else 'FAILED'}; report: {path}")
    if not result.passed:
        raise typer.Exit(1)


def _flags(message: str) -> str:
    """The library's parameter names in ``message`` as this command's options."""
    for name, flag in (("rate_hz:", "--rate:"), ("pulse_force_n:", "--force:"),
                       ("overwrite=True", "--overwrite")):  # fmt: skip
        message = message.replace(name, flag)
    return message
