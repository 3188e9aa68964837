"""The learning verdict's numpy kernels against scipy.signal, bit for bit.

A live session decimates and tracks each trial without importing scipy.signal (about a second
of CPU): the decimation's anti-alias FIR (``firwin``, Kaiser beta 5) and its line-padded
polyphase down-sampling (``upfirdn``), the verdict band's stored design (``butter`` and
``sosfilt_zi``), ``sosfilt``'s kernel and the Hilbert impulse response are numpy or Python
there.  Where scipy.signal is loaded (a batch analysis) the compiled kernels run.  The
reference is scipy itself: ``resample_poly(x, 1, q, window=("kaiser", 5.0), padtype="line")``,
``firwin``, ``upfirdn``, ``butter``, ``sosfilt_zi``, ``sosfiltfilt`` and ``hilbert``.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.signal import (
    butter,
    firwin,
    hilbert,
    resample_poly,
    sosfilt,
    sosfilt_zi,
    sosfiltfilt,
    upfirdn,
)

from motorlab.analysis import _hilbert
from motorlab.analysis import frequency as fr
from motorlab.analysis.frequency import decimate


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


def _same_bits(a, b) -> bool:
    return a.shape == b.shape and np.array_equal(_bits(a), _bits(b))


def _scipy(x: np.ndarray, q: int) -> np.ndarray:
    return resample_poly(x, 1, q, window=("kaiser", 5.0), padtype="line")


def _numpy_kernel(x: np.ndarray, q: int) -> np.ndarray:
    """The numpy kernel of :func:`decimate`, whatever is imported."""
    x = np.ascontiguousarray(x, dtype=float)
    h, first = fr._padded_fir(q, x.size)
    return fr._upfirdn_down(h, x, q, first, -(-x.size // q))


@pytest.fixture
def without_scipy_signal(monkeypatch):
    """As in a live session: scipy.signal not imported, so decimate takes its numpy kernel."""
    monkeypatch.delitem(sys.modules, "scipy.signal")


def test_the_kaiser_fir_is_scipys_firwin_bit_for_bit():
    fr._antialias_fir.cache_clear()
    for q in range(2, 101):
        want = firwin(20 * q + 1, 1.0 / q, window=("kaiser", 5.0))
        assert _same_bits(fr._antialias_fir(q), want), q


def test_the_kaiser_window_is_scipys_and_refuses_what_its_series_cannot_give():
    from scipy.signal.windows import kaiser

    for n in (2, 41, 801, 1699):
        for beta in (0.0, 0.5, 5.0, 8.0):
            assert _same_bits(fr._kaiser(n, beta), kaiser(n, beta, sym=True)), (n, beta)
    for n, beta in ((41, 8.5), (41, -1.0), (1, 5.0), (41, float("nan"))):
        with pytest.raises(ValueError, match="_kaiser"):
            fr._kaiser(n, beta)


@pytest.mark.parametrize("q", [2, 3, 10, 20])
def test_every_length_to_600_is_resample_poly_bit_for_bit(q):
    # Lengths below the filter's 20 q + 1 taps (both ends extended along the line at once)
    # and above it.
    rng = np.random.default_rng(q)
    for n in range(2, 601):
        x = np.cumsum(rng.standard_normal(n))
        assert _same_bits(_numpy_kernel(x, q), _scipy(x, q)), n


def test_factors_2_to_40_and_lengths_to_5000_are_resample_poly_bit_for_bit():
    rng = np.random.default_rng(5)
    lengths = (2, 3, 7, 40, 41, 81, 399, 400, 401, 999, 1000, 1001, 2499, 2500, 4999, 5000)
    for q in range(2, 41):
        for n in (*lengths, *rng.integers(2, 5001, 3)):
            x = np.cumsum(rng.standard_normal(n)) * 0.01
            want = _scipy(x, q)
            assert _same_bits(_numpy_kernel(x, q), want), (q, n)
            assert _same_bits(fr._resample_down(x, q), want), (q, n)  # scipy.signal loaded


@pytest.mark.parametrize(
    "make",
    [
        lambda n: np.full(n, 0.0),
        lambda n: np.full(n, -0.0),
        lambda n: np.full(n, 0.123),
        lambda n: np.linspace(-1.0, 3.0, n),  # a ramp: the line padding continues it
        lambda n: np.cumsum(np.random.default_rng(n).standard_normal(n)) * 1e300,
        lambda n: np.cumsum(np.random.default_rng(n).standard_normal(n)) * 1e-300,
        lambda n: np.random.default_rng(n).integers(-3, 4, n) * 5e-324,  # subnormals
        lambda n: np.where(np.arange(n) % 2, 1.7e308, -1.7e308),  # the line overflows
    ],
    ids=["zeros", "minus-zeros", "constant", "ramp", "huge", "tiny", "subnormal", "overflow"],
)
def test_hostile_values_give_scipys_bits_nan_and_inf_included(make):
    for q in (2, 10, 37):
        for n in (2, 5, 60, 1000):
            x = np.asarray(make(n), dtype=float)
            with np.errstate(all="ignore"):
                want = _scipy(x, q)
                got = _numpy_kernel(x, q)
            assert got.shape == want.shape
            assert np.array_equal(np.isnan(got), np.isnan(want))
            finite = ~np.isnan(want)
            assert np.array_equal(_bits(got[finite]), _bits(want[finite])), (q, n)


def test_decimate_without_scipy_signal_takes_numpy_and_keeps_the_bits(without_scipy_signal):
    rng = np.random.default_rng(7)
    record = np.zeros(3001, dtype=[("t", "<f8"), ("flag", "u1"), ("x1", "<f8")])
    record["x1"] = np.cumsum(rng.standard_normal(record.size)) * 1e-3
    field = record["x1"]  # an unaligned strided view, as a trial's samples are
    strided = np.cumsum(rng.standard_normal(4000))[::2]
    for x in (field, strided, np.cumsum(rng.standard_normal(1)), np.cumsum(rng.standard_normal(2))):
        y, rate = decimate(x, 1000.0)
        assert "scipy.signal" not in sys.modules
        assert rate == 50.0
        if x.size >= 2:
            assert _same_bits(y, _scipy(np.array(x), 20))
        else:
            assert _same_bits(y, np.array(x)[::20])


def test_both_kernels_of_decimate_give_the_same_bits(monkeypatch):
    rng = np.random.default_rng(8)
    inputs = [np.cumsum(rng.standard_normal(n)) for n in (2, 17, 500, 2500, 7451)]
    compiled = [decimate(x, 500.0, target_hz=50.0)[0] for x in inputs]
    monkeypatch.delitem(sys.modules, "scipy.signal")
    for x, want in zip(inputs, compiled, strict=True):
        assert _same_bits(decimate(x, 500.0, target_hz=50.0)[0], want)


def test_the_numpy_kernel_is_upfirdn_for_its_whole_output_range():
    # The kernel's own contract: any slice of upfirdn's line-padded output, any filter.
    rng = np.random.default_rng(9)
    for q in (2, 5, 13):
        for taps in (1, 2, q, 3 * q + 1, 40):
            h = rng.standard_normal(taps)
            for n in (2, 3, max(2, taps), 4 * taps + 1, 300):
                x = np.cumsum(rng.standard_normal(n))
                full = upfirdn(h, x, 1, q, mode="line")
                for first, count in ((0, full.size), (1, full.size - 1), (full.size // 2, 1)):
                    if count < 1:
                        continue
                    got = fr._upfirdn_down(h, x, q, first, count)
                    assert _same_bits(got, full[first : first + count]), (q, taps, n, first)


# -- the rest of the verdict: the Hilbert tracker's band-pass and analytic signal ----------


def test_every_stored_band_design_is_scipys_bit_for_bit():
    _hilbert._band_filter.cache_clear()
    for order, lo, hi, rate in _hilbert._STORED_DESIGNS:
        band = _hilbert._band_filter(order, lo, hi, rate)
        sos = butter(order, [lo, hi], btype="bandpass", fs=rate, output="sos")
        assert _same_bits(band.sos, sos)
        assert _same_bits(band.zi[0], sosfilt_zi(sos))


def test_sosfilts_kernel_in_python_is_scipys_bit_for_bit():
    rng = np.random.default_rng(10)
    for order, lo, hi, rate in ((3, 0.2, 6.0, 50.0), (2, 0.0, 5.0, 50.0), (4, 0.5, 3.0, 500.0)):
        band = _hilbert._band_filter(order, lo, hi, rate)
        for rows, n in ((1, 1), (2, 50), (3, 1301)):
            x = np.cumsum(rng.standard_normal((rows, n)), axis=1) * 1e-2
            zi = np.ascontiguousarray(band.zi * x[:, :1, None])
            want, _ = sosfilt(band.sos, x, axis=-1, zi=np.moveaxis(zi, 1, 0))
            got = _hilbert._sosfilt_python(band.sos, x.copy(), zi)
            assert _same_bits(got, want)


def test_the_band_pass_without_scipy_signal_is_sosfiltfilt(monkeypatch):
    rng = np.random.default_rng(11)
    band = _hilbert._band_filter(3, 0.2, 6.0, 50.0)
    x = np.cumsum(rng.standard_normal((2, 1700)), axis=1)
    many = np.cumsum(rng.standard_normal((64, 1700)), axis=1)  # past the Python kernel's bound
    want, want_many = sosfiltfilt(band.sos, x), sosfiltfilt(band.sos, many)
    monkeypatch.delitem(sys.modules, "scipy.signal")
    assert _same_bits(_hilbert._sosfiltfilt(band, x), want)
    assert "scipy.signal" not in sys.modules
    # A batch of rows takes the compiled kernel (importing scipy.signal costs less than Python).
    assert _same_bits(_hilbert._sosfiltfilt(band, many), want_many)


@pytest.mark.parametrize("n_ext", [1, 2, 3, 36, 37, 1600, 1601, 2875])
def test_the_hilbert_kernel_is_built_from_scipys_impulse_response(n_ext):
    # The kernel is laid out from Im(hilbert(impulse)); rebuilt here from scipy's own.
    _hilbert._hilbert_kernel.cache_clear()
    first, count = n_ext // 5, max(1, n_ext // 2)
    fft_n, kernel_f = _hilbert._hilbert_kernel(n_ext, first, count)
    impulse = np.zeros(n_ext)
    impulse[0] = 1.0
    g = hilbert(impulse).imag
    span = n_ext + count - 1
    h = np.zeros(fft_n)
    h[:span] = g[(np.arange(span) + first - n_ext + 1) % n_ext]
    from scipy import fft as sp_fft

    assert _same_bits(kernel_f.view(float), sp_fft.rfft(h).view(float))
