"""`motorlab simulate`: run a whole study with simulated participants."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import progress_bar


def simulate(
    protocol: Path = typer.Argument(..., help="Protocol YAML file.", show_default=False),
    participants: int = typer.Option(..., "--participants", "-n", help="Simulated participants."),
    out: Path = typer.Option(..., "--out", "-o", help="Study folder to create."),
    seating: list[str] = typer.Option(None, "--seating", help="Seating id (repeat; default all)."),
    model: str = typer.Option("phenomenological", "--model", help="phenomenological or adaptive."),
    seed: int = typer.Option(0, "--seed", help="Seed for schedules and participants."),
    blocks: int | None = typer.Option(
        None, "--blocks", help="Catch blocks per session (default: the protocol's)."
    ),
    params: Path | None = typer.Option(
        None,
        "--params",
        help="YAML file of participant-model parameters (default: the model's defaults).",
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", help="Worker processes (default: one per core)."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Complete an interrupted simulation (complete sessions are kept)."
    ),
) -> None:
    """Simulate every session of the protocol for N participants, writing a real study folder."""
    import time

    from motorlab.session.signals import Interrupted
    from motorlab.session.simulate import simulate_study

    model_params = None
    if params is not None:
        from motorlab.devices.params import load_model_params

        model_params = load_model_params(params, model)

    started = time.perf_counter()
    try:
        with progress_bar() as update:

            def progress(result, done, total):
                update("simulating sessions", done, total)

            results = simulate_study(
                protocol,
                out,
                participants=participants,
                seatings=seating or None,
                model=model,
                seed=seed,
                blocks=blocks,
                jobs=jobs,
                params=model_params,
                resume=resume,
                progress=progress,
            )
    except Interrupted as exc:
        typer.echo(f"simulate {exc}; finish with the same command and --resume", err=True)
        raise typer.Exit(130) from None
    wall = time.perf_counter() - started
    trials = sum(r.trials for r in results)
    simulated = sum(r.simulated_s for r in results)
    kept = sum(r.status == "skipped" for r in results)
    typer.echo(
        f"wrote {len(results) - kept} sessions, {trials} trials ({simulated / 60:.1f} min of "
        f"data) to {out} in {wall:.1f} s ({simulated / max(wall, 1e-9):.0f}x real time)"
        + (f"; {kept} sessions already complete were kept" if kept else "")
    )
    if model == "phenomenological":
        typer.echo(f"truth: {Path(out) / 'truth.csv'}")
