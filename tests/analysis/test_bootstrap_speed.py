"""A cell's bootstrap fits all its resamples at once; every fit is the one its block alone gives.

The bootstrap used to fit its resamples 64 at a time, one call per block.  It now runs every
step over all resamples at once but for the matrix products, which keep their blocks (which of
BLAS's kernels sums a row depends on the number of rows and the row's place among them).  The
reference here is that former computation: each block of 64 resamples fitted by a call of its
own.  The ridges are chosen so that the Newton polish works on a part of each block (resamples
whose tau ends on a bound are not polished), an odd number of rows in some blocks, and so that
the last block is short, down to one row.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from motorlab.analysis import bootstrap
from motorlab.analysis.adaptation import _TAU_BOUNDS, _kept, _rows_matmul, adaptation_curve

KW = dict(t_catch_s=10.0, l0_window_s=(8.0, 10.0))
FIELDS = ("l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "rmse_hz", "n_points", "converged")


def _ridges(seed: int, n_rep: int, *, flat: int, gaps: bool = False):
    """Adapting ridges, the first ``flat`` of them without adaptation and noisier (a resample
    drawing mostly those has no tau to find: it ends on a bound)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 20.0, 0.02)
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


def _block_by_block(t, r, counts, **kw):
    """The former computation: every block of resamples fitted by a call of its own."""
    step = bootstrap._BLOCK_ROWS
    parts = [
        bootstrap.fit_adaptation_mixtures(t, r, counts[lo : lo + step], **KW, **kw)
        for lo in range(0, counts.shape[0], step)
    ]
    return {f: np.concatenate([getattr(p, f) for p in parts]) for f in FIELDS}


def _assert_same(fits, ref) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(fits, f), ref[f], err_msg=f, strict=True)


@pytest.mark.parametrize("n_boot", [1000, 1001, 130, 65, 64, 1])
def test_all_resamples_at_once_equal_block_by_block(n_boot):
    t, r = _ridges(2, 10, flat=4)
    counts = _counts(7, n_boot, 10, skew=4)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_same(fits, _block_by_block(t, r, counts, rmse=False))


def test_the_polish_runs_on_a_part_of_blocks_and_odd_row_counts():
    # What the equality above must hold through: resamples not polished (tau on a bound)
    # among polished ones, and blocks with an odd number of polished rows.
    t, r = _ridges(2, 10, flat=4)
    counts = _counts(7, 1000, 10, skew=4)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    interior = fits.converged
    assert 100 < interior.sum() < 990
    per_block = np.add.reduceat(interior, np.arange(0, 1000, bootstrap._BLOCK_ROWS))
    assert (per_block % 2 == 1).any()
    assert np.isin(fits.tau_per_s, _TAU_BOUNDS).any()


@pytest.mark.parametrize("gaps", [False, True])
def test_the_residuals_and_gaps_as_block_by_block(gaps):
    t, r = _ridges(5, 8, flat=2, gaps=gaps)
    counts = _counts(3, 300, 8, skew=2)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW)
    _assert_same(fits, _block_by_block(t, r, counts))
    assert np.isfinite(fits.rmse_hz).sum() > 150


def test_hostile_ridges_nothing_finite_before_the_catch():
    # No finite L0 in any ridge: every resample is unfitted, as block by block.
    t, r = _ridges(1, 6, flat=1)
    r[:, (t >= 8.0) & (t < 10.0)] = np.nan
    counts = _counts(4, 200, 6)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_same(fits, _block_by_block(t, r, counts, rmse=False))
    assert np.isnan(fits.tau_per_s).all() and not fits.converged.any()


def test_hostile_ridges_a_ridge_of_infinities():
    t, r = _ridges(1, 6, flat=1)
    r[2] = np.inf
    counts = _counts(4, 150, 6)
    fits = bootstrap.fit_adaptation_mixtures(t, r, counts, **KW, rmse=False)
    _assert_same(fits, _block_by_block(t, r, counts, rmse=False))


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
