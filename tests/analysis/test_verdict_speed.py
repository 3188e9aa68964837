"""The learning verdict's tracker gives the bits it gave before its per-call set-up was made
once: the band-pass's initial conditions and pad, the decimation's padded filter, the end fits'
window, FFT grid and candidate scale, and the continuation's taper.

``OLD_DIGEST`` is the SHA-256 of every array below as the code *before* that change produced
them, and ``OLD_VERDICTS`` the frequencies ``excitation_frequency`` returned for the first
cases (the commit that adds this test says so): references from outside the code under test.
The cases interleave rates (250 to 2,000 Hz), durations (0.04 to 30 s), settle times, bands,
orders and numbers of rows, so that a cached array a call altered, or one reused for the
wrong length, would show in a later case; the hostile ones (NaN, constant, two samples, a
step, a pure tone at the band's edge) give what they gave.  The two helpers that replace
scipy calls are also checked against scipy itself, bit for bit.

The end fits were later rewritten to make fewer numpy calls (stacked normal equations,
cofactors and parabola bins, ufuncs for ``np.clip`` and ``np.nan_to_num``) and the filter pass
to call ``sosfilt``'s kernel: the code before that change is kept below (``_old_*``, copied
from it) as the reference the new code must equal bit for bit, on seeded and hostile ends,
and with it in place the verdicts of many trials of several protocols are the same floats.
"""

from __future__ import annotations

import hashlib
import math
import warnings

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.signal import resample_poly, sosfiltfilt

from motorlab.analysis import _hilbert
from motorlab.analysis import frequency as fr
from motorlab.analysis.frequency import (
    decimate,
    learning_verdict,
    track_frequency,
    track_frequency_rows,
)
from motorlab.analysis.learning import excitation_frequency

OLD_DIGEST = "717ea93a4ee71a60730705fdbdf82c2ec62e9d5acf36498c92332204a10c5cf6"
# fmt: off
OLD_VERDICTS = [
    "0x1.4edd4b54396b6p+0", "0x1.dd07fdbca4af5p+0", "0x1.9d5d12a70a06ap+0", "0x1.f43d645ea8e5bp-1",
    "0x1.55d1a2100aa31p+0", "0x1.601b76ab8d6bap+0", "0x1.56f34b3bc3a47p-1", "0x1.ca6600647c4aep+0",
    "0x1.380c57c82d529p+0", "0x1.eda460d7d909ep+0", "0x1.49c853ea15af8p+0", "0x1.d3e482e5a53bep-1",
    "0x1.a92b109ab4c78p+0", "0x1.24a270473e16ep+0", "0x1.70e06aa8d6123p+0", "0x1.d2d6e431ac1d2p+0",
    "0x1.a820d47ad68f7p+0", "0x1.d0c019f2a7dd5p+0", "0x1.a1cd22b2db38ap+0", "0x1.b0ae669aa8489p+0",
    "0x1.52f01d80bd83cp+0", "0x1.1390f795b9dfap+1", "0x1.5f0084e479e17p+0", "0x1.2f87bb9add186p+0",
    "0x1.8ef50e6c827a9p+0", "0x1.6f4a7222b35c4p+0", "0x1.d3ca2da9db95ap+0",
]
# fmt: on

#: (rate_hz, duration_s, settle_s): the simulated S1 trial (500 Hz, 10 s) first and last.
PROTOCOLS = [(500.0, 10.0, 2.0), (1000.0, 15.0, 2.0), (250.0, 4.5, 2.0), (2000.0, 3.0, 2.0),
             (500.0, 30.0, 5.0), (500.0, 2.9, 2.0), (100.0, 7.3, 0.5), (50.0, 10.0, 2.0),
             (500.0, 10.0, 2.0)]  # fmt: skip


