"""The state-space fits' output gain, error measure and group fit on per-participant schedules.

Reference values: every sequence is made here by the model's equations written out as a plain
loop (Smith, Ghazizadeh & Shadmehr 2006: ``x = x_f + x_s``, ``e = f - x``, ``e = 0`` on clamp
trials), not by the code under test; the fits must give back the parameters the loop was run
with.  The measured adaptation is ``g x`` (an output gain g, as a channel that shares the
hand's push with the limb reads) and the error measure ``k (f - x) + c`` on trials with an
error, plus Gaussian noise where said.

Parameters: ``SMITH`` (A_f 0.92, B_f 0.03, A_s 0.996, B_s 0.004, the set of the simulated
learner, quoted as in ``test_statespace.py``).  Designs: the phases of the shipped
spontaneous-recovery protocol (baseline 160, exposure 400, counter-exposure 20, error clamp
160, channel trials at 17 %) and variants with other phase and clamp-block lengths.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.analysis.statespace import (
    bootstrap_group_state_space,
    bootstrap_state_space,
    fit_group_state_space,
    fit_state_space,
)
from motorlab.errors import AnalysisError

SMITH = {"a_fast": 0.92, "b_fast": 0.03, "a_slow": 0.996, "b_slow": 0.004}
GAIN, SCALE, OFFSET = 0.9, 0.35, 0.01
#: (baseline, exposure, counter-exposure, error clamp) trials.
SHIPPED = (160, 400, 20, 160)
DESIGNS = {
    "shipped": SHIPPED,
    "short": (60, 300, 15, 120),
    "long-clamp": (100, 600, 30, 240),
}


def _loop(f, clamp, af, bf, as_, bs):
    """x before each trial, by the paper's equations, as plainly as possible."""
    xf = xs = 0.0
    out = []
    for n in range(len(f)):
        out.append(xf + xs)
        e = 0.0 if clamp[n] else f[n] - (xf + xs)
        xf, xs = af * xf + bf * e, as_ * xs + bs * e
    return np.array(out)


def _design(lengths, rng, probability=0.17):
    base, expo, counter, clamp_block = lengths
    f = np.r_[np.zeros(base), np.ones(expo), -np.ones(counter), np.zeros(clamp_block)]
    channel = rng.random(f.size) < probability
    channel[base + expo + counter :] = True
    return f, channel


def _participant(lengths, rng, *, noise_sd=0.0):
    """f, clamp, measured ``g x`` on channel trials, errors ``k (f - x) + c`` elsewhere."""
    f, channel = _design(lengths, rng)
    x = _loop(f, channel, *SMITH.values())
    y = np.where(channel, GAIN * x + rng.normal(0.0, noise_sd, f.size), np.nan)
    z = np.where(channel, np.nan, SCALE * (f - x) + OFFSET + rng.normal(0.0, noise_sd, f.size))
    return f, channel, y, z


def _relative_errors(fit) -> dict[str, float]:
    return {
        "gain": fit.gain / GAIN - 1,
        "tau_slow": (1 - SMITH["a_slow"]) / (1 - fit.a_slow) - 1,
        "b_slow": fit.b_slow / SMITH["b_slow"] - 1,
        "tau_fast": (1 - SMITH["a_fast"]) / (1 - fit.a_fast) - 1,
        "b_fast": fit.b_fast / SMITH["b_fast"] - 1,
    }


@pytest.mark.parametrize("lengths", DESIGNS.values(), ids=DESIGNS.keys())
def test_noise_free_gain_is_recovered_from_the_adaptation_alone(lengths):
    # Identifiable in principle: the error uses the unscaled x, so the asymptote and the
    # rates of approach and decay pin the scale (the noisy case needs the error measure).
    f, channel, y, _ = _participant(lengths, np.random.default_rng(1))
    fit = fit_state_space(f, y, clamp=channel, gain="fit")
    assert fit.gain_fitted and fit.success
    assert fit.gain == pytest.approx(GAIN, rel=1e-4)
    for name, value in SMITH.items():
        assert getattr(fit, name) == pytest.approx(value, rel=1e-4), name
    np.testing.assert_allclose(fit.curve[channel], y[channel], atol=1e-7)
    assert fit.k == 5 and fit.n_error == 0 and math.isnan(fit.error_scale)


