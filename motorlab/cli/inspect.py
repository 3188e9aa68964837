"""`motorlab inspect FILE`: summarise one trial file (participant, ticks, events, loop timing)."""

from __future__ import annotations

from pathlib import Path

import typer


def inspect(
    path: Path = typer.Argument(
        ..., metavar="FILE", help="Trial file (.mcap).", show_default=False
    ),
    salvage: bool = typer.Option(
        False, "--salvage", help="Summarise the intact part of a damaged file."
    ),
) -> None:
    """Print a summary of one trial file; a damaged file is an error (exit code 2)."""
    from motorlab.recording import summarize_trial
    from motorlab.tasks.registry import task_for_schema

    typer.echo(summarize_trial(path, salvage=salvage, find_task=task_for_schema).to_text())