def _hand(rng: np.random.Generator, rate_hz: float, duration_s: float) -> np.ndarray:
    """A hand position (m) as a participant makes it: a chirping sway of drifting amplitude,
    a slow drift and sensor noise."""
    n = max(2, round(rate_hz * duration_s))
    t = np.arange(n) / rate_hz
    f0, f1 = rng.uniform(0.6, 2.5, 2)
    phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / max(duration_s, 1e-9) * t * t)
    amp = rng.uniform(0.01, 0.08) * (1 + 0.3 * np.sin(2 * np.pi * rng.uniform(0.05, 0.3) * t))
    return amp * np.sin(phase) + 0.002 * t + rng.normal(0, 2e-4, n)


def _hostile(rate_hz: float) -> list[np.ndarray]:
    n = round(rate_hz * 6)
    t = np.arange(n) / rate_hz
    nan = np.sin(2 * np.pi * t)
    nan[n // 3] = np.nan
    return [np.full(n, 0.01), nan, np.array([0.0, 1.0]), np.where(t < 3, 0.0, 0.05),
            0.05 * np.sin(2 * np.pi * 0.2 * t), 1e-7 * np.sin(2 * np.pi * t),
            0.05 * np.sin(2 * np.pi * 1.3 * t[: round(rate_hz * 0.04) + 2])]  # fmt: skip


def _verdicts() -> list[float]:
    rng = np.random.default_rng(24)
    out = []
    for rate, duration, settle in PROTOCOLS:
        for _ in range(3):
            out.append(excitation_frequency(_hand(rng, rate, duration), rate, settle_s=settle))
    return out


def _digest() -> str:
    h = hashlib.sha256()
    h.update(np.asarray(_verdicts()).tobytes())
    rng = np.random.default_rng(7)
    for rate, duration, settle in PROTOCOLS:
        for x in [_hand(rng, rate, duration) for _ in range(2)] + _hostile(rate):
            f = excitation_frequency(x, rate, settle_s=settle)
            h.update(np.float64(f).tobytes())
            if np.all(np.isfinite(x)) and x.size >= 2:
                y, r = decimate(x, rate)
                h.update(y.tobytes())
                for kw in ({}, {"filter_band_hz": (0.0, 5.0), "filter_order": 2},
                           {"filter_band_hz": (0.5, 3.0), "filter_order": 4, "smooth_s": 0.2,
                            "edge_s": 0.3}):  # fmt: skip
                    t, fh = track_frequency(y, r, method="hilbert", **kw)
                    h.update(t.tobytes() + fh.tobytes())
        rows = np.stack([_hand(rng, rate, duration) for _ in range(5)])
        y = np.stack([decimate(row, rate)[0] for row in rows])
        for t_min in (None, settle):
            t, fh = track_frequency_rows(y, 50.0, method="hilbert", t_min_s=t_min)
            h.update(t.tobytes() + fh.tobytes())
    return h.hexdigest()


def test_the_verdicts_are_the_old_codes():
    got = _verdicts()
    assert len(got) == len(OLD_VERDICTS)
    assert np.array_equal(got, [float.fromhex(v) for v in OLD_VERDICTS], equal_nan=True)
    assert all(math.isfinite(f) for f in got)  # each case tracked, none vacuous
    decided = [learning_verdict(f, 1.5, tolerance=0.05) for f in got]
    assert decided == [learning_verdict(float.fromhex(v), 1.5, tolerance=0.05)
                       for v in OLD_VERDICTS]  # fmt: skip


def test_every_tracked_ridge_has_the_old_codes_bits():
    for fn in (fr._padded_fir, _hilbert._band_filter, _hilbert._periodogram_grid, _hilbert._fade):
        fn.cache_clear()
    assert _digest() == OLD_DIGEST
    assert _digest() == OLD_DIGEST  # again, every set-up from the cache


def test_the_filter_pass_is_scipys_sosfiltfilt_bit_for_bit():
    rng = np.random.default_rng(3)
    for order, lo, hi, rate in ((3, 0.2, 6.0, 50.0), (2, 0.0, 5.0, 50.0), (4, 0.5, 3.0, 500.0)):
        band = _hilbert._band_filter(order, lo, hi, rate)
        for n in (band.edge + 1, 64, 1101):
            x = np.cumsum(rng.standard_normal((3, n)), axis=1)
            assert np.array_equal(_hilbert._sosfiltfilt(band, x), sosfiltfilt(band.sos, x))


def test_the_decimation_is_scipys_resample_poly_bit_for_bit():
    rng = np.random.default_rng(4)
    for factor in (2, 3, 10, 20, 40):
        for n in (*range(2, 60), 499, 5000, 7451):
            x = np.cumsum(rng.standard_normal(n))
            want = resample_poly(x, 1, factor, window=fr._antialias_fir(factor), padtype="line")
            assert np.array_equal(fr._resample_down(x, factor), want)


def test_the_shared_set_up_cannot_be_altered_by_a_caller():
    band = _hilbert._band_filter(3, 0.2, 6.0, 50.0)
    window, _, freqs, _ = _hilbert._periodogram_grid(150, 50.0)
    h, _ = fr._padded_fir(10, 5000)
    for arr in (band.zi, window, freqs, h, _hilbert._fade(300), _hilbert._CANDIDATE_SCALE):
        with pytest.raises(ValueError, match="read-only"):
            arr[..., 0] = 1.0


def test_a_signal_too_short_for_the_filter_pad_is_refused_as_scipy_refuses_it():
    band = _hilbert._band_filter(3, 0.2, 6.0, 50.0)
    short = np.zeros((1, band.edge))
    with pytest.raises(ValueError):
        sosfiltfilt(band.sos, short)
    with pytest.raises(ValueError, match="samples"):
        _hilbert._sosfiltfilt(band, short)


# --- the end fits and the filter pass as they were before the numpy calls were cut ---------


def _old_sinusoid_extension_rows(seg: NDArray, rate: float, n_out: int) -> NDArray:
    """Row-wise ``analysis.frequency._sinusoid_extension``: continue each row by its sinusoid.

    The candidate least-squares fits use closed forms instead of design matrices: for
    z = exp(i w), the sums of cos, sin, cos^2, sin^2, cos sin over n = 0..N-1 are geometric
    series in z and z^2, and the projections of the segment on cos and sin are the real and
    imaginary parts of the polynomial sum(seg_n z^n) (:func:`_hilbert._power_sums`), so no
    (rows x candidates x samples) trig array is ever built.
    """
    rows, n = seg.shape
    centred = seg - seg.mean(axis=1, keepdims=True)
    window, nfft, freqs, lo = _hilbert._periodogram_grid(n, rate)
    fx = np.fft.rfft(centred * window, nfft, axis=1)
    # The peak of |X| is that of the periodogram |X|^2 (the square is monotone), and |X| is
    # cheaper; the three bins of the parabola are squared as analysis.frequency does.
    mag = np.abs(fx[:, lo:])
    r = np.arange(rows)
    i = lo + np.argmax(mag, axis=1)
    f0 = freqs[i]
    n_bins = fx.shape[1]
    inner = (i > 0) & (i < n_bins - 1)
    ic = np.clip(i, 1, n_bins - 2)
    s0, s1, s2 = (np.abs(fx[r, ic + d]) ** 2 for d in (-1, 0, 1))
    ok = inner & (s0 > 0) & (s1 > 0) & (s2 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b, c = np.log(s0), np.log(s1), np.log(s2)
        den = a - 2 * b + c
        shift = np.where(ok & (den < 0), 0.5 * (a - c) / den, 0.0)
    f0 = f0 + np.nan_to_num(shift) * (freqs[1] - freqs[0])

    cands = f0[:, None] * _hilbert._CANDIDATE_SCALE  # (rows, 41)
    w = 2.0 * np.pi * cands / rate
    z = np.exp(1j * w)
    poly = _hilbert._power_sums(seg, z)
    seg_sum = seg.sum(axis=1)
    normal, rhs = _old_normal_equations(z, n, poly, seg_sum)
    coefs = _old_solve_sym3(normal, rhs, ridge=1e-12)
    ss = np.einsum("rn,rn->r", seg, seg)[:, None]
    sse = ss - 2.0 * sum(c * b for c, b in zip(coefs, rhs, strict=True))
    sse = sse + _old_quadratic_form(normal, coefs)
    best = np.clip(np.argmin(sse, axis=1), 1, cands.shape[1] - 2)
    y0, y1, y2 = sse[r, best - 1], sse[r, best], sse[r, best + 1]
    den = y0 - 2 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(den > 0, 0.5 * (y0 - y2) / den, 0.0)
    step = cands[:, 1] - cands[:, 0]
    f_best = cands[r, best] + np.clip(np.nan_to_num(shift), -1.0, 1.0) * step

    wb = 2.0 * np.pi * f_best / rate
    zb = np.exp(1j * wb)
    poly = _hilbert._power_sums(seg, zb[:, None])[:, 0]
    normal, rhs = _old_normal_equations(zb, n, poly, seg_sum)
    c_cos, c_sin, c_one = (c[:, None] for c in _old_solve_sym3(normal, rhs))
    # c0 cos(wb m) + c1 sin(wb m) for m = n .. n + n_out - 1 as Re((c0 - i c1) exp(i wb m)),
    # the exponentials built as products of about 2 sqrt(n_out) of them (trig is the costly
    # part: ~10 ns a sample).
    step = max(1, math.isqrt(n_out))
    outer = np.exp(1j * wb[:, None] * (n + step * np.arange(-(-n_out // step)))[None, :])
    fine = np.exp(1j * wb[:, None] * np.arange(step)[None, :])
    rot = (outer[:, :, None] * fine[:, None, :]).reshape(rows, -1)[:, :n_out]
    wave = c_cos * rot.real + c_sin * rot.imag
    return c_one + wave * _hilbert._fade(n_out)


def _old_geometric(z: NDArray, z_n: NDArray, n: int) -> NDArray:
    # sum_{k<n} z**k = (1 - z**n) / (1 - z), with the limit n where z is (numerically) 1.
    near = np.abs(1.0 - z) < 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        q = (1.0 - z_n) / (1.0 - z)
    return np.where(near, n + 0j, q)


def _old_normal_equations(z: NDArray, n: int, poly: NDArray, seg_sum: NDArray):
    """Normal equations of offset + cos + sin fitted over n samples at z = exp(i w).

    Returns the six distinct entries of the symmetric normal matrix, (cos.cos, sin.sin,
    cos.sin, cos.1, sin.1, 1.1), and the right-hand side (cos.seg, sin.seg, 1.seg), each an
    array of z's shape: sums of cos, sin and their products over n samples are geometric
    series in z and z^2.
    """
    z_n = _hilbert._int_power(z, n)
    q1 = _old_geometric(z, z_n, n)
    q2 = _old_geometric(z * z, z_n * z_n, n)
    n_full = np.full(z.shape, float(n))
    normal = (0.5 * (n + q2.real), 0.5 * (n - q2.real), 0.5 * q2.imag, q1.real, q1.imag, n_full)
    seg_sum = np.broadcast_to(seg_sum.reshape(seg_sum.shape + (1,) * (z.ndim - 1)), z.shape)
    return normal, (poly.real, poly.imag, seg_sum)


def _old_solve_sym3(normal, rhs, ridge: float = 0.0):
    # Cramer's rule on stacks of symmetric 3 x 3 systems, elementwise (a batched LAPACK call
    # costs ~1 us per system); ``ridge`` is added to the diagonal.
    a, b, c, d, e, f = normal
    a, b, f = a + ridge, b + ridge, f + ridge
    r0, r1, r2 = rhs
    m00 = b * f - e * e
    m01 = d * e - c * f
    m02 = c * e - b * d
    m11 = a * f - d * d
    m12 = c * d - a * e
    m22 = a * b - c * c
    det = a * m00 + c * m01 + d * m02
    return (
        (m00 * r0 + m01 * r1 + m02 * r2) / det,
        (m01 * r0 + m11 * r1 + m12 * r2) / det,
        (m02 * r0 + m12 * r1 + m22 * r2) / det,
    )


def _old_quadratic_form(normal, x):
    # x' N x for the symmetric N of ``_normal_equations``.
    a, b, c, d, e, f = normal
    x0, x1, x2 = x
    return a * x0 * x0 + b * x1 * x1 + f * x2 * x2 + 2.0 * (c * x0 * x1 + d * x0 * x2 + e * x1 * x2)


def _old_sosfiltfilt(band, x: NDArray) -> NDArray:
    # The filter pass before it called sosfilt's kernel: scipy's sosfiltfilt itself (checked
    # bit for bit above), on the design's sections.
    return sosfiltfilt(band.sos, x)


def _ends(rng: np.random.Generator, rows: int, n: int, rate: float) -> NDArray:
    """Trial ends as the tracker fits them: tones near 0.3-5 Hz with noise, drift and offset."""
    t = np.arange(n) / rate
    f = rng.uniform(0.3, min(5.0, 0.4 * rate), (rows, 1))
    amp = rng.uniform(1e-3, 0.1, (rows, 1))
    return (
        amp * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi, (rows, 1)))
        + rng.uniform(-0.2, 0.2, (rows, 1))
        + rng.normal(0, 1e-3, (rows, 1)) * t
        + rng.normal(0, 2e-4, (rows, n))
    )


def _hostile_ends(n: int, rate: float) -> list[NDArray]:
    t = np.arange(n) / rate
    nyquist = np.where(np.arange(n) % 2, 1.0, -1.0)  # the peak in the last bin (no parabola)
    on_bin = np.sin(2 * np.pi * (rate / 4096 * 40) * t)  # exactly on an FFT bin
    return [
        np.zeros((2, n)),  # no power anywhere: every bin zero
        np.full((2, n), 0.37),  # an offset only
        np.stack([nyquist, on_bin]),
        np.stack([1e150 * on_bin, 1e-300 * on_bin]),  # |X|^2 overflows / underflows
        np.stack([t, -t]),  # a ramp: the peak at the band's low edge
        np.vstack([on_bin, np.zeros(n), nyquist]),
    ]


def test_the_end_fits_are_the_old_codes_bit_for_bit():
    rng = np.random.default_rng(34)
    cases = [(rows, n, rate, n_out)
             for rate, n_out in ((50.0, 750), (100.0, 1500), (250.0, 311), (500.0, 1))
             for rows in (1, 2, 3, 8, 64) for n in (8, 9, 37, 150, 151, 300)]  # fmt: skip
    compared = 0
    for rows, n, rate, n_out in cases:
        for seg in [_ends(rng, rows, n, rate), *_hostile_ends(n, rate)]:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                want = _old_sinusoid_extension_rows(seg, rate, n_out)
                got = _hilbert._sinusoid_extension_rows(seg, rate, n_out)
            assert want.shape == (seg.shape[0], n_out)
            assert _same_bits(got, want), (rows, n, rate)
            compared += int(np.isfinite(want).all())
    assert compared > len(cases)  # most cases are ordinary fits, not only NaN


def _same_bits(a: NDArray, b: NDArray) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # z = 1 without a ridge is singular
def test_the_stacked_solve_and_form_are_the_old_ones_bit_for_bit():
    rng = np.random.default_rng(5)
    for shape in ((2, 41), (2,), (7, 3), (1, 1)):
        z = np.exp(1j * rng.uniform(1e-12, 0.5, shape))
        z.flat[0] = 1.0  # the limit n of the geometric series
        n = int(rng.integers(8, 400))
        poly = rng.normal(size=shape) + 1j * rng.normal(size=shape)
        seg_sum = rng.normal(size=shape[:1])
        old_normal, old_rhs = _old_normal_equations(z, n, poly, seg_sum)
        normal, rhs = _hilbert._normal_equations(z, n, poly, seg_sum)
        assert _same_bits(normal, np.stack(np.broadcast_arrays(*old_normal)))
        assert _same_bits(rhs, np.stack(np.broadcast_arrays(*old_rhs)))
        for ridge in (0.0, 1e-12, 3.5):
            old = np.stack(_old_solve_sym3(old_normal, old_rhs, ridge=ridge))
            new = _hilbert._solve_sym3(normal, rhs, ridge=ridge)
            assert _same_bits(new, old)
            assert _same_bits(
                _hilbert._quadratic_form(normal, new), _old_quadratic_form(old_normal, old)
            )
    singular = np.zeros((6, 2))  # a zero determinant gives what Cramer's rule gave: NaN
    got = _hilbert._solve_sym3(singular, np.ones((3, 2)))
    want = np.stack(_old_solve_sym3(tuple(singular), tuple(np.ones((3, 2)))))
    assert np.isnan(want).all() and _same_bits(got, want)


def test_nan_to_num_is_numpys():
    x = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1.5, -2.5e-310, 1e308, -np.nan])
    before = x.copy()
    assert _same_bits(_hilbert._nan_to_num(x), np.nan_to_num(x))
    assert np.array_equal(x, before, equal_nan=True)  # the input is left alone


def test_the_filter_pass_without_sosfilts_kernel_is_the_same(monkeypatch):
    # A scipy that no longer has the private kernel takes the public sosfilt: the same bits.
    rng = np.random.default_rng(6)
    band = _hilbert._band_filter(3, 0.2, 6.0, 50.0)
    x = np.cumsum(rng.standard_normal((2, 1300)), axis=1)
    fast = _hilbert._sosfiltfilt(band, x)
    monkeypatch.setattr(_hilbert, "_sosfilt_kernel", lambda: None)
    assert np.array_equal(_hilbert._sosfiltfilt(band, x), fast)
    assert np.array_equal(fast, sosfiltfilt(band.sos, x))


def test_the_filter_pass_takes_rows_and_dtypes_as_sosfiltfilt_does():
    rng = np.random.default_rng(8)
    band = _hilbert._band_filter(2, 0.5, 3.0, 50.0)
    for rows in (1, 2, 5, 64):
        x = np.cumsum(rng.standard_normal((rows, 400)), axis=1)
        assert np.array_equal(_hilbert._sosfiltfilt(band, x), sosfiltfilt(band.sos, x))
    ints = rng.integers(-50, 50, (2, 300))
    assert np.array_equal(_hilbert._sosfiltfilt(band, ints), sosfiltfilt(band.sos, ints))
    strided = np.cumsum(rng.standard_normal((3, 900)), axis=1)[:, ::2]  # not contiguous
    assert np.array_equal(_hilbert._sosfiltfilt(band, strided), sosfiltfilt(band.sos, strided))
    before = strided.copy()
    _hilbert._sosfiltfilt(band, strided)
    assert np.array_equal(strided, before)  # the input is never filtered in place


#: (rate_hz, duration_s, settle_s) of other protocols than the shipped one: their learning
#: trials' verdicts with the old end fits and filter pass in place are the same floats.
VERDICT_PROTOCOLS = [(500.0, 10.0, 2.0), (1000.0, 8.0, 2.0), (250.0, 20.0, 3.0),
                     (2000.0, 4.0, 1.0), (100.0, 12.0, 2.0), (50.0, 6.0, 0.5)]  # fmt: skip


def test_many_verdicts_are_the_old_codes(monkeypatch):
    rng = np.random.default_rng(2024)
    trials = [(_hand(rng, rate, duration), rate, settle)
              for rate, duration, settle in VERDICT_PROTOCOLS for _ in range(12)]  # fmt: skip
    new = [excitation_frequency(x, rate, settle_s=settle) for x, rate, settle in trials]
    monkeypatch.setattr(_hilbert, "_sinusoid_extension_rows", _old_sinusoid_extension_rows)
    monkeypatch.setattr(_hilbert, "_sosfiltfilt", _old_sosfiltfilt)
    old = [excitation_frequency(x, rate, settle_s=settle) for x, rate, settle in trials]
    assert all(math.isfinite(f) for f in old)
    assert np.array_equal(new, old)
    for target, tolerance in ((1.0, 0.05), (1.5, 0.1), (2.0, 0.2)):
        assert [learning_verdict(f, target, tolerance=tolerance) for f in new] == [
            learning_verdict(f, target, tolerance=tolerance) for f in old
        ]
