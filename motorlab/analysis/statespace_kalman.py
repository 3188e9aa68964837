"""The state-noise model's Kalman filter and smoother, and draws of data from it.

The model is that of :mod:`.statespace_em` (its module docstring): the two-state recursion
with state noise ``q`` on each process, the measured adaptation with noise ``r`` and the error
measure with noise ``r_error``.  :func:`filter_smooth` is EM's E-step; :func:`simulate_data`
makes the data sets the model checks of :mod:`.statespace_checks` refit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis._compiled import compiled
from motorlab.analysis.statespace_fit import Problem, make_problem, prepare
from motorlab.analysis.statespace_model import (
    MODELS,
    Model,
    as_two_state,
    check_clamp,
    check_model,
    check_perturbation,
    error_inputs,
    simulate_state_space,
)
from motorlab.errors import AnalysisError

__all__ = [
    "EMParams",
    "KalmanPass",
    "KalmanResult",
    "filter_smooth",
    "kalman_filter",
    "kalman_smoother",
    "simulate_data",
    "simulate_noisy_state_space",
]

_LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class EMParams:
    """One point of EM: the rates (two-state order, the one-state model's in the slow slot
    with the fast process off), the noise variances, the gain and the error measure's line."""

    rates: tuple[float, float, float, float]
    q: float
    r: float
    g: float
    scale: float = math.nan
    offset: float = math.nan
    r_error: float = math.nan


@dataclass(frozen=True, eq=False)
class KalmanResult:
    """The Kalman filter's log-likelihood and the smoother's moments.

    Attributes
    ----------
    log_likelihood : float
        ``ln p(measurements)``, the full Gaussian log-likelihood (constants included).
    mean : ndarray, shape (trials, states)
        ``E[x(n) | all measurements]``; states are (fast, slow), or one column for one state.
    cov : ndarray, shape (trials, states, states)
        ``Cov x(n)`` given all measurements.
    lag_cov : ndarray, shape (trials - 1, states, states)
        ``Cov(x(n+1), x(n))`` given all measurements.
    """

    log_likelihood: float
    mean: NDArray[np.float64] = field(repr=False)
    cov: NDArray[np.float64] = field(repr=False)
    lag_cov: NDArray[np.float64] = field(repr=False)


def _inputs(prob: Problem):
    """The schedule (``u``, ``w``) and the measurements as the kernels take them: per trial
    whether the adaptation was measured and its value, whether the error measure was and its
    value with the trial's ``f`` (zeros where not; never read)."""
    n = prob.u.size
    u = np.ascontiguousarray(prob.u, dtype=float)
    w = np.ascontiguousarray(prob.w, dtype=float)
    ymask = np.ascontiguousarray(prob.mask, dtype=bool)
    y = np.where(ymask, prob.y, 0.0)
    if prob.has_error:
        zmask = np.ascontiguousarray(prob.zmask, dtype=bool)
        z, fe = np.where(zmask, prob.z, 0.0), np.where(zmask, prob.fe, 0.0)
    else:
        zmask, z, fe = np.zeros(n, dtype=bool), np.zeros(n), np.zeros(n)
    return u, w, ymask, y, zmask, z, fe


class KalmanPass:
    """The Kalman filter's pass over a problem at one point: its log-likelihood, and the
    smoother's moments (:class:`KalmanResult`) computed on the first call of
    :meth:`smoothed`.  The backward pass costs about as much as the forward one, and EM
    compares many points by their likelihood alone (SQUAREM keeps one of two, a screened
    start only its likelihood)."""

    __slots__ = ("_backward", "_result", "log_likelihood")

    def __init__(self, log_likelihood: float, backward) -> None:
        self.log_likelihood = log_likelihood
        self._backward = backward
        self._result: KalmanResult | None = None

    def smoothed(self) -> KalmanResult:
        """The smoother's moments (computed once)."""
        if self._result is None:
            self._result = self._backward(self.log_likelihood)
            self._backward = None
        return self._result


def _example_inputs() -> tuple:
    u = np.array([0.0, 1.0, 1.0, 0.0])
    ymask = np.array([True, False, True, True])
    zmask = ~ymask
    return (u, u.copy(), ymask, u.copy(), zmask, u.copy(), u.copy())


