"""Small pieces every room may use."""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from typing import Any


def lazy_exports(
    package: str, exports: dict[str, str], namespace: dict
) -> tuple[Callable, Callable]:
    """``__getattr__`` and ``__dir__`` for a module whose names load on first use.

    ``exports`` maps a public name to the submodule of ``package`` defining it, so importing
    the module (e.g. for ``motorlab --help``) pulls in neither pandas nor matplotlib.
    ``namespace`` is the module's ``globals()``: a package's own, or a module's beside the
    submodules (its error messages name it).
    """
    owner = namespace.get("__name__", package)

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {owner!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__


def describe_file_type(mode: int) -> str:
    """``"a FIFO"``, ``"a device"``, ... for an ``os.stat`` mode that is not a regular file."""
    import stat

    for test, name in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISLNK, "a symbolic link"),
    ):
        if test(mode):
            return name
    return "not a regular file"


def read_regular_file(path, *, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (links followed), refusing anything else.

    A FIFO would block the reader and a device never ends, so the type is checked before the
    file is opened, opened without blocking (in case it was swapped since) and checked again on
    the open descriptor; a file larger than ``max_bytes`` is refused before it is read, and at
    most ``max_bytes`` are ever read (in case it grows meanwhile).

    Raises
    ------
    ValueError
        Not a regular file, or larger than ``max_bytes``; the message starts with what was
        found, without the path.
    OSError
        The file cannot be opened or read (missing, permissions, ...).
    """
    import os
    import stat

    def check(st: os.stat_result) -> None:
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"expected a regular {what}, found {describe_file_type(st.st_mode)}")
        if st.st_size > max_bytes:
            raise ValueError(
                f"expected a {what} of at most {max_bytes} bytes, found {st.st_size} bytes"
            )

    check(os.stat(path))
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags)
    try:
        check(os.fstat(fd))
        parts, total = [], 0
        while True:
            part = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not part:
                break
            parts.append(part)
            total += len(part)
            if total > max_bytes:
                raise ValueError(f"expected a {what} of at most {max_bytes} bytes, found more")
        return b"".join(parts)
    finally:
        os.close(fd)


#: How often a pool worker checks that the process that started it is still alive, s.
PARENT_CHECK_S = 0.5


def exit_with_parent(parent_pid: int) -> None:
    """Pool-worker initializer: end this worker within :data:`PARENT_CHECK_S` of the death of
    ``parent_pid``, the process that started it.

    A worker of a killed parent (SIGKILL, an out-of-memory kill) is adopted by init; it would
    otherwise finish its task and wait forever for the next, holding a core meanwhile.  A
    daemon thread polls ``os.getppid()``, which changes once the parent is gone, and ends the
    worker at once: whatever it was computing could only have gone to the parent.
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_CHECK_S)
        os._exit(1)

    if os.getppid() != parent_pid:  # the parent died before this worker got here
        os._exit(1)
    threading.Thread(target=watch, name="motorlab-parent-watch", daemon=True).start()
