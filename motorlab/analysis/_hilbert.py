"""The band-pass + Hilbert frequency tracker on rows of a 2-D array (the kernel behind
``track_frequency(..., method="hilbert")``).

Each row is continued at both ends by its best-fitting sinusoid (the Hilbert transform is not
local: an abrupt end disturbs the phase for seconds), band-passed forwards and backwards, and
its analytic signal's unwrapped phase differenced over a short centred span. The costly steps
are done in closed form for all rows at once: the candidate sinusoid fits through geometric
series and blocked polynomial sums, the analytic signal through one fixed convolution kernel.
"""

from __future__ import annotations

import math
import sys
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["hilbert_rows"]

#: Rows processed together: 64 rows keep the temporaries (the 4096-bin periodograms of both
#: ends, the extended rows and their FFTs) within a core's L2 cache; 512 rows ran about a
#: fifth slower.
_ROW_BLOCK = 64


def _power_sums(seg: NDArray, z: NDArray) -> NDArray:
    """``sum_k seg[r, k] z[r, c] ** k`` for every row r and column c of ``z`` (complex).

    The polynomial is evaluated in blocks: with k = b q + j (b about sqrt(n)), the inner sums
    over j are one batched real matrix product with the powers z**j, and the outer sum over q a
    Horner recurrence in z**b, so about 2 sqrt(n) array operations instead of the 2 n of a
    plain Horner loop.  ``seg`` is (rows, n) real, ``z`` (rows, cols).
    """
    rows, n = seg.shape
    b = max(1, math.isqrt(n))
    q = -(-n // b)
    blocks = np.zeros((rows, q * b))
    blocks[:, :n] = seg
    blocks = blocks.reshape(rows, q, b)
    powers = np.empty((rows, b, z.shape[1]), dtype=complex)
    powers[:, 0] = 1.0
    for j in range(1, b):
        np.multiply(powers[:, j - 1], z, out=powers[:, j])
    z_b = powers[:, b - 1] * z
    # A real matrix times complex columns is the real product with the interleaved real and
    # imaginary parts: one matmul on the float64 view, no copies.
    cols = z.shape[1]
    inner = np.matmul(blocks, powers.view(np.float64)).view(complex).reshape(rows, q, cols)
    poly = inner[:, q - 1].copy()
    for k in range(q - 2, -1, -1):
        poly *= z_b
        poly += inner[:, k]
    return poly


def _sinusoid_extension_rows(seg: NDArray, rate: float, n_out: int) -> NDArray:
    """Row-wise ``analysis.frequency._sinusoid_extension``: continue each row by its sinusoid.

    The candidate least-squares fits use closed forms instead of design matrices: for
    z = exp(i w), the sums of cos, sin, cos^2, sin^2, cos sin over n = 0..N-1 are geometric
    series in z and z^2, and the projections of the segment on cos and sin are the real and
    imaginary parts of the polynomial sum(seg_n z^n) (:func:`_power_sums`), so no
    (rows x candidates x samples) trig array is ever built.

    A learning verdict calls this with two rows (the ends of one trial), where each numpy
    call costs more than its arithmetic: the entries of the normal equations, their solutions
    and the three bins of each parabola are stacked so that one call does what several did,
    and ``np.clip`` and ``np.nan_to_num`` (each the price of a dozen ufunc calls) are the
    ufuncs they stand for.  Every element sees the same operations in the same order as
    before, so the bits are the same.
    """
    rows, n = seg.shape
    seg_sum = seg.sum(axis=1)
    centred = seg - (seg_sum / n)[:, None]  # seg.mean(axis=1): the same sum over the same n
    window, nfft, freqs, lo = _periodogram_grid(n, rate)
    fx = np.fft.rfft(centred * window, nfft, axis=1)
    # The peak of |X| is that of the periodogram |X|^2 (the square is monotone), and |X| is
    # cheaper; the three bins of the parabola are squared as analysis.frequency does.
    mag = np.abs(fx[:, lo:])
    r = _row_index(rows)
    i = lo + np.argmax(mag, axis=1)
    f0 = freqs[i]
    n_bins = fx.shape[1]
    inner = (i > 0) & (i < n_bins - 1)
    ic = np.minimum(np.maximum(i, 1), n_bins - 2)
    s = np.abs(fx[r, ic + _PARABOLA]) ** 2  # (3, rows): the bins below, at and above the peak
    ok = inner & (s > 0).all(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b, c = np.log(s)
        den = a - 2 * b + c
        shift = np.where(ok & (den < 0), 0.5 * (a - c) / den, 0.0)
    f0 = f0 + _nan_to_num(shift) * (freqs[1] - freqs[0])

    cands = f0[:, None] * _CANDIDATE_SCALE  # (rows, 41)
    w = 2.0 * np.pi * cands / rate
    z = np.exp(1j * w)
    poly = _power_sums(seg, z)
    normal, rhs = _normal_equations(z, n, poly, seg_sum)
    coefs = _solve_sym3(normal, rhs, ridge=1e-12)
    ss = np.einsum("rn,rn->r", seg, seg)[:, None]
    # sum(c * b) as the sum of Python's ``sum`` (from 0: a -0.0 term becomes +0.0, which
    # ``ss - 2.0 * ...`` cannot tell apart).
    terms = coefs * rhs
    sse = ss - 2.0 * (terms[0] + terms[1] + terms[2])
    sse = sse + _quadratic_form(normal, coefs)
    best = np.minimum(np.maximum(np.argmin(sse, axis=1), 1), cands.shape[1] - 2)
    y0, y1, y2 = sse[r, best + _PARABOLA]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(den > 0, 0.5 * (y0 - y2) / den, 0.0)
    step = cands[:, 1] - cands[:, 0]
    shift = np.minimum(np.maximum(_nan_to_num(shift), -1.0), 1.0)
    f_best = cands[r, best] + shift * step

    wb = 2.0 * np.pi * f_best / rate
    zb = np.exp(1j * wb)
    poly = _power_sums(seg, zb[:, None])[:, 0]
    normal, rhs = _normal_equations(zb, n, poly, seg_sum)
    c_cos, c_sin, c_one = _solve_sym3(normal, rhs)[:, :, None]
    # c0 cos(wb m) + c1 sin(wb m) for m = n .. n + n_out - 1 as Re((c0 - i c1) exp(i wb m)),
    # the exponentials built as products of about 2 sqrt(n_out) of them (trig is the costly
    # part: ~10 ns a sample).
    step = max(1, math.isqrt(n_out))
    outer = np.exp(1j * wb[:, None] * (n + step * np.arange(-(-n_out // step)))[None, :])
    fine = np.exp(1j * wb[:, None] * np.arange(step)[None, :])
    rot = (outer[:, :, None] * fine[:, None, :]).reshape(rows, -1)[:, :n_out]
    wave = c_cos * rot.real + c_sin * rot.imag
    return c_one + wave * _fade(n_out)


#: Offsets of a parabola's three points from its middle one, as a column (for (3, rows)).
_PARABOLA = np.array([-1, 0, 1])[:, None]
_PARABOLA.setflags(write=False)
_FLOAT_MAX = float(np.finfo(float).max)


@lru_cache(maxsize=16)
def _row_index(rows: int) -> NDArray:
    """``np.arange(rows)`` (read-only, made once per number of rows)."""
    r = np.arange(rows)
    r.setflags(write=False)
    return r


def _nan_to_num(x: NDArray) -> NDArray:
    """``np.nan_to_num(x)`` of a float array (NaN -> 0, +-inf -> +-the largest float) in three
    ufunc calls: ``np.nan_to_num`` itself looks up the type's limits on every call."""
    out = np.where(np.isnan(x), 0.0, x)
    return np.minimum(np.maximum(out, -_FLOAT_MAX, out=out), _FLOAT_MAX, out=out)


@lru_cache(maxsize=16)
def _fade(n_out: int) -> NDArray:
    """The continuation's taper: 1 over its first half, a raised cosine to 0 over the second
    (read-only; the same for every trial)."""
    fade = np.ones(n_out)
    half = n_out // 2
    if half:
        fade[n_out - half :] = 0.5 * (1 + np.cos(np.pi * np.arange(1, half + 1) / half))
    fade.setflags(write=False)
    return fade


#: The 41 candidate frequencies of an end's fit, as multiples of its periodogram peak (-25 %
#: to +25 %): ``1.0 + np.linspace(-0.25, 0.25, 41)``, made once.
_CANDIDATE_SCALE = 1.0 + np.linspace(-0.25, 0.25, 41)[None, :]
_CANDIDATE_SCALE.setflags(write=False)


@lru_cache(maxsize=16)
def _periodogram_grid(n: int, rate: float) -> tuple[NDArray, int, NDArray, int]:
    """The Hann window of an n-sample end, the FFT length, its bin frequencies at ``rate`` and
    the first bin at or above 0.2 Hz: the same for every end of every trial of one length, so
    they are made once (read-only)."""
    window = np.hanning(n)
    nfft = max(4096, 1 << (4 * n - 1).bit_length())
    freqs = np.fft.rfftfreq(nfft, 1.0 / rate)
    lo = int(np.searchsorted(freqs, 0.2))
    window.setflags(write=False)
    freqs.setflags(write=False)
    return window, nfft, freqs, lo


def _int_power(z: NDArray, n: int) -> NDArray:
    # z ** n by repeated squaring: a dozen complex products instead of a complex exponential.
    result = np.ones_like(z)
    base = z.copy()
    while n:
        if n & 1:
            result *= base
        n >>= 1
        if n:
            base *= base
    return result


def _normal_equations(z: NDArray, n: int, poly: NDArray, seg_sum: NDArray):
    """Normal equations of offset + cos + sin fitted over n samples at z = exp(i w).

    Returns the six distinct entries of the symmetric normal matrix, (cos.cos, sin.sin,
    cos.sin, cos.1, sin.1, 1.1), stacked as one (6, *z.shape) array, and the right-hand side
    (cos.seg, sin.seg, 1.seg) as one (3, *z.shape) array: sums of cos, sin and their products
    over n samples are geometric series in z and z^2, (1 - z^n) / (1 - z) and the same in z^2,
    evaluated together, with the limit n where z is (numerically) 1.
    """
    z_n = _int_power(z, n)
    ratio = np.empty((2, *z.shape), dtype=complex)  # the series in z and in z^2
    powers = np.empty((2, *z.shape), dtype=complex)
    ratio[0] = z
    np.multiply(z, z, out=ratio[1])
    powers[0] = z_n
    np.multiply(z_n, z_n, out=powers[1])
    near = np.abs(1.0 - ratio) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (1.0 - powers) / (1.0 - ratio)
    q1, q2 = np.where(near, n + 0j, q)
    normal = np.empty((6, *z.shape))
    np.multiply(0.5, n + q2.real, out=normal[0])
    np.multiply(0.5, n - q2.real, out=normal[1])
    np.multiply(0.5, q2.imag, out=normal[2])
    normal[3] = q1.real
    normal[4] = q1.imag
    normal[5] = float(n)
    rhs = np.empty((3, *z.shape))
    rhs[0] = poly.real
    rhs[1] = poly.imag
    rhs[2] = seg_sum.reshape(seg_sum.shape + (1,) * (z.ndim - 1))
    return normal, rhs


# The symmetric 3 x 3 matrix's entries a..f = (0,0), (1,1), (0,1), (0,2), (1,2), (2,2) as the
# rows of ``normal``; its cofactors m00, m01, m02, m11, m12, m22 are products of them:
# b f - e e, d e - c f, c e - b d, a f - d d, c d - a e, a b - c c.
_COFACTOR_TERMS = tuple(
    np.array(v)
    for v in ([1, 3, 2, 0, 2, 0], [5, 4, 4, 5, 3, 1], [4, 2, 1, 3, 0, 2], [4, 5, 3, 3, 4, 2])
)
#: The inverse's rows (m00 m01 m02), (m01 m11 m12), (m02 m12 m22) as indices of the cofactors.
_ADJUGATE = np.array([[0, 1, 2], [1, 3, 4], [2, 4, 5]])
_DIAGONAL = np.array([0, 1, 5])
_DETERMINANT = np.array([0, 2, 3])


def _solve_sym3(normal: NDArray, rhs: NDArray, ridge: float = 0.0) -> NDArray:
    """Cramer's rule on stacks of symmetric 3 x 3 systems, elementwise (a batched LAPACK call
    costs ~1 us per system); ``ridge`` is added to the diagonal.  ``normal`` is (6, ...) as
    :func:`_normal_equations` stacks it, ``rhs`` (3, ...); returns the solutions, (3, ...).

    Each cofactor, the determinant and each solution is the same expression, term for term and
    summed left to right, as the six named products they stand for: the same bits."""
    normal = normal.copy()
    normal[_DIAGONAL] += ridge
    left, right, left2, right2 = _COFACTOR_TERMS
    cof = normal[left] * normal[right] - normal[left2] * normal[right2]
    terms = normal[_DETERMINANT] * cof[:3]  # a m00, c m01, d m02
    det = terms[0] + terms[1] + terms[2]
    prods = cof[_ADJUGATE] * rhs  # (3, 3, ...): row i holds m_i0 r0, m_i1 r1, m_i2 r2
    return (prods[:, 0] + prods[:, 1] + prods[:, 2]) / det


#: The quadratic form's six terms: (entry of ``normal``, left factor, right factor).
_FORM_ENTRY = np.array([0, 1, 5, 2, 3, 4])
_FORM_LEFT = np.array([0, 1, 2, 0, 0, 1])
_FORM_RIGHT = np.array([0, 1, 2, 1, 2, 2])


def _quadratic_form(normal: NDArray, x: NDArray) -> NDArray:
    """x' N x for the symmetric N of :func:`_normal_equations`: a x0 x0 + b x1 x1 + f x2 x2
    + 2 (c x0 x1 + d x0 x2 + e x1 x2), term for term as written."""
    t = normal[_FORM_ENTRY] * x[_FORM_LEFT] * x[_FORM_RIGHT]
    return t[0] + t[1] + t[2] + 2.0 * (t[3] + t[4] + t[5])


def hilbert_rows(
    arr: NDArray[np.float64],
    rate: float,
    *,
    band_hz: tuple[float, float],
    order: int,
    smooth_s: float,
    edge_s: float,
    t_min_s: float | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Band-pass + Hilbert frequency of every row of ``arr`` (checked by the caller).

    ``arr`` is (trials, n), finite, at ``rate`` Hz; ``band_hz`` the Butterworth pass band,
    ``order`` its order, ``smooth_s`` the phase-difference span and ``edge_s`` the seconds
    dropped at each end (see :func:`motorlab.analysis.track_frequency`). Only times from
    ``t_min_s`` on are returned when it is given. Returns (t_s (m,), f_hz (trials, m)).
    """
    from scipy import fft as sp_fft

    lo, hi = band_hz
    n_rows, n = arr.shape
    half = max(1, round(smooth_s * rate / 2.0))
    trim = max(round(edge_s * rate), half)
    if n <= 2 * trim + 2:
        return np.empty(0), np.empty((n_rows, 0))
    fit_n = min(n, max(round(3.0 * rate), 8))
    pad = round(max(6.0, 3.0 / max(lo, 0.2)) * rate)
    nyq = 0.999 * rate / 2
    band = _band_filter(order, float(lo), float(min(hi, nyq)), float(rate))
    first = trim if t_min_s is None else max(trim, math.ceil(float(t_min_s) * rate - 1e-9))
    first = min(first, n - trim)
    keep = slice(first, n - trim)
    n_ext = n + 2 * pad
    fft_n, kernel_f = _hilbert_kernel(n_ext, pad, n)
    out = np.empty((n_rows, n - trim - first))
    lo_z, hi_z = first - half, n - trim + half  # samples of z the kept frequencies need
    for start in range(0, n_rows, _ROW_BLOCK):
        block = arr[start : start + _ROW_BLOCK]
        m = block.shape[0]
        # Both ends of every row continued in one call: the head reversed, so that its
        # continuation runs backwards in time.
        ends = np.concatenate([block[:, fit_n - 1 :: -1], block[:, n - fit_n :]])
        cont = _sinusoid_extension_rows(ends, rate, pad)
        ext = np.empty((m, n_ext))
        ext[:, :pad] = cont[:m, ::-1]
        ext[:, pad : pad + n] = block
        ext[:, pad + n :] = cont[m:]
        ext -= ext.mean(axis=1, keepdims=True)
        y = _sosfiltfilt(band, ext)
        # The analytic signal z = y + i H(y), H the circular discrete Hilbert transform that
        # scipy.signal.hilbert applies over the n_ext samples; only z[pad : pad + n] is used,
        # and there H(y) is a convolution with a fixed kernel, computed by real FFTs of a fast
        # length (n_ext is often prime, where the FFT is several times slower).
        re = y[:, pad : pad + n]
        im = sp_fft.irfft(sp_fft.rfft(y, fft_n, axis=-1) * kernel_f, fft_n, axis=-1)
        im = im[:, n_ext - 1 : n_ext - 1 + n]
        # The unwrapped phase difference over 2*half samples is the sum of the wrapped
        # sample-to-sample increments (what numpy.unwrap accumulates), over the kept span only.
        a0, b0 = re[:, lo_z : hi_z - 1], im[:, lo_z : hi_z - 1]
        a1, b1 = re[:, lo_z + 1 : hi_z], im[:, lo_z + 1 : hi_z]
        inc = np.arctan2(b1 * a0 - a1 * b0, a1 * a0 + b1 * b0)  # angle of z_(k+1) conj(z_k)
        cum = np.empty((m, inc.shape[1] + 1))
        cum[:, 0] = 0.0
        np.cumsum(inc, axis=1, out=cum[:, 1:])
        f = (cum[:, 2 * half :] - cum[:, : -2 * half]) * (rate / (2.0 * np.pi * 2 * half))
        # |z| <= 1e-9 max |z|, compared as squares (np.hypot costs ~20 ns a sample).
        amp2 = re * re
        amp2 += im * im
        floor = 1e-9 * np.maximum(np.sqrt(amp2.max(axis=1, keepdims=True)), 1e-300)
        f[amp2[:, keep] <= floor * floor] = np.nan
        out[start : start + m] = f
    return np.arange(n)[keep] / rate, out


class _BandFilter(NamedTuple):
    """A band-pass as second-order sections with what ``scipy.signal.sosfiltfilt`` derives from
    it on every call: its steady-state initial conditions (``sosfilt_zi``, laid out as
    ``sosfilt``'s kernel takes them for rows) and the length of the odd extension at each end
    (its default ``padlen``)."""

    sos: NDArray
    zi: NDArray  # (1, sections, 2)
    edge: int


#: Band-pass designs kept as their bits, ``(order, lo, hi, rate)``: the second-order sections
#: and ``sosfilt_zi`` of each.  The first is the band of every learning verdict (order 3,
#: 0.2-6 Hz at 50 Hz): a live session tracks one trial after another, and the design functions
#: live in scipy.signal, which costs about a second of CPU to import.  A test designs each one
#: again with scipy and compares the bits.
_STORED_DESIGNS = {
    (3, 0.2, 6.0, 50.0): (
        (
            ("0x1.af2089897321cp-6", "0x1.af2089897321cp-5", "0x1.af2089897321cp-6",
             "0x1.0000000000000p+0", "-0x1.1ce7cf11d960cp+0", "0x1.067ae7008bd2ep-1"),
            ("0x1.0000000000000p+0", "0x0.0p+0", "-0x1.0000000000000p+0",
             "0x1.0000000000000p+0", "-0x1.6ef3a22b88a75p+0", "0x1.ca7c82b8e1a9bp-2"),
            ("0x1.0000000000000p+0", "-0x1.0000000000000p+1", "0x1.0000000000000p+0",
             "0x1.0000000000000p+0", "-0x1.f9b30a5fc1834p+0", "0x1.f3ba4c6904054p-1"),
        ),
        (
            ("0x1.e55cda572bad8p-3", "-0x1.bd1f323429712p-4"),
            ("-0x1.0da075c42d0b4p-2", "-0x1.0da075c42d07fp-2"),
            ("-0x0.0p+0", "0x0.0p+0"),
        ),
    ),
}  # fmt: skip


def _from_hex(rows) -> NDArray:
    return np.array([[float.fromhex(v) for v in row] for row in rows])


@lru_cache(maxsize=16)
def _band_filter(order: int, lo: float, hi: float, rate: float) -> _BandFilter:
    """The Butterworth band-pass (low-pass when ``lo`` is 0) as second-order sections; the
    design and its initial conditions are the same for every trial of a study, so they are made
    once (scipy's filters need the array writable; none of them writes to it), or taken from
    :data:`_STORED_DESIGNS`."""
    stored = _STORED_DESIGNS.get((order, lo, hi, rate))
    if stored is not None:
        sos, zi = _from_hex(stored[0]), _from_hex(stored[1])
    else:
        from scipy.signal import butter, sosfilt_zi

        if lo > 0:
            sos = butter(order, [lo, hi], btype="bandpass", fs=rate, output="sos")
        else:
            sos = butter(order, hi, btype="lowpass", fs=rate, output="sos")
        zi = sosfilt_zi(sos)
    # sosfiltfilt's default pad: 3 * (2 * sections + 1 - the poles and zeros at the origin).
    ntaps = 2 * sos.shape[0] + 1
    ntaps -= min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
    zi = zi.reshape(1, sos.shape[0], 2)
    zi.setflags(write=False)  # only ever scaled into a new array
    return _BandFilter(np.ascontiguousarray(sos, dtype=float), zi, 3 * ntaps)


def _sosfiltfilt(band: _BandFilter, x: NDArray) -> NDArray:
    """``scipy.signal.sosfiltfilt(band.sos, x, axis=-1)`` of the rows of a 2-D ``x``, step by
    step as scipy does it (odd extension, forward pass from the steady state of the first
    sample, backward pass from that of the last, trimmed), with the initial conditions and
    the pad made once per filter instead of once per call, and each pass the kernel that
    ``scipy.signal.sosfilt`` runs (:func:`_sosfilt_rows`): the same bits, at about a third of
    scipy's cost for the two rows of a learning verdict.  ``x`` must be longer than
    ``band.edge + 1`` samples."""
    sos, zi, edge = band
    x = np.asarray(x, dtype=float)
    if x.shape[1] <= edge:
        raise ValueError(f"x: expected more than {edge} samples, found {x.shape[1]}")
    ext = np.concatenate(
        (2 * x[:, :1] - x[:, edge:0:-1], x, 2 * x[:, -1:] - x[:, -2 : -(edge + 2) : -1]), axis=1
    )
    y = _sosfilt_rows(sos, ext, zi * ext[:, :1, None])
    back = np.array(y[:, ::-1], order="C")
    back = _sosfilt_rows(sos, back, zi * back[:, :1, None])
    return back[:, ::-1][:, edge:-edge]


def _sosfilt_rows(sos: NDArray, x: NDArray, zi: NDArray) -> NDArray:
    """``scipy.signal.sosfilt(sos, x, axis=-1, zi=zi)[0]`` for a C-contiguous float64 2-D ``x``
    that the caller owns (it is filtered in place and returned), ``zi`` (rows, sections, 2) C-
    contiguous float64: scipy's own kernel (``scipy.signal._sosfilt._sosfilt``, what
    ``sosfilt`` calls after moving axes, checking and copying its arguments), which costs less
    than ``sosfilt``'s Python around it for short rows.  Where the kernel cannot be imported
    (a scipy that moved it), ``sosfilt`` itself.  Where scipy.signal is not imported yet and
    the work is small (a live session's verdict: a few milliseconds), :func:`_sosfilt_python`:
    the same bits, without the second of CPU that importing scipy.signal costs."""
    if "scipy.signal" not in sys.modules and x.size * sos.shape[0] <= _PYTHON_SOSFILT_MAX:
        return _sosfilt_python(sos, x, zi)
    kernel = _sosfilt_kernel()
    if kernel is None:  # a scipy without the kernel
        from scipy.signal import sosfilt

        return sosfilt(sos, x, axis=-1, zi=np.moveaxis(zi, 1, 0))[0]
    kernel(sos, x, zi)
    return x


#: Sample-sections (samples x sections) up to which :func:`_sosfilt_rows` filters in Python
#: where scipy.signal is not imported: about 0.1 s at ~0.5 us each, a tenth of the import.  A
#: verdict's two rows of a 120 s trial are 45,000; a batch of many rows imports scipy.signal.
_PYTHON_SOSFILT_MAX = 200_000


def _sosfilt_python(sos: NDArray, x: NDArray, zi: NDArray) -> NDArray:
    """scipy's sosfilt kernel in Python floats (IEEE doubles, each operation rounded as the
    compiled loop rounds it): per sample, per section, the transposed direct form II
    ``y = b0 x + z0; z0 = b1 x - a1 y + z1; z1 = b2 x - a2 y``.  ``x`` is filtered in place
    and returned, as the kernel does (``zi`` is left alone)."""
    sections = [tuple(row) for row in sos.tolist()]
    for i, state in enumerate(zi.tolist()):
        row = x[i].tolist()
        for n, v in enumerate(row):
            for (b0, b1, b2, _, a1, a2), z in zip(sections, state, strict=True):
                y = b0 * v + z[0]
                z[0] = b1 * v - a1 * y + z[1]
                z[1] = b2 * v - a2 * y
                v = y
            row[n] = v
        x[i] = row
    return x


@lru_cache(maxsize=1)
def _sosfilt_kernel():
    """The compiled kernel of ``scipy.signal.sosfilt`` (scipy >= 0.16), or None if this scipy
    keeps it elsewhere (then the public function is called)."""
    try:
        from scipy.signal._sosfilt import _sosfilt
    except ImportError:  # pragma: no cover
        return None
    return _sosfilt


@lru_cache(maxsize=8)
def _hilbert_kernel(n_ext: int, first: int, count: int) -> tuple[int, NDArray]:
    """FFT length and kernel spectrum giving Im(scipy.signal.hilbert(y))[first : first + count].

    That imaginary part is the circular convolution of y (length n_ext) with g, the imaginary
    part of the analytic signal of a unit impulse.  Output m needs g[(m - k) mod n_ext] for all
    k, so the kernel is laid out as h[j] = g[(j + first - n_ext + 1) mod n_ext] over
    j < n_ext + count - 1; a circular convolution of any length L >= n_ext + count - 1 then
    wraps nothing for the outputs j = n_ext - 1 .. n_ext + count - 2, which are the wanted m.
    """
    from scipy import fft as sp_fft

    # scipy.signal.hilbert(impulse).imag, its steps (scipy.signal not imported for it).
    impulse = np.zeros(n_ext)
    impulse[0] = 1.0
    spectrum = sp_fft.fft(impulse, n_ext)
    half = (n_ext + 1) // 2
    zero_from = n_ext // 2 + 1 if n_ext % 2 == 0 else half
    spectrum[1:half] *= 2.0
    spectrum[zero_from:] = 0.0
    g = sp_fft.ifft(spectrum).imag
    span = n_ext + count - 1
    fft_n = sp_fft.next_fast_len(span, real=True)
    h = np.zeros(fft_n)
    h[:span] = g[(np.arange(span) + first - n_ext + 1) % n_ext]
    kernel_f = sp_fft.rfft(h)
    kernel_f.setflags(write=False)
    return fft_n, kernel_f
