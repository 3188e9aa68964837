"""Bootstrap over repetitions of the adaptation fit: all resamples of a cell at once.

The ridge is autocorrelated, so the fit's own covariance understates the uncertainty;
resampling whole repetitions keeps that correlation. :func:`bootstrap_fits` averages every
resample with one matrix product and fits them all with one call of
:func:`~motorlab.analysis.adaptation.fit_adaptation_rows`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from motorlab.analysis.adaptation import _TAU_BOUNDS, fit_adaptation_rows
from motorlab.errors import AnalysisError

__all__ = ["BOOTSTRAP_COLUMNS", "bootstrap_fit_ci", "bootstrap_fits"]

BOOTSTRAP_COLUMNS = ("l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "converged")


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
    (ignoring NaN, as :func:`average_repetitions` does); all resamples are averaged by one
    matrix product and fitted by one call of :func:`fit_adaptation_rows`, so a resample's fit
    is exactly :func:`fit_adaptation` of its mean.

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
    finite = np.isfinite(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = (counts @ np.where(finite, r, 0.0)) / (counts @ finite.astype(float))
    fits = fit_adaptation_rows(
        t,
        means,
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
