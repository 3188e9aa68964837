"""Many least-squares fits of the state-space model at once, each with its own optimiser.

A bootstrap refits the model to a few hundred resamples, and each fit spends most of its time
in the model's recursion (:func:`~.statespace_model.run_states`, a Python loop over trials,
run for every residual and every Jacobian the optimiser asks for).  :func:`fit_many` runs
every fit's own ``scipy.optimize.least_squares`` in its own thread, in lockstep: when each
running fit has asked for its next recursion, the recursions of all of them run as one
:func:`~.statespace_model.run_states_batch` (one loop over trials, each step on all fits)
and every fit goes on with its own rows.  Those rows are bit-identical to what
:func:`~.statespace_model.run_states` gives for the same fit, so every optimiser takes the
same steps and ends where it would alone: the fits equal the one-at-a-time fits to the last
bit, whatever order the threads run in.

The bootstraps refit with :mod:`.statespace_solver` (one least squares for the whole stack)
by default; this is their ``solver="scipy"``, and the stack's fallback for a resample it gives
up on.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis.statespace_fit import Problem, fit_once, lsq_result
from motorlab.analysis.statespace_model import StateSpaceFit, run_states, run_states_batch

__all__ = ["fit_many"]

#: Fits run together at most: one thread each, and the batch's arrays grow with them.
_WAVE = 256
#: Fewer recursions than this run one by one: a batch's loop over trials costs about as much
#: as this many single recursions (740 trials: 15 ms against 1.3 ms with sensitivities, 3.8
#: ms against 0.25 ms without), so the last few fits of a batch do not wait on it.
_SMALL = 12


class _Lockstep:
    """The meeting point of ``callers`` threads that each call :meth:`states` (their stand-in
    for ``run_states``) or :meth:`leave`: the last to arrive runs everyone's recursion."""

    def __init__(self, callers: int) -> None:
        self._cond = threading.Condition()
        self._live = callers
        self._pending: dict[int, tuple] = {}
        self._results: dict[int, tuple | BaseException] = {}

    def states(self, caller: int):
        """The stand-in for ``run_states`` of one caller.

        Every recursion is run with its sensitivities, and the last one is kept: the
        optimiser asks for the Jacobian at the point whose residuals it has just had, so that
        request is answered at once, without a meeting (``x`` is the same float operations
        with or without the sensitivities, so the residuals do not change).
        """
        last: list = [None, None, None, None]  # u, w, parameters' bytes, result

        def run(u, w, p, x0, sensitivities):
            key = np.array([*p, *x0], dtype=float).tobytes()
            if last[0] is u and last[1] is w and last[2] == key:
                x, jac = last[3]
                return x, (jac if sensitivities else None)
            with self._cond:
                self._pending[caller] = (u, w, p, x0, True)
                if len(self._pending) == self._live:
                    self._run()
                while caller not in self._results:
                    self._cond.wait()
                out = self._results.pop(caller)
            if isinstance(out, BaseException):
                raise out
            last[:] = [u, w, key, out]
            return out[0], (out[1] if sensitivities else None)

        return run

    def leave(self) -> None:
        with self._cond:
            self._live -= 1
            if self._pending and len(self._pending) == self._live:
                self._run()

    def _run(self) -> None:
        """Every pending recursion, in one batch per kind (with or without sensitivities)."""
        pending, self._pending = self._pending, {}
        kinds: dict[tuple, list[int]] = {}
        for c, args in pending.items():  # one batch per kind and schedule length
            kinds.setdefault((args[4], np.size(args[0])), []).append(c)
        for (sens, _), callers in kinds.items():
            try:
                args = [pending[c] for c in callers]
                if len(callers) < _SMALL:
                    for c, a in zip(callers, args, strict=True):
                        self._results[c] = run_states(*a)
                    continue
                x, jac = run_states_batch(
                    np.array([a[0] for a in args]),
                    np.array([a[1] for a in args]),
                    np.array([a[2] for a in args], dtype=float),
                    np.array([a[3] for a in args], dtype=float),
                    sens,
                )
                for i, c in enumerate(callers):
                    self._results[c] = (x[i].copy(), None if jac is None else jac[i].copy())
            except BaseException as exc:  # every waiting fit gets the failure, none hangs
                for c in callers:
                    self._results[c] = exc
        self._cond.notify_all()


def _wave(problems: Sequence[Problem], starts, sd) -> list[StateSpaceFit]:
    lock = _Lockstep(len(problems))
    fits: list[StateSpaceFit | None] = [None] * len(problems)
    failures: list[BaseException | None] = [None] * len(problems)

    def work(i: int) -> None:
        states = lock.states(i)
        try:
            res = fit_once(problems[i], starts[i], sd, states)
            fits[i] = lsq_result(problems[i], res, states)
        except BaseException as exc:
            failures[i] = exc
        finally:
            lock.leave()

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(len(problems))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for exc in failures:
        if exc is not None:
            raise exc
    return fits  # type: ignore[return-value]


def fit_many(
    problems: Sequence[Problem],
    starts: Sequence[Sequence[NDArray[np.float64]]],
    sd: tuple[float, float] = (1.0, 1.0),
) -> list[StateSpaceFit]:
    """``lsq_result(p, fit_once(p, s, sd))`` of every problem and its starts, in order.

    The same fits, to the last bit, as one at a time (the module docstring says why); the
    recursions of all of them run as one batch.  A fit that raises raises here (the first in
    order), after the others have finished.
    """
    out: list[StateSpaceFit] = []
    for lo in range(0, len(problems), _WAVE):
        out += _wave(problems[lo : lo + _WAVE], starts[lo : lo + _WAVE], sd)
    return out
