"""Bootstrap over repetitions of the adaptation fit: all resamples of a cell at once.

The ridge is autocorrelated, so the fit's own covariance understates the uncertainty;
resampling whole repetitions keeps that correlation. :func:`bootstrap_fits` fits every
resample's mean with one call of :func:`~motorlab.analysis.adaptation.fit_adaptation_mixtures`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from motorlab.analysis.adaptation import (
    _TAU_BOUNDS,
    AdaptationFits,
    _fit_rows,
    _rows_matmul,
    _span,
    _windows,
)
from motorlab.errors import AnalysisError

__all__ = [
    "BOOTSTRAP_COLUMNS",
    "bootstrap_fit_arrays",
    "bootstrap_fit_ci",
    "bootstrap_fits",
    "fit_adaptation_mixtures",
]

#: Rows of each matrix product of :func:`fit_adaptation_mixtures` (see the note there).
_BLOCK_ROWS = 64

BOOTSTRAP_COLUMNS = ("l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "converged")


def fit_adaptation_mixtures(
    t_s: ArrayLike,
    ridges_2d: ArrayLike,
    counts: ArrayLike,
    *,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
    rmse: bool = True,
) -> AdaptationFits:
    """Fit the means of many draws of the same ridges (the bootstrap's resamples) at once.

    Row i of the curves fitted is the mean of the ridges drawn ``counts[i, r]`` times each,
    ignoring NaN as :func:`~motorlab.analysis.adaptation.average_stacked` does, and its fit is exactly
    :func:`~motorlab.analysis.adaptation.fit_adaptation_rows` of that mean.  Where the ridges are finite over the L0 window
    and the fit, a mean's g.u over the tau grid is the same combination of the ridges' own,
    so the grid costs one product over the few ridges instead of one per row.

    Parameters
    ----------
    t_s : array_like, shape (m,)
        Common time grid in s.
    ridges_2d : array_like, shape (n_rep, m)
        One ridge per row.
    counts : array_like, shape (curves, n_rep)
        How often each ridge is drawn into each curve (non-negative, each row's sum > 0).
    t_catch_s, l0_window_s, fit_end_s, tau_bounds
        As in :func:`~motorlab.analysis.adaptation.fit_adaptation_rows`.
    rmse : bool
        False leaves ``rmse_hz`` NaN (a bootstrap reads only tau and Linf); every other value
        is the same to the bit.
    """
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(ridges_2d, dtype=float)
    c = np.asarray(counts, dtype=float)
    if r.ndim != 2 or r.shape[1] != t.size or t.ndim != 1:
        raise AnalysisError(
            f"ridges_2d: expected shape (n_rep, {t.size}) to match 1-D t_s, found {r.shape}"
        )
    if c.ndim != 2 or c.shape[1] != r.shape[0]:
        raise AnalysisError(
            f"counts: expected shape (curves, {r.shape[0]}) to match ridges_2d, found {c.shape}"
        )
    windows = _windows(t, t_catch_s, l0_window_s, fit_end_s)
    span = _span(windows)
    windows = in_l0, in_fit = (windows[0][span], windows[1][span])
    t, r = t[span], r[:, span]
    finite = np.isfinite(r)
    draws = c.sum(axis=1, keepdims=True)
    # The products are made block by block (_BLOCK_ROWS rows each, the blocks the curves were
    # once fitted in): which of BLAS's kernels sums a row depends on the number of rows and
    # the row's place among them, so every product keeps the rows it always had and every
    # curve's fit stays the same to the bit.  Every other step is row by row and runs over
    # all curves at once: a block's hundred small array operations cost more than its
    # arithmetic (a third of a cell's time at 64 rows).
    blocks = np.append(np.arange(0, c.shape[0], _BLOCK_ROWS), c.shape[0])

    def by_block(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _rows_matmul(a, b, False, blocks)

    grid_gu = None
    if finite.all() and np.isfinite(t).all() and in_l0.any():
        # g = mean - L0 is linear in the draws: per ridge, its points after the catch less
        # its own L0, so g.u over the tau grid is the draws' combination of the ridges' own.
        means = by_block(c, r) / draws
        g_rep = r[:, in_fit] - r[:, in_l0].mean(axis=1, keepdims=True)

        def grid_gu(u):
            return by_block(c, g_rep @ u.T) / draws

    else:
        counted = np.where(finite, r, 0.0)
        present = finite.astype(float)
        with np.errstate(invalid="ignore", divide="ignore"):
            means = by_block(c, counted) / by_block(c, present)
    return _fit_rows(
        t, means, windows, float(t_catch_s), tau_bounds, grid_gu, rmse=rmse, blocks=blocks
    )


def bootstrap_fits(
    t_s: ArrayLike,
    ridges_2d: ArrayLike,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
):
    """Refit the adaptation on bootstrap resamples of the repetitions.

    Each resample draws ``n_rep`` rows of ``ridges_2d`` with replacement and averages them
    (ignoring NaN, as :func:`average_repetitions` does); all resamples are averaged and fitted
    by one call of :func:`fit_adaptation_mixtures`, so a resample's fit is exactly
    :func:`fit_adaptation` of its mean.

    Parameters
    ----------
    t_s : array_like, shape (m,)
        Common time grid in s.
    ridges_2d : array_like, shape (n_rep, m)
        One ridge per row (:func:`stack_repetitions`).
    rng : numpy.random.Generator
        Source of the resampling.
    n_boot : int
        Number of resamples.
    t_catch_s, l0_window_s, fit_end_s, tau_bounds
        As in :func:`fit_adaptation`.

    Returns
    -------
    pandas.DataFrame
        One row per resample, columns ``l0_hz``, ``linf_hz``, ``tau_per_s``,
        ``time_constant_s`` (floats; NaN where a resample could not be fitted) and
        ``converged`` (bool).
    """
    import pandas as pd

    fits = bootstrap_fit_arrays(
        t_s,
        ridges_2d,
        rng=rng,
        n_boot=n_boot,
        t_catch_s=t_catch_s,
        l0_window_s=l0_window_s,
        fit_end_s=fit_end_s,
        tau_bounds=tau_bounds,
    )
    frame = pd.DataFrame(
        {
            "l0_hz": fits.l0_hz,
            "linf_hz": fits.linf_hz,
            "tau_per_s": fits.tau_per_s,
            "time_constant_s": fits.time_constant_s,
        }
    )
    frame["converged"] = fits.converged
    return frame


def bootstrap_fit_arrays(
    t_s: ArrayLike,
    ridges_2d: ArrayLike,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
    rmse: bool = True,
) -> AdaptationFits:
    """:func:`bootstrap_fits` as arrays (:class:`~motorlab.analysis.adaptation.AdaptationFits`,
    one entry per resample), the same draws from ``rng``; ``rmse`` as in
    :func:`fit_adaptation_mixtures`."""
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(ridges_2d, dtype=float)
    if r.ndim != 2 or r.shape[1] != t.size:
        raise AnalysisError(
            f"ridges_2d: expected shape (n_rep, {t.size}) to match t_s, found {r.shape}"
        )
    if n_boot < 1:
        raise AnalysisError(f"n_boot: expected a positive count, found {n_boot}")
    n_rep = r.shape[0]
    idx = rng.integers(0, n_rep, size=(n_boot, n_rep))
    counts = np.zeros((n_boot, n_rep))
    np.add.at(counts, (np.repeat(np.arange(n_boot), n_rep), idx.ravel()), 1.0)
    return fit_adaptation_mixtures(
        t,
        r,
        counts,
        t_catch_s=t_catch_s,
        l0_window_s=l0_window_s,
        fit_end_s=fit_end_s,
        tau_bounds=tau_bounds,
        rmse=rmse,
    )


def bootstrap_fit_ci(
    t_s: ArrayLike,
    ridges_2d: ArrayLike,
    *,
    rng: np.random.Generator,
    n_boot: int = 1000,
    ci: float = 0.95,
    param: str = "tau_per_s",
    **fit_kwargs: object,
) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of an adaptation parameter.

    The ridge is autocorrelated, so the fit's own covariance understates the uncertainty;
    resampling whole repetitions keeps that correlation.

    Parameters
    ----------
    t_s, ridges_2d, rng, n_boot
        As in :func:`bootstrap_fits`.
    ci : float
        Coverage, e.g. 0.95 for the 2.5 and 97.5 percentiles.
    param : {"tau_per_s", "linf_hz", "l0_hz", "time_constant_s"}
        The parameter (default tau, 1/s).
    **fit_kwargs
        ``t_catch_s``, ``l0_window_s``, ``fit_end_s``, ``tau_bounds`` as in :func:`fit_adaptation`.

    Returns
    -------
    (low, high) : tuple of float
        In the parameter's unit. Resamples that could not be fitted (NaN) are left out;
        resamples whose tau hit a bound are kept at the bound, which widens the interval as it
        should. (NaN, NaN) if fewer than half of the resamples could be fitted.
    """
    if param not in BOOTSTRAP_COLUMNS[:4]:
        from motorlab.errors import did_you_mean

        raise AnalysisError(
            f"param: expected one of {', '.join(BOOTSTRAP_COLUMNS[:4])}, found {param!r}"
            + did_you_mean(param, BOOTSTRAP_COLUMNS[:4])
        )
    if not 0 < ci < 1:
        raise AnalysisError(f"ci: expected a coverage between 0 and 1, found {ci!r}")
    fits = bootstrap_fits(t_s, ridges_2d, rng=rng, n_boot=n_boot, **fit_kwargs)
    vals = fits[param].to_numpy()
    vals = vals[np.isfinite(vals)]
    if vals.size < max(1, n_boot / 2):
        return math.nan, math.nan
    alpha = (1.0 - ci) / 2.0
    low, high = np.quantile(vals, [alpha, 1.0 - alpha])
    return float(low), float(high)
