"""`motorlab demo`: simulate a small study, analyse it and write both reports."""

from __future__ import annotations

from pathlib import Path

import typer


def demo(
    out: Path = typer.Option(
        Path("motorlab-demo"), "--out", "-o", metavar="FOLDER", help="Folder to create."
    ),
    force: bool = typer.Option(False, "--force", help="Replace the folder if it is not empty."),
    seed: int = typer.Option(0, "--seed", metavar="N", help="Seed for schedules and participants."),
    participants: int = typer.Option(4, "--participants", metavar="N", hidden=True),
    blocks: int = typer.Option(3, "--blocks", metavar="N", hidden=True),
    seating: list[str] = typer.Option(None, "--seating", metavar="ID", hidden=True),
    jobs: int | None = typer.Option(None, "--jobs", "-j", metavar="N", hidden=True),
) -> None:
    """Simulate 4 participants in seatings S1 and S5 of the shipped protocol, analyse, report."""
    from motorlab.pipeline import run_demo

    typer.echo(f"simulating, analysing and reporting into {out} ...")
    result = run_demo(
        out,
        participants=participants,
        seatings=seating or ("S1", "S5"),
        blocks=blocks,
        seed=seed,
        force=force,
        jobs=jobs,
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
