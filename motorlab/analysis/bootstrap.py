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
    _even_step,
    _fit_rows,
    _grid_basis,
    _offset_even,
    _polish_even,
    _refine,
    _rows_matmul,
    _span,
    _tau_grid,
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

#: Curves to each matrix product of a fit as before (:func:`_fit_as_before`).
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
    ignoring NaN as :func:`~motorlab.analysis.adaptation.average_stacked` does, and its fit is
    :func:`~motorlab.analysis.adaptation.fit_adaptation_rows` of that mean.  Where the ridges
    are finite over the L0 window and the fit, a mean's L0, g and g.u over the tau grid are
    the same combination of the ridges' own, so the grid costs one product over the few
    ridges instead of one per row, and with ``rmse=False`` the fit takes its sums in closed
    form (:func:`_fit_finite_mixtures`: equal to the fit of the mean to about 1e-13
    relative, not to the bit).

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
        False leaves ``rmse_hz`` NaN (a bootstrap reads only tau and Linf).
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
    windows = in_l0, _in_fit = (windows[0][span], windows[1][span])
    t, r = t[span], r[:, span]
    finite = np.isfinite(r)
    if finite.all() and np.isfinite(t).all() and in_l0.any() and not rmse:
        fits = _fit_finite_mixtures(t, r, c, windows, float(t_catch_s), tau_bounds)
        if fits is not None:
            return fits
    return _fit_as_before(t, r, c, windows, float(t_catch_s), tau_bounds, rmse=rmse)


def _fit_as_before(t, r, c, windows, t_catch_s, tau_bounds, *, rmse) -> AdaptationFits:
    """Each curve's mean fitted by :func:`~motorlab.analysis.adaptation._fit_rows`, the matrix
    products made block by block (``_BLOCK_ROWS`` rows each): which of BLAS's kernels sums a
    row depends on the number of rows and the row's place among them, so a curve's fit is the
    same to the bit as its block's alone.  Every other step runs over all curves at once."""
    in_l0, in_fit = windows
    finite = np.isfinite(r)
    draws = c.sum(axis=1, keepdims=True)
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
    return _fit_rows(t, means, windows, t_catch_s, tau_bounds, grid_gu, rmse=rmse, blocks=blocks)


#: A resample whose polish is this sensitive (:func:`_polish_even`'s estimate, the bound on
#: tau's relative change per relative rounding of its sums) has its block fitted as before.
#: Measured on the golden study's 48 cells: tau moved by at most 6.2e-15 times the estimate
#: between the two computations, so below 40 a resample moves by under 2.5e-13.
_SENSITIVE = 40.0


def _fit_finite_mixtures(t, r, c, windows, t_catch_s, tau_bounds) -> AdaptationFits | None:
    """:func:`fit_adaptation_mixtures` of finite ridges on an evenly spaced grid, every step
    over all curves at once and from the ridges' own sums (None where the grid is uneven or
    the fit has fewer than 3 points: the means are then fitted as before).

    A curve's mean is linear in its draws, so are its L0 and g = mean - L0 after the catch:
    each is the curve's weights (draws over their total) times the ridges' own, and so is
    g.u over the tau grid.  The grid's profile is searched on -(g.u)^2 / u.u, the part of
    RSS = g.g - (g.u)^2 / u.u that changes with tau (g.g is the curve's constant), and the
    Newton polish and the last Linf take their sums of exp(-tau dt) in closed form
    (:func:`~motorlab.analysis.adaptation._polish_even`); no (curves, points) array is made.

    Where the profile is flat, tau carries the last bits of those sums (ordered otherwise
    than in the fits of the means) up to about 1e-12 relative: the blocks of ``_BLOCK_ROWS``
    curves holding a resample more sensitive than ``_SENSITIVE`` are fitted as before
    (:func:`_fit_as_before`, the same to the bit), so every fit agrees with the fit of its
    mean to well under 1e-12 relative.
    """
    in_l0, in_fit = windows
    dt = t[in_fit] - t_catch_s
    h = _even_step(dt)
    if h is None or dt.size < 3:
        return None
    rows = c.shape[0]
    weights = c / c.sum(axis=1, keepdims=True)
    l0_rep = r[:, in_l0].mean(axis=1)
    g_rep = r[:, in_fit] - l0_rep[:, None]
    l0 = weights @ l0_rep
    g_sum = weights @ g_rep.sum(axis=1)
    taus = _tau_grid(tau_bounds)
    u, _u2, uu = _grid_basis(taus, dt)
    profile = weights @ (g_rep @ u.T)  # g.u over the grid
    np.square(profile, out=profile)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(profile, -uu, out=profile)  # -(g.u)^2 / u.u: RSS less g.g
    tau, interior = _refine(profile, taus)
    sensitive = np.zeros(rows, dtype=bool)
    if interior.any():
        step = math.log(taus[1] / taus[0])
        tau[interior], sens = _polish_even(
            dt, weights[interior], g_rep, g_sum[interior], tau[interior], step, h
        )
        sensitive[interior] = ~(sens <= _SENSITIVE)
    linf = l0 + _offset_even(dt, weights, g_rep, g_sum, tau, h)
    good = np.isfinite(linf) & np.isfinite(tau)
    fits = AdaptationFits(
        l0,
        np.where(good, linf, np.nan),
        np.where(good, tau, np.nan),
        np.full(rows, np.nan),
        np.full(rows, np.nan),
        np.full(rows, dt.size, dtype=np.int64),
        interior & good,
    )
    for lo in range(0, rows, _BLOCK_ROWS):
        hi = min(rows, lo + _BLOCK_ROWS)
        if sensitive[lo:hi].any():
            before = _fit_as_before(t, r, c[lo:hi], windows, t_catch_s, tau_bounds, rmse=False)
            for name in ("l0_hz", "linf_hz", "tau_per_s", "converged"):
                getattr(fits, name)[lo:hi] = getattr(before, name)
    with np.errstate(divide="ignore"):
        np.divide(1.0, fits.tau_per_s, out=fits.time_constant_s)
    return fits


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
        rmse=False,  # not in the frame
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
