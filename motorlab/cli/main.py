"""The ``motorlab`` console script: one typer app with a sub-command per task."""

from __future__ import annotations

import sys

import typer

from motorlab.cli import (
    analyze,
    demo,
    design,
    devices,
    export,
    inspect,
    power,
    protocol,
    report,
    run,
    simulate,
)

app = typer.Typer(
    name="motorlab",
    help="Human motor-learning experiments on haptic devices: protocol, session, analysis, report.",
    no_args_is_help=True,
    # Local variables can hold participant data: never print them in a traceback.
    pretty_exceptions_show_locals=False,
    add_completion=False,
)
app.add_typer(protocol.app, name="protocol")
app.add_typer(design.app, name="design")
app.command("simulate")(simulate.simulate)
app.command("inspect")(inspect.inspect)
app.command("run")(run.run)
app.command("devices")(devices.devices)
app.command("analyze")(analyze.analyze)
app.command("report")(report.report)
app.command("demo")(demo.demo)
app.command("power")(power.power)
app.command("export")(export.export)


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
