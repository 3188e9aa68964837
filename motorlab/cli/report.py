"""`motorlab report`: turn an analysis results folder into HTML and/or PDF reports."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import check_output_file, flag_names


def report(
    results: Path = typer.Argument(
        ...,
        metavar="FOLDER",
        help="Results folder written by 'motorlab analyze'.",
        show_default=False,
    ),
    output: list[Path] = typer.Option(
        ...,
        "--output",
        "-o",
        metavar="FILE",
        help="Report file, .html or .pdf (repeat for both).",
        show_default=False,
    ),
    study: Path | None = typer.Option(
        None,
        "--study",
        metavar="FOLDER",
        help="Study folder, for the example catch trials and data quality, or a reaching "
        "study's hand paths (default: the one analysis.json names).",
    ),
    protocol: Path | None = typer.Option(
        None,
        "--protocol",
        metavar="FILE",
        help="Protocol file (default: the one attached to the trial files).",
    ),
    example: str | None = typer.Option(
        None,
        "--example",
        metavar="PARTICIPANT:SEATING:RUN",
        help="The example catch trial of that seating (default: the one closest to the "
        "group's median tau).",
    ),
) -> None:
    """Write a self-contained HTML report and/or a PDF report of an analysed study."""
    from motorlab.pipeline import write_report

    for path in output:  # a FIFO there would block the writer after all the work
        check_output_file(path, "-o/--output")
    with flag_names({"outputs": "-o/--output", "example": "--example"}):
        # The results folder's task writes it, and checks --example as its report takes it.
        done = write_report(results, output, study=study, protocol=protocol, example=example)
    for path in done.paths:
        typer.echo(f"{'replaced' if path in done.replaced else 'wrote'} {path}")
    for line in done.missing:
        typer.echo(f"left out: {line}", err=True)
