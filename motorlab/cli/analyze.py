"""`motorlab analyze`: the batch analysis of a study folder."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import check_seed, flag_names, progress_bar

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
    "cv_blocks": "--cv-blocks",
    "lrt_boot": "--lrt-boot",
    "diagnose": "--diagnose",
}


def analyze(
    study: Path = typer.Argument(..., metavar="FOLDER", help="Study folder.", show_default=False),
    out: Path = typer.Option(
        ..., "--out", "-o", metavar="FOLDER", help="Results folder (created)."
    ),
    estimator: str | None = typer.Option(
        None,
        "--estimator",
        metavar="LIST",
        help="Resonance: frequency trackers, comma separated (default spectrogram,hilbert).",
    ),
    jobs: int | None = typer.Option(
        None,
        "--jobs",
        "-j",
        metavar="N",
        help="Worker processes (default: one per core; at most 4 per core; never more than "
        "the study's sessions).",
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
    reference: str | None = typer.Option(
        None,
        "--reference",
        metavar="NAME",
        help="Resonance: steady-state reference, fd (default), fn, position_peak, impedance_peak.",
    ),
    bootstrap: int | None = typer.Option(
        None,
        "--bootstrap",
        metavar="N",
        help="Bootstrap resamples per fit (default 1000; reaching studies 200; at most 10000).",
    ),
    seed: int | None = typer.Option(
        None, "--seed", metavar="N", help="Seed of the bootstrap (default 0; 0 <= N < 2**63)."
    ),
    follow_links: bool = typer.Option(
        False,
        "--follow-links",
        help="Read manifests and trial files reached through symbolic links that leave the "
        "study folder (by default they are listed in problems.csv and not read).",
    ),
    block_trials: int | None = typer.Option(
        None,
        "--block-trials",
        metavar="N",
        help="Reaching: trials per block of blocks.csv (default: the number of targets).",
    ),
    onset_speed: float | None = typer.Option(
        None,
        "--onset-speed",
        metavar="M_S",
        help="Reaching: movement onset speed, m/s (default 0.02).",
    ),
    gain: str | None = typer.Option(
        None,
        "--gain",
        metavar="fit|fixed",
        help="Reaching: the state-space fits' output gain, fit (default; with the direction "
        "errors of the trials with an error) or fixed at 1.",
    ),
    cv_blocks: int | None = typer.Option(
        None,
        "--cv-blocks",
        metavar="N",
        help="Reaching: compare one state with two by cross-validation over N blocks of "
        "measured trials too (default 0: BIC only; each block refits every model).",
    ),
    lrt_boot: int | None = typer.Option(
        None,
        "--lrt-boot",
        metavar="N",
        help="Reaching: EM's parametric-bootstrap likelihood-ratio test of two states against "
        "one with N simulated data sets (default 0: not run; each refits both models).",
    ),
    diagnose: int | None = typer.Option(
        None,
        "--diagnose",
        metavar="N",
        help="Reaching: refit N data sets simulated from every state-space fit to flag the "
        "parameters the design cannot pin (default 0: the design rule alone; each refits).",
    ),
    force: bool = typer.Option(
        False, "--force", help="Replace the files of a non-empty --out folder."
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", hidden=True, help="Deprecated spelling of --force."
    ),
) -> None:
    """Track, fit and test every trial of a study; write tidy CSV tables to --out.

    The study's task is the one its manifests name (docs/analysis.md, docs/reaching.md); an
    option of another task is refused.
    """
    from motorlab.analysis.results import check_results_folder
    from motorlab.analysis.study import study_task
    from motorlab.errors import DataExistsError, UsageError
    from motorlab.tasks.registry import DEFAULT_TASK, task_named

    force = force or overwrite
    check_seed(seed)
    given = {
        "estimators": None if estimator is None else tuple(estimator.split(",")),
        "reference": reference,
        "bootstrap": bootstrap,
        "seed": seed,
        "block_trials": block_trials,
        "onset_speed_m_s": onset_speed,
        "gain": gain,
        "cv_blocks": cv_blocks,
        "lrt_boot": lrt_boot,
        "diagnose": diagnose,
    }
    with flag_names(FLAGS):
        name = study_task(study, follow_links=follow_links, default_task=DEFAULT_TASK)
        task = task_named(name, what=f"{study}: manifests")
        options = task.make_analysis_options(given, FLAGS)
        try:
            check_results_folder(out, force=force)
        except DataExistsError as exc:
            raise UsageError(str(exc).replace("force=True", "--force")) from None
        with progress_bar() as progress:
            results = task.analyze_study(
                study,
                options=options,
                jobs=jobs,
                executor=executor,
                scheduler=scheduler,
                progress=progress,
                follow_links=follow_links,
            )
        task.write_results(results, out, force=force)
    typer.echo(results.summary())
    if len(results.problems):
        typer.echo(f"{len(results.problems)} problems listed in {Path(out) / 'problems.csv'}")
    typer.echo(f"results: {out}")
