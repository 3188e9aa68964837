"""Accuracy of the batch against a simulated study's known truth, for three catch timings.

The study: 4 phenomenological participants on seating S1 with the median tau of the five
catch systems set to 0.3, 0.7, 1.5, 2.5 and 4 /s (the range docs/task.md §5 discusses) and the
model's default spreads, jitter and amplitude noise; 3 catch blocks. Targets: the accuracy requirements
: the better estimator's median relative tau error <= 10 %, median |Linf error|
<= 0.01 Hz, against the mean of each cell's true per-trial values (truth.csv). The larger
table in docs/analysis.md comes from benchmarks/analysis_accuracy.py; df (4, 24) for seven
participants of the shipped protocol is checked by benchmarks/analysis.py (a full study).

Every test runs on the shipped protocol (catch at 10 s of 20 s trials) and on two variants of
it, the catch at 5 s of 12 s trials and at 15 s of 25 s trials: the analysis takes the catch
time and the L0 window [switch - 2 s, switch) from the protocol and records them in
analysis.json, and the targets are the same.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from _protocols import TIMINGS, timed_protocol

from motorlab.analysis.batch import AnalysisOptions, analyze_study
from motorlab.analysis.validation import accuracy_vs_truth, bias_table

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
TAUS_PER_S = {
    "G lowest": 0.3,
    "G lower": 0.7,
    "high nominal": 1.5,
    "G higher": 2.5,
    "G highest": 4.0,
}


@pytest.fixture(scope="module", params=TIMINGS, ids=lambda p: f"catch{p[0]}of{p[1]}")
def analysed(request, tmp_path_factory):
    from motorlab.devices.phenomenological import PhenomenologicalParams
    from motorlab.session.simulate import simulate_study

    switch, duration = request.param
    folder = tmp_path_factory.mktemp("accuracy")
    protocol = timed_protocol(folder, switch, duration)
    out = folder / "study"
    params = PhenomenologicalParams(tau_by_label=TAUS_PER_S)
    simulate_study(
        protocol, out, participants=4, seatings=["S1"], blocks=3, seed=7, params=params, jobs=2
    )
    res = analyze_study(out, options=AnalysisOptions(bootstrap=0), jobs=2)
    return request.param, out, res


@pytest.fixture(scope="module")
def accuracy(analysed):
    _, out, res = analysed
    return accuracy_vs_truth(res.fits, pd.read_csv(out / "truth.csv"), res.trials)


def test_l0_window_follows_the_catch_and_is_recorded(analysed):
    (switch, duration), _, res = analysed
    s1 = res.info["settings"]["S1"]
    assert s1["switch_time_s"] == switch and s1["catch_duration_s"] == duration
    assert s1["l0_window_s"] == [switch - 2, switch]


def test_mauchly_is_left_empty_with_four_participants_and_five_levels(analysed):
    # n = 4 <= k - 1 = 4: Mauchly's test is undefined (the contrasts' covariance is singular,
    # W would be 0 whatever the data); the Greenhouse-Geisser correction is still given.
    _, _, res = analysed
    rm = res.anova[res.anova["method"] == "rm_anova"]
    assert len(rm) == 6 and (rm["n_participants"] == 4).all()
    for col in ("sphericity_W", "sphericity_chi2", "sphericity_p"):
        assert rm[col].isna().all(), col
    assert rm["eps_gg"].between(0.25, 1.0).all() and rm["p_gg"].notna().all()


def test_truth_covers_the_tau_range(accuracy):
    assert len(accuracy) == 4 * 5 * 2
    assert accuracy["tau_true_per_s"].min() < 0.5 and accuracy["tau_true_per_s"].max() > 3.5


def test_hilbert_meets_the_targets(accuracy):
    h = accuracy[accuracy["estimator"] == "hilbert"]
    assert h["converged"].all()
    assert h["tau_rel_err"].abs().median() <= 0.10
    assert h["linf_err_hz"].abs().median() <= 0.01


def test_spectrogram_underestimates_fast_adaptation(accuracy):
    table = bias_table(accuracy).set_index(["estimator", "tau_bin"])
    spec = table.loc["spectrogram"]
    # docs/task.md §5: the 2.58 s window smears the catch, more so the faster the adaptation.
    assert spec["tau_rel_err_median"].iloc[-1] < -0.25
    assert spec["tau_rel_err_median"].iloc[-1] < spec["tau_rel_err_median"].iloc[0]
    s = accuracy[accuracy["estimator"] == "spectrogram"]
    h = accuracy[accuracy["estimator"] == "hilbert"]
    assert s["tau_rel_err"].abs().median() > h["tau_rel_err"].abs().median()
    assert s["l0_err_hz"].median() > 0  # L0 pulled towards the catch frequency
