"""Hand-excitation frequency: decimation, frequency tracking, one number per trial.

Two trackers are offered for the hand position ``x1``:

``"spectrogram"``
    The source's ridge: a short-time Fourier transform with a 2.58 s Hamming window (129
    samples at 50 Hz), hop 0.02 s (one sample at 50 Hz), and the frequency of maximum power
    at every window centre.
    The source read the ridge off raw 0.39 Hz bins; here the spectrum is zero-padded and the
    peak refined by parabolic interpolation of the log power, so the ridge is continuous.
    The long window still smears fast changes (see ``docs/estimators.md``).

``"hilbert"``
    A zero-phase band-pass, the analytic signal, and the unwrapped phase differenced over a
    short centred span (``smooth_s``), i.e. the mean instantaneous frequency over that span.
    It follows the catch far more closely than the spectrogram.

Every length is given in seconds, so a tracker's answer does not depend on the sampling rate.
:func:`track_frequency_rows` tracks many trials (rows) at once; :func:`track_frequency` is it
on one row. All functions are pure: arrays in, arrays or floats out.
"""

from __future__ import annotations

import functools
import math
import sys
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.errors import AnalysisError, did_you_mean

__all__ = [
    "METHODS",
    "SPECTROGRAM_BIN_HZ",
    "SPECTROGRAM_HOP_S",
    "SPECTROGRAM_WINDOW_S",
    "decimate",
    "learning_verdict",
    "spectrogram_window_samples",
    "track_frequency",
    "track_frequency_rows",
    "trial_frequency",
]

METHODS = ("spectrogram", "hilbert")
#: The source's spectrogram window, 129 samples at 50 Hz (2.58 s).
SPECTROGRAM_WINDOW_S = 129 / 50.0
#: The source's hop, one sample at 50 Hz.
SPECTROGRAM_HOP_S = 1 / 50.0
#: Zero-padded bin width: the 1024-point FFT at 50 Hz (0.049 Hz).
SPECTROGRAM_BIN_HZ = 50.0 / 1024
Method = Literal["spectrogram", "hilbert"]
Verdict = Literal["above", "below", "within", "none"]


def _as_signal(x: ArrayLike, name: str = "x") -> NDArray[np.float64]:
    # A field of a packed record array (a trial's samples) is an unaligned strided view, on
    # which scipy's polyphase filter returns NaN: always work on an aligned contiguous array.
    arr = np.ascontiguousarray(x, dtype=float)
    if arr.ndim != 1:
        raise AnalysisError(f"{name}: expected a 1-D signal, found an array of shape {arr.shape}")
    bad = int(np.count_nonzero(~np.isfinite(arr)))
    if bad:
        raise AnalysisError(
            f"{name}: expected finite samples, found {bad} NaN/inf of {arr.size}; "
            "split the recording at the gap or fill it before tracking"
        )
    return arr


def _as_rows(x: ArrayLike) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(x, dtype=float)
    if arr.ndim != 2:
        raise AnalysisError(f"x: expected a 2-D array (trials x samples), found shape {arr.shape}")
    bad = int(np.count_nonzero(~np.isfinite(arr)))
    if bad:
        raise AnalysisError(
            f"x: expected finite samples, found {bad} NaN/inf of {arr.size}; "
            "split the recording at the gap or fill it before tracking"
        )
    return arr


def _check_rate(rate_hz: float) -> float:
    rate = float(rate_hz)
    if not math.isfinite(rate) or rate <= 0:
        raise AnalysisError(f"rate_hz: expected a positive sampling rate, found {rate_hz!r}")
    return rate


