"""A cell's bootstrap fits all its resamples at once, from the ridges' own sums.

A resample's mean, its L0 and its g = mean - L0 are linear in its draws, so the bootstrap
never forms the (resamples, points) means: the grid's profile, the Newton polish and the last
Linf take their sums as combinations of the ridges' own, and the sums of exp(-tau dt) over an
evenly spaced grid in closed form (``bootstrap._EvenDecay``).  The reference here is what
the bootstrap means: :func:`fit_adaptation_rows` of each resample's mean, computed
explicitly.  The results agree to 1e-12 relative (sums ordered otherwise), not to the bit.
The ridges are chosen so that the polish works on a part of the resamples (those whose tau
ends on a bound are not polished).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from motorlab.analysis import adaptation, bootstrap
from motorlab.analysis.adaptation import (
    _TAU_BOUNDS,
    _kept,
    _rows_matmul,
    adaptation_curve,
    average_stacked,
    fit_adaptation_rows,
)

KW = dict(t_catch_s=10.0, l0_window_s=(8.0, 10.0))
FIELDS = ("l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "n_points", "converged")
RTOL = 1e-12


def _ridges(seed: int, n_rep: int, *, flat: int, gaps: bool = False, step: float = 0.02):
    """Adapting ridges, the first ``flat`` of them without adaptation and noisier (a resample
    drawing mostly those has no tau to find: it ends on a bound)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 20.0, step)
    truth = adaptation_curve(t, l0_hz=1.0, linf_hz=1.4, tau_per_s=1.5, t_catch_s=10.0)
    r = truth[None, :] + 0.03 * rng.standard_normal((n_rep, t.size))
    r[:flat] = 1.0 + 0.2 * rng.standard_normal((flat, t.size))
    if gaps:
        r[1, 600:640] = np.nan
        r[3, 450:455] = np.nan
    return t, r


def _counts(seed: int, n_boot: int, n_rep: int, *, skew: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, n_rep, size=(n_boot, n_rep))
    if skew:  # some resamples draw only the first `skew` ridges
        idx[::3] = rng.integers(0, skew, size=idx[::3].shape)
    counts = np.zeros((n_boot, n_rep))
    np.add.at(counts, (np.repeat(np.arange(n_boot), n_rep), idx.ravel()), 1.0)
    return counts


def _of_the_means(t, r, counts):
    """The reference: each resample's mean (the ridges repeated as drawn, NaN ignored as
    average_stacked does), fitted as any curve."""
    means = np.stack([average_stacked(np.repeat(r, c.astype(int), axis=0), axis=0) for c in counts])
    fits = fit_adaptation_rows(t, means, **KW)
    return {f: getattr(fits, f) for f in FIELDS}


#: Below this tau (1/s) the exponential is nearly a straight line over the fit, the profile
#: flat and two Newton steps from converged: any order of the sums moves tau by up to ~1e-9
#: relative there (the former bootstrap, 64 resamples to a product, was 5e-10 from the fits
#: of the means in these tests).  Such resamples are held to ILL_RTOL.
ILL_TAU = 0.1
ILL_RTOL = 1e-8


def _assert_close(fits, ref) -> None:
    ill = ~(ref["tau_per_s"] >= ILL_TAU)
    for f in FIELDS:
        got, want = getattr(fits, f), ref[f]
        if got.dtype.kind in "bi":
            np.testing.assert_array_equal(got, want, err_msg=f, strict=True)
            continue
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want), err_msg=f)
        np.testing.assert_allclose(got[~ill], want[~ill], rtol=RTOL, atol=0, err_msg=f)
        np.testing.assert_allclose(got[ill], want[ill], rtol=ILL_RTOL, atol=0, err_msg=f)


@pytest.mark.parametrize("n_boot", [1000, 1001, 130, 1])
def test_all_resamples_at_once_equal_the_fits_of_their_means(n_boot):
    t, r = _ridges(2, 10, flat=4)
    counts = _counts(7, n_boot, 10, skew=4)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_close(fits, _of_the_means(t, r, counts))
    assert np.isnan(fits.rmse_hz).all()


