"""Averaging repeated ridges and fitting the adaptation after a catch.

The model, from the catch time ``t_c`` on, is

    f(t) = Linf - (Linf - L0) exp(-tau (t - t_c))

so f starts at L0 at the catch and approaches Linf at the rate tau (1/s; larger is faster,
1/tau is the time constant). The source prints ``F = L0 - (L0 - Linf) exp(-tau t)``, which
starts at Linf and ends at L0: the two letters are swapped there, and the text around it (L0
"the starting frequency", Linf "the steady state") says which is meant. L0 is not fitted: it
is the mean of the averaged ridge over the 2 s before the catch (8-10 s in the source).

Only tau enters the model nonlinearly. For a fixed tau the best Linf is a linear least-squares
solution in closed form, so the fit is a 1-D profile over tau: a log-spaced grid over the
allowed range, a parabola through the best grid point and its neighbours, and two Newton
steps in log tau to polish it. That never needs a starting guess and cannot wander off, and
:func:`fit_adaptation_rows` evaluates it for many curves (a thousand bootstrap resamples, or
every cell of a simulated study) as one matrix product; :func:`fit_adaptation` is it on one
curve.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.analysis.repetitions import average_repetitions, average_stacked, stack_repetitions
from motorlab.errors import AnalysisError

__all__ = [
    "AdaptationFit",
    "AdaptationFits",
    "adaptation_curve",
    "average_repetitions",
    "average_stacked",
    "fit_adaptation",
    "fit_adaptation_each",
    "fit_adaptation_rows",
    "stack_repetitions",
]

_TAU_BOUNDS = (0.01, 50.0)
_GRID_SIZE = 400
_POLISH_ROUNDS = 2


def adaptation_curve(
    t_s: ArrayLike, *, l0_hz: float, linf_hz: float, tau_per_s: float, t_catch_s: float
) -> NDArray[np.float64]:
    """The adaptation model: ``l0_hz`` before the catch, then an exponential approach to ``linf_hz``.

    Parameters
    ----------
    t_s : array_like
        Times in s.
    l0_hz, linf_hz : float
        Frequency before the catch and the asymptote after it, Hz.
    tau_per_s : float
        Adaptation rate in 1/s.
    t_catch_s : float
        Time of the catch in s.

    Returns
    -------
    ndarray
        ``linf - (linf - l0) exp(-tau (t - t_catch))`` for ``t >= t_catch``, ``l0`` before.
    """
    t = np.asarray(t_s, dtype=float)
    dt = np.maximum(t - t_catch_s, 0.0)
    return linf_hz - (linf_hz - l0_hz) * np.exp(-tau_per_s * dt)


@dataclass(frozen=True)
class AdaptationFit:
    """Result of :func:`fit_adaptation`.

    Attributes
    ----------
    l0_hz : float
        Frequency before the catch (mean of the ridge over the L0 window), Hz; fixed, not fitted.
    linf_hz : float
        Fitted asymptote after the catch, Hz.
    tau_per_s : float
        Fitted adaptation rate, 1/s (larger = faster).
    time_constant_s : float
        ``1 / tau_per_s``, s.
    rmse_hz : float
        Root-mean-square residual of the fit over the fitted points, Hz.
    n_points : int
        Number of finite ridge points used in the fit (after the catch).
    converged : bool
        False when the data could not be fitted (values NaN) or tau ended on a bound of the
        allowed range (values kept, but tau is then not identified by the data).
    """

    l0_hz: float
    linf_hz: float
    tau_per_s: float
    time_constant_s: float
    rmse_hz: float
    n_points: int
    converged: bool


def _tau_grid(tau_bounds: tuple[float, float], size: int = _GRID_SIZE) -> NDArray[np.float64]:
    lo, hi = (float(v) for v in tau_bounds)
    if not (0 < lo < hi and math.isfinite(hi)):
        raise AnalysisError(f"tau_bounds: expected 0 < low < high, found {tau_bounds!r}")
    return _geomspace(lo, hi, size)


@functools.lru_cache(maxsize=8)
def _geomspace(lo: float, hi: float, size: int) -> NDArray[np.float64]:
    # The grid is the same for every fit of a study (a bootstrap fits it block by block,
    # and geomspace costs more than a block's arithmetic), so it is built once, read-only.
    grid = np.geomspace(lo, hi, size)
    grid.setflags(write=False)
    return grid


@dataclass(frozen=True)
class AdaptationFits:
    """Fits of many curves at once (:func:`fit_adaptation_rows`): arrays of shape (curves,).

    The attributes are those of :class:`AdaptationFit`, one entry per curve; :meth:`row`
    gives one curve's fit.
    """

    l0_hz: NDArray[np.float64]
    linf_hz: NDArray[np.float64]
    tau_per_s: NDArray[np.float64]
    time_constant_s: NDArray[np.float64]
    rmse_hz: NDArray[np.float64]
    n_points: NDArray[np.int64]
    converged: NDArray[np.bool_]

    def row(self, i: int) -> AdaptationFit:
        """The fit of curve ``i`` as an :class:`AdaptationFit`."""
        return AdaptationFit(
            float(self.l0_hz[i]),
            float(self.linf_hz[i]),
            float(self.tau_per_s[i]),
            float(self.time_constant_s[i]),
            float(self.rmse_hz[i]),
            int(self.n_points[i]),
            bool(self.converged[i]),
        )


def _refine(
    rss: NDArray[np.float64], taus: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Grid minimum refined by a parabola in log tau; returns (tau, interior?) per row."""
    i = np.argmin(rss, axis=1)
    interior = (i > 0) & (i < taus.size - 1)
    j = np.clip(i, 1, taus.size - 2)
    rows = np.arange(rss.shape[0])
    y0, y1, y2 = rss[rows, j - 1], rss[rows, j], rss[rows, j + 1]
    step = math.log(taus[1] / taus[0])
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        shift = np.where(interior & (denom > 0), 0.5 * (y0 - y2) / denom, 0.0)
    shift = np.clip(np.nan_to_num(shift), -1.0, 1.0)
    log_tau = np.log(taus[j]) + (j - i + shift) * step
    tau = np.where(interior, np.exp(log_tau), taus[i])
    return tau, interior


