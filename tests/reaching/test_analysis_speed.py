"""The reaching analysis's cheaper paths give the numbers of the paths they replace.

References: the group's EM fits are :func:`motorlab.analysis.statespace.fit_group_state_space`
called directly on the same curves.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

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
