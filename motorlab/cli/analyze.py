"""`motorlab analyze`: the batch analysis of a study folder."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import flag_names, progress_bar

#: Library parameter -> the flag that sets it (library errors name the parameter).
FLAGS = {
    "estimators": "--estimator",
    "reference": "--reference",
    "bootstrap": "--bootstrap",
    "seed": "--seed",
    "jobs": "--jobs",
    "executor": "--executor",
    "scheduler": "--scheduler",
    "out": "--out",
}


def analyze(
    study: Path = typer.Argument(..., help="Study folder.", show_default=False),
    out: Path = typer.Option(..., "--out", "-o", help="Results folder (created)."),
    estimator: str = typer.Option(
        "spectrogram,hilbert", "--estimator", help="Frequency trackers, comma separated."
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", help="Worker processes (default: one per core)."
    ),
    executor: str = typer.Option("local", "--executor", help="local (process pool) or dask."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="dask scheduler address (default: a LocalCluster)."
    ),
    reference: str = typer.Option(
        "fd", "--reference", help="Steady-state reference: fd, fn, position_peak, impedance_peak."
    ),
    bootstrap: int = typer.Option(1000, "--bootstrap", help="Bootstrap resamples per fit."),
    seed: int = typer.Option(0, "--seed", help="Seed of the bootstrap."),
    follow_links: bool = typer.Option(
        False,
        "--follow-links",
        help="Read trial files reached through symbolic links that leave the study folder "
        "(by default they are listed in problems.csv and not read).",
    ),
) -> None:
    """Track, fit and test every catch trial of a study; write tidy CSV tables to --out."""
    from motorlab.analysis.batch import AnalysisOptions, analyze_study, write_results

    with flag_names(FLAGS):
        options = AnalysisOptions(
            estimators=tuple(estimator.split(",")),
            reference=reference,
            bootstrap=bootstrap,
            seed=seed,
        )
        with progress_bar() as progress:
            results = analyze_study(
                study,
                options=options,
                jobs=jobs,
                executor=executor,
                scheduler=scheduler,
                progress=progress,
                follow_links=follow_links,
            )
        write_results(results, out)
    counts = results.record.counts
    wall = results.record.timings_s["total_s"]
    typer.echo(
        f"analysed {counts['catch_trials_analysed']} of {counts['catch_trials']} catch trials "
        f"and {counts['learning_trials'] + counts['washout_trials']} learning/wash-out trials "
        f"of {counts['participants']} participants in {wall:.1f} s; "
        f"{counts['fits']} fits, {len(results.anova)} omnibus tests"
    )
    if counts["problems"]:
        typer.echo(f"{counts['problems']} problems listed in {Path(out) / 'problems.csv'}")
    typer.echo(f"results: {out}")