def _exp_decay(tau: NDArray[np.float64], dt: NDArray[np.float64]) -> NDArray[np.float64]:
    """``exp(-tau dt)`` for taus (rows,) and times ``dt`` (p,): (rows, p).

    On an evenly spaced ``dt`` (a ridge's grid) the exponentials are a geometric sequence,
    built by a running product (one multiplication a point instead of an exponential; its
    relative error stays below p * 2e-16, far under what the fit resolves).
    """
    step = _even_step(dt)
    if step is not None and tau.size >= _LOCKSTEP_ROWS:
        # The same products, one time step for all rows at a time (a running product along
        # a row waits on each multiplication; across rows they are independent): on a
        # bootstrap's thousand rows 7x faster, transposed back included.
        ratio = np.exp(-tau * step)
        e_t = np.empty((dt.size, tau.size))
        e_t[0] = np.exp(-tau * dt[0])
        for k in range(1, dt.size):
            np.multiply(e_t[k - 1], ratio, out=e_t[k])
        return np.ascontiguousarray(e_t.T)
    if step is not None:
        e = np.empty((tau.size, dt.size))
        e[:, 0] = np.exp(-tau * dt[0])
        e[:, 1:] = np.exp(-tau * step)[:, None]
        return np.cumprod(e, axis=1, out=e)
    return np.exp(-np.outer(tau, dt))


#: Rows from which :func:`_exp_decay` runs its products across rows (below, a step's call
#: costs more than the running product along each row).
_LOCKSTEP_ROWS = 256


