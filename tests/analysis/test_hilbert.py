"""The Hilbert tracker's closed-form pieces against scipy and numpy, and the row kernels.

References: scipy.signal.hilbert (the circular discrete Hilbert transform) and numpy's own
polynomial evaluation.
"""

from __future__ import annotations

import numpy as np
import pytest

from motorlab.analysis.frequency import track_frequency, track_frequency_rows


def _rows():
    rng = np.random.default_rng(11)
    t = np.arange(1000) / 50.0
    f = 1.0 + 0.4 * (t > 10) * (1 - np.exp(-(t - 10).clip(0)))
    phase = 2 * np.pi * np.cumsum(f) / 50.0
    return 0.05 * np.sin(phase[None, :] + rng.uniform(0, 6, size=(3, 1)))


@pytest.mark.parametrize("method", ["spectrogram", "hilbert"])
def test_rows_from_t_min_are_the_tail_of_the_full_track(method):
    x = _rows()
    t_all, f_all = track_frequency_rows(x, 50.0, method=method)
    t_late, f_late = track_frequency_rows(x, 50.0, method=method, t_min_s=8.0)
    start = np.searchsorted(t_all, 8.0 - 1e-12)
    np.testing.assert_allclose(t_late, t_all[start:])
    np.testing.assert_allclose(f_late, f_all[:, start:], rtol=0, atol=1e-12)
    t1, f1 = track_frequency(x[1], 50.0, method=method)
    np.testing.assert_array_equal(t1, t_all)
    np.testing.assert_allclose(f1, f_all[1], rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_ext", [1601, 1600, 37])
def test_analytic_signal_by_convolution_equals_scipy_hilbert(n_ext):
    # The tracker's imaginary part on [first, first + count) against scipy.signal.hilbert over
    # the whole record (the circular discrete Hilbert transform), odd and even lengths.
    from scipy import fft as sp_fft
    from scipy.signal import hilbert

    from motorlab.analysis._hilbert import _hilbert_kernel

    rng = np.random.default_rng(3)
    y = rng.normal(size=(4, n_ext))
    first, count = n_ext // 5, n_ext // 2
    fft_n, kernel_f = _hilbert_kernel(n_ext, first, count)
    im = sp_fft.irfft(sp_fft.rfft(y, fft_n, axis=-1) * kernel_f, fft_n, axis=-1)
    ref = hilbert(y, axis=-1).imag[:, first : first + count]
    np.testing.assert_allclose(im[:, n_ext - 1 : n_ext - 1 + count], ref, rtol=0, atol=1e-12)


def test_blocked_power_sums_equal_the_polynomial():
    # sum_k seg_k z^k against numpy's own polynomial evaluation, row by row.
    from motorlab.analysis._hilbert import _power_sums

    rng = np.random.default_rng(4)
    seg = rng.normal(size=(3, 150))
    z = np.exp(1j * rng.uniform(0.05, 0.4, size=(3, 5)))
    got = _power_sums(seg, z)
    for row in range(3):
        ref = np.polynomial.polynomial.polyval(z[row], seg[row])
        np.testing.assert_allclose(got[row], ref, rtol=1e-12)
