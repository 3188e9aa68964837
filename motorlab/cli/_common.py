"""Small helpers shared by the CLI commands (no library imports here)."""

from __future__ import annotations

import re
from contextlib import contextmanager

import typer
from typer.core import TyperCommand

#: The one typer style of every command and group: help text printed literally (no console
#: markup, so ``A:B:STEP`` stays as written and option types show as words), no local
#: variables in tracebacks (they can hold participant data).
TYPER_STYLE = {
    "no_args_is_help": True,
    "rich_markup_mode": None,
    "pretty_exceptions_show_locals": False,
}


class Command(TyperCommand):
    """A command whose help names positional arguments by their word (``FILE``, ``FOLDER``).

    typer shows an argument as ``{name}`` in the usage line and adds its Python type
    (``<path>``); options already show their ``metavar``.  Register every command with
    ``cls=Command`` so that all of them read the same way.
    """

    def collect_usage_pieces(self, ctx) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if param.param_type_name == "argument":
                pieces.append(_argument_word(param))
            else:
                pieces.extend(param.get_usage_pieces(ctx))
        return pieces

    def format_options(self, ctx, formatter) -> None:
        params = [p for p in self.get_params(ctx) if not p.hidden]
        arguments = [
            (_argument_word(p), p.help or "") for p in params if p.param_type_name == "argument"
        ]
        options = [p.get_help_record(ctx) for p in params if p.param_type_name == "option"]
        if arguments:
            with formatter.section("Arguments"):
                formatter.write_dl(arguments)
        if options:
            with formatter.section("Options"):
                formatter.write_dl([record for record in options if record is not None])


def _argument_word(param) -> str:
    word = param.metavar or param.name.upper()
    if param.nargs != 1:
        word += "..."
    return word if param.required else f"[{word}]"


def not_available(name: str) -> None:
    """Tell the user a command is not part of this version and exit with code 2."""
    typer.echo(f"error: 'motorlab {name}' is not available in this version", err=True)
    raise typer.Exit(2)


@contextmanager
def progress_bar():
    """A transient rich progress display; yields ``update(stage, done, total)``.

    Each distinct ``stage`` text gets its own bar, so multi-stage work (tracking, fitting,
    statistics) shows where it is; each bar shows the time spent and an estimate of the time
    left.
    """
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        "left",
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        tasks: dict[str, int] = {}

        def update(stage: str, done: int, total: int | None) -> None:
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done, total=total)

        yield update


