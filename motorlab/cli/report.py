"""`motorlab report`: turn an analysis results folder into HTML and/or PDF reports."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import flag_names


def report(
    results: Path = typer.Argument(
        ..., help="Results folder written by 'motorlab analyze'.", show_default=False
    ),
    output: list[Path] = typer.Option(
        ...,
        "--output",
        "-o",
        help="Report file, .html or .pdf (repeat for both).",
        show_default=False,
    ),
    study: Path | None = typer.Option(
        None,
        "--study",
        help="Study folder, for the example catch trials and data quality "
        "(default: the one analysis.json names).",
    ),
    protocol: Path | None = typer.Option(
        None, "--protocol", help="Protocol file (default: the one attached to the trial files)."
    ),
) -> None:
    """Write a self-contained HTML report and/or a PDF report of an analysed study."""
    from motorlab.pipeline import check_outputs, write_report

    with flag_names({"outputs": "-o/--output"}):
        check_outputs(output)
        paths = write_report(results, output, study=study, protocol=protocol)
    for path in paths:
        typer.echo(f"wrote {path}")