_STEP_CACHE: dict = {}


def _even_step(dt: NDArray[np.float64]) -> float | None:
    """The mean step of ``dt`` if it is evenly spaced (more than two points), else None;
    cached, since a bootstrap asks about the same grid some fifty times a cell."""
    key = dt.tobytes()
    if key not in _STEP_CACHE:
        steps = np.diff(dt)
        even = dt.size > 2 and np.ptp(steps) <= 1e-9 * max(abs(float(steps[0])), 1e-300)
        if len(_STEP_CACHE) >= 8:
            _STEP_CACHE.pop(next(iter(_STEP_CACHE)))
        _STEP_CACHE[key] = float(steps.mean()) if even else None
    return _STEP_CACHE[key]


def _rows_matmul(a: NDArray, b: NDArray, rowwise: bool, bounds: NDArray | None = None) -> NDArray:
    """``a @ b``; with ``rowwise``, as one-row products stacked (a row's product is then the
    same to the bit whatever the other rows: BLAS orders a many-row product's sums otherwise
    than a one-row product's, which is what a curve fitted alone gets).  With ``bounds``
    (row offsets, from 0 to ``len(a)``), one product per span of rows, each the same to the
    bit as the product of those rows alone: which of BLAS's kernels sums a row depends on the
    number of rows and the row's place among them."""
    if rowwise:
        return np.matmul(a[:, None, :], b)[:, 0, :]
    if bounds is not None:
        out = np.empty((a.shape[0], b.shape[1]))
        for lo, hi in itertools.pairwise(bounds):
            if hi > lo:
                out[lo:hi] = a[lo:hi] @ b
        return out
    return a @ b


def _polish(dt, g, w, tau, step, rounds: int = _POLISH_ROUNDS, rowwise: bool = False, bounds=None):
    """Newton steps in log tau on the profile RSS(tau) = g.g - (g.u)^2 / (u.u), per row.

    With u = 1 - exp(-tau dt), the first and second derivatives of g.u and u.u are sums over
    the same exponentials, so a step costs one pass over the points. Steps are capped at one
    grid step, and where the profile is not convex the step goes downhill by a quarter step.
    ``w`` is None when every row uses every point (the usual case): the sums over u then
    follow from sums of e = exp(-tau dt) and e**2 against (1, dt, dt**2), two thin matrix
    products instead of a pass per sum.  ``bounds`` splits those products by spans of rows
    (:func:`_rows_matmul`).
    """
    x = np.log(tau)
    moments = np.stack([np.ones_like(dt), dt, dt * dt], axis=1)  # (p, 3)
    g_sum = g.sum(axis=1) if w is None else None
    for _ in range(rounds):
        t = np.exp(x)
        e = _exp_decay(t, dt)
        if w is None:
            ge = _rows_matmul(g * e, moments, rowwise, bounds)  # g.e, g.(e dt), g.(e dt^2)
            s1 = _rows_matmul(e, moments, rowwise, bounds)
            e *= e
            s2 = _rows_matmul(e, moments, rowwise, bounds)
            a, a1, a2 = g_sum - ge[:, 0], ge[:, 1], -ge[:, 2]
            b = dt.size - 2.0 * s1[:, 0] + s2[:, 0]
            b1 = 2.0 * (s1[:, 1] - s2[:, 1])
            b2 = 2.0 * (2.0 * s2[:, 2] - s1[:, 2])
        else:
            de = e * dt  # du/dtau
            d2e = de * dt  # -d2u/dtau2
            u = 1.0 - e
            wu = w * u
            a = np.einsum("rp,rp->r", g, u)
            a1 = np.einsum("rp,rp->r", g, de)
            a2 = -np.einsum("rp,rp->r", g, d2e)
            b = np.einsum("rp,rp->r", wu, u)
            b1 = 2.0 * np.einsum("rp,rp->r", wu, de)
            b2 = 2.0 * (np.einsum("rp,rp->r", w * de, de) - np.einsum("rp,rp->r", wu, d2e))
        x = x + _newton_step(t, a, a1, a2, b, b1, b2, step)
    return np.exp(x)


