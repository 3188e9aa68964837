"""Small helpers shared by the CLI commands (no library imports here)."""

from __future__ import annotations

import re
from contextlib import contextmanager

import typer


def not_available(name: str) -> None:
    """Tell the user a command is not part of this version and exit with code 2."""
    typer.echo(f"error: 'motorlab {name}' is not available in this version", err=True)
    raise typer.Exit(2)


@contextmanager
def progress_bar():
    """A transient rich progress display; yields ``update(stage, done, total)``.

    Each distinct ``stage`` text gets its own bar, so multi-stage work (tracking, fitting,
    statistics) shows where it is.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        transient=True,
    ) as bar:
        tasks: dict[str, int] = {}

        def update(stage: str, done: int, total: int | None) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield update


@contextmanager
def flag_names(flags: dict[str, str]):
    """Re-word library errors that name a parameter so that they name its command-line flag.

    The library starts a message with the parameter's name (``n_sims: expected ...``); a
    command knows which flag sets that parameter (``{"n_sims": "--sims"}``), and the user
    reads ``--sims: expected ...``. Other errors pass unchanged.
    """
    from motorlab.errors import MotorlabError

    try:
        yield
    except MotorlabError as exc:
        text = str(exc)
        match = re.match(r"([A-Za-z_][A-Za-z0-9_]*)(?=[: ])", text)
        if match and match.group(1) in flags:
            exc.args = (flags[match.group(1)] + text[match.end() :], *exc.args[1:])
        raise
