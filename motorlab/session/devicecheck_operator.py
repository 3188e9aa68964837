"""The operator of ``motorlab device check``: what the check asks of them, and a terminal.

:class:`Operator` is the interface :func:`~motorlab.session.devicecheck.run_device_check`
talks to; :class:`TerminalOperator` is the person at a terminal.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

__all__ = ["Operator", "TerminalOperator"]


class Operator(Protocol):
    """The person at the device, as the check talks to them."""

    def say(self, text: str) -> None:
        """Tell the operator something (an instruction, a step's verdict)."""

    def confirm(self, question: str) -> bool:
        """Ask a yes/no question; True for yes."""

    def abort_pressed(self) -> bool:
        """True once the abort key was pressed (never blocks)."""


class TerminalOperator:
    """The operator at a terminal: questions answered with y/n lines, q or ESC as the abort key.

    Reads the file descriptor directly (no Python buffering), so the abort key can be polled
    without blocking while the check drives the device; on a terminal the abort step reads
    single keys (no Enter needed).  Input that is not a terminal (a script) is read line by line.
    """

    ABORT_KEYS = ("q", "\x1b", "esc")

    def __init__(self, fd_in: int, write: Callable[[str], None]) -> None:
        import os

        self._fd = fd_in
        self._write = write
        self._buffer = ""
        self._eof = False
        self._tty = os.isatty(fd_in)
        self._saved = None

    def say(self, text: str) -> None:
        self._write(text)

    def confirm(self, question: str) -> bool:
        self.close()  # whole lines again
        while True:
            self._write(f"{question} [y/n]")
            line = self._line(block=True)
            if line is None:
                return False  # no answer is no confirmation
            answer = line.strip().lower()
            if answer in ("y", "yes"):
                return True
            if answer in ("n", "no"):
                return False

    def abort_pressed(self) -> bool:
        if self._tty and not self._buffer:
            return self._key_waiting()
        line = self._line(block=False)
        return line is not None and line.strip().lower() in self.ABORT_KEYS

    def close(self) -> None:
        """Give the terminal its line mode back (safe to call twice)."""
        if self._saved is not None:
            import termios

            termios.tcsetattr(self._fd, termios.TCSANOW, self._saved)
            self._saved = None

    def _key_waiting(self) -> bool:
        import os
        import select

        if self._saved is None:
            import termios
            import tty

            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)  # single keys, no Enter
        while select.select([self._fd], [], [], 0)[0]:
            key = os.read(self._fd, 1).decode(errors="replace").lower()
            if key in ("q", "\x1b"):
                return True
        return False

    def _line(self, *, block: bool) -> str | None:
        import os
        import select

        while "\n" not in self._buffer:
            if self._eof:
                if self._buffer:
                    line, self._buffer = self._buffer, ""
                    return line
                return None
            if not block and not select.select([self._fd], [], [], 0)[0]:
                return None
            chunk = os.read(self._fd, 4096)
            if not chunk:
                self._eof = True
            self._buffer += chunk.decode(errors="replace")
        line, self._buffer = self._buffer.split("\n", 1)
        return line