def _newton_step(t, a, a1, a2, b, b1, b2, step, *, curvature: bool = False):
    """One capped Newton step in log tau on RSS = g.g - a^2 / b, from a = g.u, b = u.u and
    their first and second derivatives in tau (:func:`_polish`).  With ``curvature``, also
    the second derivative of RSS in log tau where the step was taken."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        num = 2.0 * a * a1 * b - a * a * b1
        f1 = -num / (b * b)
        num1 = 2.0 * a1 * a1 * b + 2.0 * a * a2 * b - a * a * b2
        f2 = -(num1 * b - 2.0 * num * b1) / (b * b * b)
        gx = t * f1
        hx = t * f1 + t * t * f2
        dx = np.where(hx > 0, -gx / hx, -np.sign(gx) * step / 4.0)
    dx = np.clip(np.nan_to_num(dx), -step, step)
    return (dx, hx) if curvature else dx


_BASIS_CACHE: dict = {}


def _grid_basis(taus: NDArray[np.float64], dt: NDArray[np.float64]):
    """``u = 1 - exp(-tau dt)`` over the tau grid, ``u**2`` and ``u.u``; cached, since every
    trial and every cell of a seating shares its ridge's time grid."""
    key = (taus[0], taus[-1], taus.size, dt.tobytes())
    hit = _BASIS_CACHE.get(key)
    if hit is None:
        u = -np.expm1(-np.outer(taus, dt))
        u2 = u * u
        hit = (u, u2, u2.sum(axis=1))
        for a in hit:
            a.setflags(write=False)
        if len(_BASIS_CACHE) >= 8:
            _BASIS_CACHE.pop(next(iter(_BASIS_CACHE)))
        _BASIS_CACHE[key] = hit
    return hit


def _as_slice(mask: NDArray[np.bool_]) -> slice | NDArray[np.bool_]:
    """A boolean mask as the slice it is when its True entries are contiguous (a view, not a
    copy, when indexing), else the mask itself."""
    idx = np.flatnonzero(mask)
    if idx.size and idx[-1] - idx[0] + 1 == idx.size:
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return mask


def _span(windows) -> slice:
    """The columns from the first to the last one either window uses (nothing else is read)."""
    idx = np.flatnonzero(windows[0] | windows[1])
    return slice(int(idx[0]), int(idx[-1]) + 1) if idx.size else slice(0, 0)