def decimate(
    x: ArrayLike, rate_hz: float, *, target_hz: float = 50.0
) -> tuple[NDArray[np.float64], float]:
    """Low-pass and down-sample a signal by an integer factor, without phase shift.

    Parameters
    ----------
    x : array_like, shape (n,)
        Samples at ``rate_hz`` (any unit; the hand position ``x1`` in m in practice).
    rate_hz : float
        Sampling rate of ``x`` in Hz (500 or 1000 for the haptic loop).
    target_hz : float, keyword-only
        Wanted rate in Hz (50 in the source). ``rate_hz / target_hz`` must be an integer.

    Returns
    -------
    y : ndarray, shape (ceil(n / q),)
        ``y[i]`` is the filtered signal at the time of input sample ``i * q`` (q the factor),
        so sample times stay ``i / target_hz`` from the same origin.
    new_rate_hz : float
        ``rate_hz / q``.

    Raises
    ------
    AnalysisError
        If the factor is not a positive integer, or ``x`` holds NaN/inf (a filter would spread
        them over the whole trial; split or fill gaps first).

    Notes
    -----
    The anti-alias filter is the zero-phase polyphase FIR of :func:`scipy.signal.resample_poly`
    (Kaiser window, beta 5, cut-off at the new Nyquist rate). The signal is padded with a
    straight line fitted at each end so that the ends do not ring as they would if the signal
    were padded with zeros. A factor of 1 returns a copy.
    """
    arr = _as_signal(x)
    rate = _check_rate(rate_hz)
    target = _check_rate(target_hz)
    ratio = rate / target
    factor = round(ratio)
    if factor < 1 or abs(ratio - factor) > 1e-9 * max(1.0, ratio):
        raise AnalysisError(
            f"decimate: rate_hz / target_hz must be a positive integer, found "
            f"{rate:g} / {target:g} = {ratio:g}; choose a target that divides the rate"
        )
    if factor == 1:
        return arr.copy(), rate
    if arr.size < 2:
        return arr[::factor].copy(), rate / factor
    return _resample_down(arr, factor), rate / factor


