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
    "block_trials": "--block-trials",
    "onset_speed_m_s": "--onset-speed",
    "gain": "--gain",
}


def analyze(
    study: Path = typer.Argument(..., metavar="FOLDER", help="Study folder.", show_default=False),
    out: Path = typer.Option(
        ..., "--out", "-o", metavar="FOLDER", help="Results folder (created)."
    ),
    estimator: str = typer.Option(
        "spectrogram,hilbert",
        "--estimator",
        metavar="LIST",
        help="Frequency trackers, comma separated.",
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", metavar="N", help="Worker processes (default: one per core)."
    ),
    executor: str = typer.Option(
        "local", "--executor", metavar="NAME", help="local (process pool) or dask."
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        metavar="ADDRESS",
        help="dask scheduler address (default: a LocalCluster).",
    ),
    reference: str = typer.Option(
        "fd",
        "--reference",
        metavar="NAME",
        help="Steady-state reference: fd, fn, position_peak, impedance_peak.",
    ),
    bootstrap: int | None = typer.Option(
        None,
        "--bootstrap",
        metavar="N",
        help="Bootstrap resamples per fit (default 1000; reaching studies 200).",
    ),
    seed: int = typer.Option(0, "--seed", metavar="N", help="Seed of the bootstrap."),
    follow_links: bool = typer.Option(
        False,
        "--follow-links",
        help="Read trial files reached through symbolic links that leave the study folder "
        "(by default they are listed in problems.csv and not read).",
    ),
    block_trials: int | None = typer.Option(
        None,
        "--block-trials",
        metavar="N",
        help="Reaching: trials per block of blocks.csv (default: the number of targets).",
    ),
    onset_speed: float = typer.Option(
        0.02, "--onset-speed", metavar="M_S", help="Reaching: movement onset speed, m/s."
    ),
    gain: str = typer.Option(
        "fit",
        "--gain",
        metavar="fit|fixed",
        help="Reaching: the state-space fits' output gain, fit (with the direction errors of "
        "the trials with an error) or fixed at 1.",
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", help="Reaching: replace the files of a non-empty --out folder."
    ),
) -> None:
    """Track, fit and test every catch trial of a study; write tidy CSV tables to --out.

    A reaching study (manifests motorlab-reach-session/1) gets per-trial measures, state-space
    fits, curves, blocks and an RM-ANOVA over phases instead (docs/reaching.md).
    """
    from motorlab.tasks.reaching.batch import study_task

    with flag_names(FLAGS):
        if study_task(study) == "reaching":
            _analyze_reaching(study, out, jobs, bootstrap, seed, block_trials, onset_speed,
                              gain, overwrite)  # fmt: skip
            return
    from motorlab.analysis.batch import AnalysisOptions, analyze_study, write_results

    with flag_names(FLAGS):
        options = AnalysisOptions(
            estimators=tuple(estimator.split(",")),
            reference=reference,
            bootstrap=1000 if bootstrap is None else bootstrap,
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


def _analyze_reaching(
    study, out, jobs, bootstrap, seed, block_trials, onset_speed, gain, overwrite
):
    """The reaching branch (motorlab.tasks.reaching.batch)."""
    from motorlab.errors import DataExistsError, UsageError
    from motorlab.tasks.reaching.batch import (
        ReachingOptions,
        analyze_reaching_study,
        write_reaching_results,
    )

    if gain not in ("fit", "fixed"):
        raise UsageError(f"--gain: expected fit or fixed, found {gain!r}")
    options = ReachingOptions(
        bootstrap=200 if bootstrap is None else bootstrap,
        block_trials=block_trials,
        seed=seed,
        onset_speed_m_s=onset_speed,
        gain="fit" if gain == "fit" else None,
    )
    if Path(out).is_dir() and any(Path(out).iterdir()) and not overwrite:
        raise UsageError(f"--out {out}: exists and is not empty; --overwrite replaces its files")
    with progress_bar() as progress:
        results = analyze_reaching_study(study, options=options, jobs=jobs, progress=progress)
    try:
        write_reaching_results(results, out, overwrite=overwrite)
    except DataExistsError as exc:
        raise UsageError(str(exc).replace("overwrite=True", "--overwrite")) from None
    rec = results.record
    n_fits = len(results.fits)
    typer.echo(
        f"analysed {len(results.trials)} reaching trials of {len(rec['participants'])} "
        f"participants; {n_fits} fits, {len(results.anova)} omnibus tests"
    )
    if rec["problems"]:
        typer.echo(f"{rec['problems']} problems listed in {Path(out) / 'problems.csv'}")
    typer.echo(f"results: {out}")
