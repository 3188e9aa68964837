"""The reaching analysis's cheaper paths give the numbers of the paths they replace.

References: the group's EM fits are :func:`motorlab.analysis.statespace.fit_group_state_space`
called directly on the same curves.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import motorlab.analysis.statespace_em as em
from motorlab.analysis.statespace import fit_group_state_space
from motorlab.tasks.reaching.statespace_tables import EMSettings, study_statespace, wide_curves
from motorlab.tasks.reaching.study import participant_fits

SMITH = (0.92, 0.03, 0.996, 0.004)


def _curve(participant, seed, n=160):
    """One curl-protocol learner's rows of trials.csv (Smith et al.'s equations as a loop)."""
    rng = np.random.default_rng(seed)
    f = np.r_[np.zeros(20), np.ones(n - 50), -np.ones(10), np.zeros(20)]
    channel = rng.random(f.size) < 0.2
    channel[-20:] = True
    af, bf, as_, bs = SMITH
    xf = xs = 0.0
    x = []
    for k in range(f.size):
        x.append(xf + xs)
        e = 0.0 if channel[k] else f[k] - (xf + xs)
        xf, xs = af * xf + bf * e + rng.normal(0, 0.01), as_ * xs + bs * e + rng.normal(0, 0.01)
    x = np.array(x)
    err = 0.35 * (f - x) + rng.normal(0, 0.02, f.size)
    trials = pd.DataFrame(
        {
            "participant": participant,
            "run": np.arange(1, f.size + 1),
            "phase": "p",
            "catch": np.where(channel, "channel", None),
            "perturbation": np.where(channel, 0.0, f),
            "clamped": channel,
            "initial_direction_error_deg": np.degrees(np.arctan(err)),
            "adaptation": np.where(channel, 0.9 * x + rng.normal(0, 0.05, f.size), np.nan),
        }
    )
    return participant_fits(trials, n_boot=1, gain="fit")[1]


def test_the_group_em_fits_are_made_once_and_are_the_direct_fits(monkeypatch):
    curves = pd.concat([_curve(p, i) for i, p in enumerate(("P01", "P02"))], ignore_index=True)
    calls = []
    fit_em = em.fit_em

    def counted(prob):
        calls.append(prob.model)
        return fit_em(prob)

    monkeypatch.setattr(em, "fit_em", counted)
    frames, problems = study_statespace([], curves, EMSettings(gain="fit"))
    assert problems == []
    # Each model once: the comparison's fits are the group's rows (the code before fitted
    # each twice, ["two-state", "one-state", "two-state", "one-state"]).
    assert sorted(calls) == ["one-state", "two-state"]
    monkeypatch.setattr(em, "fit_em", fit_em)
    _, _, fs, ys, cs, errs = wide_curves(curves)
    fits = frames["fits_em"].set_index("model")
    for model in ("two-state", "one-state"):
        direct = fit_group_state_space(
            fs, ys, clamp=cs, gain="fit", error=errs, model=model, method="em"
        )
        for name, value in {**direct.params, **direct.noise}.items():
            assert fits.loc[model, name] == value, (model, name)  # the same floats
        assert fits.loc[model, "log_likelihood"] == direct.log_likelihood


def test_a_group_comparison_that_cannot_be_made_still_fits_the_models_one_by_one():
    """Two measured trials a participant: the two-state comparison cannot be made (its
    problem needs more), the one-state EM fit can; its row is made, each failure a line."""
    curves = pd.concat([_curve(p, i) for i, p in enumerate(("P01", "P02"))], ignore_index=True)
    keep = curves.groupby("participant")["measured"].transform(
        lambda s: s.notna().cumsum().le(2) & s.notna()
    )
    curves["measured"] = curves["measured"].where(keep)
    curves["error"] = np.nan
    frames, problems = study_statespace([], curves, EMSettings(gain=None))
    assert frames["fits_em"]["model"].tolist() == ["one-state"]
    assert any(p.startswith("EM two-state group fit not made") for p in problems), problems
    assert any("model comparison (em) of the group not made" in p for p in problems), problems


# -- the Kalman filter: the code before, kept as the reference --------------------------


def _old_observations(prob, p):
    """The filter's measurements as the code before built them on every call."""
    obs = [[] for _ in range(prob.u.size)]
    for i in np.flatnonzero(prob.mask).tolist():
        obs[i].append((float(prob.y[i]), p.g, 0.0, p.r))
    if prob.has_error:
        for i in np.flatnonzero(prob.zmask).tolist():
            obs[i].append(
                (float(prob.z[i]), -p.scale, p.scale * float(prob.fe[i]) + p.offset, p.r_error)
            )
    return obs


