"""`motorlab run`: one seating of one participant, live."""

from __future__ import annotations

import os
from pathlib import Path

import typer


def run(
    protocol: Path = typer.Argument(..., help="Protocol YAML file.", show_default=False),
    participant: str = typer.Option(..., "--participant", "-p", help="Participant id."),
    seating: str = typer.Option(..., "--seating", "-s", help="Seating id."),
    device: str = typer.Option(
        ...,
        "--device",
        "-d",
        help="sim:adaptive, sim:phenomenological, mouse, udp or udp:HOST:PORT.",
    ),
    data: Path = typer.Option(Path("data"), "--data", help="Study folder."),
    seed: int = typer.Option(0, "--seed", help="Seed for the schedule and simulated participants."),
    fast: bool = typer.Option(False, "--fast", help="No real-time pacing (simulated devices)."),
    headless: bool = typer.Option(False, "--headless", help="No window (SDL_VIDEODRIVER=dummy)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted session."),
    force: bool = typer.Option(
        False, "--force", help="Replace an existing session (the old one is moved aside)."
    ),
    blocks: int | None = typer.Option(
        None, "--blocks", help="Catch blocks (default: the protocol's)."
    ),
    token: str | None = typer.Option(
        None,
        "--token",
        help="udp session token, decimal or 0x hex (default $MOTORLAB_UDP_TOKEN, else random).",
    ),
    connect_timeout: float = typer.Option(
        30.0, "--connect-timeout", help="udp: seconds to wait for the device controller."
    ),
    attended: bool | None = typer.Option(
        None,
        "--attended/--unattended",
        help="Wait for SPACE between trials (default: yes for real devices with a window).",
    ),
) -> None:
    """Run one seating live: instructions, learning with feedback, catch blocks, closing screen."""
    from motorlab.devices.registry import is_udp, parse_udp
    from motorlab.devices.udp import session_token
    from motorlab.errors import UsageError
    from motorlab.protocol import compile_schedule, load_protocol
    from motorlab.session.live import LiveOptions, check_options, run_live_session
    from motorlab.session.recorder import SessionRecorder
    from motorlab.session.signals import Interrupted

    if resume and force:
        raise UsageError("--resume and --force exclude each other; choose one")
    if headless:
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    udp = is_udp(device)
    token_value = None
    if udp:
        token_value = session_token(
            token if token is not None else os.environ.get("MOTORLAB_UDP_TOKEN")
        )
    options = LiveOptions(
        device=device,
        seed=seed,
        fast=fast,
        headless=headless,
        attended=attended,
        token=token_value,
        connect_timeout_s=connect_timeout,
    )
    check_options(options)
    proto = load_protocol(protocol)
    plan = compile_schedule(proto, participant, seating, seed=seed, blocks=blocks)
    # Claimed (locked and checked) now, written once the device answers: a failed start
    # leaves nothing behind, and the lock lasts until this process ends.
    recorder = SessionRecorder.claim(data, proto, plan, device=device, resume=resume, force=force)
    if udp:
        _, port = parse_udp(device)
        typer.echo(
            f"udp token 0x{token_value:016x}; start the controller with: python -m "
            f"motorlab.devices.udp_peer --port {port} --token 0x{token_value:016x}"
        )
    try:
        with recorder:
            outcome = run_live_session(proto, recorder, options)
    except Interrupted as exc:
        typer.echo(f"session {exc}: resume with the same command and --resume", err=True)
        raise typer.Exit(130) from None
    if outcome.status != "complete":
        typer.echo(f"session {outcome.status}: resume with the same command and --resume", err=True)
        raise typer.Exit(1)
