"""What the design cannot pin: pinned.csv and the report's grey cells.

References: the exposure is counted here from the schedule the test builds (trials with a
non-zero perturbation that are not channel trials); the slow time constants come from
:func:`motorlab.analysis.statespace.fit_state_space` called directly on the same curve; the
simulated refits are :func:`motorlab.analysis.statespace_checks.diagnose_state_space_fit`
called directly with the same generator.  The learners are Smith et al. (2006)'s two-state
equations as a plain loop with Gaussian measurement noise.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from motorlab.analysis.statespace import fit_state_space
from motorlab.analysis.statespace_checks import design_reason, diagnose_state_space_fit
from motorlab.errors import AnalysisError
from motorlab.tasks.reaching.statespace_pinned import (
    PINNED_COLUMNS,
    check_diagnose,
    participant_diagnosis,
    pinned_table,
)
from motorlab.tasks.reaching.statespace_tables import EMSettings, participant_statespace
from motorlab.tasks.reaching.study import participant_fits

SMITH = (0.92, 0.03, 0.996, 0.004)  # slow time constant 250 trials


def _trials(participant, seed, exposure):
    """trials.csv rows of one learner: 20 baseline trials, ``exposure`` curl trials, 30 clamp
    trials; every fifth baseline/exposure trial and every clamp trial is a channel trial."""
    rng = np.random.default_rng(seed)
    lengths = (20, exposure, 30)
    f = np.r_[np.zeros(20), np.ones(exposure), np.zeros(30)]
    phase = np.repeat(["baseline", "adaptation", "error-clamp"], lengths)
    channel = np.arange(f.size) % 5 == 4
    channel[20 + exposure :] = True
    af, bf, as_, bs = SMITH
    xf = xs = 0.0
    x = []
    for n in range(f.size):
        x.append(xf + xs)
        e = 0.0 if channel[n] else f[n] - (xf + xs)
        xf, xs = af * xf + bf * e, as_ * xs + bs * e
    x = np.array(x)
    y = x + rng.normal(0, 0.03, f.size)
    err = 0.35 * (f - x) + rng.normal(0, 0.02, f.size)
    return pd.DataFrame(
        {
            "participant": participant,
            "run": np.arange(1, f.size + 1),
            "phase": phase,
            "phase_kind": np.repeat(["baseline", "exposure", "error_clamp"], lengths),
            "catch": np.where(channel & (phase != "error-clamp"), "channel", None),
            "perturbation": np.where(channel, 0.0, f),
            "clamped": channel,
            "initial_direction_error_deg": np.degrees(np.arctan(err)),
            "adaptation": np.where(channel, y, np.nan),
        }
    )


def _exposure(exposure: int) -> int:
    """Trials with an error of :func:`_trials`' schedule, counted from its definition."""
    return sum(1 for n in range(20, 20 + exposure) if n % 5 != 4)


@functools.cache
def _fit_once(participant, seed, exposure):
    rows, curve, problems = participant_fits(
        _trials(participant, seed, exposure), n_boot=1, gain="fit"
    )
    assert problems == []
    return pd.DataFrame(rows), curve


def _fitted(participant, seed, exposure):
    """(fits, curve) of :func:`participant_fits` on one learner, fitted once per test process
    (the same learners serve several tests); each caller gets its own copies."""
    fits, curve = _fit_once(participant, seed, exposure)
    return fits.copy(), curve.copy()


@pytest.mark.parametrize(
    "parameter, exposure, tau, has_error, flagged",
    [
        ("b_slow", 50, 140.0, True, True),
        ("b_slow", 140, 140.0, True, False),  # as long as the time constant: pinned
        ("b_fast", 50, 140.0, True, False),
        ("gain", 50, 140.0, False, True),  # a gain without an error measure
        ("gain", 50, 140.0, True, False),
        ("b_slow", 50, float("nan"), True, False),  # no time constant, no rule
    ],
)
def test_the_design_rule_flags_b_slow_and_a_gain_without_error_on_a_short_exposure(
    parameter, exposure, tau, has_error, flagged
):
    reason = design_reason(parameter, exposure, tau, has_error)
    assert bool(reason) is flagged
    if flagged:
        assert f"({exposure} trials with an error)" in reason and f"({tau:.0f} trials)" in reason