class Stopped:
    """Which signal :func:`signals_interrupt` turned into a KeyboardInterrupt (None: none)."""

    name: str | None = None

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports it (130 for SIGINT, 143 SIGTERM)."""
        import signal

        return 128 + int(getattr(signal, self.name or "SIGINT"))


@contextmanager
def signals_interrupt():
    """Within the block, SIGINT and SIGTERM raise KeyboardInterrupt; yields a :class:`Stopped`.

    Set explicitly, not left to Python's default: a command started from a script in the
    background inherits SIGINT ignored, and SIGTERM (what a batch scheduler sends at its time
    limit) would otherwise end the process before it writes what it has.  Outside the main
    thread this does nothing.
    """
    import signal
    import threading

    stopped = Stopped()
    if threading.current_thread() is not threading.main_thread():
        yield stopped
        return

    def handle(signum, _frame) -> None:
        if stopped.name is None:
            stopped.name = signal.Signals(signum).name
            raise KeyboardInterrupt

    old = {sig: signal.signal(sig, handle) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stopped
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


@contextmanager
def flag_names(flags: dict[str, str]):
    """Re-word library errors that name a parameter so that they name its command-line flag.

    The library starts a message with the parameter's name (``n_sims: expected ...``); a
    command knows which flag sets that parameter (``{"n_sims": "--sims"}``), and the user
    reads ``--sims: expected ...``. Other errors pass unchanged.
    """
    from motorlab.errors import MotorlabError

    try:
        yield
    except MotorlabError as exc:
        text = str(exc)
        match = re.match(r"([A-Za-z_][A-Za-z0-9_]*)(?=[: ])", text)
        if match and match.group(1) in flags:
            exc.args = (flags[match.group(1)] + text[match.end() :], *exc.args[1:])
        raise


def check_output_path(path, flag: str, *, below_bytes: int = 0) -> None:
    """Refuse, before anything is written, a folder the file system cannot hold.

    Each component of ``path`` must fit NAME_MAX and the whole absolute path, plus
    ``below_bytes`` for what the command writes below it, PATH_MAX (the lower of
    :mod:`motorlab.limits`' values and the file system's own, read from the nearest existing
    folder).  Without this check the first ``mkdir`` or ``open`` fails with an
    ``ENAMETOOLONG`` traceback, possibly after other folders were made.

    Raises
    ------
    UsageError
        Naming ``flag``, the offending name (shortened), its size and the limit.
    """
    import contextlib
    import os

    from motorlab.errors import UsageError
    from motorlab.limits import NAME_MAX_BYTES, PATH_MAX_BYTES

    text = os.fspath(path)
    if "\0" in text:
        raise UsageError(f"{flag}: a path cannot contain a NUL character, found {text!r}")
    full = os.path.abspath(text)
    existing = full
    while not os.path.isdir(existing) and os.path.dirname(existing) != existing:
        existing = os.path.dirname(existing)
    name_max, path_max = NAME_MAX_BYTES, PATH_MAX_BYTES
    with contextlib.suppress(OSError, ValueError, AttributeError):  # no pathconf on Windows
        name_max = min(name_max, os.pathconf(existing, "PC_NAME_MAX"))
        path_max = min(path_max, os.pathconf(existing, "PC_PATH_MAX"))
    for part in full.split(os.sep):
        size = len(os.fsencode(part))
        if size > name_max:
            shown = part if len(part) <= 24 else part[:24] + "..."
            raise UsageError(
                f"{flag}: the name {shown!r} is {size} bytes; a file system takes at most "
                f"{name_max} bytes per name (NAME_MAX); choose a shorter one"
            )
    size = len(os.fsencode(full))
    if size + below_bytes > path_max:
        raise UsageError(
            f"{flag}: the path is {size} bytes long and what is written below it needs up to "
            f"{below_bytes} more; a path may have at most {path_max} bytes (PATH_MAX); choose "
            "a shorter one"
        )


def check_output_file(path, flag: str) -> None:
    """Refuse, before any work, an output file that cannot be written as a regular file.

    ``path`` may be new (the command makes its missing folders when it writes it) or an
    existing regular file (replaced).  Anything else there is refused without being opened: a
    folder, a FIFO (opening one to write blocks until some reader comes), a device; so are a
    path below a file, a file or nearest existing folder this process may not write, and a
    name the file system cannot hold (:func:`check_output_path`).  Nothing is made here.

    Raises
    ------
    UsageError
        One line naming ``flag`` and ``path``.
    """
    import os
    import stat

    from motorlab._util import describe_file_type
    from motorlab.errors import UsageError

    check_output_path(path, flag)
    try:
        mode: int | None = os.stat(path).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:  # a parent that is a file, a loop of links, no permission
        raise UsageError(f"{flag}: {path}: cannot write there ({exc.strerror or exc})") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise UsageError(
            f"{flag}: {path}: expected a regular file to write, found {describe_file_type(mode)}"
        )
    target = os.path.abspath(path)
    if mode is None:  # the nearest existing folder gets the file (or its missing folders)
        target = os.path.dirname(target)
        while not os.path.exists(target):
            target = os.path.dirname(target)
    if not os.access(target, os.W_OK if mode is not None else os.W_OK | os.X_OK):
        raise UsageError(f"{flag}: {path}: cannot write there (permission denied on {target})")


def check_participant_count(count: int | None, flag: str) -> None:
    """Refuse a participant count above :data:`motorlab.limits.MAX_PARTICIPANTS` (one line),
    before any id, schedule or folder is made for it; None passes (the command's default)."""
    from motorlab.errors import UsageError
    from motorlab.limits import MAX_PARTICIPANTS

    if count is not None and count > MAX_PARTICIPANTS:
        shown = str(count) if count < 10**40 else f"{str(count)[:40]}... ({len(str(count))} digits)"
        raise UsageError(
            f"{flag}: at most {MAX_PARTICIPANTS} participants in a study "
            f"(motorlab.limits.MAX_PARTICIPANTS), found {shown}"
        )


def check_seed(seed: int | None, flag: str = "--seed") -> None:
    """Refuse, before anything is read or written, a seed outside ``0 <= seed < 2**63`` (the
    bounds of a protocol's own seed, :data:`motorlab.protocol.schedule.SEED_LIMIT`) in one
    line naming ``flag``; None passes (the command's default)."""
    from motorlab.errors import UsageError
    from motorlab.protocol.schedule import check_seed as check

    if seed is not None:
        check(seed, flag, error=UsageError)
