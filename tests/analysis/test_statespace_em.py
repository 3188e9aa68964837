"""EM fits of the state-noise two-state model: the smoother against a dense Gaussian, recovery.

Reference values: the Kalman filter's log-likelihood and the smoother's moments are checked
against the Gaussian of the whole sequence written out densely here (the states as a linear
map of the state noises, ``scipy.stats.multivariate_normal`` for the density, the Gaussian
conditioning formula for the smoothed moments), which shares no code with the filter.
Recovery is checked against the parameters the learners were simulated with.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from motorlab.analysis.statespace import fit_group_state_space, fit_state_space
from motorlab.analysis.statespace_checks import (
    COMPARISON_COLUMNS,
    DIAGNOSIS_COLUMNS,
    _spread_reasons,
    compare_group_state_space_models,
    compare_state_space_models,
    diagnose_state_space_fit,
)
from motorlab.analysis.statespace_em import (
    StateSpaceEMFit,
    kalman_smoother,
    simulate_noisy_state_space,
)
from motorlab.errors import AnalysisError

TWO = {"a_fast": 0.85, "b_fast": 0.25, "a_slow": 0.985, "b_slow": 0.05}
ONE = {"a": 0.95, "b": 0.1}


def _dense(f, clamp, rates, q, measures):
    """Mean and covariance of the states (trials x 2, stacked) and of the measurements.

    ``rates`` (A_f, B_f, A_s, B_s) (the fast pair 0 for one state, with no fast noise);
    ``measures``: list of (trial, coefficient, offset, variance, value) for ``c s + d + v``.
    The states are ``x = mu + L eps`` with ``eps`` the state noises of trials 1..N-1; ``L`` is
    built by running the recursion on unit noises.
    """
    af, bf, as_, bs = rates
    n = len(f)
    one = af == 0 and bf == 0
    a_mat = np.array([[af, 0.0], [0.0, as_]])
    b_vec = np.array([bf, bs])
    ones = np.ones(2)
    mu = np.zeros((n, 2))
    lmap = np.zeros((n, 2, n - 1, 2))  # d x(t) / d eps(j)
    for t in range(n - 1):
        w = 0.0 if clamp[t] else 1.0
        trans = a_mat - w * np.outer(b_vec, ones)
        mu[t + 1] = trans @ mu[t] + b_vec * w * f[t]
        lmap[t + 1] = np.einsum("ij,jkl->ikl", trans, lmap[t])
        lmap[t + 1, :, t, :] += np.eye(2)
    noise_sd = np.array([0.0 if one else math.sqrt(q), math.sqrt(q)])
    lmap = lmap * noise_sd[None, None, None, :]
    big = lmap.reshape(2 * n, 2 * (n - 1))
    cov_x = big @ big.T
    # Each measure reads s(t) = x_f(t) + x_s(t), columns 2t and 2t + 1 of the stacked states.
    rows = np.zeros((len(measures), 2 * n))
    for j, (t, c, *_) in enumerate(measures):
        rows[j, 2 * t : 2 * t + 2] = c
    d = np.array([m[2] for m in measures])
    mean_y = rows @ mu.reshape(-1) + d
    cov_y = rows @ cov_x @ rows.T + np.diag([m[3] for m in measures])
    values = np.array([m[4] for m in measures])
    return mu.reshape(-1), cov_x, rows, mean_y, cov_y, values


def _assert_conditioned(k, model, mu, cov_x, rows, mean_y, cov_y, values):
    """The smoother's moments equal the Gaussian conditioning of the states on the
    measurements (:func:`_dense`'s moments)."""
    gain_mat = cov_x @ rows.T @ np.linalg.inv(cov_y)
    cond_mean = (mu + gain_mat @ (values - mean_y)).reshape(-1, 2)
    cond_cov = cov_x - gain_mat @ rows @ cov_x
    n = cond_mean.shape[0]
    cols = slice(None) if model == "two-state" else slice(1, 2)
    np.testing.assert_allclose(k.mean, cond_mean[:, cols], atol=1e-10)
    diag = np.array([cond_cov[2 * t : 2 * t + 2, 2 * t : 2 * t + 2] for t in range(n)])
    np.testing.assert_allclose(k.cov, diag[:, cols, cols], atol=1e-10)
    lag = np.array([cond_cov[2 * t + 2 : 2 * t + 4, 2 * t : 2 * t + 2] for t in range(n - 1)])
    np.testing.assert_allclose(k.lag_cov, lag[:, cols, cols], atol=1e-10)


def _short_series(rng, n=14):
    f = np.r_[np.zeros(3), np.ones(7), -np.ones(2), np.zeros(n - 12)]
    clamp = np.zeros(n, bool)
    clamp[[4, 8]] = True
    clamp[12:] = True
    y = rng.normal(0.3, 0.2, n)
    y[[1, 5, 6, 10]] = np.nan  # missing measurements, handled by the smoother
    return f, clamp, y


@pytest.mark.parametrize("model", ["two-state", "one-state"])
def test_kalman_log_likelihood_and_smoother_equal_the_dense_gaussian(model):
    rng = np.random.default_rng(5)
    f, clamp, y = _short_series(rng)
    params = TWO if model == "two-state" else ONE
    rates = tuple(TWO.values()) if model == "two-state" else (0.0, 0.0, *ONE.values())
    q, r, g = 4e-3, 9e-3, 0.8
    k = kalman_smoother(f, y, params, q=q, r=r, model=model, clamp=clamp, gain=g)
    measures = [(t, g, 0.0, r, y[t]) for t in range(f.size) if np.isfinite(y[t])]
    mu, cov_x, rows, mean_y, cov_y, values = _dense(f, clamp, rates, q, measures)
    dense = multivariate_normal(mean_y, cov_y).logpdf(values)
    assert k.log_likelihood == pytest.approx(dense, abs=1e-8)
    _assert_conditioned(k, model, mu, cov_x, rows, mean_y, cov_y, values)


def _error_measures(f, y, z, g, r, line, rz):
    """The dense computation's measures of ``y = g s + v`` and ``z = c (f - s) + d + v_e``."""
    measures = [(t, g, 0.0, r, y[t]) for t in range(f.size) if np.isfinite(y[t])]
    measures += [
        (t, -line[0], line[0] * f[t] + line[1], rz, z[t])
        for t in range(f.size)
        if np.isfinite(z[t])
    ]
    return measures


def test_log_likelihood_with_an_error_measure_equals_the_dense_gaussian():
    """Two measures (the adaptation on channel trials and, on some of the same and other
    trials, the kinematic error ``c (f - s) + d``), some trials with both, some with none."""
    rng = np.random.default_rng(8)
    f, clamp, y = _short_series(rng)
    z = np.where(clamp, np.nan, rng.normal(0.2, 0.3, f.size))
    z[[2, 9]] = np.nan
    y[3] = 0.25  # a trial with both measures
    q, r, g, line, rz = 2e-3, 5e-3, 1.3, (1.7, 0.05), 2e-2
    k = kalman_smoother(
        f, y, TWO, q=q, r=r, clamp=clamp, gain=g, error=z, error_line=line, r_error=rz
    )
    measures = _error_measures(f, y, z, g, r, line, rz)
    *_, mean_y, cov_y, values = _dense(f, clamp, tuple(TWO.values()), q, measures)
    assert k.log_likelihood == pytest.approx(
        multivariate_normal(mean_y, cov_y).logpdf(values), abs=1e-8
    )


def test_em_fit_with_gain_and_error_measure_reports_its_noise_and_criteria():
    rng = np.random.default_rng(8)
    f = np.r_[np.zeros(20), np.ones(120), -np.ones(10), np.zeros(50)]
    clamp = rng.random(f.size) < 0.2
    clamp[150:] = True
    s, y = simulate_noisy_state_space(f, TWO, q=1e-4, r=4e-3, seed=rng, clamp=clamp)
    y = np.where(clamp, 0.8 * y, np.nan)
    z = np.where(clamp, np.nan, 2.0 * (f - s) + 0.1 + rng.normal(0, 0.2, f.size))
    fit = fit_state_space(f, y, clamp=clamp, gain="fit", error=z, method="em")
    assert isinstance(fit, StateSpaceEMFit)
    assert fit.k == 4 + 1 + 2 + 3  # rates, gain, error line; q, r, r_error
    assert fit.aic == pytest.approx(-2 * fit.log_likelihood + 2 * fit.k)
    assert fit.bic == pytest.approx(-2 * fit.log_likelihood + fit.k * math.log(fit.n + fit.n_error))
    assert fit.gain == pytest.approx(0.8, rel=0.2)
    assert fit.error_scale == pytest.approx(2.0, rel=0.2)
    assert set(fit.to_dict()) >= {"q", "r", "r_error", "log_likelihood", "states", "method"}


def _design(rng):
    """The spontaneous-recovery shape (as the shipped protocol): baseline, long exposure with
    17 % channel trials, a brief opposite field, then channel trials throughout."""
    f = np.r_[np.zeros(80), np.ones(300), -np.ones(20), np.zeros(120)]
    clamp = rng.random(f.size) < 0.17
    clamp[400:] = True
    return f, clamp


def test_em_recovers_a_simulated_learner_with_state_noise():
    rng = np.random.default_rng(11)
    truth = {"a_fast": 0.9, "b_fast": 0.12, "a_slow": 0.995, "b_slow": 0.02}
    q, r = 0.02**2, 0.05**2
    est = []
    for _ in range(4):
        f, clamp = _design(rng)
        _, y = simulate_noisy_state_space(f, truth, q=q, r=r, seed=rng, clamp=clamp)
        fit = fit_state_space(f, np.where(clamp, y, np.nan), clamp=clamp, method="em")
        assert fit.success
        est.append([*fit.params.values(), fit.q, fit.r])
        # Smoothed states exist on every trial, with finite variances.
        assert fit.states.shape == (f.size, 2) and np.all(np.isfinite(fit.state_var))
        assert np.all(fit.state_var >= -1e-15)
        assert fit.a_fast < fit.a_slow and fit.b_fast > fit.b_slow
    med = np.median(np.array(est), axis=0)
    expected = [*truth.values(), q, r]
    rel = np.abs(med / np.array(expected) - 1.0)
    # Loose: 4 learners; the benchmark measures the accuracy over 40.
    assert rel[0] < 0.05 and rel[2] < 0.005  # retentions
    assert rel[1] < 0.5 and rel[3] < 0.5  # learning rates
    assert rel[5] < 0.3  # output noise
    assert 0.25 < med[4] / q < 4  # state noise, within a factor of 4


def test_em_without_state_noise_stays_at_the_least_squares_fit():
    """With only output noise the maximum likelihood is at q = 0: the least-squares rates."""
    rng = np.random.default_rng(2)
    f, clamp = _design(rng)
    _, y = simulate_noisy_state_space(f, TWO, q=0.0, r=0.05**2, seed=rng, clamp=clamp)
    y = np.where(clamp, y, np.nan)
    lsq = fit_state_space(f, y, clamp=clamp)
    em = fit_state_space(f, y, clamp=clamp, method="em")
    for k, v in lsq.params.items():
        assert em.params[k] == pytest.approx(v, rel=0.05)
    assert em.q < 0.1 * em.r


def test_group_em_fit_on_own_schedules():
    rng = np.random.default_rng(4)
    ys, cs = [], []
    for _ in range(3):
        f, clamp = _design(rng)
        _, y = simulate_noisy_state_space(f, TWO, q=1e-4, r=0.05**2, seed=rng, clamp=clamp)
        ys.append(np.where(clamp, y, np.nan))
        cs.append(clamp)
    fit = fit_group_state_space(f, np.array(ys), clamp=np.array(cs), method="em")
    assert isinstance(fit, StateSpaceEMFit) and fit.success
    assert fit.a_slow == pytest.approx(TWO["a_slow"], abs=0.01)
    assert fit.smoothed_curve.shape == (f.size,)


def test_unknown_method_is_one_error_with_a_near_match():
    with pytest.raises(AnalysisError, match="did you mean 'em'"):
        fit_state_space([0, 1, 1], [0, 0.1, 0.2], model="one-state", method="emm")


@pytest.mark.parametrize("method", ["lsq", "em"])
def test_hostile_inputs_end_in_one_error_or_an_answer_in_bounded_time(method):
    f = np.r_[np.zeros(5), np.ones(30)]
    # All measurements missing.
    with pytest.raises(AnalysisError, match="measured"):
        fit_state_space(f, np.full(f.size, np.nan), method=method)
    # A single measured trial.
    one = np.full(f.size, np.nan)
    one[10] = 0.4
    with pytest.raises(AnalysisError, match="1 measured"):
        fit_state_space(f, one, method=method)
    # 1e6 trials: refused at once, not fitted for an hour.
    big = np.ones(1_000_000)
    with pytest.raises(AnalysisError, match="at most"):
        fit_state_space(big, np.zeros(big.size), method=method)


def test_model_checks_refuse_hostile_inputs_in_one_error():
    f = np.r_[np.zeros(5), np.ones(30)]
    with pytest.raises(AnalysisError, match="measured"):
        compare_state_space_models(f, np.full(f.size, np.nan), n_blocks=0)
    with pytest.raises(AnalysisError, match="n_sim"):
        diagnose_state_space_fit(f, np.linspace(0, 1, f.size), n_sim=1)
    with pytest.raises(AnalysisError, match="n_boot"):
        compare_state_space_models(f, np.linspace(0, 1, f.size), n_blocks=0, n_boot=-1)


def test_zero_perturbation_is_one_error_for_em_and_an_answer_for_lsq():
    rng = np.random.default_rng(0)
    f = np.zeros(60)
    y = rng.normal(0, 0.05, 60)
    with pytest.raises(AnalysisError, match="not identified"):
        fit_state_space(f, y, method="em")
    fit = fit_state_space(f, y)  # least squares: the curve is 0 whatever the rates
    assert np.all(fit.curve == 0)


def test_kalman_smoother_refuses_bad_variances():
    with pytest.raises(AnalysisError, match="r: expected a positive number"):
        kalman_smoother([0, 1, 1], [0, 0.1, 0.2], ONE, q=0.1, r=0.0, model="one-state")
    with pytest.raises(AnalysisError, match="q: expected a variance >= 0"):
        kalman_smoother([0, 1, 1], [0, 0.1, 0.2], ONE, q=math.nan, r=0.1, model="one-state")


# --- Model selection and diagnostics (motorlab.analysis.statespace_checks) ---------------


def _short_design(rng):
    """:func:`_design`'s shape in 220 trials instead of 520: for the checks of a mechanism
    (a p-value's possible values), not of an estimate's accuracy."""
    f = np.r_[np.zeros(30), np.ones(120), -np.ones(10), np.zeros(60)]
    clamp = rng.random(f.size) < 0.17
    clamp[160:] = True
    return f, clamp


def _learner(rng, params, model, q=1e-5, design=_design):
    f, clamp = design(rng)
    _, y = simulate_noisy_state_space(
        f, params, q=q, r=0.04**2, seed=rng, clamp=clamp, model=model
    )
    return f, clamp, np.where(clamp, y, np.nan)


@pytest.mark.parametrize("method", ["lsq", "em"])
def test_model_selection_picks_the_number_of_states_the_learner_has(method):
    rng = np.random.default_rng(21)
    two = {"a_fast": 0.85, "b_fast": 0.15, "a_slow": 0.995, "b_slow": 0.03}
    for truth, params in (("two-state", two), ("one-state", {"a": 0.98, "b": 0.06})):
        picks = []
        for _ in range(2):
            f, clamp, y = _learner(rng, params, truth)
            c = compare_state_space_models(f, y, clamp=clamp, method=method, n_blocks=0)
            picks.append(c.by_bic)
        assert picks.count(truth) >= 1, (truth, picks)  # loose: 2 learners each
    table = c.table
    assert list(table.columns) == list(COMPARISON_COLUMNS)
    assert table["best_bic"].sum() == 1


def test_cross_validation_leaves_out_blocks_and_scores_the_predictive_likelihood():
    rng = np.random.default_rng(3)
    f, clamp, y = _learner(rng, ONE, "one-state")
    c = compare_state_space_models(f, y, clamp=clamp, method="lsq", n_blocks=3)
    cv = c.table.set_index("model")["cv_log_likelihood"]
    # The predictive likelihood of held-out blocks is below the in-sample likelihood.
    ll = c.table.set_index("model")["log_likelihood"]
    assert np.all(cv < ll)
    assert c.by_cv in ("one-state", "two-state")
    with pytest.raises(AnalysisError, match="n_blocks"):
        compare_state_space_models(f, y, clamp=clamp, method="lsq", n_blocks=10_000)
    with pytest.raises(AnalysisError, match="n_blocks"):
        compare_state_space_models(f, y, clamp=clamp, method="lsq", n_blocks=1)


def test_bootstrap_likelihood_ratio_test_is_em_only_and_gives_a_p_value():
    rng = np.random.default_rng(5)
    f, clamp, y = _learner(rng, {"a": 0.98, "b": 0.06}, "one-state", design=_short_design)
    with pytest.raises(AnalysisError, match="method='em'"):
        compare_state_space_models(f, y, clamp=clamp, method="lsq", n_blocks=0, n_boot=3)
    c = compare_state_space_models(f, y, clamp=clamp, method="em", n_blocks=0, n_boot=3)
    # p = (1 + #{simulated >= observed}) / (1 + n_boot): one of 1/4, 2/4, 3/4, 1.
    assert c.lrt_p in (0.25, 0.5, 0.75, 1.0)


def test_group_comparison_has_rows_per_participant_and_for_the_group():
    rng = np.random.default_rng(6)
    rows = [_learner(rng, ONE, "one-state") for _ in range(2)]
    f = rows[0][0]
    table = compare_group_state_space_models(
        f,
        np.array([r[2] for r in rows]),
        clamp=np.array([r[1] for r in rows]),
        participants=["p1", "p2"],
        method="lsq",
        n_blocks=0,
    )
    assert list(table["participant"]) == ["p1", "p1", "p2", "p2", "group", "group"]
    with pytest.raises(AnalysisError, match="2 rows"):
        compare_group_state_space_models(
            f, np.array([r[2] for r in rows]), clamp=np.array([r[1] for r in rows]),
            participants=["p1"], method="lsq", n_blocks=0,
        )


def test_diagnosis_flags_the_slow_rate_when_the_exposure_is_shorter_than_its_time_constant():
    """A short exposure (60 trials) against a slow time constant of 500 trials: B_s and a
    fitted gain trade against each other, so they must come out as not pinned."""
    rng = np.random.default_rng(9)
    truth = {"a_fast": 0.85, "b_fast": 0.2, "a_slow": 0.998, "b_slow": 0.02}
    f = np.r_[np.zeros(20), np.ones(60), np.zeros(60)]
    clamp = rng.random(f.size) < 0.3
    clamp[80:] = True
    _, y = simulate_noisy_state_space(f, truth, q=0.0, r=0.03**2, seed=rng, clamp=clamp)
    y = np.where(clamp, y, np.nan)
    table = diagnose_state_space_fit(
        f, y, clamp=clamp, gain="fit", method="lsq", n_sim=4, seed=1
    ).set_index("parameter")
    assert list(table.reset_index().columns) == list(DIAGNOSIS_COLUMNS)
    assert not table.loc["b_slow", "pinned"]
    assert "shorter than the slow time constant" in table.loc["b_slow", "reason"]
    assert not table.loc["gain", "pinned"]
    assert table.loc["b_slow", "low"] <= table.loc["b_slow", "high"]


def test_diagnosis_pins_a_well_designed_fit():
    rng = np.random.default_rng(10)
    f, clamp, y = _learner(rng, {"a": 0.97, "b": 0.08}, "one-state", q=0.0)
    table = diagnose_state_space_fit(
        f, y, model="one-state", clamp=clamp, method="lsq", n_sim=5, seed=2
    ).set_index("parameter")
    assert table.loc["a", "pinned"] and table.loc["b", "pinned"]
    assert abs(table.loc["a", "relative_bias"]) < 0.05


def test_constrained_m_step_equals_a_general_constrained_solver():
    """The M-step's quadratic when its free minimum breaks A_f < A_s: the answer must keep the
    constraints and match scipy's trust-constr on the same quadratic (an independent solver)."""
    from scipy.optimize import LinearConstraint, minimize

    from motorlab.analysis.statespace_em import _rates_qp

    rng = np.random.default_rng(0)
    free = np.array([0.99, 0.1, 0.9, 0.05])  # A_f > A_s: infeasible
    hess, grad = [], []
    for i in range(2):
        m = rng.normal(size=(30, 2))
        h = m.T @ m
        hess.append(h)
        grad.append(h @ free[2 * i : 2 * i + 2])
    sxx = [h[0, 0] for h in hess]
    sxe = [h[0, 1] for h in hess]
    see = [h[1, 1] for h in hess]
    sxy = [g[0] for g in grad]
    sey = [g[1] for g in grad]
    rates, cost = _rates_qp("two-state", sxx, sxe, see, sxy, sey, [0.0, 0.0], (0.5, 0.2, 0.9, 0.1))
    af, bf, as_, bs = rates
    assert 0 < af < as_ < 1 and 0 < bs < bf < 1
    big = np.zeros((4, 4))
    big[:2, :2], big[2:, 2:] = hess
    g = np.r_[grad[0], grad[1]]
    ref = minimize(
        lambda t: t @ big @ t - 2 * t @ g,
        np.array([0.5, 0.2, 0.9, 0.1]),
        jac=lambda t: 2 * (big @ t - g),
        method="trust-constr",
        bounds=[(0, 1)] * 4,
        constraints=[LinearConstraint([[-1, 0, 1, 0], [0, 1, 0, -1]], 0, np.inf)],
        options={"gtol": 1e-12, "xtol": 1e-12, "maxiter": 5000},
    )
    assert cost == pytest.approx(float(ref.fun), abs=1e-6 * abs(ref.fun) + 1e-8)
    np.testing.assert_allclose(rates, ref.x, atol=1e-4)


@pytest.mark.parametrize(
    ("estimate", "mean", "low", "high", "pinned", "says"),
    [
        # A noise variance EM put at its bound 0, which every refit finds again: the design
        # pins it at 0.  The old check called this "interval [0, 0] wider than ±50 % of it".
        (0.0, 0.0, 0.0, 0.0, True, ""),
        (0.0, 1e-4, 0.0, 3e-4, False, "bound 0"),
        # A tiny estimate whose refits are far above it: two values, not "+1670726887%".
        (1e-9, 1.67e-2, 1e-3, 3e-2, False, "against the estimate"),
        (0.5, 0.52, 0.45, 0.6, True, ""),
        (0.5, 0.7, 0.45, 0.9, False, "biased by +40%"),
        (0.5, 0.5, 0.1, 0.9, False, "wider than"),
        (math.nan, 0.5, 0.1, 0.9, False, "not finite"),
    ],
)
def test_diagnosis_reasons_read_sensibly_at_zero_and_far_from_the_estimate(
    estimate, mean, low, high, pinned, says
):
    reasons = _spread_reasons(estimate, mean, low, high)
    assert (not reasons) is pinned
    assert says in "; ".join(reasons)
    if abs(mean - estimate) > 10 * abs(estimate):
        assert "biased by" not in "; ".join(reasons)


@pytest.mark.parametrize("model", ["two-state", "one-state"])
def test_smoothed_states_with_an_error_measure_equal_gaussian_conditioning(model):
    """With both measures (the reaching analysis's fits: adaptation on channel trials, the
    direction error on the others, some trials with both or none), the filter's likelihood
    and the smoother's moments equal the dense Gaussian's, for both models."""
    rng = np.random.default_rng(21)
    f, clamp, y = _short_series(rng)
    z = np.where(clamp, np.nan, rng.normal(-0.1, 0.3, f.size))
    z[[2, 9]] = np.nan
    y[3] = 0.25
    y[0] = np.nan
    params = TWO if model == "two-state" else ONE
    rates = tuple(TWO.values()) if model == "two-state" else (0.0, 0.0, *ONE.values())
    q, r, g, line, rz = 3e-3, 6e-3, 0.9, (-0.4, 0.02), 2.5e-3
    k = kalman_smoother(
        f, y, params, q=q, r=r, model=model, clamp=clamp, gain=g, error=z, error_line=line,
        r_error=rz,
    )  # fmt: skip
    measures = _error_measures(f, y, z, g, r, line, rz)
    mu, cov_x, rows, mean_y, cov_y, values = _dense(f, clamp, rates, q, measures)
    assert k.log_likelihood == pytest.approx(
        multivariate_normal(mean_y, cov_y).logpdf(values), abs=1e-8
    )
    _assert_conditioned(k, model, mu, cov_x, rows, mean_y, cov_y, values)


def _dense_log_likelihood(f, clamp, y, z, v):
    """The dense Gaussian's ln L at ``v`` = (A_f, B_f, A_s, B_s, ln q, ln r, g, c, d, ln r_e)."""
    af, bf, as_, bs, lq, lr, g, c, d, lrz = v
    measures = _error_measures(f, y, z, g, math.exp(lr), (c, d), math.exp(lrz))
    *_, mean_y, cov_y, values = _dense(f, clamp, (af, bf, as_, bs), math.exp(lq), measures)
    return float(multivariate_normal(mean_y, cov_y).logpdf(values))


def test_em_with_an_error_measure_ends_at_a_maximum_of_the_dense_likelihood():
    """EM's M-step for the gain and the error measure's line and noise: at EM's end no point
    is higher by the dense Gaussian's likelihood (a general optimiser started there, over
    every parameter, the noise variances and the error line included).  Reference: scipy's
    ``multivariate_normal`` and ``minimize``, sharing no code with the filter or the M-step."""
    from scipy.optimize import minimize

    rng = np.random.default_rng(32)
    f = np.r_[np.zeros(8), np.ones(36), np.zeros(16)]
    clamp = rng.random(f.size) < 0.3
    clamp[52:] = True
    truth = {"a_fast": 0.7, "b_fast": 0.3, "a_slow": 0.97, "b_slow": 0.08}
    s, y = simulate_noisy_state_space(f, truth, q=0.05**2, r=0.03**2, seed=rng, clamp=clamp)
    y = np.where(clamp, 0.9 * y, np.nan)
    z = np.where(clamp, np.nan, -0.4 * (f - s) + 0.01 + rng.normal(0, 0.03, f.size))
    fit = fit_state_space(f, y, clamp=clamp, gain="fit", error=z, method="em")
    # An inner maximum: state noise, every constraint slack.
    assert fit.success and fit.q > 1e-6
    assert fit.a_fast + 0.05 < fit.a_slow and fit.b_slow + 0.05 < fit.b_fast
    start = np.array(
        [fit.a_fast, fit.b_fast, fit.a_slow, fit.b_slow, math.log(fit.q), math.log(fit.r),
         fit.gain, fit.error_scale, fit.error_offset, math.log(fit.r_error)]
    )  # fmt: skip
    at_fit = _dense_log_likelihood(f, clamp, y, z, start)
    assert at_fit == pytest.approx(fit.log_likelihood, abs=1e-8)
    box = [(1e-6, 1 - 1e-6)] * 4 + [(None, None)] * 6
    # Six quasi-Newton steps (88 likelihoods, about 1.5 s) find any ascent there is: with the
    # M-step's E[(f-s)^2] replaced by E[f-s]^2 they gain 0.49, where 500 steps took 30 s.
    best = minimize(
        lambda v: -_dense_log_likelihood(f, clamp, y, z, v), start, method="L-BFGS-B",
        bounds=box, options={"ftol": 1e-14, "gtol": 1e-9, "maxiter": 6},
    )  # fmt: skip
    assert -best.fun <= fit.log_likelihood + 1e-4