def _old_kalman_filter(prob, p):
    """The code before's forward pass: (log-likelihood, predicted, filtered moments)."""
    import math

    log_2pi = math.log(2.0 * math.pi)
    uu, ww, obs = prob.u.tolist(), prob.w.tolist(), _old_observations(prob, p)
    n = len(uu)
    ll = 0.0
    pred, filt = [None] * n, [None] * n
    if prob.model == "one-state":
        _, _, a, b = p.rates
        m = v = 0.0
        for i in range(n):
            pred[i] = (m, v)
            for value, c, d, var in obs[i]:
                h = c * v
                s = c * h + var
                innov = value - c * m - d
                k = h / s
                m += k * innov
                v -= k * h
                ll -= 0.5 * (log_2pi + math.log(s) + innov * innov / s)
            filt[i] = (m, v)
            f = a - ww[i] * b
            m = f * m + b * uu[i]
            v = f * v * f + p.q
        return ll, pred, filt
    af, bf, as_, bs = p.rates
    q = p.q
    m1 = m2 = p11 = p12 = p22 = 0.0
    for i in range(n):
        pred[i] = (m1, m2, p11, p12, p22)
        for value, c, d, var in obs[i]:
            h1 = c * (p11 + p12)
            h2 = c * (p12 + p22)
            s = c * (h1 + h2) + var
            innov = value - c * (m1 + m2) - d
            k1, k2 = h1 / s, h2 / s
            m1 += k1 * innov
            m2 += k2 * innov
            p11 -= k1 * h1
            p12 -= k1 * h2
            p22 -= k2 * h2
            ll -= 0.5 * (log_2pi + math.log(s) + innov * innov / s)
        filt[i] = (m1, m2, p11, p12, p22)
        wi = ww[i]
        f11, f12, f21, f22 = af - wi * bf, -wi * bf, -wi * bs, as_ - wi * bs
        m1, m2 = f11 * m1 + f12 * m2 + bf * uu[i], f21 * m1 + f22 * m2 + bs * uu[i]
        t11, t12 = f11 * p11 + f12 * p12, f11 * p12 + f12 * p22
        t21, t22 = f21 * p11 + f22 * p12, f21 * p12 + f22 * p22
        p11, p12, p22 = t11 * f11 + t12 * f12 + q, t11 * f21 + t12 * f22, t21 * f21 + t22 * f22 + q
    return ll, pred, filt


def _old_smooth_two(rates, ww, pred, filt, ll):
    """The code before's RTS smoother over the two-state moments: (mean, cov, lag_cov)."""
    af, bf, as_, bs = rates
    n = len(ww)
    # Plain floats collected last trial first, the arrays made once at the end; the
    # transition matrix once per distinct w (0 and 1 on a participant's trials).
    s1, s2, c11, c12, c22 = filt[-1]
    rows = [(s1, s2, c11, c12, c22)]
    lags = []
    trans = {}
    for i in range(n - 2, -1, -1):
        fm1, fm2, f11_, f12_, f22_ = filt[i]
        pm1, pm2, q11, q12, q22 = pred[i + 1]
        wi = ww[i]
        a = trans.get(wi)
        if a is None:
            a = trans[wi] = (af - wi * bf, -wi * bf, -wi * bs, as_ - wi * bs)
        a11, a12, a21, a22 = a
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
        lags.append(
            (
                c11 * j11 + c12 * j12,
                c11 * j21 + c12 * j22,
                c12 * j11 + c22 * j12,
                c12 * j21 + c22 * j22,
            )
        )
        c11, c12, c22 = (
            f11_ + u11 * j11 + u12 * j12,
            f12_ + u11 * j21 + u12 * j22,
            f22_ + u21 * j21 + u22 * j22,
        )
        s1, s2 = s1n, s2n
        rows.append((s1, s2, c11, c12, c22))
    back = np.array(rows[::-1])
    mean = back[:, :2].copy()
    cov = back[:, (2, 3, 3, 4)].reshape(n, 2, 2)
    lag = np.array(lags[::-1]).reshape(max(n - 1, 0), 2, 2)
    return mean, cov, lag


