"""The frequency response of a recorded response to a periodic reference, at chosen frequencies.

For a reference made of sinusoids that each complete whole periods in the recording (a
sum-of-sines tracking target over its analysed part), the Fourier coefficient of a signal at
each of those frequencies is exact (no leakage), and the ratio of the response's coefficient to
the reference's is the system's frequency response there.  Usable on any recording: the
continuous-tracking task builds its gain matrices on it.
"""

from __future__ import annotations

import numbers

import numpy as np

from motorlab.errors import AnalysisError

#: How far from a whole number of periods in the window a frequency may be (periods).
WHOLE_PERIODS_TOL = 1e-6
#: Most frequencies in one call (a call with more is a mistake, not an analysis).
MAX_FREQUENCIES = 10_000
#: Reference coefficients smaller than this share of the reference's RMS are "not excited".
MIN_REFERENCE_SHARE = 1e-9


def _signal(values, name: str) -> np.ndarray:
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise AnalysisError(f"{name}: expected a 1-D array of numbers") from None
    if x.ndim != 1:
        raise AnalysisError(f"{name}: expected a 1-D array, found {x.ndim} dimensions")
    if x.size < 2:
        raise AnalysisError(f"{name}: expected at least 2 samples, found {x.size}")
    if not np.all(np.isfinite(x)):
        raise AnalysisError(f"{name}: expected finite values, found NaN or infinity at sample "
                            f"{int(np.flatnonzero(~np.isfinite(x))[0])}")  # fmt: skip
    return x


def frequency_response(reference, response, *, rate_hz: float, frequencies_hz) -> np.ndarray:
    """Complex ratio of ``response`` to ``reference`` at each frequency.

    Parameters
    ----------
    reference, response : array_like
        Two 1-D arrays of equal length sampled at ``rate_hz``, spanning whole periods of every
        frequency in ``frequencies_hz`` (for a sum-of-sines target, whole periods of its base
        frequency).
    rate_hz : float, keyword-only
        Sample rate, Hz (> 0).
    frequencies_hz : array_like, keyword-only
        Frequencies to evaluate, Hz: each above 0, below the Nyquist frequency, and completing
        a whole number of periods in the window (``f * n / rate_hz`` an integer).

    Returns
    -------
    numpy.ndarray
        Complex, one value per frequency: ``Y(f) / X(f)``, the Fourier coefficients of
        response and reference over the window (gain ``abs``, phase ``angle``; a response
        lagging the reference has a negative phase).

    Raises
    ------
    AnalysisError
        Arrays that are not 1-D, of different lengths, shorter than 2 samples or not finite;
        a rate that is not a positive finite number; a frequency not in (0, Nyquist), not on a
        whole number of periods, or at which the reference has no power.
    """
    x = _signal(reference, "reference")
    y = _signal(response, "response")
    if x.size != y.size:
        raise AnalysisError(f"response: expected the reference's length ({x.size} samples), "
                            f"found {y.size}")  # fmt: skip
    if (isinstance(rate_hz, bool) or not isinstance(rate_hz, numbers.Real)
            or not np.isfinite(rate_hz) or rate_hz <= 0):  # fmt: skip
        raise AnalysisError(f"rate_hz: expected a positive finite number, found {rate_hz!r:.40}")
    try:
        f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    except (TypeError, ValueError):
        raise AnalysisError("frequencies_hz: expected numbers") from None
    if f.ndim != 1 or f.size == 0 or f.size > MAX_FREQUENCIES:
        raise AnalysisError(f"frequencies_hz: expected 1 to {MAX_FREQUENCIES} frequencies in a "
                            f"1-D array, found shape {f.shape}")  # fmt: skip
    n = x.size
    periods = f * n / float(rate_hz)
    for i, (fi, k) in enumerate(zip(f, periods, strict=True)):
        if not (np.isfinite(fi) and 0 < fi < rate_hz / 2):
            raise AnalysisError(f"frequencies_hz[{i}]: expected above 0 and below the Nyquist "
                                f"frequency ({rate_hz / 2:g} Hz), found {fi!r}")  # fmt: skip
        if abs(k - round(k)) > WHOLE_PERIODS_TOL:
            raise AnalysisError(
                f"frequencies_hz[{i}]: {fi:g} Hz completes {k:.6g} periods in {n} samples at "
                f"{rate_hz:g} Hz; expected a whole number (analyse whole periods)"
            )
    bins = np.rint(periods).astype(np.int64)
    # the DFT's bins: exact for whole periods, and O(n log n) whatever the number of frequencies
    cx, cy = np.fft.rfft(x)[bins], np.fft.rfft(y)[bins]
    floor = MIN_REFERENCE_SHARE * n * max(float(np.sqrt(np.mean(x * x))), np.finfo(float).tiny)
    weak = np.flatnonzero(np.abs(cx) <= floor)
    if weak.size:
        i = int(weak[0])
        raise AnalysisError(f"frequencies_hz[{i}]: the reference has no power at {f[i]:g} Hz "
                            "(is the frequency excited?)")  # fmt: skip
    return cy / cx
