"""`motorlab inspect FILE`: summarise one trial file (participant, ticks, events, loop timing)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import typer


@runtime_checkable
class RecordsTrials(Protocol):
    """A task whose trial files the commands recognise: its sample layout and inspect lines."""

    name: str
    session_word: str

    @property
    def sample_layout(self) -> Any: ...

    def describe_trial(self, record) -> list[str]: ...


def task_for_schema(schema_name: str):
    """The installed task whose trials hold samples of ``schema_name`` (None: none does).

    A file's sample schema is what tells its task; the tasks declare theirs
    (``Task.sample_layout``), and the registry lists them.
    """
    from motorlab.tasks.registry import get_task, installed

    for name in installed():
        task = get_task(name)
        if isinstance(task, RecordsTrials) and task.sample_layout.schema_name == schema_name:
            return task
    return None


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

    typer.echo(summarize_trial(path, salvage=salvage, find_task=task_for_schema).to_text())