@pytest.mark.parametrize("lengths", DESIGNS.values(), ids=DESIGNS.keys())
def test_noise_free_gain_and_error_line_are_recovered_with_the_error_measure(lengths):
    f, channel, y, z = _participant(lengths, np.random.default_rng(2))
    fit = fit_state_space(f, y, clamp=channel, gain="fit", error=z)
    assert fit.gain == pytest.approx(GAIN, rel=1e-5)
    assert fit.error_scale == pytest.approx(SCALE, rel=1e-5)
    assert fit.error_offset == pytest.approx(OFFSET, rel=1e-4)
    for name, value in SMITH.items():
        assert getattr(fit, name) == pytest.approx(value, rel=1e-5), name
    assert fit.n_error == int((~channel).sum()) and fit.k == 7
    np.testing.assert_allclose(fit.error_curve[~channel], z[~channel], atol=1e-8)


def test_the_gain_fixed_at_1_absorbs_the_gain_into_the_learning_rates():
    # What the analysis did before the gain: the slow learning rate comes out about g times
    # too small, the time constants nearly right.
    f, channel, y, _ = _participant(SHIPPED, np.random.default_rng(1))
    fixed = fit_state_space(f, y, clamp=channel)
    assert fixed.gain == 1.0 and not fixed.gain_fitted
    assert fixed.b_slow / SMITH["b_slow"] < 0.9
    assert fixed.time_constants["tau_slow_trials"] == pytest.approx(250, rel=0.02)


@pytest.mark.parametrize("lengths", [SHIPPED, DESIGNS["short"]], ids=["shipped", "short"])
def test_noisy_gain_fit_with_errors_recovers_the_parameters(lengths):
    # 4 participants with noise sd 0.03 on both measures.  Seen at writing, median
    # |relative error| on the shipped design: gain 2.4 %, tau_s 2.4 %, B_s 7 %, tau_f 3.3 %,
    # B_f 4.1 %; on the short one: 1.0 %, 2.4 %, 0.3 %, 4.8 %, 8 %.
    rng = np.random.default_rng(100)
    errors = []
    for _ in range(4):
        f, channel, y, z = _participant(lengths, rng, noise_sd=0.03)
        fit = fit_state_space(f, y, clamp=channel, gain="fit", error=z)
        assert 0 < fit.a_fast < fit.a_slow < 1 and 0 < fit.b_slow < fit.b_fast < 1
        assert fit.residual_sd == pytest.approx(0.03, rel=0.2)
        assert fit.error_residual_sd == pytest.approx(0.03, rel=0.2)
        errors.append(_relative_errors(fit))
    median = {k: float(np.median([abs(e[k]) for e in errors])) for k in errors[0]}
    assert median["gain"] < 0.05, median
    assert median["tau_slow"] < 0.12 and median["b_slow"] < 0.15, median
    assert median["tau_fast"] < 0.2 and median["b_fast"] < 0.25, median


def test_a_fixed_gain_is_the_fit_of_the_rescaled_curve():
    # g x - y = g (x - y / g): the same minimiser, the residuals scaled by g.
    f, channel, y, _ = _participant(SHIPPED, np.random.default_rng(3), noise_sd=0.03)
    fixed = fit_state_space(f, y, clamp=channel, gain=GAIN)
    rescaled = fit_state_space(f, y / GAIN, clamp=channel)
    assert fixed.params == pytest.approx(rescaled.params, rel=1e-6)
    assert fixed.gain == GAIN and not fixed.gain_fitted and fixed.k == 4
    np.testing.assert_allclose(fixed.curve, GAIN * rescaled.curve, rtol=1e-6)


def test_bootstrap_reports_the_gain_and_covers_the_truth():
    f, channel, y, z = _participant(SHIPPED, np.random.default_rng(4), noise_sd=0.03)
    boot = bootstrap_state_space(f, y, clamp=channel, gain="fit", error=z, n_boot=12, seed=5)
    assert boot.names == (
        "a_fast", "b_fast", "a_slow", "b_slow", "gain", "tau_fast_trials", "tau_slow_trials",
    )  # fmt: skip
    assert boot.estimates["gain"] == boot.fit.gain
    low, high = boot.ci["gain"]
    assert low < high and low <= boot.fit.gain <= high
    assert abs(boot.fit.gain - GAIN) < 3 * (high - low)  # within a few interval widths
    np.testing.assert_allclose(boot.samples[:, 6], 1 / (1 - boot.samples[:, 2]))
    d = boot.fit.to_dict()
    assert d["gain_fitted"] is True and len(d["error_curve"]) == f.size


def _mean(rows):
    """Mean per trial over the rows that measured it, NaN where none did."""
    counts = np.isfinite(rows).sum(axis=0)
    return np.where(counts > 0, np.nansum(rows, axis=0) / np.maximum(counts, 1), np.nan)