def test_the_polish_runs_on_a_part_of_the_resamples():
    # What the equality above must hold through: resamples not polished (tau on a bound)
    # among polished ones, and most of them held to RTOL.
    t, r = _ridges(2, 10, flat=4)
    counts = _counts(7, 1000, 10, skew=4)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    assert 100 < fits.converged.sum() < 990
    assert np.isin(fits.tau_per_s, _TAU_BOUNDS).any()
    assert (fits.converged & (fits.tau_per_s >= ILL_TAU)).sum() > 500


@pytest.mark.parametrize("gaps", [False, True])
def test_the_residuals_and_gaps_take_the_means(gaps):
    # Asked for residuals, or with gaps in the ridges, the bootstrap fits each mean.
    t, r = _ridges(5, 8, flat=2, gaps=gaps)
    counts = _counts(3, 300, 8, skew=2)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW)
    _assert_close(fits, _of_the_means(t, r, counts))
    assert np.isfinite(fits.rmse_hz).sum() > 150


def test_an_uneven_grid_takes_the_means():
    t, r = _ridges(6, 6, flat=1)
    t = t + np.where(t > 12.0, 0.003, 0.0)  # one uneven step after the catch
    counts = _counts(2, 200, 6)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_close(fits, _of_the_means(t, r, counts))


def test_hostile_ridges_nothing_finite_before_the_catch():
    # No finite L0 in any ridge: every resample is unfitted.
    t, r = _ridges(1, 6, flat=1)
    r[:, (t >= 8.0) & (t < 10.0)] = np.nan
    counts = _counts(4, 200, 6)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_close(fits, _of_the_means(t, r, counts))
    assert np.isnan(fits.tau_per_s).all() and not fits.converged.any()


def test_hostile_ridges_a_ridge_of_infinities():
    t, r = _ridges(1, 6, flat=1)
    r[2] = np.inf
    counts = _counts(4, 150, 6)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    ref = _of_the_means(t, r, counts)
    _assert_close(fits, ref)
    assert np.isfinite(fits.tau_per_s).all()  # each mean leaves the infinite ridge out


def test_hostile_ridges_three_points_after_the_catch():
    # The fewest points a fit takes, and one fewer: too few is unfitted, as for the means.
    t, r = _ridges(3, 5, flat=1)
    for end in (10.04, 10.02):
        keep = t <= end + 1e-9
        counts = _counts(5, 100, 5)
        fits = bootstrap.fit_adaptation_mixtures(t[keep], r[:, keep], counts, **KW, rmse=False)
        _assert_close(fits, _of_the_means(t[keep], r[:, keep], counts))


@pytest.mark.parametrize("p", [3, 4, 436, 437, 500])
def test_closed_form_sums_equal_the_sums_over_the_points(p):
    # Sums of exp(-tau dt) and its square against weights, over p points of an even grid
    # (p a square, not one, prime), for taus over the whole allowed range and past it: the
    # exponentials from numpy directly, summed over the points.
    rng = np.random.default_rng(p)
    tau = np.concatenate([[_TAU_BOUNDS[0] / 2, _TAU_BOUNDS[1] * 2], rng.uniform(0.01, 50.0, 40)])
    dt = 0.013 + 0.02 * np.arange(p)
    weights = np.stack([np.ones(p), dt, dt * dt, rng.standard_normal(p)], axis=1)
    decay = bootstrap._EvenDecay(tau, dt, 0.02)
    blocked = decay.block_weights(weights)
    e = np.exp(-np.outer(tau, dt))
    for squared, ref in ((False, e @ weights), (True, (e * e) @ weights)):
        got = decay.sums(blocked, squared=squared)
        scale = np.abs(e * e if squared else e) @ np.abs(weights)  # a sum's size
        assert np.all(np.abs(got - ref) <= 1e-13 * scale)


def test_products_split_by_spans_equal_each_span_alone():
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((23, 437)), rng.standard_normal((437, 3))
    bounds = np.array([0, 0, 1, 8, 15, 15, 23])
    out = _rows_matmul(a, b, False, bounds)
    for lo, hi in itertools.pairwise(bounds):
        np.testing.assert_array_equal(out[lo:hi], a[lo:hi].copy() @ b)
    np.testing.assert_array_equal(_rows_matmul(a, b, False, None), a @ b)