def _old_smooth_one(a, b, ww, pred, filt):
    """The code before's RTS smoother over the one-state moments: (mean, cov, lag_cov)."""
    n = len(ww)
    s, c = filt[-1]
    means, covs, lags = [s], [c], []
    for i in range(n - 2, -1, -1):
        fm, fv = filt[i]
        pm, pv = pred[i + 1]
        j = fv * (a - ww[i] * b) / pv if pv > 0 else 0.0
        s = fm + j * (s - pm)
        lags.append(c * j)
        c = fv + j * (c - pv) * j
        means.append(s)
        covs.append(c)
    mean = np.array(means[::-1]).reshape(n, 1)
    cov = np.array(covs[::-1]).reshape(n, 1, 1)
    return mean, cov, np.array(lags[::-1]).reshape(max(n - 1, 0), 1, 1)


def _textbook_log_likelihood(prob, p):
    """The same model's log-likelihood by a plain matrix Kalman filter in numpy (state
    ``x = (fast, slow)``, ``x(n+1) = F x(n) + b u(n) + noise(q I)``, each measurement a row
    ``H = c (1, 1)``): nothing shared with the code under test."""
    af, bf, as_, bs = p.rates
    if prob.model == "one-state":
        af = bf = 0.0
    q_mat = p.q * (np.diag([0.0, 1.0]) if prob.model == "one-state" else np.eye(2))
    x, cov, ll = np.zeros(2), np.zeros((2, 2)), 0.0
    for i in range(prob.u.size):
        rows = []
        if prob.mask[i]:
            rows.append((prob.y[i], p.g, 0.0, p.r))
        if prob.has_error and prob.zmask[i]:
            rows.append((prob.z[i], -p.scale, p.scale * prob.fe[i] + p.offset, p.r_error))
        for value, c, d, var in rows:
            h = np.array([c, c])
            s = h @ cov @ h + var
            innov = value - h @ x - d
            gain = cov @ h / s
            x = x + gain * innov
            cov = cov - np.outer(gain, h @ cov)
            ll -= 0.5 * (np.log(2 * np.pi) + np.log(s) + innov**2 / s)
        w = prob.w[i]
        f = np.array([[af - w * bf, -w * bf], [-w * bs, as_ - w * bs]])
        x = f @ x + np.array([bf, bs]) * prob.u[i]
        cov = f @ cov @ f.T + q_mat
    return ll


