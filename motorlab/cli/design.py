"""`motorlab design ...`: derive equivalent systems from a nominal one."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import TYPER_STYLE, Command

app = typer.Typer(**TYPER_STYLE, help="Design virtual systems.")


@app.command(cls=Command)
def equivalent(
    source: str = typer.Option(
        ...,
        "--from",
        metavar="SYSTEM",
        help="A system: a name in --protocol, a YAML file with m, b, k, G, or inline YAML "
        "such as '{m: 0.8, b: 2.4, k: 64, G: 0.32}'.",
    ),
    keep: str = typer.Option(
        ..., "--keep", metavar="NAME", help="position or impedance: the TF to keep."
    ),
    scales: str = typer.Option(
        ..., "--scales", metavar="LIST", help="Comma-separated scale factors, e.g. 0.25,0.5,2,4."
    ),
    protocol: Path | None = typer.Option(
        None,
        "--protocol",
        metavar="FILE",
        help="Protocol to look names up in (default: the shipped one).",
    ),
) -> None:
    """Print a family of systems sharing the nominal's position or impedance TF, as YAML."""
    from motorlab.protocol.design import equivalent_family_yaml

    typer.echo(
        equivalent_family_yaml(source, keep=keep, scales=scales, protocol=protocol), nl=False
    )