def test_kept_offsets_count_the_kept_rows_of_each_span():
    keep = np.array([1, 0, 1, 1, 0, 0, 1, 1], dtype=bool)
    np.testing.assert_array_equal(_kept(np.array([0, 3, 3, 8]), keep), [0, 2, 2, 5])
    assert _kept(np.array([0, 8]), np.zeros(8, dtype=bool)).tolist() == [0, 0]


def test_workers_keep_freed_memory_once_and_without_glibc_change_nothing(monkeypatch):
    # The workers set glibc's heap thresholds once; where there is no mallopt (another C
    # library) or no C library to open, nothing is set and nothing raises.
    import ctypes

    from motorlab.analysis import executors

    calls = []

    class FakeLibc:
        def mallopt(self, param, value):
            calls.append((param, value))
            return 1

    monkeypatch.setattr(executors, "_HEAP_KEPT", False)
    monkeypatch.setattr(ctypes, "CDLL", lambda name: FakeLibc())
    executors._keep_freed_memory()
    executors._keep_freed_memory()
    assert calls == [(-3, 32 << 20), (-1, 256 << 20)]

    for broken in (OSError("no libc"), AttributeError("mallopt")):

        def refuse(name, broken=broken):
            raise broken

        monkeypatch.setattr(executors, "_HEAP_KEPT", False)
        monkeypatch.setattr(ctypes, "CDLL", refuse)
        executors._keep_freed_memory()
        assert executors._HEAP_KEPT
    assert len(calls) == 2


@pytest.mark.parametrize("rows", [256, 1000])
def test_running_products_across_rows_equal_along_each_row(monkeypatch, rows):
    # From _LOCKSTEP_ROWS rows on, exp(-tau dt) is built one time step for all rows at a
    # time; it is the running product along each row, to the bit (the same multiplications).
    from motorlab.analysis import adaptation

    rng = np.random.default_rng(4)
    tau = np.concatenate([[_TAU_BOUNDS[0], _TAU_BOUNDS[1]], rng.uniform(0.01, 50.0, rows - 2)])
    dt = np.arange(437) * 0.02 + 0.013
    assert rows >= adaptation._LOCKSTEP_ROWS > 64  # the bootstrap's thousand rows take it
    across = adaptation._exp_decay(tau, dt)
    monkeypatch.setattr(adaptation, "_LOCKSTEP_ROWS", 10**9)
    along = adaptation._exp_decay(tau, dt)
    np.testing.assert_array_equal(across, along, strict=True)
    assert across.flags.c_contiguous
    uneven = np.concatenate([[0.0], np.cumsum(rng.uniform(0.01, 0.03, 50))])
    np.testing.assert_array_equal(
        adaptation._exp_decay(tau, uneven), np.exp(-np.outer(tau, uneven))
    )


def test_blocks_with_a_sensitive_resample_are_fitted_as_before_to_the_bit(monkeypatch):
    # A third of the resamples draw only the 3 flat ridges: some have flat profiles.
    t, r = _ridges(2, 10, flat=3)
    counts = _counts(7, 640, 10, skew=4)
    calls = []
    former = bootstrap._fit_as_before

    def spy(t_, r_, c_, *args, **kwargs):
        calls.append(c_.shape[0])
        return former(t_, r_, c_, *args, **kwargs)

    monkeypatch.setattr(bootstrap, "_fit_as_before", spy)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    assert 0 < len(calls) < 10  # some of the 10 blocks, not all
    _assert_close(fits, _of_the_means(t, r, counts))
    # Every block redone: the whole result is the former computation's, bit for bit.
    monkeypatch.setattr(bootstrap, "_SENSITIVE", -1.0)
    every = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    windows = adaptation._windows(t, 10.0, (8.0, 10.0), None)
    span = adaptation._span(windows)
    before = former(t[span], r[:, span], counts, (windows[0][span], windows[1][span]), 10.0,
                    _TAU_BOUNDS, rmse=False)  # fmt: skip
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(every, f), getattr(before, f), err_msg=f)
