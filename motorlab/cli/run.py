"""`motorlab run`: one seating of one participant, live."""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import typer


def run(
    protocol: Path = typer.Argument(
        ..., metavar="FILE", help="Protocol YAML file.", show_default=False
    ),
    participant: str = typer.Option(
        ..., "--participant", "-p", metavar="ID", help="Participant id."
    ),
    seating: str | None = typer.Option(
        None, "--seating", "-s", metavar="ID", help="Seating id (resonance protocols)."
    ),
    device: str = typer.Option(
        ...,
        "--device",
        "-d",
        metavar="DEVICE",
        help="sim:adaptive, sim:phenomenological, mouse, udp or udp:HOST:PORT, "
        "forcedimension[:INDEX], openhaptics[:NAME], haply[:ID][@URL] (see 'motorlab devices').",
    ),
    device_config: Path | None = typer.Option(
        None,
        "--device-config",
        metavar="FILE",
        help="Device configuration file (forcedimension, openhaptics, haply), e.g. "
        "devices/touch.yaml.",
    ),
    data: Path = typer.Option(Path("data"), "--data", metavar="FOLDER", help="Study folder."),
    seed: int = typer.Option(
        0,
        "--seed",
        metavar="N",
        help="Seed for the schedule and simulated participants (0 <= N < 2**63).",
    ),
    fast: bool = typer.Option(False, "--fast", help="No real-time pacing (simulated devices)."),
    headless: bool = typer.Option(False, "--headless", help="No window (SDL_VIDEODRIVER=dummy)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted session."),
    force: bool = typer.Option(
        False, "--force", help="Replace an existing session (the old one is moved aside)."
    ),
    blocks: int | None = typer.Option(
        None, "--blocks", metavar="N", help="Catch blocks (default: the protocol's)."
    ),
    token_file: Path | None = typer.Option(
        None,
        "--token-file",
        metavar="FILE",
        help="udp: file with the session token, mode 600 (made with a fresh token if missing); "
        "default $MOTORLAB_UDP_TOKEN.",
    ),
    token: str | None = typer.Option(None, "--token", hidden=True),
    connect_timeout: float = typer.Option(
        30.0,
        "--connect-timeout",
        metavar="SECONDS",
        help="udp: seconds to wait for the device controller.",
    ),
    attended: bool | None = typer.Option(
        None,
        "--attended/--unattended",
        help="Wait for SPACE between trials (default: yes for real devices with a window).",
    ),
    lsl: bool = typer.Option(
        False, "--lsl", help="Stream ticks and events to Lab Streaming Layer (docs/lsl.md)."
    ),
    lsl_wait: float = typer.Option(
        30.0,
        "--lsl-wait",
        metavar="SECONDS",
        help="--lsl: seconds to wait for a consumer before the first trial.",
    ),
    monitor: str | None = typer.Option(
        None,
        "--monitor",
        metavar="[HOST:]PORT",
        help="Serve the operator console in the browser (docs/console.md); host 127.0.0.1 "
        "unless given, port 0 for any free one.",
    ),
    monitor_token_file: Path | None = typer.Option(
        None,
        "--monitor-token-file",
        metavar="FILE",
        help="--monitor: file with the console's control token, mode 600 (made with a fresh "
        "token if missing); default $MOTORLAB_CONSOLE_TOKEN; without one the console only watches.",
    ),
    foxglove: int | None = typer.Option(
        None,
        "--foxglove",
        metavar="PORT",
        help="Serve the session over the Foxglove WebSocket protocol on 127.0.0.1:PORT (0: any "
        "free port): the trial files' channels as trials are recorded, and the ticks live.",
    ),
    foxglove_wait: float = typer.Option(
        0.0,
        "--foxglove-wait",
        metavar="SECONDS",
        help="--foxglove: seconds to wait before the first trial for a client subscribed to the "
        "live ticks (0: start at once).",
    ),
    device_damping: float | None = typer.Option(
        None,
        "--device-damping",
        metavar="N_S_PER_M",
        help="Reaching: the device's own damping, for the force channels' passivity check "
        "(default: the device configuration's damping_n_s_per_m).",
    ),
) -> None:
    """Run one seating live (resonance: instructions, learning with feedback, catch blocks), or
    one participant's reaches (reaching: hold, go cue, reach, speed feedback)."""
    from motorlab.cli._common import check_output_path, check_seed, flag_names
    from motorlab.devices.registry import is_udp, parse_udp
    from motorlab.devices.udp import TOKEN_ENV, resolve_token
    from motorlab.errors import UsageError
    from motorlab.limits import OUTPUT_DEPTH_BYTES
    from motorlab.session.live import LiveOptions
    from motorlab.session.lsl import check_wait_s
    from motorlab.session.signals import Interrupted
    from motorlab.tasks import load_protocol, task_of

    if resume and force:
        raise UsageError("--resume and --force exclude each other; choose one")
    check_seed(seed)
    check_output_path(data, "--data", below_bytes=OUTPUT_DEPTH_BYTES)
    with flag_names({"lsl_wait_s": "--lsl-wait"}):
        check_wait_s(lsl_wait)
    if token_file is not None:
        check_output_path(token_file, "--token-file")
    if headless:
        os.environ["SDL_VIDEODRIVER"] = "dummy"
    udp = is_udp(device)
    if token is not None:
        raise UsageError(
            "--token: a token on the command line is visible to every user of this machine; "
            f"set ${TOKEN_ENV} or pass --token-file PATH (mode 600)"
        )
    options = LiveOptions(
        device=device,
        seed=seed,
        fast=fast,
        headless=headless,
        attended=attended,
        connect_timeout_s=connect_timeout,
        lsl=lsl,
        lsl_wait_s=lsl_wait,
        device_config=device_config,
        device_damping_n_s_per_m=device_damping,
    )
    if device_damping is not None and not (math.isfinite(device_damping) and device_damping >= 0):
        raise UsageError(f"--device-damping: expected N s/m >= 0, found {device_damping}")
    proto = load_protocol(protocol)
    task = task_of(proto)
    task.refuse_options(
        {
            "seating": ("--seating", seating),
            "blocks": ("--blocks", blocks),
            "fast": ("--fast", fast),
        },
        command="run",
    )
    with flag_names({"device_config": "--device-config"}):
        # the device configuration and binding too, before any file is touched
        plan, notes = task.plan_live_session(
            proto, participant, seating=seating, seed=seed, blocks=blocks, options=options
        )
    server = console = live = fresh_token = None
    if (monitor is not None or foxglove is not None) and fast:
        raise UsageError("--monitor, --foxglove: a --fast run has no live trials to watch")
    if monitor is not None:
        from motorlab.console.live import open_session_console

        if monitor_token_file is not None:
            check_output_path(monitor_token_file, "--monitor-token-file")
            fresh_token = None if os.path.lexists(monitor_token_file) else monitor_token_file
        console, server = open_session_console(task, proto, address=monitor,
                                               token_file=monitor_token_file)  # fmt: skip
    if foxglove is not None:
        from motorlab.console.foxglove import FoxgloveLive, Observers

        if not 0 <= foxglove < 65536:
            raise UsageError(f"--foxglove: expected a port from 0 to 65535, found {foxglove}")
        with flag_names({"lsl_wait_s": "--foxglove-wait"}):
            wait_s = check_wait_s(foxglove_wait)
        live = FoxgloveLive(task.sample_layout, port=foxglove, wait_s=wait_s, say=typer.echo)
        observer = live if console is None else Observers(console, live)
        options = dataclasses.replace(options, monitor=observer)
    elif console is not None:
        options = dataclasses.replace(options, monitor=console)
    token_source = None
    if udp:
        if token_file is None and TOKEN_ENV not in os.environ:
            raise UsageError(
                f"--device {device}: needs a session token; set ${TOKEN_ENV} or pass "
                "--token-file PATH (created with a fresh token if it does not exist)"
            )
        token_value, token_source = resolve_token(token_file, create=True)
        options = dataclasses.replace(options, token=token_value)
    # Claimed (locked and checked) now, written once the device answers: a failed start
    # leaves nothing behind, and the lock lasts until this process ends.
    recorder = task.claim_session(data, proto, plan, device=device, resume=resume, force=force)
    if udp:
        # Never the token itself: the controller reads it from the same place.
        _, port = parse_udp(device)
        peer = f"python -m motorlab.devices.udp_peer --port {port}"
        if token_file is None:
            typer.echo(f"udp token from ${TOKEN_ENV}; start the controller with the same "
                       f"${TOKEN_ENV} set: {peer}")  # fmt: skip
        else:
            made = "a fresh " if token_source == "new file" else ""
            typer.echo(f"udp token in {made}token file {token_file}; start the controller with: "
                       f"{peer} --token-file {token_file}")  # fmt: skip
    if server is not None:
        server.start()
        controls = "controls need its token" if console.controls_enabled else "watch only, no token"
        if fresh_token is not None:
            controls += f", made in the fresh token file {fresh_token}"
        typer.echo(f"console: {server.url} ({controls})")
    if live is not None:
        typer.echo(f"foxglove: {live.url} (open it in Foxglove: Open connection)")
    try:
        with recorder:
            outcome = task.run_live_session(proto, recorder, options, notes=notes)
    except Interrupted as exc:
        if not recorder.manifest_path.exists():
            # Stopped while starting (waiting for an LSL consumer, the device...): the claim
            # was given back and there is nothing to resume.
            typer.echo(f"session {exc} before it started; nothing was written", err=True)
        else:
            typer.echo(f"session {exc}: resume with the same command and --resume", err=True)
        raise typer.Exit(130) from None
    finally:
        if server is not None:
            console.finish()
            server.stop()
        if live is not None:
            live.close()
    if outcome.status != "complete":
        typer.echo(f"session {outcome.status}: resume with the same command and --resume", err=True)
        raise typer.Exit(1)