def _example_filter() -> tuple:
    return (0.9, 0.1, 0.99, 0.01, 1e-3, 1.0, 1e-2, -1.0, 1e-2, 1.0, 0.0, *_example_inputs())


@compiled(_example_filter)
def _filter_two_kernel(af, bf, as_, bs, q, g, r, c_z, r_z, scale, offset, u, w, ymask, y,
                       zmask, z, fe):  # fmt: skip
    """The two-state filter: ``(log-likelihood, predicted, filtered)``, the moments
    ``(m1, m2, p11, p12, p22)`` per trial before and after its measurements."""
    n = u.shape[0]
    m1 = m2 = 0.0
    p11 = p12 = p22 = 0.0
    ll = 0.0
    pred = np.empty((n, 5))
    filt = np.empty((n, 5))
    # A measurement ``value = c s + d + noise(var)``: the adaptation (c = g, d = 0), then the
    # error measure (c = -scale, d = scale f + offset), each update written out.
    for i in range(n):
        pred[i, 0], pred[i, 1], pred[i, 2], pred[i, 3], pred[i, 4] = m1, m2, p11, p12, p22
        if ymask[i]:
            h1 = g * (p11 + p12)
            h2 = g * (p12 + p22)
            s = g * (h1 + h2) + r
            innov = y[i] - g * (m1 + m2) - 0.0
            k1, k2 = h1 / s, h2 / s
            m1 += k1 * innov
            m2 += k2 * innov
            p11 -= k1 * h1
            p12 -= k1 * h2
            p22 -= k2 * h2
            if s <= 0.0:  # math.log's error, which compiled code does not raise (NaN)
                raise ValueError("math domain error")
            ll -= 0.5 * (_LOG_2PI + math.log(s) + innov * innov / s)
        if zmask[i]:
            h1 = c_z * (p11 + p12)
            h2 = c_z * (p12 + p22)
            s = c_z * (h1 + h2) + r_z
            innov = z[i] - c_z * (m1 + m2) - (scale * fe[i] + offset)
            k1, k2 = h1 / s, h2 / s
            m1 += k1 * innov
            m2 += k2 * innov
            p11 -= k1 * h1
            p12 -= k1 * h2
            p22 -= k2 * h2
            if s <= 0.0:  # math.log's error, which compiled code does not raise (NaN)
                raise ValueError("math domain error")
            ll -= 0.5 * (_LOG_2PI + math.log(s) + innov * innov / s)
        filt[i, 0], filt[i, 1], filt[i, 2], filt[i, 3], filt[i, 4] = m1, m2, p11, p12, p22
        wi = w[i]
        f11, f12, f21, f22 = af - wi * bf, -wi * bf, -wi * bs, as_ - wi * bs
        m1, m2 = f11 * m1 + f12 * m2 + bf * u[i], f21 * m1 + f22 * m2 + bs * u[i]
        t11, t12 = f11 * p11 + f12 * p12, f11 * p12 + f12 * p22
        t21, t22 = f21 * p11 + f22 * p12, f21 * p12 + f22 * p22
        p11, p12, p22 = t11 * f11 + t12 * f12 + q, t11 * f21 + t12 * f22, t21 * f21 + t22 * f22 + q
    return ll, pred, filt


def _example_smooth_two() -> tuple:
    _, pred, filt = _filter_two_kernel.py_func(*_example_filter())
    return (0.9, 0.1, 0.99, 0.01, _example_inputs()[1], pred, filt)