def _problem(model, *, error, measured_share, n, seed, gain=None):
    from motorlab.analysis.statespace_fit import prepare

    rng = np.random.default_rng(seed)
    f = np.where(np.arange(n) < n // 4, 0.0, 1.0)
    clamp = rng.random(n) < 0.2
    y = np.where(rng.random(n) < measured_share, rng.normal(0.4, 0.2, n), np.nan)
    y[:3] = [0.1, -0.0, 0.2]  # a negative zero among the values
    z = rng.normal(0.1, 0.05, n) if error else None
    return prepare(f, y, clamp, model, "fit" if gain is None else gain, z)


_PARAMS = {
    "noisy": lambda: em.EMParams((0.92, 0.03, 0.996, 0.004), 1e-4, 0.01, 0.9, 0.35, 0.01, 4e-4),
    "no state noise": lambda: em.EMParams((0.9, 0.1, 0.99, 0.02), 0.0, 0.02, 1.1, 0.3, -0.02, 1e-3),
    "tiny variances": lambda: em.EMParams((0.5, 0.5, 0.999, 1e-6), 1e-300, 1e-300, 1e-8, -2.0, 5.0, 1e-300),
}  # fmt: skip


@pytest.mark.parametrize("params", list(_PARAMS), ids=list(_PARAMS))
@pytest.mark.parametrize(
    "model, error, share, n",
    [
        ("two-state", True, 0.3, 300),
        ("two-state", False, 0.9, 120),
        ("one-state", True, 0.5, 200),
        ("one-state", False, 0.2, 150),
        ("two-state", True, 0.02, 80),  # almost nothing measured
        ("two-state", True, 1.0, 5),  # a short schedule
    ],
)
def test_the_kalman_filter_and_smoother_are_the_code_before_to_the_bit(
    params, model, error, share, n
):
    from motorlab.analysis.statespace_kalman import kalman_filter

    prob = _problem(model, error=error, measured_share=share, n=n, seed=n)
    p = _PARAMS[params]()
    ll, pred, filt = _old_kalman_filter(prob, p)
    new = kalman_filter(prob, p)
    assert new.log_likelihood == ll or (np.isnan(ll) and np.isnan(new.log_likelihood))
    back = new.smoothed()
    # The code before's smoother over the code before's forward pass gives the same arrays.
    ww = prob.w.tolist()
    if model == "one-state":
        ref = _old_smooth_one(p.rates[2], p.rates[3], ww, pred, filt)
    else:
        ref = _old_smooth_two(p.rates, ww, pred, filt, ll)
    for name, value in zip(("mean", "cov", "lag_cov"), ref, strict=True):
        assert getattr(back, name).shape == value.shape, name
        np.testing.assert_array_equal(getattr(back, name), value, err_msg=name)
    if params != "tiny variances":  # the textbook filter's own rounding differs there
        assert new.log_likelihood == pytest.approx(_textbook_log_likelihood(prob, p), rel=1e-9)


def _old_sensitivities(u, w, p):
    """The code before's ``run_states(..., sensitivities=True)``: the recursion of Smith et
    al.'s two states and its derivatives, the rows collected as tuples into ``np.array``."""
    af, bf, as_, bs = p
    xf = xs = 0.0
    f1 = f2 = f3 = f4 = s1 = s2 = s3 = s4 = 0.0
    out, jac = [], []
    for ui, wi in zip(u.tolist(), w.tolist(), strict=True):
        x = xf + xs
        out.append(x)
        d1, d2, d3, d4 = f1 + s1, f2 + s2, f3 + s3, f4 + s4
        jac.append((d1, d2, d3, d4))
        e = ui - wi * x
        e1, e2, e3, e4 = -wi * d1, -wi * d2, -wi * d3, -wi * d4
        f1, f2, f3, f4 = (af * f1 + bf * e1 + xf, af * f2 + bf * e2 + e, af * f3 + bf * e3,
                          af * f4 + bf * e4)  # fmt: skip
        s1, s2, s3, s4 = (as_ * s1 + bs * e1, as_ * s2 + bs * e2, as_ * s3 + bs * e3 + xs,
                          as_ * s4 + bs * e4 + e)  # fmt: skip
        xf = af * xf + bf * e
        xs = as_ * xs + bs * e
    return np.array(out), np.array(jac)


@pytest.mark.parametrize("n", [0, 1, 2, 740])
def test_the_recursion_s_sensitivities_are_the_code_before_s(n):
    from motorlab.analysis.statespace_model import run_states

    rng = np.random.default_rng(n)
    u = np.where(rng.random(n) < 0.3, 0.0, rng.choice([-1.0, 1.0, 0.5], n))
    w = np.where(u == 0.0, rng.choice([0.0, 1.0], n), rng.random(n))
    p = (0.92, 0.03, 0.996, 0.004)
    x, jac = run_states(u, w, p, (0.0, 0.0), True)
    x_ref, jac_ref = _old_sensitivities(u, w, p)
    np.testing.assert_array_equal(x, x_ref)
    # (N, 4) for every N: the code before gave shape (0,) for an empty schedule
    assert jac.shape == (n, 4) and jac.dtype == jac_ref.dtype
    np.testing.assert_array_equal(jac, jac_ref.reshape(n, 4))


def test_the_workers_import_nothing_the_analysis_had_not_imported_before_the_pool(tmp_path):
    # Forked workers inherit the parent's modules: whatever a participant's analysis imports
    # on its own (scipy's optimiser alone is about half a second) is paid once per worker.
    # In a fresh process, as `motorlab analyze` runs, a participant imports nothing new but
    # pieces pandas loads on first use.  (One short participant: the shared three-participant
    # study cost this test's worker 16 s to build for it alone.)
    import subprocess
    import sys

    from _reaching import SHIPPED_REACHING, shortened

    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    shipped = {p.stem: p for p in SHIPPED_REACHING}["reaching-spontaneous-recovery"]
    study = tmp_path / "study"
    simulate_reaching_study(shortened(shipped, tmp_path, [8, 24, 6, 12]), study, participants=1,
                            jobs=1)  # fmt: skip

    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "import motorlab.tasks.reaching.batch as b\n"
        "seen = []\n"
        "run = b._participant\n"
        "def spy(job):\n"
        "    seen.append(set(sys.modules))\n"
        "    out = run(job)\n"
        "    seen.append(set(sys.modules))\n"
        "    return out\n"
        "b._participant = spy\n"
        "b.analyze_reaching_study(Path(sys.argv[1]), options=b.ReachingOptions(4), jobs=1)\n"
        "print(' '.join(sorted(seen[-1] - seen[0])))\n"
    )
    done = subprocess.run([sys.executable, "-c", code, str(study)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    new = done.stdout.split()
    assert [m for m in new if not m.startswith("pandas.")] == [], new
