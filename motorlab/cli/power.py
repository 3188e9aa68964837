"""`motorlab power`: simulation-based power and sample size for one seating."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import (
    check_output_file,
    check_seed,
    flag_names,
    progress_bar,
    signals_interrupt,
)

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
    "precision": "--precision",
    "scheduler": "--scheduler",
    "connect_timeout_s": "--scheduler-timeout",
    "fits": "--calibrate",
    "path": "--calibrate",
}


def power(
    protocol: Path = typer.Argument(
        ..., metavar="FILE", help="Protocol YAML file.", show_default=False
    ),
    seating: str = typer.Option(
        ..., "--seating", metavar="ID", help="Seating id.", show_default=False
    ),
    metric: str = typer.Option("tau", "--metric", metavar="NAME", help="tau or linf."),
    participants: str = typer.Option(
        "5:20",
        "--participants",
        metavar="COUNTS",
        help="Participant counts: N, A:B, A:B:STEP or N,M,...",
    ),
    sims: int = typer.Option(
        1000,
        "--sims",
        metavar="N",
        help="Most simulated seatings per participant count (a row stops at --precision).",
    ),
    precision: float | None = typer.Option(
        None,
        "--precision",
        metavar="H",
        help="Stop a row once its power's 95 % interval is +-H or narrower "
        "(default 0.031, as 1,000 seatings at power 0.5; 0: always --sims).",
    ),
    effect: str = typer.Option(
        "model",
        "--effect",
        metavar="EFFECT",
        help="none, model, law:ALPHA or means:NAME=V,... (see docs/power.md).",
    ),
    alpha: float = typer.Option(0.05, "--alpha", metavar="P", help="Significance level."),
    estimator: str = typer.Option(
        "hilbert", "--estimator", metavar="NAME", help="hilbert or spectrogram."
    ),
    correction: str = typer.Option(
        "none",
        "--correction",
        metavar="NAME",
        help="Omnibus p: none (as the source) or gg (Greenhouse-Geisser).",
    ),
    seed: int = typer.Option(
        0,
        "--seed",
        metavar="N",
        help="Seed; the same seed gives the same table (0 <= N < 2**63).",
    ),
    executor: str = typer.Option(
        "local", "--executor", metavar="NAME", help="local (process pool) or dask."
    ),
    jobs: int | None = typer.Option(
        None,
        "--jobs",
        "-j",
        metavar="N",
        help="Worker processes (default: one per core; at most 4 per core).",
    ),
    scheduler: str | None = typer.Option(
        None,
        "--scheduler",
        metavar="ADDRESS",
        help="dask scheduler address (default: a LocalCluster).",
    ),
    # Hidden: how long to keep trying an unreachable --scheduler (its test need not wait 20 s).
    scheduler_timeout: float = typer.Option(20.0, "--scheduler-timeout", metavar="S", hidden=True),
    calibrate: Path | None = typer.Option(
        None,
        "--calibrate",
        metavar="FILE",
        help="A study's fits.csv to estimate the noise spreads from.",
    ),
    out: Path | None = typer.Option(None, "--out", "-o", metavar="FILE", help="CSV file to write."),
    plot: Path | None = typer.Option(
        None, "--plot", metavar="FILE", help="PNG file for the power curve."
    ),
) -> None:
    """Power of the omnibus test and of each pairwise comparison, per participant count."""
    import time

    from motorlab.planning.power import (
        DEFAULT_PRECISION,
        PowerInterrupted,
        parse_effect,
        parse_participants,
        power_table,
        seating_design,
    )
    from motorlab.protocol import load_protocol

    check_seed(seed)
    if out is not None:  # checked before the simulations, not after them
        check_output_file(out, "-o/--out")
    if plot is not None:
        check_output_file(plot, "--plot")
    with flag_names(FLAGS):
        counts = parse_participants(participants)
        if precision is None:
            precision = DEFAULT_PRECISION
        proto = load_protocol(protocol)
        params = None
        if calibrate is not None:
            params, summary = _calibrate(calibrate, proto, seating, estimator)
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
        _check_effect(design, effect)
        started = time.perf_counter()
        try:
            with signals_interrupt() as stopped, progress_bar() as progress:
                table = power_table(
                    design,
                    counts,
                    n_sims=sims,
                    precision=precision,
                    seed=seed,
                    executor=executor,
                    jobs=jobs,
                    scheduler=scheduler,
                    scheduler_timeout_s=scheduler_timeout,
                    progress=progress,
                )
        except PowerInterrupted as stop:
            rows = stop.table
            if not len(rows):
                typer.echo(
                    "interrupted before the first seatings were gathered; nothing written",
                    err=True,
                )
                raise typer.Exit(stopped.exit_code) from None
            _write(rows, out, plot, proto, seating, metric, design, alpha)
            n_partial = int(rows["partial"].sum()) if len(rows) else 0
            where = f" to {out}" if out is not None else ""
            typer.echo(
                f"interrupted: wrote the {len(rows) - n_partial} finished rows and {n_partial} "
                f"partial ones (column partial = True){where}",
                err=True,
            )
            raise typer.Exit(stopped.exit_code) from None
    wall = time.perf_counter() - started
    _write(table, out, plot, proto, seating, metric, design, alpha)
    typer.echo(
        f"{int(table['sims'].sum())} simulated seatings over {len(counts)} participant counts "
        f"in {wall:.1f} s"
        + (f"; wrote {out}" if out is not None else "")
        + (f", {plot}" if plot is not None else ""),
        err=True,
    )


def _calibrate(path: Path, proto, seating: str, estimator: str):
    """:func:`~motorlab.planning.calibrate.calibrate_from_file`, a file that is no CSV table
    (binary, not UTF-8, malformed, empty) refused in one line naming it."""
    import pandas as pd

    from motorlab.errors import UsageError
    from motorlab.planning.calibrate import calibrate_from_file

    try:
        return calibrate_from_file(path, proto, seating, estimator=estimator)
    except (UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        if isinstance(exc, UnicodeDecodeError):
            raise UsageError(f"--calibrate: {path}: not UTF-8 text (byte {exc.start})") from None
        why = " ".join(str(exc).split())
        raise UsageError(f"--calibrate: {path}: expected a fits.csv table ({why})") from None


def _check_effect(design, effect: str) -> None:
    """Refuse, before any simulation, an effect whose population tau cannot be computed (an
    ``law:ALPHA`` so large that a level's tau overflows, or underflows to 0)."""
    import math

    from motorlab.errors import UsageError

    for system in design.systems:
        try:
            tau = design.params.tau_median_per_s(system)
        except OverflowError:
            tau = math.inf
        if not (math.isfinite(tau) and tau > 0):
            raise UsageError(
                f"--effect: {effect!r} gives level {system.label} a median tau of {tau:g} 1/s; "
                "expected a finite positive rate (choose an ALPHA nearer 0)"
            )


def _write(table, out, plot, proto, seating, metric, design, alpha) -> None:
    """Print the table, write the CSV and the plot (what exists of them); missing folders
    are made, as ``motorlab report`` makes them."""
    from motorlab.planning.power import plot_power

    for path in (out, plot):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    if out is not None:
        table.to_csv(out, index=False)
    if plot is not None and len(table):
        plot_power(
            table,
            plot,
            alpha=alpha,
            title=f"{proto.name} {seating}: {metric}, effect {design.effect}",
        )
    shown = table[["participants", "power", "ci_low", "ci_high", "sims"]]
    typer.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