@compiled(_example_smooth_two)
def _smooth_two_kernel(af, bf, as_, bs, w, pred, filt):
    """The RTS smoother's backward pass over :func:`_filter_two_kernel`'s moments:
    ``(rows, lags)``, per trial ``(mean_f, mean_s, c11, c12, c22)`` and per pair of trials
    ``Cov(x(n+1), x(n))`` as ``(11, 12, 21, 22)``."""
    n = w.shape[0]
    rows = np.empty((n, 5))
    lags = np.empty((max(n - 1, 0), 4))
    if n == 0:
        return rows, lags
    last = filt[n - 1]
    rows[n - 1] = last
    s1, s2, c11, c12, c22 = last[0], last[1], last[2], last[3], last[4]
    for i in range(n - 2, -1, -1):
        now, nxt = filt[i], pred[i + 1]
        fm1, fm2, f11_, f12_, f22_ = now[0], now[1], now[2], now[3], now[4]
        pm1, pm2, q11, q12, q22 = nxt[0], nxt[1], nxt[2], nxt[3], nxt[4]
        wi = w[i]
        a11, a12, a21, a22 = af - wi * bf, -wi * bf, -wi * bs, as_ - wi * bs
        # G = P_f F' (2x2), then J = G P_pred^-1.
        g11, g12 = f11_ * a11 + f12_ * a12, f11_ * a21 + f12_ * a22
        g21, g22 = f12_ * a11 + f22_ * a12, f12_ * a21 + f22_ * a22
        det = q11 * q22 - q12 * q12
        if det > 0:
            i11, i12, i22 = q22 / det, -q12 / det, q11 / det
            j11, j12 = g11 * i11 + g12 * i12, g11 * i12 + g12 * i22
            j21, j22 = g21 * i11 + g22 * i12, g21 * i12 + g22 * i22
        else:
            # No state noise (q = 0): the state is known from the parameters alone.
            j11 = j12 = j21 = j22 = 0.0
        d1, d2 = s1 - pm1, s2 - pm2
        s1n, s2n = fm1 + j11 * d1 + j12 * d2, fm2 + j21 * d1 + j22 * d2
        # D = P_s(n+1) - P_pred(n+1); P_s(n) = P_f + J D J'; Cov(x(n+1), x(n)) = P_s(n+1) J'.
        e11, e12, e22 = c11 - q11, c12 - q12, c22 - q22
        u11, u12 = j11 * e11 + j12 * e12, j11 * e12 + j12 * e22
        u21, u22 = j21 * e11 + j22 * e12, j21 * e12 + j22 * e22
        lags[i, 0] = c11 * j11 + c12 * j12
        lags[i, 1] = c11 * j21 + c12 * j22
        lags[i, 2] = c12 * j11 + c22 * j12
        lags[i, 3] = c12 * j21 + c22 * j22
        c11, c12, c22 = (
            f11_ + u11 * j11 + u12 * j12,
            f12_ + u11 * j21 + u12 * j22,
            f22_ + u21 * j21 + u22 * j22,
        )
        s1, s2 = s1n, s2n
        rows[i, 0], rows[i, 1], rows[i, 2], rows[i, 3], rows[i, 4] = s1, s2, c11, c12, c22
    return rows, lags


def _example_filter_one() -> tuple:
    return (0.99, 0.01, 1e-3, 1.0, 1e-2, -1.0, 1e-2, 1.0, 0.0, *_example_inputs())


@compiled(_example_filter_one)
def _filter_one_kernel(a, b, q, g, r, c_z, r_z, scale, offset, u, w, ymask, y, zmask, z, fe):
    """The one-state filter: the slow process alone, each step the two-state step's slow
    terms in the same order; ``(log-likelihood, predicted, filtered)`` as (mean, variance)."""
    n = u.shape[0]
    m = v = 0.0
    ll = 0.0
    pred = np.empty((n, 2))
    filt = np.empty((n, 2))
    for i in range(n):
        pred[i, 0], pred[i, 1] = m, v
        if ymask[i]:
            h = g * v
            s = g * h + r
            innov = y[i] - g * m - 0.0
            k = h / s
            m += k * innov
            v -= k * h
            if s <= 0.0:  # math.log's error, which compiled code does not raise (NaN)
                raise ValueError("math domain error")
            ll -= 0.5 * (_LOG_2PI + math.log(s) + innov * innov / s)
        if zmask[i]:
            h = c_z * v
            s = c_z * h + r_z
            innov = z[i] - c_z * m - (scale * fe[i] + offset)
            k = h / s
            m += k * innov
            v -= k * h
            if s <= 0.0:  # math.log's error, which compiled code does not raise (NaN)
                raise ValueError("math domain error")
            ll -= 0.5 * (_LOG_2PI + math.log(s) + innov * innov / s)
        filt[i, 0], filt[i, 1] = m, v
        f = a - w[i] * b
        m = f * m + b * u[i]
        v = f * v * f + q
    return ll, pred, filt


