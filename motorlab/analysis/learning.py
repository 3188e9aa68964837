"""Learning-session summaries: the excitation frequency of a trial, its verdict, the criterion.

:func:`excitation_frequency` is the estimate the session's feedback used (the state machine
imports it from here), so the analysis' learning table and the verdicts the participant saw
come from one function.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from motorlab.errors import AnalysisError
from motorlab.protocol import Protocol

__all__ = [
    "SETTLE_S",
    "VERDICT_METHOD",
    "decimated_for_frequency",
    "excitation_frequency",
    "first_window_met",
    "frequency_over_window",
    "verdict_target_hz",
]

#: Seconds at the start of a learning trial left out of its frequency estimate (the hand is
#: still getting going from rest).
SETTLE_S = 2.0
#: Tracker for the learning verdict and for the analysis' learning summaries.
VERDICT_METHOD = "hilbert"


def excitation_frequency(
    x1_m: ArrayLike,
    rate_hz: float,
    *,
    settle_s: float = SETTLE_S,
    method: str = VERDICT_METHOD,
    target_hz: float = 50.0,
) -> float:
    """A trial's excitation frequency in Hz: decimate to 50 Hz, track, median after settling.

    Parameters
    ----------
    x1_m : array_like, shape (n,)
        Hand position in m at ``rate_hz`` (a field of a record array is fine: it is copied to
        a contiguous float array first).
    rate_hz : float
        Sampling rate in Hz (a multiple of 50).
    settle_s : float, keyword-only
        Seconds at the start left out (2 s); ignored for trials shorter than ``settle_s + 1``.
    method : {"hilbert", "spectrogram"}
        Tracker (:func:`~motorlab.analysis.frequency.track_frequency`).
    target_hz : float
        Rate the position is decimated to first (50 Hz, the analysis rate).

    Returns
    -------
    float
        Median tracked frequency in Hz; NaN when nothing could be tracked (no movement, fewer
        than two samples, or NaN/inf in the signal).
    """
    from motorlab.analysis.frequency import trial_frequency

    prepared = decimated_for_frequency(x1_m, rate_hz, settle_s=settle_s, target_hz=target_hz)
    if prepared is None:
        return math.nan
    y, rate, window = prepared
    return float(trial_frequency(y, rate, method=method, window_s=window))


def decimated_for_frequency(
    x1_m: ArrayLike, rate_hz: float, *, settle_s: float = SETTLE_S, target_hz: float = 50.0
) -> tuple[np.ndarray, float, tuple[float, float]] | None:
    """The first steps of :func:`excitation_frequency`: the decimated position, its rate and
    the window (s) the median is taken over; None where the answer is NaN without tracking.

    A batch tracks many trials' decimated positions at once and takes each one's median with
    :func:`frequency_over_window`; the numbers are those of :func:`excitation_frequency`.
    """
    from motorlab.analysis.frequency import decimate

    # A field of a packed record array is unaligned; filters want a plain contiguous copy.
    x = np.ascontiguousarray(x1_m, dtype=float)
    if x.size < 2 or not np.all(np.isfinite(x)) or np.ptp(x) < 1e-6:
        return None
    y, rate = decimate(x, rate_hz, target_hz=target_hz)
    duration = y.size / rate
    if duration <= settle_s + 1.0:
        settle_s = 0.0
    return y, rate, (settle_s, duration)


def frequency_over_window(t_s: np.ndarray, f_hz: np.ndarray, window_s: tuple[float, float]):
    """The median of a tracked ridge over ``start <= t_s <= end``, ignoring NaN (NaN if none):
    what :func:`~motorlab.analysis.frequency.trial_frequency` returns for that window."""
    start, end = window_s
    f = f_hz[(t_s >= start) & (t_s <= end)]
    f = f[np.isfinite(f)]
    return float(np.median(f)) if f.size else math.nan


def verdict_target_hz(protocol: Protocol, seating: str, system_name: str) -> float:
    """The frequency a learning verdict compares with: the criterion's ``target`` of the system.

    ``fd`` or ``position_peak`` when the protocol asks for it and the system has one, else fn.
    """
    criterion = protocol.seating(seating).settings.learning.criterion
    system = protocol.system(system_name)
    if criterion.target == "fd" and system.fd_hz is not None:
        return system.fd_hz
    if criterion.target == "position_peak" and system.position_peak_hz is not None:
        return system.position_peak_hz
    return system.fn_hz


def first_window_met(within: Sequence[bool], *, window: int, required: int) -> int | None:
    """The first learning trial (1-based) after which ``required`` of the last ``window`` were within.

    A measure of learning speed that does not depend on when the session checked the criterion
    (the session checks it only at the end of the planned trials and of each extension).

    Returns
    -------
    int or None
        The trial count, or None if the rolling criterion was never met.
    """
    if window < 1 or not 0 <= required <= window:
        raise AnalysisError(
            f"window/required: expected 1 <= window and 0 <= required <= window, found "
            f"{window}/{required}"
        )
    flags = np.asarray([bool(v) for v in within], dtype=int)
    if flags.size < window:
        return None
    rolling = np.convolve(flags, np.ones(window, dtype=int), mode="valid")
    hit = np.flatnonzero(rolling >= required)
    return int(hit[0]) + window if hit.size else None
