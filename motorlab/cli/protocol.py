"""`motorlab protocol ...`: validate, show, schedule and plot a protocol."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import TYPER_STYLE, Command, check_output_file

app = typer.Typer(**TYPER_STYLE, help="Check and inspect an experiment protocol.")

FILE = typer.Argument(..., metavar="FILE", help="Protocol YAML file.", show_default=False)


@app.command(cls=Command)
def validate(path: Path = FILE) -> None:
    """Check a protocol file; print one line per problem-free file, exit 2 on the first error."""
    from motorlab.tasks import load_protocol, task_of

    protocol = load_protocol(path)
    summary = task_of(protocol).protocol_summary(protocol)
    typer.echo(f"{path}: ok — {summary}, sha256 {protocol.sha256[:12]}")


@app.command(cls=Command)
def show(
    path: Path = FILE,
    seating: str | None = typer.Option(
        None, "--seating", metavar="ID", help="Only this seating's levels."
    ),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """List the systems with m, b, k, G and their derived frequencies and gains.

    For a reaching protocol: targets, timing, and the phases with their trials,
    perturbations and catch trials.
    """
    from motorlab.tasks import load_protocol, task_of

    protocol = load_protocol(path)
    typer.echo(task_of(protocol).show_protocol(protocol, seating=seating, as_json=as_json))


@app.command(cls=Command)
def schedule(
    path: Path = FILE,
    participant: str = typer.Option(
        ..., "--participant", metavar="ID", help="Participant id, e.g. P01."
    ),
    seating: str | None = typer.Option(
        None, "--seating", metavar="ID", help="Seating id (resonance protocols)."
    ),
    seed: int = typer.Option(
        0,
        "--seed",
        metavar="N",
        help="User seed combined with the protocol's seed (0 <= N < 2**63).",
    ),
    as_json: bool = typer.Option(False, "--json", help="Print the full plan as JSON."),
) -> None:
    """Print the deterministic plan of one participant's session."""
    from motorlab.cli._common import check_seed
    from motorlab.tasks import load_protocol, task_of

    check_seed(seed)
    protocol = load_protocol(path)
    task = task_of(protocol)
    typer.echo(
        task.show_schedule(protocol, participant, seating=seating, seed=seed, as_json=as_json)
    )


@app.command(cls=Command)
def bode(
    path: Path = FILE,
    seating: str | None = typer.Option(
        None, "--seating", metavar="ID", help="Seating id (resonance protocols)."
    ),
    out: Path = typer.Option(
        ..., "-o", "--out", metavar="FILE", help="Output figure (.png, .svg or .pdf)."
    ),
) -> None:
    """Magnitude Bode plots of the position and impedance TFs of a protocol's virtual systems."""
    from motorlab.tasks import load_protocol, task_of

    check_output_file(out, "-o/--out")
    protocol = load_protocol(path)
    task_of(protocol).save_bode(protocol, seating, out)
    typer.echo(f"wrote {out}")