def test_pinned_csv_flags_b_slow_of_the_short_exposure_and_not_of_the_long_one():
    short_fits, short = _fitted("P01", 1, 60)
    long_fits, long = _fitted("P02", 2, 500)
    fits = pd.concat([short_fits, long_fits], ignore_index=True)
    curves = pd.concat([short, long], ignore_index=True)
    table = pinned_table(fits, None, curves, EMSettings(gain="fit"), [], problems := [])
    assert tuple(table.columns) == PINNED_COLUMNS and problems == []
    assert set(table["source"]) == {"design"} and set(table["method"]) == {"lsq"}
    for who, exposure, curve in (("P01", 60, short), ("P02", 500, long)):
        from motorlab.tasks.reaching.study import _error_and_gain

        error, gain = _error_and_gain(curve["error"].to_numpy(float), "fit")
        fit = fit_state_space(
            curve["perturbation"].to_numpy(float),
            curve["measured"].to_numpy(float),
            clamp=curve["clamped"].to_numpy(bool),
            gain=gain,
            error=error,
        )
        tau = fit.time_constants["tau_slow_trials"]
        row = table[
            (table["participant"] == who)
            & (table["model"] == "two-state")
            & (table["parameter"] == "b_slow")
        ].iloc[0]
        assert row["estimate"] == pytest.approx(fit.params["b_slow"], rel=1e-6)
        assert bool(row["pinned"]) is not (_exposure(exposure) < tau), (who, tau)
        # the gain is fitted with the direction errors: the rule leaves it pinned
        gain_row = table[(table["participant"] == who) & (table["parameter"] == "gain")]
        assert gain_row["pinned"].all() and len(gain_row) == 2
    flagged = table[~table["pinned"].astype(bool)]
    assert set(flagged["participant"]) == {"P01"} and set(flagged["parameter"]) == {"b_slow"}
    assert f"({_exposure(60)} trials with an error)" in flagged["reason"].iloc[0]


def test_the_simulated_refits_are_the_diagnosis_of_each_fit_with_the_same_generator():
    fits, curve = _fitted("P01", 1, 60)
    settings = EMSettings(gain="fit", diagnose=3, seed=4)
    problems: list[str] = []
    rows = pd.DataFrame(participant_diagnosis(curve, settings, problems))
    assert problems == []
    assert set(zip(rows["model"], rows["method"], strict=True)) == {
        (m, k) for m in ("two-state", "one-state") for k in ("lsq", "em")
    }
    from motorlab.tasks.reaching.statespace_pinned import _rng
    from motorlab.tasks.reaching.study import _error_and_gain

    error, gain = _error_and_gain(curve["error"].to_numpy(float), "fit")
    rng = _rng(4, "P01")
    for model in ("two-state", "one-state"):
        for method in ("lsq", "em"):
            ref = diagnose_state_space_fit(
                curve["perturbation"].to_numpy(float),
                curve["measured"].to_numpy(float),
                model=model,
                clamp=curve["clamped"].to_numpy(bool),
                gain=gain,
                error=error,
                method=method,
                n_sim=3,
                seed=rng,
            )
            got = rows[(rows["model"] == model) & (rows["method"] == method)]
            assert list(got["parameter"]) == list(ref["parameter"])
            np.testing.assert_allclose(got["low"], ref["low"], rtol=1e-9)
            assert list(got["pinned"]) == list(ref["pinned"])
            assert (got["source"] == "simulation").all() and (got["n_sim"] == 3).all()
    # the simulated rows replace the design rule's for those fits
    table = pinned_table(fits, None, curve, settings, rows.to_dict("records"), [])
    assert set(table["source"]) == {"simulation"}


def test_a_diagnosis_that_cannot_be_made_is_a_problem_and_the_design_rule_stays():
    fits, curve = _fitted("P01", 1, 60)
    curve = curve.assign(measured=np.nan)  # nothing measured: no fit, no refit
    problems: list[str] = []
    rows = participant_diagnosis(curve, EMSettings(diagnose=2), problems)
    assert rows == [] and len(problems) == 4
    assert all(p.startswith("diagnosis (") and "of P01 not made" in p for p in problems)
    table = pinned_table(fits, None, curve, EMSettings(diagnose=2), rows, [])
    assert set(table["source"]) == {"design"}


@pytest.mark.parametrize("value", [1, -2, 2.5, True, "3"])
def test_a_bad_number_of_refits_is_refused_in_one_line(value):
    from motorlab.tasks.reaching.batch import ReachingOptions

    with pytest.raises(AnalysisError, match=r"^diagnose: expected 0 .* found") as info:
        ReachingOptions(diagnose=value)
    assert "\n" not in str(info.value)
    check_diagnose(0)
    assert ReachingOptions(diagnose=2).diagnose == 2


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """A results folder of two learners (short and long exposure), EM fits included."""
    from _reaching import write_results

    out = tmp_path_factory.mktemp("pinned") / "out"
    out.mkdir()
    fits, curves, parts = [], [], []
    for who, seed, exposure in (("P01", 1, 60), ("P02", 2, 500)):
        f, c = _fitted(who, seed, exposure)
        fits.append(f)
        curves.append(c)
        parts.append(participant_statespace(c, EMSettings(gain="fit")))
    from motorlab.tasks.reaching.statespace_tables import study_statespace

    fits = pd.concat(fits, ignore_index=True)
    curves = pd.concat(curves, ignore_index=True)
    frames, problems = study_statespace(parts, curves, EMSettings(gain="fit"), fits)
    tables = {
        "fits": fits,
        "curves": curves,
        "problems": pd.DataFrame({"file": "", "problem": problems}),
        **frames,
    }
    return write_results(out, tables, ["P01", "P02"])