def _group(lengths, participants, rng):
    rows = [_participant(lengths, rng) for _ in range(participants)]
    return tuple(np.array(a) for a in zip(*rows, strict=True))


def test_group_fit_on_own_schedules_is_unbiased_where_the_common_schedule_is_not():
    # 150 noiseless participants whose channel trials (17 % of the exposure) fall on
    # different trials.  Their mean state follows the model with the error weighted by the
    # fraction not clamped on each trial, exactly in expectation: the fit on each one's own
    # schedule gives the parameters back; the old group fit, on the most common schedule
    # (every exposure trial a field trial), learns from 17 % too many errors.
    # Seen at writing: own schedules B_s +0.1 %, B_f +0.3 %; the most common one -17 %, -18 %.
    fs, cs, ys, zs = _group(SHIPPED, 150, np.random.default_rng(6))
    own = fit_group_state_space(fs, ys, clamp=cs, gain=GAIN)
    for name, value in SMITH.items():
        assert getattr(own, name) == pytest.approx(value, rel=0.01), name
    common = cs.mean(axis=0) > 0.5
    old = fit_state_space(fs[0], _mean(ys), clamp=common, gain=GAIN)
    assert old.b_slow / SMITH["b_slow"] < 0.9 and old.b_fast / SMITH["b_fast"] < 0.9
    # With the errors, the gain too.
    joint = fit_group_state_space(fs, ys, clamp=cs, gain="fit", error=zs)
    assert joint.gain == pytest.approx(GAIN, rel=0.005)
    assert joint.b_slow == pytest.approx(SMITH["b_slow"], rel=0.01)


def test_group_fit_with_one_schedule_is_the_fit_of_the_mean_curve():
    rng = np.random.default_rng(7)
    f, channel = _design(DESIGNS["short"], rng)
    x = _loop(f, channel, *SMITH.values())
    ys = np.where(channel, GAIN * x + rng.normal(0, 0.05, (5, f.size)), np.nan)
    shared = fit_group_state_space(f, ys, clamp=channel)
    each = fit_group_state_space(np.tile(f, (5, 1)), ys, clamp=np.tile(channel, (5, 1)))
    direct = fit_state_space(f, _mean(ys), clamp=channel)
    assert shared.params == pytest.approx(direct.params, rel=1e-9)
    assert each.params == pytest.approx(direct.params, rel=1e-9)
    boot = bootstrap_group_state_space(
        np.tile(f, (5, 1)), ys, clamp=np.tile(channel, (5, 1)), n_boot=4, seed=1
    )
    assert boot.fit.params == pytest.approx(direct.params, rel=1e-9)


def test_gain_and_error_arguments_are_checked():
    f, channel, y, z = _participant(DESIGNS["short"], np.random.default_rng(8))
    with pytest.raises(AnalysisError, match=r"gain: expected None .* found 'fitted'.*'fit'"):
        fit_state_space(f, y, clamp=channel, gain="fitted")
    for bad in (0.0, -1.0, math.inf, True):
        with pytest.raises(AnalysisError, match="gain: expected"):
            fit_state_space(f, y, clamp=channel, gain=bad)
    with pytest.raises(AnalysisError, match=r"error: expected \d+ trials"):
        fit_state_space(f, y, clamp=channel, error=z[:-1])
    few = np.full(f.size, np.nan)
    few[np.flatnonzero(~channel)[0]] = 0.1
    with pytest.raises(AnalysisError, match="error: 1 error value"):
        fit_state_space(f, y, clamp=channel, gain="fit", error=few)
    # Errors only on clamped trials: no error measure at all.
    on_clamps = np.where(channel, 0.1, np.nan)
    assert fit_state_space(f, y, clamp=channel, error=on_clamps).n_error == 0
    four = np.full(f.size, np.nan)
    four[np.flatnonzero(channel)[:4]] = 0.1
    with pytest.raises(AnalysisError, match=r"4 measured .* 5 parameters .* with a fitted gain"):
        fit_state_space(f, four, clamp=channel, gain="fit")
    with pytest.raises(AnalysisError, match="perturbation: expected shape"):
        fit_group_state_space(np.zeros((3, f.size)), np.tile(y, (2, 1)), clamp=channel)
    with pytest.raises(AnalysisError, match="clamp: expected shape"):
        fit_group_state_space(f, np.tile(y, (2, 1)), clamp=np.tile(channel, (3, 1)))
    with pytest.raises(AnalysisError, match="error: expected shape"):
        fit_group_state_space(f, np.tile(y, (2, 1)), clamp=channel, error=z)
