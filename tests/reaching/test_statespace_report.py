"""The reaching analysis's EM tables and the report's state-noise section.

References: the tables' numbers are the analysis functions called directly on the same
schedules (:func:`motorlab.analysis.statespace.fit_state_space` and
``fit_group_state_space`` with ``method="em"``,
:func:`motorlab.analysis.statespace_checks.compare_state_space_models` and
``compare_group_state_space_models``); the learners are Smith et al. (2006)'s two-state
equations as a plain loop with Gaussian state and measurement noise, so nothing here is
computed by the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from motorlab.analysis.statespace import fit_group_state_space, fit_state_space
from motorlab.analysis.statespace_checks import (
    compare_group_state_space_models,
    compare_state_space_models,
)
from motorlab.tasks.reaching.statespace_tables import (
    FITS_EM_COLUMNS,
    SELECTION_COLUMNS,
    STATES_EM_COLUMNS,
    EMSettings,
    participant_statespace,
    study_statespace,
    wide_curves,
)
from motorlab.tasks.reaching.study import participant_fits

SMITH = (0.92, 0.03, 0.996, 0.004)


def _trials(participant, seed, *, lengths=(20, 120, 10, 40), state_sd=0.01, gain=0.9):
    """Rows of trials.csv for one curl-protocol learner: channel trials (20 % of the baseline
    and exposure, every clamp-phase trial) measure ``gain x`` plus noise, the other trials'
    initial direction error is ``atan(0.35 (f - x))`` plus noise."""
    rng = np.random.default_rng(seed)
    base, expo, counter, clamp_n = lengths
    f = np.r_[np.zeros(base), np.ones(expo), -np.ones(counter), np.zeros(clamp_n)]
    phase = np.repeat(["baseline", "adaptation", "de-adaptation", "error-clamp"], lengths)
    channel = rng.random(f.size) < 0.2
    channel[base + expo + counter :] = True
    channel[base + expo : base + expo + counter] = False
    af, bf, as_, bs = SMITH
    xf = xs = 0.0
    x = []
    for n in range(f.size):
        x.append(xf + xs)
        e = 0.0 if channel[n] else f[n] - (xf + xs)
        xf = af * xf + bf * e + rng.normal(0, state_sd)
        xs = as_ * xs + bs * e + rng.normal(0, state_sd)
    x = np.array(x)
    y = gain * x + rng.normal(0, 0.05, f.size)
    err = 0.35 * (f - x) + rng.normal(0, 0.02, f.size)
    return pd.DataFrame({
        "participant": participant, "run": np.arange(1, f.size + 1), "phase": phase,
        "phase_kind": np.repeat(["baseline", "exposure", "counter_exposure", "error_clamp"],
                                lengths),
        "catch": np.where(channel & (phase != "error-clamp"), "channel", None),
        "perturbation": np.where(channel, 0.0, f), "clamped": channel,
        "initial_direction_error_deg": np.degrees(np.arctan(err)),
        "adaptation": np.where(channel, y, np.nan),
    })  # fmt: skip


def _curve(trials):
    _, curve, problems = participant_fits(trials, n_boot=1, gain="fit")
    assert problems == []
    return curve


@pytest.fixture(scope="module")
def three():
    return {p: _curve(_trials(p, i)) for i, p in enumerate(("P01", "P02", "P03"))}


def _inputs(curve):
    from motorlab.tasks.reaching.study import _error_and_gain

    error, gain = _error_and_gain(curve["error"].to_numpy(float), "fit")
    return (curve["perturbation"].to_numpy(float), curve["measured"].to_numpy(float),
            curve["clamped"].to_numpy(bool), error, gain)  # fmt: skip


def test_participant_tables_are_the_em_fits_and_comparisons_on_the_same_schedule(three):
    curve = three["P01"]
    out = participant_statespace(curve, EMSettings(gain="fit"))
    assert out.problems == []
    f, y, c, error, gain = _inputs(curve)
    assert gain == "fit" and np.isfinite(error).any()
    frames = study_statespace([out], None, EMSettings())[0]
    fits, states = frames["fits_em"], frames["states_em"]
    assert tuple(fits.columns) == FITS_EM_COLUMNS and tuple(states.columns) == STATES_EM_COLUMNS
    for model in ("two-state", "one-state"):
        direct = fit_state_space(f, y, clamp=c, gain=gain, error=error, model=model, method="em")
        row = fits[fits["model"] == model].iloc[0]
        for name, value in {**direct.params, **direct.time_constants, **direct.noise}.items():
            assert row[name] == pytest.approx(value, rel=1e-12, abs=1e-15), (model, name)
        for name in ("gain", "log_likelihood", "aic", "bic", "n", "n_error", "iterations"):
            assert row[name] == pytest.approx(getattr(direct, name), rel=1e-12), (model, name)
        st = states[states["model"] == model]
        np.testing.assert_array_equal(st["run"], curve["run"])
        np.testing.assert_allclose(st["smoothed"], direct.smoothed_curve, rtol=1e-12)
        np.testing.assert_allclose(st["smoothed_sd"], direct.smoothed_curve_sd, rtol=1e-12)
        if model == "two-state":
            np.testing.assert_allclose(st["fast"], direct.states[:, 0], rtol=1e-12)
            np.testing.assert_allclose(st["slow_sd"] ** 2, direct.state_var[:, 1], rtol=1e-10)
        else:
            assert st["fast"].isna().all() and st["slow"].isna().all()
    sel = frames["model_selection"]
    assert tuple(sel.columns) == SELECTION_COLUMNS
    for method in ("lsq", "em"):
        direct = compare_state_space_models(f, y, clamp=c, gain=gain, error=error,
                                            method=method, n_blocks=0).table  # fmt: skip
        mine = sel[sel["method"] == method].reset_index(drop=True)
        assert (mine["participant"] == "P01").all()
        pd.testing.assert_frame_equal(mine.drop(columns="participant"),
                                      direct.drop(columns="participant"))  # fmt: skip


def test_group_rows_are_the_group_fit_and_the_group_comparison(three):
    curves = pd.concat(three.values(), ignore_index=True)
    settings = EMSettings(gain="fit", cv_blocks=2)
    parts = [participant_statespace(c, settings) for c in three.values()]
    frames, problems = study_statespace(parts, curves, settings)
    assert problems == []
    people, runs, fs, ys, cs, errs = wide_curves(curves)
    assert people == ["P01", "P02", "P03"] and len(runs) == 190
    fits = frames["fits_em"]
    for model in ("two-state", "one-state"):
        direct = fit_group_state_space(fs, ys, clamp=cs, gain="fit", error=errs, model=model,
                                       method="em")  # fmt: skip
        row = fits[(fits["participant"] == "group") & (fits["model"] == model)].iloc[0]
        for name, value in {**direct.params, **direct.noise}.items():
            assert row[name] == pytest.approx(value, rel=1e-12, abs=1e-15), (model, name)
        assert row["bic"] == pytest.approx(direct.bic, rel=1e-12)
    sel = frames["model_selection"]
    for method in ("lsq", "em"):
        direct = compare_group_state_space_models(fs, ys, participants=people, clamp=cs,
                                                  gain="fit", error=errs, method=method,
                                                  n_blocks=2)  # fmt: skip
        mine = sel[sel["method"] == method]
        # Every participant's rows (made in their own worker) and the group's, as the one
        # call over the study gives them.
        merged = mine.merge(direct, on=["participant", "model"], suffixes=("", "_ref"))
        assert len(merged) == len(direct) == 8
        for col in ("log_likelihood", "bic", "cv_log_likelihood"):
            np.testing.assert_allclose(merged[col], merged[f"{col}_ref"], rtol=1e-9, err_msg=col)
        assert (merged["best_bic"] == merged["best_bic_ref"]).all()
        assert merged["cv_log_likelihood"].notna().all()


@pytest.mark.parametrize(
    "spoil",
    [
        pytest.param(lambda y: np.full_like(y, np.nan), id="all-NaN"),
        pytest.param(lambda y: np.where(np.arange(y.size) == np.flatnonzero(np.isfinite(y))[0],
                                        y, np.nan), id="one measured trial"),  # fmt: skip
    ],
)
def test_a_participant_em_cannot_fit_is_a_problem_row_and_the_rest_is_made(three, spoil):
    bad = three["P02"].copy()
    bad["measured"] = spoil(bad["measured"].to_numpy(float))
    bad["error"] = np.nan
    settings = EMSettings(gain="fit")
    parts = [participant_statespace(c, settings) for c in (three["P01"], bad, three["P03"])]
    curves = pd.concat([three["P01"], bad, three["P03"]], ignore_index=True)
    frames, problems = study_statespace(parts, curves, settings)
    assert problems and all("P02" in p or "group" in p for p in problems), problems
    assert any(p.startswith("model comparison (em) of P02 not made:") for p in problems)
    fits = frames["fits_em"]
    assert "P02" not in set(fits["participant"])
    assert {"P01", "P03"} <= set(fits["participant"])
    assert not (frames["model_selection"]["participant"] == "P02").any()


def test_options_out_of_range_are_refused_in_one_line():
    from motorlab.errors import AnalysisError
    from motorlab.tasks.reaching.batch import ReachingOptions

    for bad, name in (({"cv_blocks": 1}, "cv_blocks"), ({"cv_blocks": -3}, "cv_blocks"),
                      ({"lrt_boot": -1}, "lrt_boot"), ({"lrt_boot": True}, "lrt_boot"),
                      ({"cv_blocks": 2.5}, "cv_blocks")):  # fmt: skip
        with pytest.raises(AnalysisError, match=f"^{name}: expected") as info:
            ReachingOptions(**bad)
        assert "\n" not in str(info.value)
    assert ReachingOptions(cv_blocks=3, lrt_boot=5).cv_blocks == 3
    assert math.isfinite(ReachingOptions().lrt_boot)
