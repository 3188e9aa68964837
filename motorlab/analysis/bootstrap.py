"""Bootstrap over repetitions of the adaptation fit: all resamples of a cell at once.

The ridge is autocorrelated, so the fit's own covariance understates the uncertainty;
resampling whole repetitions keeps that correlation. :func:`bootstrap_fits` fits every
resample's mean with one call of :func:`~motorlab.analysis.adaptation.fit_adaptation_mixtures`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.analysis.adaptation import (
    _POLISH_ROUNDS,
    _TAU_BOUNDS,
    AdaptationFits,
    _even_step,
    _fit_rows,
    _grid_basis,
    _newton_step,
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
    (:func:`_polish_even`); no (curves, points) array is made.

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


# ------------------------------------------------------------- sums in closed form


class _EvenDecay:
    """``exp(-tau dt)`` on an evenly spaced ``dt`` (p points from ``dt[0]``, step ``h``) as
    the product of two small factors: with k = b q + j (b about sqrt(p)), ``fine[r, j] =
    exp(-tau_r h j)`` and ``coarse[r, q] = exp(-tau_r (dt[0] + h b q))``.  A sum over the
    points of the exponentials (or their squares) against any weights is then one small
    product of ``fine`` with the weights and a pass over (rows, q): about 2 sqrt(p)
    exponentials a row and no (rows, p) array.

    Each exponential is within a few ulp (the running product of :func:`~motorlab.analysis.adaptation._exp_decay` drifts
    up to p ulp), and the sums are ordered otherwise than sums over the points: a fit from
    them agrees with :func:`~motorlab.analysis.adaptation._polish`'s to about 1e-13 relative, not to the bit.
    """

    def __init__(self, tau: NDArray[np.float64], dt: NDArray[np.float64], h: float) -> None:
        p = dt.size
        self.p = p
        self.b = max(1, math.isqrt(p))
        self.q = -(-p // self.b)
        j = np.arange(self.b, dtype=float)
        self.fine = np.exp(np.multiply.outer(-tau, h * j))
        self.coarse = np.exp(np.multiply.outer(-tau, dt[0] + (h * self.b) * np.arange(self.q)))

    def sums(self, weights_blocked: NDArray[np.float64], squared: bool) -> NDArray[np.float64]:
        """``sum_k e[r, k] weights[k, m]`` (of ``e**2`` with ``squared``) for every row r and
        column m; ``weights_blocked`` is :meth:`block_weights` of the (p, m) weights."""
        fine, coarse = self.fine, self.coarse
        if squared:
            fine, coarse = fine * fine, coarse * coarse
        m = weights_blocked.shape[1] // self.q
        inner = (fine @ weights_blocked).reshape(-1, self.q, m)
        return np.einsum("rq,rqm->rm", coarse, inner)

    def block_weights(self, weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """(p, m) weights laid out for :meth:`sums`: (b, q m), entry (j, q m + i) the weight
        ``i`` of point b q + j (0 past p)."""
        m = weights.shape[1]
        pad = np.zeros((self.b * self.q, m))
        pad[: self.p] = weights
        return np.ascontiguousarray(pad.reshape(self.q, self.b, m).transpose(1, 0, 2)).reshape(
            self.b, self.q * m
        )


def _polish_even(dt, weights, g_rep, g_sum, tau, step, h, rounds: int = _POLISH_ROUNDS):
    """:func:`~motorlab.analysis.adaptation._polish` without weights on an evenly spaced ``dt`` of step ``h``, for curves
    whose g is ``weights @ g_rep`` (combinations of a few ridges' own g, as a bootstrap's
    resamples are): the same Newton steps, with every sum over the points in closed form
    (:class:`_EvenDecay`), those against g as the weights' combination of the ridges' sums.
    ``g_sum`` is each curve's sum of g.  No (curves, points) array is ever made.

    Returns tau and, per curve, the sensitivity of its last step: the relative change of
    tau per relative rounding of the sums (large where the profile is flat)."""
    x = np.log(tau)
    p = dt.size
    moments = np.stack([np.ones_like(dt), dt, dt * dt], axis=1)  # (p, 3)
    n_rep = g_rep.shape[0]
    # The sums' weights: the moments (for u.u), then each ridge's g times each moment.
    by_ridge = (g_rep.T[:, :, None] * moments[:, None, :]).reshape(p, 3 * n_rep)
    against = np.concatenate([moments, by_ridge], axis=1)
    blocked = blocked_moments = None
    for _ in range(rounds):
        t = np.exp(x)
        decay = _EvenDecay(t, dt, h)
        if blocked is None:
            blocked = decay.block_weights(against)
            blocked_moments = decay.block_weights(moments)
        sums = decay.sums(blocked, squared=False)
        s1 = sums[:, :3]
        # g.e, g.(e dt), g.(e dt^2) of each curve from its ridges'
        ge = np.einsum("rn,rnm->rm", weights, sums[:, 3:].reshape(-1, n_rep, 3))
        s2 = decay.sums(blocked_moments, squared=True)
        a, a1, a2 = g_sum - ge[:, 0], ge[:, 1], -ge[:, 2]
        b = p - 2.0 * s1[:, 0] + s2[:, 0]
        b1 = 2.0 * (s1[:, 1] - s2[:, 1])
        b2 = 2.0 * (2.0 * s2[:, 2] - s1[:, 2])
        dx, hx = _newton_step(t, a, a1, a2, b, b1, b2, step, curvature=True)
        x = x + dx
    # How far tau carries the rounding of its last step's sums: d(RSS)/d(log tau) is a
    # difference of terms of this size, and a relative change of them moves log tau by it
    # over the curvature.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        terms = (np.abs(2.0 * a * a1 * b) + np.abs(a * a * b1)) / (b * b)
        sensitivity = t * terms / np.abs(hx)
    return np.exp(x), sensitivity


def _offset_even(dt, weights, g_rep, g_sum, tau, h):
    """Linf - L0 at each curve's tau, g.u / u.u with u = 1 - exp(-tau dt), for the curves of
    :func:`_polish_even`, from the same closed-form sums."""
    decay = _EvenDecay(tau, dt, h)
    against = np.concatenate([np.ones((dt.size, 1)), g_rep.T], axis=1)
    sums = decay.sums(decay.block_weights(against), squared=False)
    ge = np.einsum("rn,rn->r", weights, sums[:, 1:])
    uu = dt.size - 2.0 * sums[:, 0]
    uu += decay.sums(decay.block_weights(np.ones((dt.size, 1))), squared=True)[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (g_sum - ge) / uu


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
