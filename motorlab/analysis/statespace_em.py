"""State-space fits with state noise: Kalman smoother and expectation-maximisation (EM).

The least-squares fit of :mod:`motorlab.analysis.statespace` takes the learner to be
deterministic, with all the noise in the measurement.  Albert & Shadmehr (2018, J
Neurophysiol 119: 1367) showed that learners also carry trial-to-trial noise in their states,
and that under it least squares biases the rates; their EM fit, with a Kalman smoother,
recovers them.  This module is that fit, on the same model, the same error definition and
clamp handling, the same constraints and the same measures as the least-squares fit.

The model, with ``s(n) = x_f(n) + x_s(n)`` the adaptation on trial n (one state: ``x(n)``):

    e(n) = u(n) - w(n) s(n)                       (the error; statespace_model.error_inputs)
    x(n+1) = A x(n) + b e(n) + eps(n),            eps(n) ~ N(0, q I)
           = (A - w(n) b 1') x(n) + b u(n) + eps(n)
    y(n) = g s(n) + v(n),                         v(n) ~ N(0, r)            (measured trials)
    z(n) = c (f_e(n) - s(n)) + d + v_e(n),        v_e(n) ~ N(0, r_error)    (error measure)

``A = diag(A_f, A_s)`` and ``b = (B_f, B_s)``; ``w(n)`` is 1 on a trial with an error and 0
on a clamp trial (``u = w f``), or between 0 and 1 for a group's mean (the fraction of
participants not clamped).  Because the error depends on the state, the state-noise model's
transition matrix is ``A - w(n) b 1'``, not ``A``: the noise of one trial is corrected on the
next through the error it causes, which is what makes least squares biased.  The state noise
has one variance ``q`` for both processes (as Albert & Shadmehr assume), the two measures one
variance each; the state starts at zero adaptation, exactly (``x(1) = 0``), as in the
least-squares fit.  A trial whose measurement is missing (NaN) is not dropped: the filter
predicts through it and the smoother estimates its state.

EM alternates

- E-step: the Kalman filter (forward) and the Rauch-Tung-Striebel smoother (backward) give
  ``E[x(n)]``, ``Cov x(n)`` and ``Cov(x(n+1), x(n))`` given all the measurements, and the
  log-likelihood of the measurements (the sum of the innovations' Gaussian densities);
- M-step: the maximiser of the expected complete-data log-likelihood.  Its state part is
  ``-(1 / 2q) sum_n E|x(n+1) - A x(n) - b e(n)|^2``: for each process a least-squares
  problem in ``(A_i, B_i)`` on the regressors ``(x_i(n), e(n))``, a quadratic in the four
  rates.  With one ``q`` the two processes share the weight, so the constrained maximiser is
  that of a 4-variable quadratic programme, solved exactly (the unconstrained solution when
  it satisfies ``0 < A_f < A_s < 1``, ``0 < B_s < B_f < 1``; otherwise SLSQP on the
  quadratic), as Albert & Shadmehr maximise the expected log-likelihood under their
  constraints.  Then ``q`` is the mean expected squared state residual, and the measures'
  parts are linear regressions on the smoothed moments: ``g`` (when fitted) and ``r``; the
  error measure's ``c``, ``d`` and ``r_error``.

Each EM step cannot lower the likelihood; iterations stop when it rises by less than
``_TOL`` (relative) or after ``_MAX_ITER``.  EM starts from the least-squares fit (the maximum
likelihood when ``q = 0``), with ``q`` one and ten per cent of its residual variance, and
from the least-squares grid of rates (``_GRID_Q_SHARE`` of the variance to the state noise),
each grid start screened by ``_SCREEN_ITER`` steps and the highest run on to convergence; the
highest end is kept.  If that is still below the likelihood of the least-squares fit itself
(``q = 0``, the boundary EM can only creep towards), the answer is that fit, with no state
noise.  One state-noise variance for both processes is Albert & Shadmehr's model too (their
toolbox's ``Q = sigma_x^2 I``).  AIC and BIC
count the noise variances among the parameters and are ``-2 ln L + ...`` with the full
Gaussian likelihood: comparable between EM fits of the same data, not with least-squares AIC.

The Kalman filter and smoother (the E-step) and the draws of data from the model are in
:mod:`.statespace_kalman`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis.statespace_fit import (
    Problem,
    fit_lsq,
    from_q,
    lsq_result,
    lsq_starts,
    measure_residuals,
    to_q,
)
from motorlab.analysis.statespace_kalman import (
    EMParams,
    KalmanResult,
    filter_smooth,
    kalman_filter,
    kalman_smoother,
    simulate_noisy_state_space,
)
from motorlab.analysis.statespace_model import MODELS, StateSpaceFit, as_two_state
from motorlab.errors import AnalysisError

__all__ = ["KalmanResult", "StateSpaceEMFit", "kalman_smoother", "simulate_noisy_state_space"]

_TOL = 1e-8
_MAX_ITER = 1000
# Cycles in a row in which q falls while the likelihood is still below that of no state noise
# (the least-squares fit): EM is creeping to the boundary q = 0, which is then the answer.
_TO_BOUNDARY = 3
# EM's starting state noise, as shares of the least-squares residual variance: EM is run from
# each and the higher likelihood kept (from one start alone it can creep towards q = 0 on a
# sparse design while a higher maximum with state noise exists).
_Q_STARTS = (0.01, 0.1)
# Further starts: the least-squares fit's grid of rates (statespace_fit.lsq_starts), with this
# share of the residual variance to the state noise.  Each runs ``_SCREEN_ITER`` EM steps and
# the one that is then highest goes on to convergence: on a sparse design with state noise the
# likelihood has several maxima, and from the least-squares fit alone EM ended below the
# likelihood at the true parameters in 2 of 12 simulated learners (benchmarks/statespace_em.py,
# case ``albert``).
_GRID_Q_SHARE = 0.3
_SCREEN_ITER = 30
# Floors of the variances, as shares of the measure's variance (0 would make the smoother's
# covariances singular; the floors are far below any noise a study can resolve).
_FLOOR = 1e-10
# The constrained M-step keeps the inequalities strict by this margin.
_MARGIN = 1e-9


def _moments(k: KalmanResult, prob: Problem):
    """Smoothed first and second moments of the states, of ``s`` and of the error."""
    m, c, lag = k.mean, k.cov, k.lag_cov
    second = c + m[:, :, None] * m[:, None, :]  # E[x(n) x(n)']
    cross = lag + m[1:, :, None] * m[:-1, None, :]  # E[x(n+1) x(n)']
    es = m.sum(axis=1)
    ess = second.sum(axis=(1, 2))
    return m, second, cross, es, ess


def _m_step(prob: Problem, k: KalmanResult, p: EMParams) -> EMParams:
    """The maximiser of the expected complete-data log-likelihood (module docstring)."""
    m, second, cross, es, ess = _moments(k, prob)
    u, w = prob.u[:-1], prob.w[:-1]
    n_states = m.shape[1]
    # E[x_i(n) s(n)] and the error moments, trials 1..N-1 (those with a successor).
    exs = second[:-1].sum(axis=2)  # (N-1, states)
    ee = u * u - 2.0 * u * w * es[:-1] + w * w * ess[:-1]
    sxx, sxe, see, sxy, sey, syy = [], [], [], [], [], []
    for i in range(n_states):
        xi = m[:-1, i]
        xe = u * xi - w * exs[:, i]
        # E[x_i(n+1) x_i(n)] and E[x_i(n+1) e(n)] = u E[x_i(n+1)] - w E[x_i(n+1) s(n)].
        cross_ii = cross[:, i, i]
        cross_is = cross[:, i, :].sum(axis=1)
        sxx.append(float(second[:-1, i, i].sum()))
        sxe.append(float(xe.sum()))
        see.append(float(ee.sum()))
        sxy.append(float(cross_ii.sum()))
        sey.append(float((u * m[1:, i] - w * cross_is).sum()))
        syy.append(float(second[1:, i, i].sum()))
    rates, rss = _rates_qp(prob.model, sxx, sxe, see, sxy, sey, syy, p.rates)
    steps = max(prob.u.size - 1, 1)
    q = max(rss / (n_states * steps), _floor(prob))
    # The measures: y = g s + v on the measured trials; z = c (fe - s) + d + v_e.
    mask = prob.mask
    y = prob.y[mask]
    s_y, ss_y = es[mask], ess[mask]
    g = p.g
    if prob.gain is None:
        g = max(float(np.sum(y * s_y) / np.sum(ss_y)), _MARGIN)
    r = float(np.mean(y * y - 2.0 * g * y * s_y + g * g * ss_y))
    r = max(r, _floor(prob))
    scale = offset = r_error = math.nan
    if prob.has_error:
        zm = prob.zmask
        z, fe, s_z, ss_z = prob.z[zm], prob.fe[zm], es[zm], ess[zm]
        d1 = fe - s_z  # E[fe - s]
        d2 = fe * fe - 2.0 * fe * s_z + ss_z  # E[(fe - s)^2]
        mat = np.array([[d2.sum(), d1.sum()], [d1.sum(), float(z.size)]])
        rhs = np.array([np.sum(z * d1), np.sum(z)])
        scale, offset = (float(v) for v in np.linalg.solve(mat, rhs))
        resid = (
            z * z
            + scale * scale * d2
            + offset * offset
            - 2.0 * scale * z * d1
            - 2.0 * offset * z
            + 2.0 * scale * offset * d1
        )
        r_error = max(float(np.mean(resid)), _floor(prob, error=True))
    return EMParams(rates, q, r, g, scale, offset, r_error)


def _floor(prob: Problem, error: bool = False) -> float:
    values = prob.z[prob.zmask] if error else prob.y[prob.mask]
    spread = float(np.var(values)) if values.size > 1 else 0.0
    return _FLOOR * (spread if spread > 0 else 1.0)


def _rates_qp(model, sxx, sxe, see, sxy, sey, syy, previous):
    """The rates maximising the expected state log-likelihood under the constraints.

    Per process i the expected squared residual is
    ``syy - 2 (a sxy + b sey) + a^2 sxx + 2 a b sxe + b^2 see``; the sum over processes is
    minimised.  Returns the rates (two-state order) and the minimum.
    """
    hess = [np.array([[sxx[i], sxe[i]], [sxe[i], see[i]]]) for i in range(len(sxx))]
    grad = [np.array([sxy[i], sey[i]]) for i in range(len(sxx))]

    def cost(theta_pairs):
        return sum(
            syy[i] - 2.0 * t @ grad[i] + t @ hess[i] @ t for i, t in enumerate(theta_pairs)
        )

    free = []
    for h, gvec in zip(hess, grad, strict=True):
        try:
            free.append(np.linalg.solve(h, gvec))
        except np.linalg.LinAlgError:
            free.append(np.linalg.lstsq(h, gvec, rcond=None)[0])
    lo, hi = _MARGIN, 1.0 - _MARGIN
    if model == "one-state":
        (a, b), = free
        if lo <= a <= hi and lo <= b <= hi:
            theta = (float(a), float(b))
        else:
            theta = _qp_fallback(hess, grad, np.array([previous[2], previous[3]]), model)
        return (0.0, 0.0, *theta), float(cost([np.array(theta)]))
    (af, bf), (as_, bs) = free
    if lo <= af and af + _MARGIN <= as_ <= hi and lo <= bs and bs + _MARGIN <= bf <= hi:
        theta = (float(af), float(bf), float(as_), float(bs))
    else:
        theta = _qp_fallback(hess, grad, np.array(previous, dtype=float), model)
    pairs = [np.array(theta[:2]), np.array(theta[2:])]
    return tuple(float(v) for v in theta), float(cost(pairs))


def _qp_fallback(hess, grad, start, model):
    """SLSQP on the M-step's quadratic when its free minimum breaks a constraint."""
    from scipy.optimize import minimize

    h = np.zeros((2 * len(hess),) * 2)
    gvec = np.zeros(2 * len(hess))
    for i, (hi, gi) in enumerate(zip(hess, grad, strict=True)):
        h[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = hi
        gvec[2 * i : 2 * i + 2] = gi
    scale = max(float(np.abs(h).max()), 1e-300)
    h, gvec = h / scale, gvec / scale
    bounds = [(_MARGIN, 1.0 - _MARGIN)] * h.shape[0]
    x0 = np.clip(start, _MARGIN, 1.0 - _MARGIN)
    cons = []
    if model == "two-state":
        # theta = (A_f, B_f, A_s, B_s): A_s - A_f >= margin, B_f - B_s >= margin, as linear
        # inequalities c' theta - margin >= 0; the start is moved inside them.
        rows = (np.array([-1.0, 0.0, 1.0, 0.0]), np.array([0.0, 1.0, 0.0, -1.0]))
        cons = [
            {"type": "ineq", "fun": lambda t, c=c: c @ t - _MARGIN, "jac": lambda t, c=c: c}
            for c in rows
        ]
        inside = from_q(model, to_q(model, dict(zip(MODELS[model], x0, strict=True))))
        x0 = np.array(as_two_state(model, inside))
    res = minimize(
        lambda t: t @ h @ t - 2.0 * t @ gvec,
        x0,
        jac=lambda t: 2.0 * (h @ t - gvec),
        method="SLSQP",
        bounds=bounds,
        constraints=cons,
        options={"ftol": 1e-15, "maxiter": 200},
    )
    return tuple(float(v) for v in res.x)


@dataclass(frozen=True, eq=False)
class StateSpaceEMFit(StateSpaceFit):
    """Result of ``fit_state_space(..., method="em")``: a :class:`StateSpaceFit` and more.

    The inherited fields keep their meaning (``curve``, ``rss`` and ``residual_sd`` are those
    of the fitted model's mean curve, without the smoother), except ``aic`` and ``bic``:
    ``-2 ln L + 2 k`` and ``-2 ln L + k ln N`` with the full Gaussian log-likelihood and
    ``k`` counting the noise variances (:attr:`k`).

    Attributes
    ----------
    q : float
        State-noise variance of each process, per trial (units of the perturbation squared).
    r : float
        Measurement-noise variance of the measured adaptation.
    r_error : float
        Noise variance of the error measure (NaN without one).
    log_likelihood : float
        ``ln p(measurements)`` at the fit (the Kalman filter's, constants included).
    states : ndarray, shape (trials, states)
        Smoothed hidden states ``E[x(n) | all measurements]``, columns (fast, slow) for two
        states, one column for one; on every trial, measured or not.
    state_var : ndarray, shape (trials, states)
        Their variances.
    smoothed_curve : ndarray, shape (trials,)
        ``gain`` times the smoothed adaptation ``E[s(n) | all]``.
    smoothed_curve_sd : ndarray, shape (trials,)
        Its sd (``gain`` times the sd of ``s``).
    iterations : int
        EM steps run, over all starts; ``success`` says whether the kept start's likelihood
        converged within ``_MAX_ITER`` steps (or the maximum is at ``q = 0``).
    """

    q: float = math.nan
    r: float = math.nan
    r_error: float = math.nan
    log_likelihood: float = math.nan
    states: NDArray[np.float64] | None = field(default=None, repr=False)
    state_var: NDArray[np.float64] | None = field(default=None, repr=False)
    smoothed_curve: NDArray[np.float64] | None = field(default=None, repr=False)
    smoothed_curve_sd: NDArray[np.float64] | None = field(default=None, repr=False)
    iterations: int = 0

    method = "em"

    @property
    def k(self) -> int:
        """Fitted parameters: the least-squares fit's, ``q``, ``r`` and ``r_error`` if any."""
        return super().k + 2 + int(self.n_error > 0)

    @property
    def noise(self) -> dict[str, float]:
        """The noise variances by name."""
        out = {"q": self.q, "r": self.r}
        if self.n_error:
            out["r_error"] = self.r_error
        return out

    def to_dict(self) -> dict[str, Any]:
        """:meth:`StateSpaceFit.to_dict`, plus the method, the noise variances, the
        log-likelihood, the iterations and the smoothed states as lists."""
        return {
            **super().to_dict(),
            "method": "em",
            **self.noise,
            "log_likelihood": self.log_likelihood,
            "iterations": self.iterations,
            "states": self.states.tolist(),
            "state_var": self.state_var.tolist(),
        }


def _starts(prob: Problem) -> list[EMParams]:
    """EM's starts: the least-squares fit's rates, gain and line, its residual variance split
    each of ``_Q_STARTS`` to the state noise and the rest to the measurement."""
    lsq, _ = fit_lsq(prob, lsq_starts(prob))
    values, g, scale, offset = prob.split(lsq.x)
    r_y, r_z = measure_residuals(prob, lsq.x)
    var = max(float(np.mean(r_y**2)), _floor(prob))
    r_error = math.nan
    if r_z is not None:
        r_error = max(float(np.mean(r_z**2)), _floor(prob, True))
    rates = as_two_state(prob.model, values)
    return [
        EMParams(rates, share * var, (1.0 - share) * var, g, scale, offset, r_error)
        for share in _Q_STARTS
    ]


def _grid_starts(prob: Problem, like: EMParams) -> list[EMParams]:
    """EM's grid starts: the least-squares grid's rates, ``like``'s gain and error line, and
    its total variance split ``_GRID_Q_SHARE`` to the state noise."""
    var = like.q + like.r
    out = []
    for x in lsq_starts(prob):
        values = from_q(prob.model, x[: len(MODELS[prob.model])])
        rates = as_two_state(prob.model, values)
        out.append(
            dataclasses.replace(
                like, rates=rates, q=_GRID_Q_SHARE * var, r=(1.0 - _GRID_Q_SHARE) * var
            )
        )
    return out


def _logit(v: float) -> float:
    v = min(max(v, _MARGIN), 1.0 - _MARGIN)
    return math.log(v / (1.0 - v))


def _expit(v: float) -> float:
    return 1.0 / (1.0 + math.exp(-v)) if v >= 0 else math.exp(v) / (1.0 + math.exp(v))


def _to_vec(prob: Problem, p: EMParams) -> NDArray[np.float64]:
    """``p`` as an unconstrained vector: logits of the reparametrised rates (module docstring
    of :mod:`.statespace`), logs of the variances and the gain, the error line as is."""
    two = prob.model == "two-state"
    names = MODELS[prob.model]
    values = dict(zip(names, p.rates if two else p.rates[2:], strict=True))
    v = [_logit(float(x)) for x in to_q(prob.model, values)]
    v += [math.log(p.q), math.log(p.r), math.log(p.g)]
    if prob.has_error:
        v += [p.scale, p.offset, math.log(p.r_error)]
    return np.array(v)


def _from_vec(prob: Problem, v: NDArray[np.float64]) -> EMParams:
    m = len(MODELS[prob.model])
    values = from_q(prob.model, np.array([_expit(float(x)) for x in v[:m]]))
    rates = as_two_state(prob.model, values)
    q, r, g = (math.exp(min(float(x), 700.0)) for x in v[m : m + 3])
    if prob.has_error:
        return EMParams(rates, q, r, g, float(v[m + 3]), float(v[m + 4]), math.exp(float(v[m + 5])))
    return EMParams(rates, q, r, g)


def _em(prob: Problem, p: EMParams, max_iter: int = _MAX_ITER, boundary: float = math.inf):
    """EM from ``p``, accelerated by SQUAREM (Varadhan & Roland 2008, Scand J Stat 35: 335):
    two EM steps give a direction, the step along it is extrapolated and then stabilised by
    one more EM step, and kept only if the likelihood did not fall (else the plain EM steps
    are kept), so the likelihood still never falls.  Each point's smoother runs only if its
    M-step does (:class:`.statespace_kalman.KalmanPass`).  Returns the last parameters, their
    filter pass, the EM steps run and whether the likelihood converged (None: stopped on the
    way to ``q = 0`` while below ``boundary``, the likelihood there)."""
    k = kalman_filter(prob, p)
    ll = k.log_likelihood
    steps = 0
    falling = 0
    while steps < max_iter:
        p1 = _m_step(prob, k.smoothed(), p)
        k1 = kalman_filter(prob, p1)
        p2 = _m_step(prob, k1.smoothed(), p1)
        k2 = kalman_filter(prob, p2)
        steps += 2
        best_p, best_k = p2, k2
        v0, v1, v2 = _to_vec(prob, p), _to_vec(prob, p1), _to_vec(prob, p2)
        r = v1 - v0
        dv = v2 - 2.0 * v1 + v0
        nr, nv = float(np.linalg.norm(r)), float(np.linalg.norm(dv))
        if nv > 0 and nr > 0:
            alpha = min(-nr / nv, -1.0)
            # The extrapolated point can leave the model (a variance and a rate underflowing to
            # 0 make every state 0, and the gain's update 0 / 0): its NaN likelihood drops it
            # below, and numpy is not to warn the user of it on the way.
            try:
                with np.errstate(divide="ignore", invalid="ignore"):
                    p3 = _from_vec(prob, v0 - 2.0 * alpha * r + alpha * alpha * dv)
                    p3 = _m_step(prob, kalman_filter(prob, p3).smoothed(), p3)
                    k3 = kalman_filter(prob, p3)
                steps += 1
                if math.isfinite(k3.log_likelihood) and k3.log_likelihood >= k2.log_likelihood:
                    best_p, best_k = p3, k3
            except (ArithmeticError, ValueError, np.linalg.LinAlgError):
                pass
        gain = best_k.log_likelihood - ll
        falling = falling + 1 if best_p.q < p.q and best_k.log_likelihood < boundary else 0
        p, k, ll = best_p, best_k, best_k.log_likelihood
        if abs(gain) <= _TOL * (1.0 + abs(ll)):
            return p, k, steps, True
        if falling >= _TO_BOUNDARY:
            return p, k, steps, None
    return p, k, steps, False


def fit_em(prob: Problem) -> StateSpaceEMFit:
    """The EM fit of one problem (a participant or a group's mean; module docstring)."""
    if prob.u.size < 2:
        raise AnalysisError(
            f"perturbation: {prob.u.size} trial; a state-noise fit needs at least 2"
        )
    if not np.any(prob.u):
        raise AnalysisError(
            "perturbation: no trial has a perturbation with an error to learn from (all 0 or"
            " clamped); the learning rates are not identified"
        )
    starts = _starts(prob)
    # The maximum with no state noise: the least-squares fit, r its mean squared residual.
    p_zero = dataclasses.replace(starts[0], q=0.0, r=starts[0].r / (1.0 - _Q_STARTS[0]))
    ll_zero = filter_smooth(prob, p_zero, smooth=False).log_likelihood
    best = None
    iterations = 0
    for p0 in starts:
        p, k, steps, converged = _em(prob, p0, boundary=ll_zero)
        iterations += steps
        if best is None or k.log_likelihood > best[1].log_likelihood:
            best = (p, k, converged)
    screened = None
    for p0 in _grid_starts(prob, starts[-1]):
        p, k, steps, _ = _em(prob, p0, max_iter=_SCREEN_ITER)
        iterations += steps
        if screened is None or k.log_likelihood > screened[1].log_likelihood:
            screened = (p, k)
    if screened is not None and screened[1].log_likelihood > ll_zero:
        p, k, steps, converged = _em(prob, screened[0], boundary=ll_zero)
        iterations += steps
        if k.log_likelihood > best[1].log_likelihood:
            best = (p, k, converged)
    p, k, converged = best
    if k.log_likelihood < ll_zero:
        return _result(prob, p_zero, filter_smooth(prob, p_zero), iterations, True)
    return _result(prob, p, k.smoothed(), iterations, bool(converged))


def _result(prob, p: EMParams, k: KalmanResult, iterations: int, converged: bool):
    """A :class:`StateSpaceEMFit` from EM's last point."""
    two = prob.model == "two-state"
    names = MODELS[prob.model]
    values = dict(zip(names, p.rates if two else p.rates[2:], strict=True))
    q_vec = to_q(prob.model, values)
    extra = []
    if prob.gain is None:
        extra.append(p.g)
    if prob.has_error:
        extra += [p.scale, p.offset]
    # The least-squares result's curves and sums, at EM's rates, gain and line; the rates
    # themselves exactly (the reparametrisation's clip can move them by 1e-9).
    x = np.concatenate([q_vec, extra]) if extra else q_vec
    base = lsq_result(prob, SimpleNamespace(x=x, success=converged))
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(StateSpaceFit)}
    fields.update(values)
    s_var = k.cov.sum(axis=(1, 2))
    fit = StateSpaceEMFit(
        **fields,
        q=p.q,
        r=p.r,
        r_error=p.r_error if prob.has_error else math.nan,
        log_likelihood=k.log_likelihood,
        states=k.mean.copy(),
        state_var=np.diagonal(k.cov, axis1=1, axis2=2).copy(),
        smoothed_curve=p.g * k.mean.sum(axis=1),
        smoothed_curve_sd=p.g * np.sqrt(np.maximum(s_var, 0.0)),
        iterations=iterations,
    )
    minus2ll = -2.0 * k.log_likelihood
    return dataclasses.replace(
        fit, aic=minus2ll + 2 * fit.k, bic=minus2ll + fit.k * math.log(prob.n_values)
    )
