"""`motorlab monitor`: the study dashboard in the browser (read-only)."""

from __future__ import annotations

import time
from pathlib import Path

import typer


def monitor(
    study: Path = typer.Argument(..., metavar="STUDY", help="Study folder.", show_default=False),
    port: int = typer.Option(
        8766, "--port", metavar="P", help="Port on 127.0.0.1 (0: any free one)."
    ),
) -> None:
    """Serve a study's dashboard on 127.0.0.1: every participant and session with its status,
    trials and problems, and each trial's traces, updated as the files change (docs/console.md).
    Ctrl-C stops it."""
    from motorlab.console.study import open_study_dashboard
    from motorlab.errors import MotorlabError
    from motorlab.tasks.registry import task_named

    def task_of(manifest: dict):
        name = manifest.get("task")
        try:
            return task_named(name if isinstance(name, str) else None, what="manifest task")
        except MotorlabError as exc:
            raise ValueError(str(exc)) from None

    _, server = open_study_dashboard(study, task_of, port=port)
    with server:
        typer.echo(f"study dashboard: {server.url} (read-only; Ctrl-C stops it)")
        try:
            while server.thread.is_alive():
                time.sleep(0.2)
        except KeyboardInterrupt:
            typer.echo("dashboard stopped")
