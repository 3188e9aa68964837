"""`motorlab export`: a study as a BIDS motion dataset, tidy CSV tables, MATLAB or NWB files."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import check_output_path, progress_bar


def export(
    study: Path = typer.Argument(..., metavar="FOLDER", help="Study folder.", show_default=False),
    to: str = typer.Option(
        ...,
        "--to",
        metavar="FORMAT",
        help="bids-motion, csv, mat or nwb (see docs/export.md).",
        show_default=False,
    ),
    out: Path = typer.Option(
        ...,
        "--out",
        "-o",
        metavar="FOLDER",
        help="Export folder (created; must be empty, or an earlier export with --force).",
        show_default=False,
    ),
    force: bool = typer.Option(
        False, "--force", help="Replace an earlier motorlab export at --out (never anything else)."
    ),
    allow_unverified: bool = typer.Option(
        False,
        "--allow-unverified",
        help="Export trials that cannot be verified against their session manifest, marked "
        "unverified, and exit 0 although files are listed.",
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", metavar="N", help="Worker processes (default: one per core)."
    ),
) -> None:
    """Export every trial of a study that its session manifest verifies.

    Damaged, changed and unverifiable trial files are listed on stderr and in the export's
    problems file; the command then exits 1 (0 with --allow-unverified).  Nothing is left
    under --out unless the export is complete.
    """
    from motorlab.cli._common import signals_interrupt
    from motorlab.errors import ExportError
    from motorlab.export import export_study
    from motorlab.limits import OUTPUT_DEPTH_BYTES
    from motorlab.tasks import registry

    check_output_path(out, "--out", below_bytes=OUTPUT_DEPTH_BYTES)
    with signals_interrupt() as stopped:
        try:
            with progress_bar() as progress:
                result = export_study(
                    study, out, to=to, views=registry.export_views(), jobs=jobs, force=force,
                    allow_unverified=allow_unverified, progress=progress,
                )  # fmt: skip
        except ExportError as exc:
            message = str(exc).replace("force=True", "--force")
            raise ExportError(message) from None
        except KeyboardInterrupt:
            typer.echo(f"export interrupted ({stopped.name or 'SIGINT'}); {out} is as it was "
                       "before", err=True)  # fmt: skip
            raise typer.Exit(stopped.exit_code) from None
    typer.echo(
        f"exported {result.trials} trials of {study} as {result.format} to {result.out} "
        f"({result.files} files)"
    )
    for problem in result.problems:
        typer.echo(f"left out {problem.file}: {problem.problem}", err=True)
    for problem in result.unverified:
        typer.echo(f"unverified {problem.file}: {problem.problem}", err=True)
    if result.problems:
        typer.echo(f"{len(result.problems)} files left out (listed above)", err=True)
    if result.unverified:
        typer.echo(f"{len(result.unverified)} trials exported unverified (listed above)", err=True)
    if not result.complete and not allow_unverified:
        raise typer.Exit(1)
