"""Ctrl-C and SIGTERM as a request to stop, answered at a safe point.

A terminal sends SIGINT to every process of its foreground process group, and a service manager
sends SIGTERM.  A session must not die where the signal lands (mid-write, or in the real-time
loop with force on the handle): while a :class:`StopSignals` is active, both signals only
record the request and call the registered callbacks (the live session sets the loop's stop
flag there, so the force ramp starts at once).  The session then ends the running trial through
the same ramp as an abort and stops as ``interrupted``.

:func:`ignoring_signals` starts child processes with both signals ignored (the disposition is
inherited across ``fork`` and ``exec``), so only the session process decides how to stop.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """The session stopped because of SIGINT or SIGTERM (exit code 130 on the command line)."""


class StopSignals:
    """Record SIGINT / SIGTERM instead of dying, while the ``with`` block runs.

    Attributes
    ----------
    received : str or None
        Name of the first signal received (``"SIGINT"``, ``"SIGTERM"``), None if none was.

    Outside the main thread (where Python cannot install handlers) this is a no-op.
    """

    def __init__(self) -> None:
        self.received: str | None = None
        self._callbacks: list[Callable[[], None]] = []
        self._old: dict[int, object] = {}

    def __enter__(self) -> StopSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum: int, _frame: object) -> None:
        if self.received is None:
            self.received = signal.Signals(signum).name
        for callback in list(self._callbacks):
            callback()

    def on_signal(self, callback: Callable[[], None]) -> Callable[[], None]:
        """Call ``callback()`` (from the signal handler) on every signal; returns ``callback``.

        If a signal has already arrived, ``callback`` is called at once.
        """
        self._callbacks.append(callback)
        if self.received is not None:
            callback()
        return callback

    def forget(self, callback: Callable[[], None]) -> None:
        """Stop calling ``callback``."""
        with contextlib.suppress(ValueError):
            self._callbacks.remove(callback)

    def check(self) -> None:
        """Raise :class:`Interrupted` if a signal has arrived."""
        if self.received is not None:
            raise Interrupted(f"interrupted by {self.received}")


@contextlib.contextmanager
def ignoring_signals() -> Iterator[None]:
    """Ignore SIGINT and SIGTERM in this block (children started here inherit it)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in SIGNALS}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