def _example_smooth_one() -> tuple:
    _, pred, filt = _filter_one_kernel.py_func(*_example_filter_one())
    return (0.99, 0.01, _example_inputs()[1], pred, filt)


@compiled(_example_smooth_one)
def _smooth_one_kernel(a, b, w, pred, filt):
    """The RTS smoother's backward pass over :func:`_filter_one_kernel`'s moments:
    ``(means, variances, lags)``."""
    n = w.shape[0]
    means = np.empty(n)
    covs = np.empty(n)
    lags = np.empty(max(n - 1, 0))
    if n == 0:
        return means, covs, lags
    s, c = filt[n - 1, 0], filt[n - 1, 1]
    means[n - 1], covs[n - 1] = s, c
    for i in range(n - 2, -1, -1):
        fm, fv = filt[i, 0], filt[i, 1]
        pm, pv = pred[i + 1, 0], pred[i + 1, 1]
        j = fv * (a - w[i] * b) / pv if pv > 0 else 0.0
        s = fm + j * (s - pm)
        lags[i] = c * j
        c = fv + j * (c - pv) * j
        means[i], covs[i] = s, c
    return means, covs, lags


def kalman_filter(prob: Problem, p: EMParams) -> KalmanPass:
    """Kalman filter of the two-state model, the RTS smoother deferred (:class:`KalmanPass`).

    Loops over trials on scalars, compiled (:mod:`._compiled`): with 2x2 matrices this is far
    faster than numpy's operations on small arrays.  The one-state model has its own scalar
    recursion: the two-state one with the fast process off (rates, variance and state 0)
    computes the same numbers for the slow process, every fast term being an exact zero.
    """
    inputs = _inputs(prob)
    w = inputs[1]
    # Plain floats, one compiled signature whatever types the parameters came as.
    af, bf, as_, bs = (float(v) for v in p.rates)
    noise = (float(v) for v in (p.q, p.g, p.r, -p.scale, p.r_error, p.scale, p.offset))
    if prob.model == "one-state":
        ll, pred, filt = _filter_one_kernel(as_, bs, *noise, *inputs)
        return KalmanPass(ll, lambda ll: _smooth_one(as_, bs, w, pred, filt, ll))
    ll, pred, filt = _filter_two_kernel(af, bf, as_, bs, *noise, *inputs)
    return KalmanPass(ll, lambda ll: _smooth_two((af, bf, as_, bs), w, pred, filt, ll))


def _smooth_two(rates, w, pred, filt, ll: float) -> KalmanResult:
    n = w.shape[0]
    back, lag = _smooth_two_kernel(*rates, w, pred, filt)
    mean = back[:, :2].copy()
    cov = back[:, (2, 3, 3, 4)].reshape(n, 2, 2)
    return KalmanResult(ll, mean, cov, lag.reshape(max(n - 1, 0), 2, 2))


def _smooth_one(a: float, b: float, w, pred, filt, ll: float) -> KalmanResult:
    n = w.shape[0]
    means, covs, lags = _smooth_one_kernel(a, b, w, pred, filt)
    return KalmanResult(
        ll, means.reshape(n, 1), covs.reshape(n, 1, 1), lags.reshape(max(n - 1, 0), 1, 1)
    )


def filter_smooth(prob: Problem, p: EMParams, smooth: bool = True) -> KalmanResult:
    """Kalman filter and RTS smoother (:func:`kalman_filter`); without ``smooth`` only the
    log-likelihood (the moments empty)."""
    k = kalman_filter(prob, p)
    if not smooth:
        empty = np.empty((0, 1 if prob.model == "one-state" else 2))
        return KalmanResult(k.log_likelihood, empty, empty, empty)
    return k.smoothed()


