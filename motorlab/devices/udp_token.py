"""The session token of the UDP bridge: drawn, written to and read from an owner-only file,
or taken from the environment (never from a command line)."""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Mapping
from pathlib import Path

from motorlab.errors import DeviceError

__all__ = [
    "TOKEN_ENV",
    "create_token_file",
    "new_token",
    "parse_token",
    "read_token_file",
    "resolve_token",
]

#: The environment variable both sides read the session token from.
TOKEN_ENV = "MOTORLAB_UDP_TOKEN"
#: Largest token file read (a token is at most 20 decimal digits; comments are not allowed).
_TOKEN_FILE_MAX = 128


def new_token() -> int:
    """A fresh random 64-bit session token (never 0, which peers may treat as unset)."""
    return secrets.randbits(64) or 1


def parse_token(text: str, *, where: str = "token") -> int:
    """A session token written as text: decimal or ``0x`` hex, 1 .. 2**64 - 1.

    Raises
    ------
    DeviceError
        Not a number, or out of range; the message starts with ``where`` and never repeats
        the text itself (it may be a token).
    """
    try:
        value = int(text.strip(), 0)
    except ValueError:
        raise DeviceError(
            f"{where}: expected a 64-bit number (decimal or 0x hex), found something else"
        ) from None
    if not 0 < value < 2**64:
        raise DeviceError(f"{where}: expected a 64-bit token (1 .. 2**64 - 1), found {value}")
    return value


def read_token_file(path: str | Path) -> int:
    """The token held in a token file, which only its owner may read.

    Raises
    ------
    DeviceError
        The file is missing, not a regular file, readable or writable by group or others
        (``chmod 600`` it), or does not hold one token.
    """
    path = Path(path)
    try:
        # O_NONBLOCK: a FIFO put where the token file should be must not hang the start.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise DeviceError(f"token file {path}: cannot open ({exc.strerror})") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise DeviceError(f"token file {path}: expected a regular file, found something else")
        if info.st_mode & 0o077:
            raise DeviceError(
                f"token file {path}: expected access for its owner only (mode 600), found mode "
                f"{stat.S_IMODE(info.st_mode):o}; run: chmod 600 {path}"
            )
        data = os.read(fd, _TOKEN_FILE_MAX + 1)
    finally:
        os.close(fd)
    if len(data) > _TOKEN_FILE_MAX:
        raise DeviceError(f"token file {path}: expected one token, found {len(data)}+ bytes")
    return parse_token(data.decode("ascii", "replace"), where=f"token file {path}")


def create_token_file(path: str | Path) -> int:
    """Write a fresh token to a new file readable by its owner only (mode 600); return it.

    Raises
    ------
    DeviceError
        The file exists already (never overwritten) or cannot be created.
    """
    path = Path(path)
    token = new_token()
    try:
        fd = os.open(
            path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600
        )
    except OSError as exc:
        raise DeviceError(f"token file {path}: cannot create ({exc.strerror})") from None
    try:
        os.write(fd, f"0x{token:016x}\n".encode("ascii"))
        os.fsync(fd)
    finally:
        os.close(fd)
    return token


def resolve_token(
    token_file: str | Path | None = None,
    *,
    environ: Mapping[str, str] | None = None,
    create: bool = False,
) -> tuple[int, str]:
    """The session token and where it came from: the token file, else ``$MOTORLAB_UDP_TOKEN``.

    Parameters
    ----------
    token_file : path-like, optional
        A file holding the token (mode 600, see :func:`read_token_file`).
    environ : mapping, optional
        The environment to read :data:`TOKEN_ENV` from (default ``os.environ``).
    create : bool
        Create ``token_file`` with a fresh token when it does not exist (motorlab's side;
        the controller only reads it).

    Returns
    -------
    (token, source)
        ``source`` is ``"file"``, ``"new file"`` or ``"environment"``.

    Raises
    ------
    DeviceError
        No token anywhere, or an unusable one.  A token is never taken from a command line:
        every user of the machine can read those.
    """
    if token_file is not None:
        if create and not os.path.lexists(token_file):
            return create_token_file(token_file), "new file"
        return read_token_file(token_file), "file"
    text = (os.environ if environ is None else environ).get(TOKEN_ENV)
    if text is None:
        raise DeviceError(
            f"udp session token: expected a token file (token_file) or ${TOKEN_ENV} in the "
            "environment, found neither"
        )
    return parse_token(text, where=f"${TOKEN_ENV}"), "environment"