def _resample_down(arr: NDArray[np.float64], factor: int) -> NDArray[np.float64]:
    """``scipy.signal.resample_poly(arr, 1, factor, window=("kaiser", 5.0), padtype="line")``,
    step by step as scipy does it: the filter zero-padded so that the outputs fall on the input
    samples ``i * factor``, one ``upfirdn`` with line padding, the excess removed.

    Two kernels give the same bits: scipy's compiled ``upfirdn`` where ``scipy.signal`` is
    already imported (a batch analysis), else :func:`_upfirdn_down` in numpy.  Importing
    ``scipy.signal`` costs about a second of CPU, far more than any one call: a live session's
    verdict after each trial then never pays for it."""
    h, n_pre_remove = _padded_fir(factor, arr.size)
    n_out = -(-arr.size // factor)
    if "scipy.signal" in sys.modules:
        from scipy.signal import upfirdn

        y = upfirdn(h, arr, 1, factor, mode="line")
        return np.asarray(y[n_pre_remove : n_pre_remove + n_out], dtype=float)
    return _upfirdn_down(h, arr, factor, n_pre_remove, n_out)


def _upfirdn_down(
    h: NDArray[np.float64], x: NDArray[np.float64], q: int, first: int, count: int
) -> NDArray[np.float64]:
    """``scipy.signal.upfirdn(h, x, 1, q, mode="line")[first : first + count]`` in numpy, to
    the bit, for ``x`` of at least two samples.

    upfirdn's C loop sums each output tap by tap in order, from zero: output ``k`` is
    ``0 + x_e[k q - L + 1] h[L - 1] + ... + x_e[k q] h[0]`` (``L`` taps), ``x_e`` the input
    extended at each end along the line through its first and last samples (``x[0] + j s``
    before it, ``x[-1] + j s`` after it, ``s = (x[-1] - x[0]) / (n - 1)``).  Here every product
    is one element of a (taps, outputs) array and ``np.add.reduce`` over its first axis adds
    the rows in order, vectorised over the outputs (numpy sums pairwise only along the
    contiguous axis; a zero column keeps that axis the outputs' when there is one output).
    The product rows are contiguous slices of the extended signal laid out by phase
    (``c[p, r] = x_e[start + r q + p]``): tap ``m = a q + p`` of every output is ``c[p, a:]``.
    """
    n = x.size
    taps = h.size
    h_rev = h[::-1]
    blocks, rest = divmod(taps, q)
    rows = count + blocks - 1 + (rest > 0)
    start = first * q - taps + 1  # the extended signal's index of output 0's first tap
    before = max(0, -start)
    after = max(0, start + rows * q - n)
    slope = (x[n - 1] - x[0]) / (n - 1)
    ext = np.concatenate((
        x[0] + np.arange(-before, 0, dtype=float) * slope,
        x,
        x[n - 1] + np.arange(1, after + 1, dtype=float) * slope,
    ))  # fmt: skip
    start += before
    phases = np.ascontiguousarray(ext[start : start + rows * q].reshape(rows, q).T)
    products = np.empty((taps, count + 1))
    products[:, count] = 0.0
    if blocks:
        item = phases.itemsize
        by_block = np.ndarray(
            (blocks, q, count), dtype=float, buffer=phases, strides=(item, item * rows, item)
        )
        np.multiply(
            h_rev[: blocks * q].reshape(blocks, q, 1),
            by_block,
            out=products[: blocks * q, :count].reshape(blocks, q, count),
        )
    if rest:
        np.multiply(
            h_rev[blocks * q :, None],
            phases[:rest, blocks : blocks + count],
            out=products[blocks * q :, :count],
        )
    return np.add.reduce(products, axis=0, initial=0.0)[:count]


@functools.lru_cache(maxsize=16)
def _padded_fir(factor: int, n_in: int) -> tuple[NDArray[np.float64], int]:
    """resample_poly's filter for down-sampling ``n_in`` samples by ``factor`` (up 1), padded
    with the zeros it adds, and the number of leading outputs it drops (read-only)."""
    window = _antialias_fir(factor)
    half_len = (window.size - 1) // 2
    n_pre_pad = factor - half_len % factor
    n_pre_remove = (half_len + n_pre_pad) // factor
    n_out = -(-n_in // factor)
    n_post_pad = 0
    # scipy's loop: enough trailing zeros for n_out outputs after the dropped ones (upfirdn
    # gives (n_in - 1 + taps - 1) // factor + 1 outputs).
    taps = window.size + n_pre_pad
    while (n_in + taps + n_post_pad - 2) // factor + 1 < n_out + n_pre_remove:
        n_post_pad += 1
    h = np.concatenate((np.zeros(n_pre_pad), window, np.zeros(n_post_pad)))
    h.setflags(write=False)
    return h, n_pre_remove


#: Shape parameter of the Kaiser window of the anti-alias filter (resample_poly's default).
KAISER_BETA = 5.0


#: Chebyshev coefficients of exp(-x) I0(x) for 0 <= x <= 8 (Cephes' ``i0``, which
#: scipy.special.i0 evaluates).
_I0_CHEBYSHEV = (
    -4.4153416464793395e-18, 3.3307945188222384e-17, -2.431279846547955e-16,
    1.715391285555133e-15, -1.1685332877993451e-14, 7.676185498604936e-14,
    -4.856446783111929e-13, 2.95505266312964e-12, -1.726826291441556e-11,
    9.675809035373237e-11, -5.189795601635263e-10, 2.6598237246823866e-09,
    -1.300025009986248e-08, 6.046995022541919e-08, -2.670793853940612e-07,
    1.1173875391201037e-06, -4.4167383584587505e-06, 1.6448448070728896e-05,
    -5.754195010082104e-05, 0.00018850288509584165, -0.0005763755745385824,
    0.0016394756169413357, -0.004324309995050576, 0.010546460394594998,
    -0.02373741480589947, 0.04930528423967071, -0.09490109704804764,
    0.17162090152220877, -0.3046826723431984, 0.6767952744094761,
)  # fmt: skip


def _i0(x: float) -> float:
    """The modified Bessel function I0 at ``0 <= x <= 8`` as scipy.special.i0 computes it: the
    C library's ``exp`` (``math.exp`` is it) times Cephes' Chebyshev series, in its order.

    ``np.i0`` evaluates the same series but with numpy's own ``exp``, whose SIMD kernels
    (AVX-512 on some processors) give other last bits than the C library's; this one gives
    scipy's on every machine."""
    y = x / 2.0 - 2.0
    b0, b1, b2 = _I0_CHEBYSHEV[0], 0.0, 0.0
    for c in _I0_CHEBYSHEV[1:]:
        b2 = b1
        b1 = b0
        b0 = y * b1 - b2 + c
    return math.exp(x) * (0.5 * (b0 - b2))


def _kaiser(numtaps: int, beta: float) -> NDArray[np.float64]:
    """``scipy.signal.windows.kaiser(numtaps, beta)`` (symmetric, ``beta <= 8``), its bits."""
    if not (numtaps >= 2 and 0.0 <= beta <= 8.0):  # :func:`_i0` holds on [0, 8] only
        raise ValueError(
            f"_kaiser: expected numtaps >= 2 and 0 <= beta <= 8, found {numtaps}, {beta}"
        )
    n = np.arange(numtaps, dtype=float)
    alpha = (numtaps - 1) / 2.0
    arg = beta * np.sqrt(1 - ((n - alpha) / alpha) ** 2.0)
    return np.array([_i0(float(v)) for v in arg]) / _i0(beta)


@functools.lru_cache(maxsize=8)
def _antialias_fir(factor: int) -> NDArray[np.float64]:
    """The FIR :func:`scipy.signal.resample_poly` designs for down-sampling by ``factor``:
    ``firwin(20 * factor + 1, 1 / factor, window=("kaiser", 5.0))``, designed once (every trial
    of a study uses the same one), in numpy with scipy's operations in scipy's order (the
    same bits): the ideal low-pass ``c sinc(c m)`` (cut-off ``c`` at the new Nyquist rate,
    ``m`` the taps' offsets from the centre) times the Kaiser window (:func:`_kaiser`),
    scaled to unit gain at zero frequency."""
    numtaps = 2 * 10 * factor + 1
    cutoff = 1.0 / factor
    m = np.arange(numtaps, dtype=float) - 0.5 * (numtaps - 1)
    taps = cutoff * np.sinc(cutoff * m) * _kaiser(numtaps, KAISER_BETA)
    taps /= np.sum(taps)
    taps.setflags(write=False)
    return taps


def _check_band(
    band_hz: tuple[float, float], rate: float, *, name: str = "band_hz"
) -> tuple[float, float]:
    lo, hi = (float(v) for v in band_hz)
    if not (0.0 <= lo < hi <= rate / 2):
        raise AnalysisError(
            f"{name}: expected 0 <= low < high <= Nyquist ({rate / 2:g} Hz), found {band_hz!r}"
        )
    return lo, hi


def spectrogram_window_samples(window_s: float, rate_hz: float) -> int:
    """Samples of a spectrogram window of ``window_s`` seconds at ``rate_hz`` (at least 3)."""
    return max(3, round(float(window_s) * float(rate_hz)))


@functools.lru_cache(maxsize=16)
def _dft_basis(n_win: int, nfft: int, k_lo: int, k_hi: int) -> tuple[NDArray, NDArray]:
    """Hamming-windowed cosines and sines of the zero-padded DFT bins ``k_lo..k_hi``
    (n_win, 2 bins) and their column sums; the same for every trial of a study (read-only)."""
    win = np.hamming(n_win)
    arg = 2.0 * np.pi * np.outer(np.arange(n_win), np.arange(k_lo, k_hi + 1)) / nfft
    basis = np.concatenate([win[:, None] * np.cos(arg), win[:, None] * np.sin(arg)], axis=1)
    basis_sum = basis.sum(axis=0)
    basis.setflags(write=False)
    basis_sum.setflags(write=False)
    return basis, basis_sum


def _spectrogram_rows(
    x: NDArray[np.float64],
    rate: float,
    *,
    window_s: float,
    hop_s: float,
    bin_hz: float,
    band_hz: tuple[float, float],
    interpolate: bool,
    t_min_s: float | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    n_win = spectrogram_window_samples(window_s, rate)
    hop = max(1, round(float(hop_s) * rate))
    if not (math.isfinite(bin_hz) and bin_hz > 0):
        raise AnalysisError(f"bin_hz: expected a positive bin width in Hz, found {bin_hz!r}")
    # Zero-padding to bins of bin_hz whatever the rate (1024 points at 50 Hz, the default):
    # the ridge then does not depend on the rate the hand position was sampled at.
    nfft = max(n_win, round(rate / float(bin_hz)))
    lo, hi = _check_band(band_hz, rate)
    n_rows, n = x.shape
    n_frames = (n - n_win) // hop + 1 if n >= n_win else 0
    t_all = (np.arange(n_frames) * hop + (n_win - 1) / 2.0) / rate
    first = 0 if t_min_s is None else int(np.searchsorted(t_all, float(t_min_s) - 1e-12))
    t = t_all[first:]
    out = np.empty((n_rows, t.size))
    if t.size == 0:
        return t, out
    df = rate / nfft
    # Only the zero-padded FFT bins inside the band are needed (plus one each side for the
    # interpolation), so a real matrix product replaces the full FFT: the same numbers, ~8x less.
    k_lo = max(0, math.ceil(lo / df) - 1)
    k_hi = min(nfft // 2, math.floor(hi / df) + 1)
    k = np.arange(k_lo, k_hi + 1)
    basis, basis_sum = _dft_basis(n_win, nfft, k_lo, k_hi)
    n_k = k.size
    inside = (k * df >= lo) & (k * df <= hi)
    for row in range(n_rows):
        frames = np.lib.stride_tricks.sliding_window_view(x[row, first * hop :], n_win)[::hop]
        # A contiguous copy: a product on the overlapping strided view skips BLAS (~10x).
        frames = np.ascontiguousarray(frames[: t.size])
        spec = frames @ basis
        # Remove each frame's mean (its DC leaks through the Hamming main lobe up to ~0.8 Hz).
        spec -= frames.mean(axis=1)[:, None] * basis_sum[None, :]
        power = spec[:, :n_k] ** 2 + spec[:, n_k:] ** 2
        masked = np.where(inside[None, :], power, -np.inf)
        idx = np.argmax(masked, axis=1)
        rows = np.arange(power.shape[0])
        peak = power[rows, idx]
        f = (k_lo + idx).astype(float)
        if interpolate:
            # Parabola through the log power of the peak bin and its neighbours; the Hamming
            # main lobe is close to Gaussian, for which this is nearly exact.
            has_both = (idx > 0) & (idx < n_k - 1)
            i0 = np.clip(idx - 1, 0, n_k - 1)
            i2 = np.clip(idx + 1, 0, n_k - 1)
            with np.errstate(divide="ignore", invalid="ignore"):
                a = np.log(power[rows, i0])
                b = np.log(peak)
                c = np.log(power[rows, i2])
                denom = a - 2.0 * b + c
                delta = np.where(has_both & (denom < 0), 0.5 * (a - c) / denom, 0.0)
            f += np.clip(np.nan_to_num(delta), -0.5, 0.5)
        f *= df
        f[~(peak > 0)] = np.nan  # a frame with no power has no frequency
        out[row] = f
    return t, out


def track_frequency_rows(
    x: ArrayLike,
    rate_hz: float,
    *,
    method: Method = "spectrogram",
    band_hz: tuple[float, float] = (0.3, 4.0),
    window_s: float = SPECTROGRAM_WINDOW_S,
    hop_s: float = SPECTROGRAM_HOP_S,
    bin_hz: float = SPECTROGRAM_BIN_HZ,
    interpolate: bool = True,
    filter_band_hz: tuple[float, float] = (0.2, 6.0),
    filter_order: int = 3,
    smooth_s: float = 0.1,
    edge_s: float = 0.5,
    t_min_s: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`track_frequency` of every row of a 2-D array (trials of one length) at once.

    Parameters
    ----------
    x : array_like, shape (trials, n)
        Hand positions (m), finite, at ``rate_hz``.
    rate_hz, method, band_hz, window_s, hop_s, bin_hz, interpolate, filter_band_hz,
    filter_order, smooth_s, edge_s
        As in :func:`track_frequency`.
    t_min_s : float, optional
        Return only times from this one on (s): the power analysis needs the ridge from the L0
        window on, and the earlier frames are most of the cost.

    Returns
    -------
    t_s : ndarray, shape (m,)
        Times in s, as :func:`track_frequency` gives them.
    f_hz : ndarray, shape (trials, m)
        The frequency of each row; row ``i`` equals ``track_frequency(x[i], ...)``.
    """
    if method not in METHODS:
        raise AnalysisError(
            f"method: expected one of {', '.join(METHODS)}, found {method!r}"
            + did_you_mean(method, METHODS)
        )
    arr = _as_rows(x)
    rate = _check_rate(rate_hz)
    for name, value in (("window_s", window_s), ("hop_s", hop_s), ("edge_s", edge_s)):
        if not (math.isfinite(float(value)) and float(value) > 0):
            raise AnalysisError(f"{name}: expected a positive length in s, found {value!r}")
    if method == "spectrogram":
        return _spectrogram_rows(
            arr,
            rate,
            window_s=float(window_s),
            hop_s=float(hop_s),
            bin_hz=float(bin_hz),
            band_hz=band_hz,
            interpolate=bool(interpolate),
            t_min_s=t_min_s,
        )
    from motorlab.analysis._hilbert import hilbert_rows

    return hilbert_rows(
        arr,
        rate,
        band_hz=_check_band(filter_band_hz, rate, name="filter_band_hz"),
        order=int(filter_order),
        smooth_s=float(smooth_s),
        edge_s=float(edge_s),
        t_min_s=t_min_s,
    )


def track_frequency(
    x: ArrayLike,
    rate_hz: float,
    *,
    method: Method = "spectrogram",
    band_hz: tuple[float, float] = (0.3, 4.0),
    window_s: float = SPECTROGRAM_WINDOW_S,
    hop_s: float = SPECTROGRAM_HOP_S,
    bin_hz: float = SPECTROGRAM_BIN_HZ,
    interpolate: bool = True,
    filter_band_hz: tuple[float, float] = (0.2, 6.0),
    filter_order: int = 3,
    smooth_s: float = 0.1,
    edge_s: float = 0.5,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Instantaneous excitation frequency of a signal over time.

    Every length is in seconds and every resolution in Hz, so the answer does not depend on
    the rate ``x`` is sampled at: the 500 Hz recording and its 50 Hz decimation give the same
    ridge (to well under 1 %; the 50 Hz one is ten times cheaper).

    Parameters
    ----------
    x : array_like, shape (n,)
        Hand position in m (any unit works), usually after :func:`decimate` to 50 Hz. Must be
        finite: NaN/inf raise :class:`~motorlab.errors.AnalysisError`.
    rate_hz : float
        Sampling rate of ``x`` in Hz.
    method : {"spectrogram", "hilbert"}, keyword-only
        The tracker (see the module notes).
    band_hz : (float, float)
        Spectrogram: search band for the ridge in Hz (default 0.3-4 Hz).
    window_s : float
        Spectrogram: Hamming window length in s (default 2.58 s, the source's 129 samples at
        50 Hz); ``round(window_s * rate_hz)`` samples.
    hop_s : float
        Spectrogram: time between successive windows in s (default 0.02 s, the source's one
        sample at 50 Hz); rounded to a whole number of samples, at least one.
    bin_hz : float
        Spectrogram: width of the zero-padded FFT bins in Hz (default 50/1024 = 0.049 Hz, the
        1024-point FFT at 50 Hz), refined by ``interpolate``.
    interpolate : bool
        Spectrogram: refine the peak by a parabola through the log power of the peak bin and
        its two neighbours (default True; False gives raw bin frequencies).
    filter_band_hz : (float, float)
        Hilbert: pass band of the zero-phase Butterworth band-pass in Hz (default 0.2-6 Hz:
        a fast frequency change spreads the spectrum well below and above the carrier, and a
        narrower band slows the tracked change; see ``docs/estimators.md``).
    filter_order : int
        Hilbert: Butterworth order (applied forwards and backwards, so twice the attenuation).
    smooth_s : float
        Hilbert: span in s over which the unwrapped phase is differenced (a centred moving
        mean of the instantaneous frequency). Default 0.1 s.
    edge_s : float
        Hilbert: seconds dropped at each end (default 0.5 s). Each end is first continued by
        its best-fitting sinusoid, so the remaining end transients are small.

    Returns
    -------
    t_s : ndarray, shape (m,)
        Times in s from the first sample of ``x`` (window centres for the spectrogram:
        ``(j * hop + (window - 1) / 2) / rate_hz`` with hop and window in samples; sample
        times for the Hilbert tracker).
    f_hz : ndarray, shape (m,)
        Frequency in Hz at each time. NaN where there is no signal (a window with zero power,
        or a vanishing analytic amplitude). Both arrays are empty if ``x`` is shorter than
        one window (spectrogram) or than twice ``edge_s`` (Hilbert).

    Raises
    ------
    AnalysisError
        Unknown method, bad band or lengths, NaN in ``x``.

    Notes
    -----
    The 2.58 s spectrogram needs about two cycles per window: below ~0.7 Hz the tone and its
    mirror image at -f share the Hamming main lobe and the ridge is biased by a few
    hundredths of a Hz. The Hilbert tracker has no such floor above its band's low edge.
    This is :func:`track_frequency_rows` on one row.
    """
    arr = _as_signal(x)
    t, f = track_frequency_rows(
        arr[None, :],
        rate_hz,
        method=method,
        band_hz=band_hz,
        window_s=window_s,
        hop_s=hop_s,
        bin_hz=bin_hz,
        interpolate=interpolate,
        filter_band_hz=filter_band_hz,
        filter_order=filter_order,
        smooth_s=smooth_s,
        edge_s=edge_s,
    )
    return t, f[0]


def trial_frequency(
    x: ArrayLike,
    rate_hz: float,
    *,
    method: Method = "spectrogram",
    window_s: tuple[float, float] | None = None,
    **track_kwargs: object,
) -> float:
    """One excitation frequency for a trial: the median of the tracked frequency.

    Parameters
    ----------
    x : array_like, shape (n,)
        Hand position (m), finite, at ``rate_hz``. Decimate first for speed; any rate works.
    rate_hz : float
        Sampling rate in Hz.
    method : {"spectrogram", "hilbert"}, keyword-only
        Tracker passed to :func:`track_frequency`.
    window_s : (float, float), optional
        Only tracked times ``start <= t_s <= end`` (s from the first sample) count. Default:
        every tracked time.
    **track_kwargs
        Passed on to :func:`track_frequency`.

    Returns
    -------
    float
        Median frequency in Hz over the window, ignoring NaN; NaN if no tracked time falls in
        the window or none has a frequency (e.g. a trial shorter than the spectrogram window).
    """
    t, f = track_frequency(x, rate_hz, method=method, **track_kwargs)
    if window_s is not None:
        start, end = (float(v) for v in window_s)
        if end < start:
            raise AnalysisError(
                f"window_s: expected (start, end) with start <= end, found {window_s!r}"
            )
        f = f[(t >= start) & (t <= end)]
    f = f[np.isfinite(f)]
    return float(np.median(f)) if f.size else math.nan


def learning_verdict(f_hz: float, target_hz: float, *, tolerance: float) -> Verdict:
    """Feedback after a learning trial: was the excitation above, below or within tolerance?

    Parameters
    ----------
    f_hz : float
        The trial's excitation frequency in Hz (:func:`trial_frequency`).
    target_hz : float
        The system's natural frequency fn in Hz.
    tolerance : float, keyword-only
        Relative band: ``|f - target| <= tolerance * target`` is "within" (the protocol's
        ``learning.criterion.tolerance``, 5 % in the source; the boundary counts as within).

    Returns
    -------
    {"above", "below", "within", "none"}
        "none" when ``f_hz`` is NaN (no movement could be tracked); it never counts as within.
    """
    target = float(target_hz)
    if not math.isfinite(target) or target <= 0:
        raise AnalysisError(f"target_hz: expected a positive frequency, found {target_hz!r}")
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise AnalysisError(f"tolerance: expected a non-negative fraction, found {tolerance!r}")
    f = float(f_hz)
    if not math.isfinite(f):
        return "none"
    # A small slack so that a frequency printed exactly on the boundary is not split by rounding.
    if abs(f - target) <= tolerance * target * (1 + 1e-12):
        return "within"
    return "above" if f > target else "below"
