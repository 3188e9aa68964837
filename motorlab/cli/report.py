"""`motorlab report`: turn an analysis results folder into HTML and/or PDF reports."""

from __future__ import annotations

from pathlib import Path

import typer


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
        help="Study folder, for the example catch trials and data quality "
        "(default: the one analysis.json names).",
    ),
    protocol: Path | None = typer.Option(
        None,
        "--protocol",
        metavar="FILE",
        help="Protocol file (default: the one attached to the trial files).",
    ),
) -> None:
    """Write a self-contained HTML report and/or a PDF report of an analysed study."""
    from motorlab.pipeline import check_outputs, write_report

    check_outputs(output)
    for path in write_report(results, output, study=study, protocol=protocol):
        typer.echo(f"wrote {path}")