def _windows(
    t: NDArray[np.float64],
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    start, end = (float(v) for v in l0_window_s)
    if end <= start:
        raise AnalysisError(
            f"l0_window_s: expected (start, end) with start < end, found {l0_window_s!r}"
        )
    in_l0 = (t >= start) & (t < end)
    in_fit = t >= float(t_catch_s)
    if fit_end_s is not None:
        in_fit &= t <= float(fit_end_s)
    return in_l0, in_fit


def fit_adaptation_rows(
    t_s: ArrayLike,
    f_hz: ArrayLike,
    *,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
) -> AdaptationFits:
    """Fit the exponential adaptation to every row of ``f_hz`` at once.

    For every row: L0 is the mean of its finite points in ``l0_window_s``; then, over its
    finite points from ``t_catch_s`` on, the residual sum of squares of the best Linf is
    profiled over a log grid of 400 taus (one matrix product for all rows), the grid minimum
    refined by a parabola and polished by two Newton steps in log tau (tau then agrees with
    a bounded Brent search to about 1e-7, the precision to which the RSS determines it).

    Parameters
    ----------
    t_s : array_like, shape (m,)
        Times in s, from the start of the trial; common to all rows.
    f_hz : array_like, shape (curves, m)
        Frequencies in Hz (NaN points are left out of that row's fit).
    t_catch_s : float, keyword-only
        Catch time in s (the protocol's ``catch.switch_time_s``); the fit uses
        ``t_s >= t_catch_s``.
    l0_window_s : (float, float)
        L0 is the mean of the finite ``f_hz`` with ``start <= t_s < end``
        (:class:`~motorlab.analysis.settings.SeatingSettings`: the 2 s before the catch).
    fit_end_s : float, optional
        Last time used in the fit (default: the end of the ridge).
    tau_bounds : (float, float)
        Allowed range of tau in 1/s (default 0.01-50).

    Returns
    -------
    AdaptationFits
        Rows with no finite L0 or fewer than 3 finite points after the catch are NaN but for
        ``l0_hz`` and ``n_points``, with ``converged`` False; so is ``converged`` where tau
        ends on a bound (values kept).

    Raises
    ------
    AnalysisError
        Only for malformed input: shapes that do not match, an empty or reversed window.
    """
    t, f, windows = _rows_in_span(t_s, f_hz, t_catch_s, l0_window_s, fit_end_s)
    return _fit_rows(t, f, windows, float(t_catch_s), tau_bounds)


def _rows_in_span(t_s, f_hz, t_catch_s, l0_window_s, fit_end_s):
    """Checked (t, f, (in_l0, in_fit)) cut to the columns either window uses."""
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(f_hz, dtype=float)
    if t.ndim != 1 or f.ndim != 2 or f.shape[1] != t.size:
        raise AnalysisError(
            f"f_hz: expected shape (curves, {t.size}) to match 1-D t_s, found {f.shape}"
        )
    windows = _windows(t, t_catch_s, l0_window_s, fit_end_s)
    span = _span(windows)
    return t[span], f[:, span], (windows[0][span], windows[1][span])


def _fit_rows(
    t, f, windows, t_catch_s, tau_bounds, grid_gu=None, *, rmse=True, rowwise=False, blocks=None
) -> AdaptationFits:
    """:func:`fit_adaptation_rows` on checked arrays.  ``grid_gu``, if given, computes g.u
    over the tau grid for all rows from the grid's u (taus, points after the catch), when
    the rows are known combinations of fewer curves
    (:func:`~motorlab.analysis.bootstrap.fit_adaptation_mixtures`).  ``rmse=False`` leaves
    the residual NaN, for a caller that never reads it; every other value is the same.
    ``rowwise`` fits every row as it would be fitted alone, to the bit (:func:`_rows_matmul`).
    ``blocks`` (row offsets from 0 to ``len(f)``, finite ``f`` and ``t`` only) fits every span
    of rows as it would be fitted alone, to the bit: every step but the matrix products is row
    by row, and the products are split by span."""
    taus = _tau_grid(tau_bounds)
    in_l0, in_fit = windows
    rows = f.shape[0]
    finite = bool(np.isfinite(f).all() and np.isfinite(t).all())

    def span_by_span() -> AdaptationFits:
        # A span's masks and choices would be its own: the spans are fitted one by one.
        spans = [(lo, hi) for lo, hi in itertools.pairwise(blocks) if hi > lo]
        return _concat_fits(
            [
                _fit_rows(
                    t,
                    f[lo:hi],
                    windows,
                    t_catch_s,
                    tau_bounds,
                    None if grid_gu is None else lambda u, lo=lo, hi=hi: grid_gu(u)[lo:hi],
                    rmse=rmse,
                )
                for lo, hi in spans
            ]
        )

    if blocks is not None and not finite:
        return span_by_span()
    if finite:  # the usual case: no masks to apply
        part = f[:, in_l0]  # column-major when a mask picks columns: sums go column by column
        with np.errstate(invalid="ignore", divide="ignore"):
            l0 = (np.ascontiguousarray(part) if rowwise else part).sum(axis=1)
            l0 /= np.count_nonzero(in_l0)
        use = None  # every point of every row
        n = np.full(rows, np.count_nonzero(in_fit))
    else:
        ok = np.isfinite(f) & np.isfinite(t)[None, :]
        l0_ok = ok[:, in_l0]
        with np.errstate(invalid="ignore", divide="ignore"):
            l0 = np.where(l0_ok, f[:, in_l0], 0.0).sum(axis=1) / l0_ok.sum(axis=1)
        use = ok[:, in_fit]
        n = use.sum(axis=1)
    dt = t[in_fit] - t_catch_s
    out = {k: np.full(rows, np.nan) for k in ("linf", "tau", "rmse")}
    conv = np.zeros(rows, dtype=bool)
    todo = np.isfinite(l0) & (n >= 3)
    if blocks is not None and todo.any() and not todo.all():
        return span_by_span()
    if todo.any():
        if use is None and not todo.all():
            use = np.ones((rows, dt.size), dtype=bool)
        gaps = use is not None and not use[todo].all()
        w = use[todo].astype(float) if gaps else None
        if gaps or not todo.all():
            g = np.where(use[todo], f[todo][:, in_fit] - l0[todo, None], 0.0)
        else:  # every row, every point: no masked copies
            g = f[:, _as_slice(in_fit)] - l0[:, None]
        gg = np.einsum("rp,rp->r", g, g)
        u, u2, uu_all = _grid_basis(taus, dt)  # (taus, p), its square, u.u per tau
        if grid_gu is not None and todo.all():
            gu = grid_gu(u)
        else:
            gu = _rows_matmul(g, u.T, rowwise, blocks)
        # the usual case: no gaps, one u.u for every row
        uu = _rows_matmul(w, u2.T, rowwise) if gaps else uu_all[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):  # in place: the same operations
            rss = np.square(gu)
            rss /= uu
            np.subtract(gg[:, None], rss, out=rss)
            np.maximum(rss, 0.0, out=rss)
        tau, interior = _refine(rss, taus)
        step = math.log(taus[1] / taus[0])
        if interior.any():
            wi = w[interior] if gaps else None
            sub = None if blocks is None else _kept(blocks, interior)
            tau[interior] = _polish(
                dt, g[interior], wi, tau[interior], step, rowwise=rowwise, bounds=sub
            )
        ub = 1.0 - _exp_decay(tau, dt)
        with np.errstate(invalid="ignore", divide="ignore"):
            ubw = ub * w if gaps else ub
            a = np.einsum("rp,rp->r", g, ub) / np.einsum("rp,rp->r", ubw, ub)
        linf = l0[todo] + a
        good = np.isfinite(linf) & np.isfinite(tau)
        out["linf"][todo] = np.where(good, linf, np.nan)
        out["tau"][todo] = np.where(good, tau, np.nan)
        if rmse:
            with np.errstate(invalid="ignore", divide="ignore"):
                resid = g - a[:, None] * ub
                if gaps:
                    resid *= w
                out["rmse"][todo] = np.where(
                    good, np.sqrt(np.einsum("rp,rp->r", resid, resid) / n[todo]), np.nan
                )
        conv[todo] = interior & good
    with np.errstate(divide="ignore"):
        tc = 1.0 / out["tau"]
    return AdaptationFits(l0, out["linf"], out["tau"], tc, out["rmse"], n.astype(np.int64), conv)


def _kept(bounds: NDArray, keep: NDArray[np.bool_]) -> NDArray:
    """The row offsets of ``bounds``'s spans once only the rows where ``keep`` are kept."""
    before = np.concatenate([[0], np.cumsum(keep)])
    return before[np.asarray(bounds)]


def _concat_fits(parts: list[AdaptationFits]) -> AdaptationFits:
    """The fits of several calls as one, in order."""
    if len(parts) == 1:
        return parts[0]
    return AdaptationFits(
        *(
            np.concatenate([getattr(p, fl.name) for p in parts])
            for fl in dataclasses.fields(AdaptationFits)
        )
    )


def fit_adaptation_each(
    t_s: ArrayLike,
    f_hz: ArrayLike,
    *,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
) -> AdaptationFits:
    """:func:`fit_adaptation` of every row of ``f_hz``, each fit the same to the bit as the
    row's fit alone, in a few array operations for all rows.

    :func:`fit_adaptation_rows` is the faster for many curves, but its products over many
    rows order their sums otherwise than over one (a few 1e-12 relative in tau where the
    profile is flat).  Here the rows without NaN are fitted together with one-row products
    stacked (:func:`_rows_matmul`), and a row with NaN alone (its masks are its own).
    Parameters, returns and raises as :func:`fit_adaptation_rows`.
    """
    t, f, windows = _rows_in_span(t_s, f_hz, t_catch_s, l0_window_s, fit_end_s)
    whole = np.isfinite(f).all(axis=1) & bool(np.isfinite(t).all())
    parts = []
    if whole.any():
        fitted = _fit_rows(t, f[whole], windows, float(t_catch_s), tau_bounds, rowwise=True)
        parts.append((np.flatnonzero(whole), fitted))
    for i in np.flatnonzero(~whole):
        parts.append(([i], _fit_rows(t, f[i : i + 1], windows, float(t_catch_s), tau_bounds)))
    out = {}
    for name in (fl.name for fl in dataclasses.fields(AdaptationFits)):
        first = getattr(parts[0][1], name)
        col = np.empty(f.shape[0], dtype=first.dtype)
        for rows, fits in parts:
            col[rows] = getattr(fits, name)
        out[name] = col
    return AdaptationFits(**out)


def fit_adaptation(
    t_s: ArrayLike,
    f_hz: ArrayLike,
    *,
    t_catch_s: float,
    l0_window_s: tuple[float, float],
    fit_end_s: float | None = None,
    tau_bounds: tuple[float, float] = _TAU_BOUNDS,
) -> AdaptationFit:
    """Fit the exponential adaptation to a (usually averaged) frequency ridge.

    This is :func:`fit_adaptation_rows` on one row.

    Parameters
    ----------
    t_s : array_like, shape (n,)
        Times in s, from the start of the trial.
    f_hz : array_like, shape (n,)
        Frequency in Hz at those times; NaN points are ignored.
    t_catch_s : float, keyword-only
        Catch time in s (the protocol's); the fit uses ``t_s >= t_catch_s``.
    l0_window_s : (float, float)
        L0 is the mean of the finite ``f_hz`` with ``start <= t_s < end`` (the 2 s before
        the catch, :class:`~motorlab.analysis.settings.SeatingSettings`).
    fit_end_s : float, optional
        Last time used in the fit (default: the end of the ridge).
    tau_bounds : (float, float)
        Allowed range of tau in 1/s (default 0.01-50).

    Returns
    -------
    AdaptationFit
        Never raises on bad data: with no finite L0 or fewer than 3 finite points after the
        catch, every value but ``l0_hz`` and ``n_points`` is NaN and ``converged`` is False.
        If tau ends on a bound, the values are returned with ``converged=False``.

    Raises
    ------
    AnalysisError
        Only for malformed input: arrays of different shapes, an empty or reversed window.
    """
    t = np.asarray(t_s, dtype=float)
    f = np.asarray(f_hz, dtype=float)
    if t.shape != f.shape or t.ndim != 1:
        raise AnalysisError(
            f"fit_adaptation: expected 1-D t_s and f_hz of equal length, found shapes "
            f"{t.shape} and {f.shape}"
        )
    fits = fit_adaptation_rows(
        t,
        f[None, :],
        t_catch_s=t_catch_s,
        l0_window_s=l0_window_s,
        fit_end_s=fit_end_s,
        tau_bounds=tau_bounds,
    )
    return fits.row(0)
