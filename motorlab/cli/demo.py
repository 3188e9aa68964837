"""`motorlab demo`: simulate a small study, analyse it and write both reports."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import (
    check_output_path,
    check_participant_count,
    check_seed,
    flag_names,
)

#: Library parameter -> the flag that sets it (library errors name the parameter).
FLAGS = {
    "task": "--task",
    "participants": "--participants",
    "seatings": "--seating",
    "blocks": "--blocks",
    "bootstrap": "--bootstrap",
    "jobs": "--jobs",
}


def demo(
    out: Path = typer.Option(
        Path("motorlab-demo"), "--out", "-o", metavar="FOLDER", help="Folder to create."
    ),
    task: str = typer.Option(
        "resonance",
        "--task",
        metavar="NAME",
        help="An installed task (motorlab demo runs its shipped protocol on a small simulated "
        "study; the default is resonance).",
    ),
    force: bool = typer.Option(False, "--force", help="Replace the folder if it is not empty."),
    seed: int = typer.Option(
        0, "--seed", metavar="N", help="Seed for schedules and participants (0 <= N < 2**63)."
    ),
    participants: int | None = typer.Option(None, "--participants", metavar="N", hidden=True),
    blocks: int | None = typer.Option(None, "--blocks", metavar="N", hidden=True),
    seating: list[str] = typer.Option(None, "--seating", metavar="ID", hidden=True),
    protocol: Path | None = typer.Option(None, "--protocol", metavar="FILE", hidden=True),
    bootstrap: int | None = typer.Option(None, "--bootstrap", metavar="N", hidden=True),
    jobs: int | None = typer.Option(None, "--jobs", "-j", metavar="N", hidden=True),
) -> None:
    """Simulate a small study, analyse it and write an HTML and a PDF report."""
    from motorlab.limits import OUTPUT_DEPTH_BYTES
    from motorlab.pipeline import run_demo

    check_participant_count(participants, "--participants")
    check_seed(seed)
    # The study, the results and the reports go below --out: a study's depth and one more.
    check_output_path(out, "--out", below_bytes=2 * OUTPUT_DEPTH_BYTES)
    with flag_names(FLAGS):
        result = run_demo(
            out,
            task=task,
            participants=participants,
            seatings=seating or None,
            blocks=blocks,
            protocol=protocol,
            seed=seed,
            bootstrap=bootstrap,
            force=force,
            jobs=jobs,
            on_start=lambda: typer.echo(f"simulating, analysing and reporting into {out} ..."),
        )
    total = result.simulate_s + result.analyze_s + result.report_s
    typer.echo(
        f"simulated in {result.simulate_s:.1f} s, analysed in {result.analyze_s:.1f} s, "
        f"reported in {result.report_s:.1f} s ({total:.0f} s in all)"
    )
    typer.echo(f"study:   {result.study}")
    typer.echo(f"results: {result.results}")
    typer.echo(f"HTML report: {result.html}")
    typer.echo(f"PDF report:  {result.pdf}")
