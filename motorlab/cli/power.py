"""`motorlab power`: simulation-based power and sample size for one seating."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import flag_names, progress_bar

#: Library parameter -> the flag that sets it (library errors name the parameter).
FLAGS = {
    "participants": "--participants",
    "effect": "--effect",
    "metric": "--metric",
    "estimator": "--estimator",
    "alpha": "--alpha",
    "correction": "--correction",
    "n_sims": "--sims",
    "seed": "--seed",
    "executor": "--executor",
    "jobs": "--jobs",
    "fits": "--calibrate",
    "path": "--calibrate",
}


def power(
    protocol: Path = typer.Argument(..., help="Protocol YAML file.", show_default=False),
    seating: str = typer.Option(..., "--seating", help="Seating id.", show_default=False),
    metric: str = typer.Option("tau", "--metric", help="tau or linf."),
    participants: str = typer.Option(
        "5:20", "--participants", help="Participant counts: N, A:B, A:B:STEP or N,M,..."
    ),
    sims: int = typer.Option(1000, "--sims", help="Simulated seatings per participant count."),
    effect: str = typer.Option(
        "model", "--effect", help="none, model, law:ALPHA or means:NAME=V,... (see docs/power.md)."
    ),
    alpha: float = typer.Option(0.05, "--alpha", help="Significance level."),
    estimator: str = typer.Option("hilbert", "--estimator", help="hilbert or spectrogram."),
    correction: str = typer.Option(
        "none", "--correction", help="Omnibus p: none (as the source) or gg (Greenhouse-Geisser)."
    ),
    seed: int = typer.Option(0, "--seed", help="Seed; the same seed gives the same table."),
    executor: str = typer.Option("local", "--executor", help="local (process pool) or dask."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="dask scheduler address (default: a LocalCluster)."
    ),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Worker processes."),
    calibrate: Path | None = typer.Option(
        None, "--calibrate", help="A study's fits.csv to estimate the noise spreads from."
    ),
    out: Path | None = typer.Option(None, "--out", "-o", help="CSV file to write."),
    plot: Path | None = typer.Option(None, "--plot", help="PNG file for the power curve."),
) -> None:
    """Power of the omnibus test and of each pairwise comparison, per participant count."""
    import time

    from motorlab.planning.calibrate import calibrate_from_file
    from motorlab.planning.power import (
        parse_effect,
        parse_participants,
        plot_power,
        power_table,
        seating_design,
    )
    from motorlab.protocol import load_protocol

    with flag_names(FLAGS):
        counts = parse_participants(participants)
        proto = load_protocol(protocol)
        params = None
        if calibrate is not None:
            params, summary = calibrate_from_file(calibrate, proto, seating, estimator=estimator)
            typer.echo(
                "calibrated from "
                + str(calibrate)
                + ": "
                + ", ".join(f"{k} {v:.3g}" for k, v in summary.items()),
                err=True,
            )
        design = seating_design(
            proto,
            seating,
            metric=metric,
            effect=parse_effect(effect),
            params=params,
            estimator=estimator,
            alpha=alpha,
            correction=correction,
        )
        started = time.perf_counter()
        with progress_bar() as progress:
            table = power_table(
                design,
                counts,
                n_sims=sims,
                seed=seed,
                executor=executor,
                jobs=jobs,
                scheduler=scheduler,
                progress=progress,
            )
    wall = time.perf_counter() - started
    if out is not None:
        table.to_csv(out, index=False)
    if plot is not None:
        plot_power(
            table,
            plot,
            alpha=alpha,
            title=f"{proto.name} {seating}: {metric}, effect {design.effect}",
        )
    shown = table[["participants", "power", "ci_low", "ci_high"]]
    typer.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    typer.echo(
        f"{sims} simulated seatings x {len(counts)} participant counts in {wall:.1f} s"
        + (f"; wrote {out}" if out is not None else "")
        + (f", {plot}" if plot is not None else ""),
        err=True,
    )
