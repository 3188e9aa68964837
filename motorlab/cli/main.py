"""The ``motorlab`` console script: one typer app with a sub-command per task."""

from __future__ import annotations

import sys

import typer

from motorlab.cli import (
    analyze,
    demo,
    design,
    device,
    devices,
    export,
    inspect,
    monitor,
    participant,
    power,
    protocol,
    report,
    run,
    simulate,
)
from motorlab.cli._common import TYPER_STYLE, Command

app = typer.Typer(
    name="motorlab",
    **TYPER_STYLE,
)
app.add_typer(protocol.app, name="protocol")
app.add_typer(design.app, name="design")
app.add_typer(device.app, name="device")
app.command("simulate", cls=Command)(simulate.simulate)
app.command("inspect", cls=Command)(inspect.inspect)
app.command("run", cls=Command)(run.run)
app.command("devices", cls=Command)(devices.devices)
app.command("analyze", cls=Command)(analyze.analyze)
app.command("report", cls=Command)(report.report)
app.command("demo", cls=Command)(demo.demo)
app.command("power", cls=Command)(power.power)
app.command("export", cls=Command)(export.export)
app.command("monitor", cls=Command)(monitor.monitor)
app.command("participant", cls=Command)(participant.participant)


def _print_version(value: bool) -> None:
    if value:
        from motorlab import __version__

        typer.echo(f"motorlab {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,
        help="Print the version and exit.",
    ),
) -> None:
    """Human motor-learning experiments on haptic devices: protocol, session, analysis, report."""


def main() -> None:
    """Run the CLI; expected errors become a short message on stderr and exit code 2."""
    from motorlab.errors import MotorlabError

    try:
        app()
    except MotorlabError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("interrupted", err=True)
        sys.exit(130)


if __name__ == "__main__":
    main()
