"""The adaptation fit, repetition averaging and the bootstrap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.analysis.adaptation import (
    adaptation_curve,
    average_repetitions,
    fit_adaptation,
    stack_repetitions,
)
from motorlab.analysis.bootstrap import bootstrap_fit_ci, bootstrap_fits
from motorlab.errors import AnalysisError

T = np.arange(1.28, 18.72, 0.02)
# the source's timing: catch at 10 s, L0 over the 2 s before it
CATCH = {"t_catch_s": 10.0, "l0_window_s": (8.0, 10.0)}


def _ridge(tau=1.5, l0=1.0, linf=1.42, noise=0.0, rng=None):
    f = adaptation_curve(T, l0_hz=l0, linf_hz=linf, tau_per_s=tau, t_catch_s=10.0)
    if noise:
        f = f + rng.normal(0, noise, T.size)
    return f


@pytest.mark.parametrize("tau", [0.05, 0.3, 1.0, 4.0, 20.0])
def test_exact_model_is_recovered(tau):
    fit = fit_adaptation(T, _ridge(tau), **CATCH)
    assert fit.converged
    assert fit.l0_hz == pytest.approx(1.0, abs=1e-12)
    assert fit.tau_per_s == pytest.approx(tau, rel=1e-6)
    assert fit.linf_hz == pytest.approx(1.42, abs=1e-6)
    assert fit.time_constant_s == pytest.approx(1 / tau, rel=1e-6)
    assert fit.rmse_hz < 1e-6
    assert fit.n_points == int(np.sum(T >= 10.0))


def test_model_starts_at_l0_and_ends_at_linf():
    # The source prints the two swapped; the model here starts at L0 at the catch.
    f = adaptation_curve([0.0, 10.0, 1e3], l0_hz=1.0, linf_hz=1.42, tau_per_s=2.0, t_catch_s=10.0)
    assert f.tolist() == pytest.approx([1.0, 1.0, 1.42])


def test_l0_is_the_window_mean_not_fitted():
    f = _ridge(2.0)
    f[(T >= 8) & (T < 10)] += 0.05  # raise the L0 window only
    fit = fit_adaptation(T, f, **CATCH)
    assert fit.l0_hz == pytest.approx(1.05, abs=1e-12)
    fit2 = fit_adaptation(T, f, t_catch_s=10.0, l0_window_s=(2.0, 8.0))
    assert fit2.l0_hz == pytest.approx(1.0, abs=1e-12)


def test_fit_end_and_nan_points_are_honoured():
    f = _ridge(1.0)
    f[(T > 15)] = 3.0  # garbage after 15 s
    assert fit_adaptation(T, f, fit_end_s=15.0, **CATCH).tau_per_s == pytest.approx(1.0, rel=1e-6)
    f[(T > 15)] = np.nan
    fit = fit_adaptation(T, f, **CATCH)
    assert fit.tau_per_s == pytest.approx(1.0, rel=1e-6)
    assert fit.n_points == int(np.sum((T >= 10) & (T <= 15)))


def test_bad_data_never_raises():
    nan_fit = fit_adaptation(T, np.full(T.size, np.nan), **CATCH)
    assert not nan_fit.converged and math.isnan(nan_fit.tau_per_s) and math.isnan(nan_fit.l0_hz)
    short = fit_adaptation(T[T < 10.03], _ridge()[T < 10.03], **CATCH)  # two points after the catch
    assert not short.converged and math.isnan(short.linf_hz) and short.l0_hz == pytest.approx(1.0)
    flat = fit_adaptation(T, np.ones(T.size), **CATCH)  # no adaptation: tau unidentified
    assert not flat.converged or flat.linf_hz == pytest.approx(1.0)


def test_tau_on_a_bound_is_flagged():
    f = np.where(T >= 10.0, 1.42, 1.0)  # a step: tau would be infinite
    fit = fit_adaptation(T, f, **CATCH)
    assert not fit.converged
    assert fit.tau_per_s == pytest.approx(50.0)
    assert fit.linf_hz == pytest.approx(1.42, abs=1e-3)


def test_fit_rejects_malformed_input():
    with pytest.raises(AnalysisError, match="equal length"):
        fit_adaptation(T, T[:-1], **CATCH)
    with pytest.raises(AnalysisError, match="l0_window_s"):
        fit_adaptation(T, _ridge(), t_catch_s=10.0, l0_window_s=(10.0, 8.0))


def test_average_repetitions_ignores_nan():
    a = _ridge(1.0)
    b = _ridge(1.0) + 0.1
    b[:100] = np.nan
    t, m = average_repetitions([(T, a), (T, b)])
    assert np.array_equal(t, T)
    assert m[:100] == pytest.approx(a[:100])
    assert m[100:] == pytest.approx(a[100:] + 0.05)
    t, m = average_repetitions([(T, a), (T, b)], min_count=2)
    assert np.all(np.isnan(m[:100]))
    t, m = average_repetitions([(T, np.full(T.size, np.nan))])
    assert np.all(np.isnan(m))


def test_average_on_a_common_grid_when_times_differ():
    t1 = np.arange(0.0, 10.0, 0.02)
    t2 = np.arange(0.01, 12.0, 0.02)
    line = lambda t: 1.0 + 0.01 * t  # noqa: E731  (a linear ridge interpolates exactly)
    t, f2d = stack_repetitions([(t1, line(t1)), (t2, line(t2))])
    assert t[0] == pytest.approx(0.0) and t[-1] == pytest.approx(t2[-1], abs=0.02)
    assert np.all(np.isnan(f2d[0][t > t1[-1]]))
    both = np.isfinite(f2d).all(axis=0)
    assert f2d[1][both] == pytest.approx(line(t[both]))
    g = t1.copy()
    gap = line(t1)
    gap[200] = np.nan
    _, f2d = stack_repetitions([(t1, gap)], grid_s=t1[::1] + 0.01)
    assert np.isnan(f2d[0][199]) and np.isnan(f2d[0][200]) and np.isfinite(f2d[0][198])
    with pytest.raises(AnalysisError):
        average_repetitions([])
    del g


def test_bootstrap_is_seeded_and_covers_the_truth():
    rng = np.random.default_rng(7)
    ridges = np.vstack([_ridge(1.5, noise=0.03, rng=rng) for _ in range(10)])
    lo1, hi1 = bootstrap_fit_ci(T, ridges, rng=np.random.default_rng(3), n_boot=400, **CATCH)
    lo2, hi2 = bootstrap_fit_ci(T, ridges, rng=np.random.default_rng(3), n_boot=400, **CATCH)
    assert (lo1, hi1) == (lo2, hi2)
    assert lo1 < 1.5 < hi1 and hi1 - lo1 < 1.0
    lo, hi = bootstrap_fit_ci(
        T, ridges, rng=np.random.default_rng(3), n_boot=400, param="linf_hz", **CATCH
    )
    assert lo < 1.42 < hi


@pytest.mark.parametrize("gap", [False, True], ids=["finite", "with-nan"])
@pytest.mark.parametrize("t_catch", [5.0, 10.0, 15.0])
def test_vectorised_bootstrap_matches_one_fit_per_resample(gap, t_catch):
    # finite ridges take the grid through the ridges' own projections (linear in the draws),
    # a NaN stretch the per-resample means; catches other than the shipped 10 s move both
    catch = {"t_catch_s": t_catch, "l0_window_s": (t_catch - 2.0, t_catch)}
    rng = np.random.default_rng(11)
    ridges = np.vstack([
        adaptation_curve(T, l0_hz=1.0, linf_hz=1.42, tau_per_s=2.0, t_catch_s=t_catch)
        + rng.normal(0, 0.05, T.size)
        for _ in range(6)
    ])  # fmt: skip
    if gap:
        ridges[2, 600:610] = np.nan  # after every catch tried here
    fits = bootstrap_fits(T, ridges, rng=np.random.default_rng(5), n_boot=30, **catch)
    idx = np.random.default_rng(5).integers(0, 6, size=(30, 6))
    for b in range(30):
        _, mean = average_repetitions([(T, ridges[i]) for i in idx[b]])
        ref = fit_adaptation(T, mean, **catch)
        assert fits.tau_per_s[b] == pytest.approx(ref.tau_per_s, rel=1e-6)
        assert fits.linf_hz[b] == pytest.approx(ref.linf_hz, abs=1e-5)
        assert fits.l0_hz[b] == pytest.approx(ref.l0_hz, abs=1e-12)
    assert list(fits.columns) == ["l0_hz", "linf_hz", "tau_per_s", "time_constant_s", "converged"]


def test_bootstrap_input_checks():
    with pytest.raises(AnalysisError, match="ridges_2d"):
        bootstrap_fits(T, np.zeros((3, 5)), rng=np.random.default_rng(0), **CATCH)
    with pytest.raises(AnalysisError, match="did you mean 'tau_per_s'"):
        bootstrap_fit_ci(
            T, np.zeros((3, T.size)), rng=np.random.default_rng(0), param="tau_pers", **CATCH
        )
    lo, hi = bootstrap_fit_ci(
        T, np.full((3, T.size), np.nan), rng=np.random.default_rng(0), **CATCH
    )
    assert math.isnan(lo) and math.isnan(hi)


def test_rows_with_and_without_gaps_fit_alike():
    """The gap-free Newton polish (sums of exp moments) and the masked one agree."""
    from motorlab.analysis.adaptation import fit_adaptation_rows

    rng = np.random.default_rng(2)
    rows = np.vstack([_ridge(tau, noise=0.04, rng=rng) for tau in (0.2, 0.9, 3.0, 12.0)])
    clean = fit_adaptation_rows(T, rows, **CATCH)
    gapped = rows.copy()
    gapped[0, 700:705] = np.nan  # one row with a gap: every row takes the masked path
    mixed = fit_adaptation_rows(T, gapped, **CATCH)
    np.testing.assert_allclose(clean.tau_per_s[1:], mixed.tau_per_s[1:], rtol=1e-9)
    np.testing.assert_allclose(clean.linf_hz[1:], mixed.linf_hz[1:], rtol=1e-12)
    np.testing.assert_allclose(clean.rmse_hz[1:], mixed.rmse_hz[1:], rtol=1e-9)
    for i in range(4):
        one = fit_adaptation(T, rows[i], **CATCH)
        assert clean.tau_per_s[i] == pytest.approx(one.tau_per_s, rel=1e-12)


def test_fit_each_row_equals_each_row_fitted_alone_to_the_bit():
    # The batch fits the catch trials of a session with fit_adaptation_each; every fit must be
    # the trial's fit alone to the bit (trials.csv and the golden study pin them).  One
    # product over many rows orders its sums otherwise: fit_adaptation_rows, the faster, moves
    # tau by up to a few 1e-12 relative on flat profiles, which is why the batch does not use it.
    from motorlab.analysis.adaptation import fit_adaptation_each

    rng = np.random.default_rng(21)
    t = np.arange(0.0, 20.0, 0.02)
    rows = []
    for tau in np.geomspace(0.05, 20.0, 40):
        truth = adaptation_curve(t, l0_hz=1.1, linf_hz=1.35, tau_per_s=tau, t_catch_s=10.0)
        rows.append(truth + 0.05 * rng.standard_normal(t.size))
    f = np.array(rows)
    f[3, 700:720] = np.nan  # a gap after the catch
    f[5, 420:460] = np.nan  # a gap in the L0 window
    f[7, :] = np.nan  # nothing tracked
    f[9, 500:] = np.nan  # nothing after the catch
    f[11] = 1.2  # flat: tau on a bound
    each = fit_adaptation_each(t, f, t_catch_s=10.0, l0_window_s=(8.0, 10.0))
    for i, row in enumerate(f):
        alone = fit_adaptation(t, row, t_catch_s=10.0, l0_window_s=(8.0, 10.0))
        assert each.row(i) == alone or _same_with_nan(each.row(i), alone), i
    assert np.isfinite(each.tau_per_s).sum() >= 35


def _same_with_nan(a, b) -> bool:
    from dataclasses import astuple

    return all(x == y or (x != x and y != y) for x, y in zip(astuple(a), astuple(b), strict=True))


def test_fit_each_row_refuses_mismatched_shapes():
    from motorlab.analysis.adaptation import fit_adaptation_each

    with pytest.raises(AnalysisError, match="f_hz: expected shape"):
        fit_adaptation_each(T, np.zeros((2, 5)), **CATCH)