def _tables(folder):
    from motorlab.report.document import Builder, Paragraph, Table
    from motorlab.tasks.reaching.report import _fits, load_reaching_results
    from motorlab.tasks.reaching.report_statespace import statespace_section

    b = Builder()
    data = load_reaching_results(folder)
    _fits(b, data)
    statespace_section(b, data)
    notes = [x.text for x in b.blocks if isinstance(x, Paragraph) and x.style == "note"]
    return b, [x for x in b.blocks if isinstance(x, Table)], notes


def test_the_report_greys_the_unpinned_values_and_says_why(results):
    from motorlab.report.document import Muted
    from motorlab.report.html import render_html

    folder = results
    pinned = pd.read_csv(folder / "pinned.csv", dtype={"participant": str})
    flagged = pinned[~pinned["pinned"]]
    # the group's EM fit runs on the runs both have: the short learner's 60 exposure trials
    # (no least-squares group fit in this folder)
    assert set(zip(flagged["participant"], flagged["method"], strict=True)) == {
        ("P01", "lsq"),
        ("P01", "em"),
        ("group", "em"),
    }
    assert set(flagged["parameter"]) == {"b_slow"}
    b, tables, notes = _tables(folder)
    lsq, side_two = tables[0], tables[2]
    b_slow = lsq.columns.index("B slow")
    muted = {(r[0], c) for r in lsq.rows for c, v in enumerate(r) if isinstance(v, Muted)}
    assert muted == {("P01", b_slow)}
    row = next(r for r in lsq.rows if r[0] == "P01")
    assert row[b_slow].endswith(" †")
    side = side_two.columns.index("B slow")
    muted = {(r[0], r[1]) for r in side_two.rows if isinstance(r[side], Muted)}
    assert muted == {("P01", "least squares"), ("P01", "EM"), ("group", "EM")}
    assert sum(isinstance(v, Muted) for r in side_two.rows for v in r) == 3
    assert not any(isinstance(v, Muted) for t in tables[3:] for r in t.rows for v in r)
    said = [n for n in notes if n.startswith("† Grey")]
    assert len(said) == 2 and all("P01: B slow" in n and "shorter than the slow" in n for n in said)
    assert "group: B slow (EM)" in said[1]
    html = render_html(b.report("t", "s", "now"))
    assert html.count('class="num muted"') == 4


def test_a_folder_without_pinned_csv_marks_nothing_and_says_so(results, tmp_path):
    import shutil

    from motorlab.report.document import Muted

    folder = Path(shutil.copytree(results, tmp_path / "old"))
    (folder / "pinned.csv").unlink()  # a folder written before pinned.csv
    _, tables, notes = _tables(folder)
    assert not any(isinstance(v, Muted) for t in tables for r in t.rows for v in r)
    assert sum("pinned.csv is missing" in n for n in notes) == 1


def test_the_pdf_draws_the_grey_cells(tmp_path):
    from motorlab.report.document import Muted
    from motorlab.report.pdf import _cell_text

    assert _cell_text(Muted("0.5 <†>")) == '<font color="#8a8f96">0.5 &lt;†&gt;</font>'
    assert _cell_text("0.5 <x>") == "0.5 &lt;x&gt;"


def test_analyze_diagnose_writes_the_simulated_refits_and_the_report_greys_them(curl_analysis):
    # The shared analysis of tests/reaching/conftest.py: ``--bootstrap 2 --diagnose 2`` (and
    # ``--lrt-boot 1``, whose tables test_statespace_report.py reads), by main() in this
    # process, and its report.
    out = curl_analysis.out
    pinned = pd.read_csv(out / "pinned.csv", dtype={"participant": str})
    assert tuple(pinned.columns) == PINNED_COLUMNS
    made = pinned.groupby(["participant", "method"])["source"].agg(set)
    # every participant's and the group's fits, both methods, by simulated refits
    assert set(made.index) == {(p, m) for p in ("P01", "P02", "group") for m in ("lsq", "em")}
    assert all(s == {"simulation"} for s in made) and (pinned["n_sim"] == 2).all()
    assert json.loads((out / "analysis.json").read_text())["options"]["diagnose"] == 2
    html = curl_analysis.report.read_text()
    n_flagged = int((~pinned["pinned"].astype(bool)).sum())
    assert n_flagged and 'class="num muted"' in html and "† Grey" in html


def test_analyze_refuses_a_bad_diagnose_in_one_line(curl_analysis, tmp_path, capsys):
    # main() in this process: the refusal of a bad comparison option runs as a real process
    # in test_statespace_report.py, the same path of the command.
    from _cli import motorlab_in_process, one_line_error

    args = ("analyze", curl_analysis.study, "--out", tmp_path / "x", "--diagnose", "1")
    line = one_line_error(motorlab_in_process(*args, capsys=capsys))
    assert "--diagnose" in line and not (tmp_path / "x").exists()
