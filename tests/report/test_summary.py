"""The findings summary, checked against the analysis tables it reads (not a fixed text)."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from motorlab.tasks.resonance.report_summary import omnibus_p, summarize_findings

ALPHA, JND = 0.05, 0.04
NAMES = {"tau_per_s": "Tau", "linf_hz": "Linf", "power_w": "Mechanical power"}


@pytest.fixture(scope="module")
def tables(results_dir):
    return {n: pd.read_csv(results_dir / f"{n}.csv") for n in ("anova", "pairwise", "fits")}


def _texts(tables):
    found = summarize_findings(
        tables["anova"], tables["pairwise"], tables["fits"], alpha=ALPHA, jnd=JND
    )
    return {f.seating: " ".join(f.sentences()) for f in found}, found


def test_summary_names_every_significant_effect_and_pair_of_every_seating(tables):
    texts, _ = _texts(tables)
    anova, pairwise = tables["anova"], tables["pairwise"]
    assert set(texts) == set(anova["seating"])
    n_sig = 0
    for row in anova.itertuples():
        text = texts[row.seating]
        # The p-value the summary must use, read off the row: Greenhouse-Geisser unless
        # Mauchly's test keeps sphericity.
        p = row.p_unc if row.sphericity_p >= ALPHA else row.p_gg
        name = NAMES[row.metric]
        if p < ALPHA:
            n_sig += 1
            assert f"{name} differs" in text, (row, text)
            assert f"F({row.df1:.0f}, {row.df2:.0f}) = {row.F:.2f}" in text, (row, text)
            assert f"partial eta² = {row.np2:.2f}" in text
        else:
            assert f"{name} does not differ" in text or f"not with {row.estimator}" in text
    n_pairs = 0
    for row in pairwise.itertuples():
        if row.p_bonf < ALPHA:
            n_pairs += 1
            assert f"{row.a} vs {row.b}" in texts[row.seating]
            assert f"g = {row.hedges_g:.2f}" in texts[row.seating]
    # the fake results have both kinds (conftest: tau falls steeply with the S1 level)
    assert n_sig >= 2 and n_pairs >= 1


def test_steady_state_counts_come_from_fits(tables):
    _, found = _texts(tables)
    fits = tables["fits"]
    for seating in found:
        for s in seating.steady:
            sub = fits[(fits.seating == seating.seating) & (fits.estimator == s.estimator)]
            assert s.fits == len(sub) and s.within == int(sub["within_jnd"].sum())
            worst = sub.groupby("system")["ss_error_hz"].mean()
            assert s.worst_error_hz == pytest.approx(worst[worst.abs().idxmax()])
        assert f"{JND * 100:g} % JND" in " ".join(seating.sentences())


def test_p_value_rule_and_the_mixed_model():
    row = pd.DataFrame(
        [
            {"method": "rm_anova", "p_unc": 0.01, "p_gg": 0.08, "sphericity_p": 0.5},
            {"method": "rm_anova", "p_unc": 0.01, "p_gg": 0.08, "sphericity_p": 0.01},
            {"method": "rm_anova", "p_unc": 0.01, "p_gg": 0.08, "sphericity_p": math.nan},
            {"method": "mixedlm_lr", "p_unc": 0.02, "p_gg": math.nan, "sphericity_p": math.nan},
        ]
    )
    got = [omnibus_p(r, alpha=ALPHA) for r in row.itertuples()]
    assert got == [
        (0.01, "none"),
        (0.08, "Greenhouse-Geisser"),
        (0.08, "Greenhouse-Geisser"),
        (0.02, "likelihood ratio"),
    ]
    anova = pd.DataFrame(
        [{"seating": "S9", "metric": "tau_per_s", "estimator": "hilbert", "method": "mixedlm_lr",
          "F": math.nan, "chi2": 12.5, "df1": 4, "df2": math.nan, "p_unc": 0.014,
          "p_gg": math.nan, "sphericity_p": math.nan, "np2": math.nan}]
    )  # fmt: skip
    (finding,) = summarize_findings(
        anova, anova.iloc[0:0].assign(a=[], b=[], p_bonf=[], hedges_g=[]), pd.DataFrame(
            columns=["seating", "system", "participant", "estimator"]),
        alpha=ALPHA, jnd=JND, seatings=["S9"],
    )  # fmt: skip
    text = " ".join(finding.sentences())
    assert "chi²(4) = 12.50, p = 0.014 (likelihood ratio)" in text