def kalman_smoother(
    perturbation,
    measured,
    params,
    *,
    q: float,
    r: float,
    model: Model = "two-state",
    clamp=None,
    gain: float = 1.0,
    error=None,
    error_line: tuple[float, float] = (1.0, 0.0),
    r_error: float | None = None,
) -> KalmanResult:
    """Log-likelihood and smoothed states of the state-noise model at given parameters.

    Parameters
    ----------
    perturbation, measured, model, clamp, error
        As in :func:`motorlab.analysis.statespace.fit_state_space` (NaN: not measured).
    params : mapping
        The model's rates (``MODELS[model]``).
    q, r : float
        State-noise variance (each process, >= 0) and measurement-noise variance (> 0).
    gain : float
        Output gain ``g`` of ``y = g s``.
    error_line : (float, float)
        ``(c, d)`` of the error measure ``z = c (f - s) + d``.
    r_error : float
        The error measure's noise variance (> 0), required with ``error``.

    Returns
    -------
    KalmanResult
    """
    checks = [("q", q, True), ("r", r, False), ("gain", gain, False)]
    if error is not None:
        checks.append(("r_error", r_error, False))
    for name, v, zero_ok in checks:
        ok = isinstance(v, int | float) and math.isfinite(v) and (v >= 0 if zero_ok else v > 0)
        if not ok:
            want = "a variance >= 0" if zero_ok else "a positive number"
            raise AnalysisError(f"{name}: expected {want}, found {v!r}")
    prob = prepare(perturbation, measured, clamp, model, float(gain), error)
    values = {k: float(params[k]) for k in MODELS[prob.model]}
    rates = as_two_state(prob.model, values)
    line = (float(error_line[0]), float(error_line[1]))
    rz = math.nan if r_error is None else float(r_error)
    return filter_smooth(prob, EMParams(rates, q, r, float(gain), *line, rz))


def simulate_data(prob: Problem, p: EMParams, rng: np.random.Generator):
    """A new data set from the state-noise model at ``p``, on ``prob``'s schedule and at its
    measured trials: ``(adaptation s, y, z)`` (z None without an error measure)."""
    af, bf, as_, bs = p.rates
    n = prob.u.size
    sd = math.sqrt(p.q)
    noise = rng.normal(0.0, sd, size=(n, 2))
    if prob.model == "one-state":
        noise[:, 0] = 0.0
    xf = xs = 0.0
    s = np.empty(n)
    uu, ww = prob.u.tolist(), prob.w.tolist()
    nf, ns = noise[:, 0].tolist(), noise[:, 1].tolist()
    for i in range(n):
        x = xf + xs
        s[i] = x
        e = uu[i] - ww[i] * x
        xf, xs = af * xf + bf * e + nf[i], as_ * xs + bs * e + ns[i]
    y = np.full(n, np.nan)
    y[prob.mask] = p.g * s[prob.mask] + rng.normal(0.0, math.sqrt(p.r), int(prob.mask.sum()))
    z = None
    if prob.has_error:
        zm = prob.zmask
        z = np.full(n, np.nan)
        z[zm] = (
            p.scale * (prob.fe[zm] - s[zm])
            + p.offset
            + rng.normal(0.0, math.sqrt(p.r_error), int(zm.sum()))
        )
    return s, y, z


def simulate_noisy_state_space(
    perturbation,
    params,
    *,
    q: float,
    r: float,
    seed: int | np.random.Generator = 0,
    model: Model = "two-state",
    clamp=None,
    gain: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One learner of the state-noise model (:mod:`.statespace_em`), from zero adaptation.

    Parameters
    ----------
    perturbation, model, clamp
        As in :func:`motorlab.analysis.statespace.simulate_state_space`.
    params : mapping
        The model's rates (``MODELS[model]``).
    q, r : float
        State-noise variance of each process and measurement-noise variance, >= 0.
    seed : int or numpy.random.Generator
        The noise's seed (or generator).
    gain : float
        Output gain of the measurement.

    Returns
    -------
    (adaptation, measured) : ndarrays, shape (trials,)
        ``s(n)`` with its state noise, and ``gain s(n) + v(n)`` on every trial (mask the
        trials a design does not measure).
    """
    for name, v in (("q", q), ("r", r)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise AnalysisError(f"{name}: expected a variance >= 0, found {v!r}")
    f = check_perturbation(perturbation)
    simulate_state_space(f, params, model=model, clamp=clamp)  # checks the rest
    u, w = error_inputs(f, check_clamp(clamp, f.size))
    prob = make_problem(check_model(model), u, w, np.zeros(f.size), float(gain))
    values = {k: float(params[k]) for k in MODELS[prob.model]}
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    s, y, _ = simulate_data(
        prob, EMParams(as_two_state(prob.model, values), q, r, float(gain)), rng
    )
    return s, y
