"""The bootstrap fits its resamples in blocks of rows; the blocks change no bit of the result.

The reference is the same function with every resample in one block (what the code did before
it was blocked), on ridges with and without gaps (the two ways a mean is formed).
"""

from __future__ import annotations

import numpy as np
import pytest

from motorlab.analysis import bootstrap
from motorlab.analysis.adaptation import adaptation_curve


def _ridges(rng, n_rep: int, gaps: bool):
    t = np.arange(0.0, 20.0, 0.02)
    truth = adaptation_curve(t, l0_hz=1.0, linf_hz=1.4, tau_per_s=1.5, t_catch_s=10.0)
    r = truth[None, :] + 0.03 * rng.standard_normal((n_rep, t.size))
    if gaps:
        r[1, 600:640] = np.nan
        r[3, 450:455] = np.nan
    return t, r


@pytest.mark.parametrize("gaps", [False, True])
def test_blocked_bootstrap_equals_one_block(monkeypatch, gaps):
    t, r = _ridges(np.random.default_rng(11), 10, gaps)
    kwargs = dict(n_boot=300, t_catch_s=10.0, l0_window_s=(8.0, 10.0))
    blocked = bootstrap.bootstrap_fits(t, r, rng=np.random.default_rng(5), **kwargs)
    monkeypatch.setattr(bootstrap, "_BLOCK_ROWS", 10**9)
    whole = bootstrap.bootstrap_fits(t, r, rng=np.random.default_rng(5), **kwargs)
    np.testing.assert_array_equal(blocked.to_numpy(), whole.to_numpy())
    assert np.isfinite(blocked["tau_per_s"]).sum() > 250


def test_several_blocks_were_used():
    assert bootstrap._BLOCK_ROWS < 300


@pytest.mark.parametrize("gaps", [False, True])
def test_the_arrays_without_residuals_equal_the_table(gaps):
    # fit_cell reads tau and Linf of bootstrap_fit_arrays(rmse=False); they are the table's
    # numbers to the bit (the residual, which nothing reads, is left NaN).
    t, r = _ridges(np.random.default_rng(3), 8, gaps)
    kwargs = dict(n_boot=200, t_catch_s=10.0, l0_window_s=(8.0, 10.0))
    table = bootstrap.bootstrap_fits(t, r, rng=np.random.default_rng(9), **kwargs)
    arrays = bootstrap.bootstrap_fit_arrays(
        t, r, rng=np.random.default_rng(9), rmse=False, **kwargs
    )
    for col in ("l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "converged"):
        np.testing.assert_array_equal(getattr(arrays, col), table[col].to_numpy(), err_msg=col)
    assert np.isnan(arrays.rmse_hz).all()
    with_rmse = bootstrap.bootstrap_fit_arrays(t, r, rng=np.random.default_rng(9), **kwargs)
    assert np.isfinite(with_rmse.rmse_hz).sum() > 150
