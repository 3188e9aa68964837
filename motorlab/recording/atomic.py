"""Crash-safe file writes: data files never replace anything, manifests replace atomically.

A power cut or a crash at any point leaves either the old state or the new state on disk, never
a half-written data file under a data name.  Temporary files start with ``.`` and end with
``.tmp`` so a study scanner never takes them for data (see :func:`is_temp_name`).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import secrets
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from motorlab.errors import DataExistsError, RecordingError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows: no flock; locks are then advisory no-ops
    fcntl = None

TEMP_PREFIX = "."
TEMP_SUFFIX = ".tmp"


def is_temp_name(name: str) -> bool:
    """True for names this module gives its temporary files (``.<name>.<random>.tmp``)."""
    return name.startswith(TEMP_PREFIX) and name.endswith(TEMP_SUFFIX)


def fsync_dir(folder: str | Path) -> None:
    """Flush a directory entry to disk so a new or renamed name survives a power cut.

    Platforms that cannot open a directory (Windows) make this a no-op; their file systems
    journal metadata anyway.
    """
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(folder, flags)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        # Some file systems (e.g. certain network mounts) refuse fsync on directories.
        if exc.errno not in (errno.EINVAL, errno.EBADF, errno.ENOTSUP):
            raise
    finally:
        os.close(fd)


def _write_temp(folder: Path, name: str, data: bytes | Sequence[bytes]) -> Path:
    """Write ``data`` (bytes, or a sequence of bytes-like parts written one after the other) to
    a new temporary file next to ``name``; flush and fsync it."""
    parts = (data,) if isinstance(data, bytes | bytearray | memoryview) else tuple(data)
    for part in parts:
        if not isinstance(part, bytes | bytearray | memoryview):
            raise TypeError(f"data: expected bytes or parts of bytes, found {type(part).__name__}")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        tmp = folder / f"{TEMP_PREFIX}{name}.{secrets.token_hex(4)}{TEMP_SUFFIX}"
        try:
            # Mode 0o666 filtered by the umask, as for any file the user creates.
            fd = os.open(tmp, flags, 0o666)
            break
        except FileExistsError:
            continue
    else:  # pragma: no cover - 100 collisions of 32 random bits
        raise RecordingError(f"cannot create a temporary file in {folder}")
    try:
        with os.fdopen(fd, "wb") as fh:
            for part in parts:  # a large part goes to the file from where it lies, uncopied
                fh.write(part)
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def write_new_file(
    path: str | Path, data: bytes | Sequence[bytes], *, overwrite: bool = False
) -> Path:
    """Write ``data`` to ``path`` crash-safely, never replacing an existing file by accident.

    ``data`` is the file's bytes, or a sequence of bytes-like parts that joined are the file
    (written one after the other, so the caller need not join them into one copy).

    The bytes go to ``.<name>.<random>.tmp`` in the same folder, are flushed and fsynced, then
    hard-linked to ``path`` (``os.link`` fails instead of replacing), the temporary name is
    removed and the folder fsynced.  With ``overwrite=True`` the file is instead moved over the
    target atomically (``os.replace``).  Missing parent folders are created.

    Raises
    ------
    DataExistsError
        ``path`` exists and ``overwrite`` is False (the existing file is untouched).
    RecordingError
        The folder cannot be written, or its file system has no hard links.
    """
    path = Path(path)
    folder = path.parent
    if not overwrite and os.path.lexists(path):
        raise DataExistsError(f"{path}: refusing to overwrite existing data (overwrite=False)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = _write_temp(folder, path.name, data)
    except OSError as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    try:
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise DataExistsError(
                    f"{path}: refusing to overwrite existing data (it appeared while writing)"
                ) from None
            except OSError as exc:
                raise RecordingError(
                    f"{path}: cannot link the finished file into place ({exc.strerror or exc}); "
                    "the data folder must be on a file system with hard links"
                ) from exc
            os.unlink(tmp)
        fsync_dir(folder)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def replace_file_atomic(path: str | Path, data: bytes) -> Path:
    """Replace ``path`` with ``data`` atomically: temp + fsync + ``os.replace`` + fsync dir."""
    path = Path(path)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = _write_temp(folder, path.name, data)
        try:
            os.replace(tmp, path)
        finally:
            tmp.unlink(missing_ok=True)
        fsync_dir(folder)
    except OSError as exc:
        if isinstance(exc, RecordingError):
            raise
        raise RecordingError(f"{path}: cannot write ({exc.strerror or exc})") from exc
    return path


def write_manifest_atomic(path: str | Path, data: dict[str, Any]) -> Path:
    """Write a session manifest (JSON object) so a crash leaves the old or the new version.

    Parameters
    ----------
    path : path-like
        Usually ``StudyLayout.manifest_path(participant, seating)`` (``session.json``).
    data : dict
        JSON-able; written with 2-space indentation, keys in the order given, UTF-8, and a
        final newline.  NaN and infinity are refused (JSON has no such numbers).

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: a manifest must be a dict, found {type(data).__name__}")
    try:
        text = json.dumps(data, indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise RecordingError(f"{path}: manifest is not JSON-serialisable ({exc})") from None
    return replace_file_atomic(path, (text + "\n").encode("utf-8"))


def read_manifest(path: str | Path) -> dict[str, Any]:
    """Read a manifest written by :func:`write_manifest_atomic`.

    Raises
    ------
    RecordingError
        The file is missing, is not UTF-8 JSON (the message gives line and column), or does not
        hold a JSON object.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no manifest there") from None
    except OSError as exc:
        raise RecordingError(f"{path}: cannot read the manifest ({exc.strerror or exc})") from exc
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: manifest is not UTF-8 text (byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise RecordingError(
            f"{path}:{exc.lineno}:{exc.colno}: malformed manifest: {exc.msg}"
        ) from None
    if not isinstance(data, dict):
        raise RecordingError(
            f"{path}: a manifest must hold a JSON object, found {type(data).__name__}"
        )
    return data


class LockedError(RecordingError, BlockingIOError):
    """Another process holds the lock; ``holder_pid`` is its process id when it wrote one."""

    def __init__(self, message: str, *, holder_pid: int | None = None) -> None:
        super().__init__(message)
        self.holder_pid = holder_pid


class ExclusiveLock:
    """An exclusive ``flock`` on a lock file or a folder, held until :meth:`release`.

    Use :meth:`acquire`; the kernel releases the lock when the process ends, however it ends
    (a ``kill -9`` included), so a stale lock file never blocks anyone.  A lock *file* holds the
    holder's process id (one line of text) so that the process refused can name it.
    """

    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, path: str | Path, *, blocking: bool = False) -> ExclusiveLock:
        """Lock ``path`` (a folder, or a file created if missing).

        Parameters
        ----------
        path : path-like
            An existing folder (nothing is written), or a lock file.
        blocking : bool
            Wait for the holder to release it (for short critical sections); otherwise
            fail at once.

        Raises
        ------
        LockedError
            ``blocking`` is False and another process holds the lock (its PID in the message
            when it is known).
        RecordingError
            The lock file cannot be created or opened.
        """
        path = Path(path)
        folder = path.is_dir()
        flags = os.O_RDONLY if folder else os.O_RDWR | os.O_CREAT
        for _ in range(100):
            try:
                fd = os.open(path, flags, 0o666)
            except OSError as exc:
                raise RecordingError(
                    f"{path}: cannot open the lock ({exc.strerror or exc})"
                ) from exc
            if fcntl is None:  # pragma: no cover
                return cls(path, fd)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
            except BlockingIOError:
                holder = _read_pid(fd) if not folder else None
                os.close(fd)
                who = f"process {holder}" if holder else "another process"
                raise LockedError(
                    f"{path}: in use by {who}; expected no other motorlab process on it",
                    holder_pid=holder,
                ) from None
            except BaseException:
                os.close(fd)
                raise
            if folder or _same_file(fd, path):
                break
            os.close(fd)  # the lock file was removed while we waited: lock the new one
        else:  # pragma: no cover - a lock file replaced 100 times in a row
            raise RecordingError(f"{path}: the lock file keeps changing")
        if not folder:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        return cls(path, fd)

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self, *, remove: bool = False) -> None:
        """Release the lock (safe to call twice); ``remove`` also deletes the lock file first."""
        if self._fd is None:
            return
        try:
            if remove:
                self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)  # closing the descriptor releases the flock
            self._fd = None

    def __enter__(self) -> ExclusiveLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii").strip()
        return int(text) if text.isdigit() else None
    except (OSError, UnicodeDecodeError):
        return None


def _same_file(fd: int, path: Path) -> bool:
    try:
        now = os.stat(path)
    except FileNotFoundError:
        return False
    here = os.fstat(fd)
    return (here.st_dev, here.st_ino) == (now.st_dev, now.st_ino)


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in blocks, so any size works)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            return hashlib.file_digest(fh, "sha256").hexdigest()
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
