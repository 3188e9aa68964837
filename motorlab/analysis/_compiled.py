"""Loops over trials compiled to machine code: the state-space recursions, when numba is there.

The model's recursion and the Kalman filter and smoother step through a participant's trials
one at a time, and a fit runs them hundreds of times.  In Python each trial costs about a
microsecond; compiled by numba (``njit``, IEEE arithmetic: no fast-math, so no reordering and
no fused multiply-adds) the same operations in the same order give the same floats, bit for
bit, some fifty times faster.

:func:`compiled` marks such a loop.  The loop stays a plain Python function (``py_func``), and
is compiled on its first call, not on import: a session, or an analysis that fits no
state-space model, never loads numba (half a second).  Compiled code is cached on disk
(numba's ``cache=True``) and reused by the next process.  Without numba, or with
``MOTORLAB_COMPILE=0`` in the environment, the Python function runs as it is: the same
numbers, slower.

A kernel takes and returns numbers and numpy arrays only (numba's subset of Python), raises only
the exceptions its Python function raises for the same arguments, and is checked against its
``py_func`` to the last bit (``tests/analysis/test_compiled.py``).
"""

from __future__ import annotations

import os
import threading
import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["Kernel", "compiled", "enabled", "warm"]

_KERNELS: list[Kernel] = []
_LOCK = threading.Lock()


def enabled() -> bool:
    """Whether kernels are compiled: numba importable and ``MOTORLAB_COMPILE`` not ``0``."""
    if os.environ.get("MOTORLAB_COMPILE", "1").strip() == "0":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


class Kernel:
    """A loop compiled on its first call (:func:`compiled`); ``py_func`` is the Python one."""

    def __init__(self, fn: Callable[..., Any], example: Callable[[], tuple] | None) -> None:
        self.py_func = fn
        self.__name__ = fn.__name__
        self.__doc__ = fn.__doc__
        self._call: Callable[..., Any] | None = None
        self._example = example

    def __call__(self, *args: Any) -> Any:
        call = self._call
        if call is None:
            return self._first(*args)
        return call(*args)

    def _first(self, *args: Any) -> Any:
        """The first call: compile, and if numba cannot (a version that does not take this
        code), say so once and run the Python function from then on."""
        call = self._compile()
        if call is self.py_func:
            return call(*args)
        from numba.core.errors import NumbaError

        try:
            return call(*args)
        except NumbaError as exc:
            first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc)
            warnings.warn(
                f"numba could not compile {self.__name__} ({first_line}); the state-space fits"
                " run as plain Python: the same numbers, slower",
                RuntimeWarning,
                stacklevel=3,
            )
            self._call = self.py_func
            return self.py_func(*args)

    @property
    def is_compiled(self) -> bool:
        """Whether calls run machine code (after the first call, or :func:`warm`)."""
        return self._call is not None and self._call is not self.py_func

    def _compile(self) -> Callable[..., Any]:
        with _LOCK:  # threads of one process compile a kernel once
            if self._call is None:
                call = self.py_func
                if enabled():
                    import numba

                    try:
                        call = numba.njit(cache=True, nogil=True)(self.py_func)
                    except RuntimeError:  # no writable cache folder: compile in memory
                        call = numba.njit(nogil=True)(self.py_func)
                self._call = call
            return self._call

    def warm(self) -> None:
        """Compile (or load from the cache) now, with the kernel's example arguments."""
        if self._call is None and self._example is not None:
            self._first(*self._example())


def compiled(example: Callable[[], tuple] | None = None) -> Callable[[Callable], Kernel]:
    """Decorator: the function as a :class:`Kernel`.  ``example`` returns arguments of the
    types the callers pass, for :func:`warm`."""

    def wrap(fn: Callable[..., Any]) -> Kernel:
        kernel = Kernel(fn, example)
        _KERNELS.append(kernel)
        return kernel

    return wrap


def warm() -> None:
    """Compile (or load) every kernel now: before an analysis forks its workers, so that they
    inherit the machine code instead of each loading it again."""
    from motorlab.analysis import statespace_kalman, statespace_model  # noqa: F401  (kernels)

    for kernel in _KERNELS:
        kernel.warm()
