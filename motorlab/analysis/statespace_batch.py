"""Many least-squares fits of the state-space model, each with its own optimiser.

A bootstrap refits the model to a few hundred resamples.  The refits run on
:mod:`.statespace_solver` (one least squares for the whole stack) by default; :func:`fit_many`
is their ``solver="scipy"``, and the stack's fallback for a resample it gives up on: every
problem's own ``scipy.optimize.least_squares``, one after the other.

(These fits once ran in lockstep threads, every fit's recursion of a step batched into one
loop over trials, when the recursion was a Python loop.  Compiled (:mod:`._compiled`), one
recursion costs about 10 us against the optimiser's step of about 0.7 ms, and the threads'
meetings cost three to six times what they saved: 200 fits took 1.8-2.0 s of CPU in lockstep
against 0.3-0.7 s one after the other, the same fits to the last bit.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis.statespace_fit import Problem, fit_once, lsq_result
from motorlab.analysis.statespace_model import StateSpaceFit

__all__ = ["fit_many"]


def fit_many(
    problems: Sequence[Problem],
    starts: Sequence[Sequence[NDArray[np.float64]]],
    sd: tuple[float, float] = (1.0, 1.0),
) -> list[StateSpaceFit]:
    """``lsq_result(p, fit_once(p, s, sd))`` of every problem and its starts, in order.

    A fit that raises raises here (the first in order), after the others have been tried.
    """
    fits: list[StateSpaceFit] = []
    failure: BaseException | None = None
    for prob, start in zip(problems, starts, strict=True):
        try:
            fits.append(lsq_result(prob, fit_once(prob, start, sd)))
        except Exception as exc:
            failure = failure or exc
    if failure is not None:
        raise failure
    return fits
