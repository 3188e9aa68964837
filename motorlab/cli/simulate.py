"""`motorlab simulate`: run a whole study with simulated participants."""

from __future__ import annotations

from pathlib import Path

import typer

from motorlab.cli._common import (
    check_output_path,
    check_participant_count,
    check_seed,
    progress_bar,
)


def simulate(
    protocol: Path = typer.Argument(
        ..., metavar="FILE", help="Protocol YAML file.", show_default=False
    ),
    participants: int = typer.Option(
        ..., "--participants", "-n", metavar="N", help="Simulated participants."
    ),
    out: Path = typer.Option(..., "--out", "-o", metavar="FOLDER", help="Study folder to create."),
    seating: list[str] = typer.Option(
        None, "--seating", metavar="ID", help="Seating id (repeat; default all)."
    ),
    model: str | None = typer.Option(
        None,
        "--model",
        metavar="NAME",
        help="Simulated-participant model (resonance: phenomenological or adaptive, default "
        "phenomenological; reaching: reaching).",
    ),
    seed: int = typer.Option(
        0, "--seed", metavar="N", help="Seed for schedules and participants (0 <= N < 2**63)."
    ),
    blocks: int | None = typer.Option(
        None, "--blocks", metavar="N", help="Catch blocks per session (default: the protocol's)."
    ),
    params: Path | None = typer.Option(
        None,
        "--params",
        metavar="FILE",
        help="YAML file of participant-model parameters (default: the model's defaults).",
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", metavar="N", help="Worker processes (default: one per core)."
    ),
    resume: bool = typer.Option(
        False, "--resume", help="Complete an interrupted simulation (complete sessions are kept)."
    ),
    force: bool = typer.Option(
        False,
        "--force",
        help="Reaching: replace an existing study (old sessions are moved aside, never deleted).",
    ),
) -> None:
    """Simulate every session of the protocol for N participants, writing a real study folder."""
    import time

    from motorlab.limits import OUTPUT_DEPTH_BYTES
    from motorlab.session.signals import Interrupted
    from motorlab.tasks import load_protocol, task_of

    check_participant_count(participants, "--participants")
    check_seed(seed)
    if jobs is not None and jobs < 1:  # the words of `motorlab analyze -j 0`
        _usage(f"--jobs: expected at least 1, found {jobs}")
    check_output_path(out, "--out", below_bytes=OUTPUT_DEPTH_BYTES)
    _check_out_folder(out)
    task = task_of(load_protocol(protocol))
    task.refuse_options(
        {
            "seating": ("--seating", seating),
            "blocks": ("--blocks", blocks),
            "force": ("--force", force),
        },
        command="simulate",
    )
    if model is not None and model not in task.models:
        _usage(f"--model: a {task.name} protocol is simulated by {task.model_words}, not {model!r}")
    if resume and force:
        _usage("--resume and --force exclude each other")
    model = model or task.models[0]
    model_params = None if params is None else task.load_model_params(params, model)
    started = time.perf_counter()
    try:
        with progress_bar() as update:
            results = task.simulate_study(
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
                force=force,
                progress=lambda done, total: update(task.simulate_progress_label, done, total),
                on_plan=lambda plan: typer.echo(f"simulating {plan.describe()} into {out}"),
            )
    except Interrupted as exc:
        typer.echo(f"simulate {exc}; finish with the same command and --resume", err=True)
        raise typer.Exit(130) from None
    _say_written(results, out, time.perf_counter() - started,
                 truth=task.writes_truth(model))  # fmt: skip


def _say_written(results, out, wall: float, *, truth: bool) -> None:
    """The closing lines: what was written, how fast, and where the truth is."""
    trials = sum(r.trials for r in results)
    simulated = sum(r.simulated_s for r in results)
    kept = sum(r.status == "skipped" for r in results)
    typer.echo(
        f"wrote {len(results) - kept} sessions, {trials} trials ({simulated / 60:.1f} min of "
        f"data) to {out} in {wall:.1f} s ({simulated / max(wall, 1e-9):.0f}x real time)"
        + (f"; {kept} sessions already complete were kept" if kept else "")
    )
    if truth:
        typer.echo(f"truth: {Path(out) / 'truth.csv'}")


def _check_out_folder(out: Path) -> None:
    """Refuse an --out that is, or lies below, something other than a folder (a file, a broken
    link), before the plan is printed: making the study there would fail half way."""
    probe = out
    while True:
        try:
            there = probe.is_symlink() or probe.exists()
        except OSError:  # not for this check to say (the study's own mkdir reports it)
            return
        if there:
            if not probe.is_dir():
                where = "" if probe == out else f" (in {out})"
                _usage(
                    f"--out: {probe} exists and is not a folder{where}; simulate into a new "
                    "folder or an existing study"
                )
            return
        if probe.parent == probe:
            return
        probe = probe.parent


def _usage(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)
