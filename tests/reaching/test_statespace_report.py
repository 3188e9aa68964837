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
from pathlib import Path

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
    return pd.DataFrame(
        {
            "participant": participant,
            "run": np.arange(1, f.size + 1),
            "phase": phase,
            "phase_kind": np.repeat(
                ["baseline", "exposure", "counter_exposure", "error_clamp"], lengths
            ),
            "catch": np.where(channel & (phase != "error-clamp"), "channel", None),
            "perturbation": np.where(channel, 0.0, f),
            "clamped": channel,
            "initial_direction_error_deg": np.degrees(np.arctan(err)),
            "adaptation": np.where(channel, y, np.nan),
        }
    )


@pytest.fixture(scope="module")
def fitted():
    """Each learner's least-squares rows and curve (:func:`participant_fits`, one resample),
    made once for the tests and the results folders."""
    out = {}
    for i, p in enumerate(("P01", "P02", "P03")):
        rows, curve, problems = participant_fits(_trials(p, i), n_boot=1, gain="fit")
        assert problems == []
        out[p] = (rows, curve)
    return out


@pytest.fixture(scope="module")
def three(fitted):
    return {p: curve for p, (_, curve) in fitted.items()}


@pytest.fixture(scope="module")
def parts(three):
    return {p: participant_statespace(c, EMSettings(gain="fit")) for p, c in three.items()}


@pytest.fixture(scope="module")
def study_of_three(three, parts):
    """(EM tables, problems) of :func:`study_statespace` over the three learners, read by the
    group's test and written into the results folder ``full``."""
    curves = pd.concat(three.values(), ignore_index=True)
    return study_statespace(list(parts.values()), curves, EMSettings(gain="fit"))


def _inputs(curve):
    from motorlab.tasks.reaching.study import _error_and_gain

    error, gain = _error_and_gain(curve["error"].to_numpy(float), "fit")
    return (
        curve["perturbation"].to_numpy(float),
        curve["measured"].to_numpy(float),
        curve["clamped"].to_numpy(bool),
        error,
        gain,
    )


def test_participant_tables_are_the_em_fits_and_comparisons_on_the_same_schedule(three, parts):
    curve = three["P01"]
    out = parts["P01"]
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
        direct = compare_state_space_models(
            f, y, clamp=c, gain=gain, error=error, method=method, n_blocks=0
        ).table
        mine = sel[sel["method"] == method].reset_index(drop=True)
        assert (mine["participant"] == "P01").all()
        pd.testing.assert_frame_equal(
            mine.drop(columns="participant"), direct.drop(columns="participant")
        )


def test_group_rows_are_the_group_fit_and_the_group_comparison(three, study_of_three):
    curves = pd.concat(three.values(), ignore_index=True)
    frames, problems = study_of_three
    assert problems == []
    people, runs, fs, ys, cs, errs = wide_curves(curves)
    assert people == ["P01", "P02", "P03"] and len(runs) == 190
    fits = frames["fits_em"]
    for model in ("two-state", "one-state"):
        direct = fit_group_state_space(
            fs, ys, clamp=cs, gain="fit", error=errs, model=model, method="em"
        )
        row = fits[(fits["participant"] == "group") & (fits["model"] == model)].iloc[0]
        for name, value in {**direct.params, **direct.noise}.items():
            assert row[name] == pytest.approx(value, rel=1e-12, abs=1e-15), (model, name)
        assert row["bic"] == pytest.approx(direct.bic, rel=1e-12)
    sel = frames["model_selection"]
    for method in ("lsq", "em"):
        direct = compare_group_state_space_models(
            fs, ys, participants=people, clamp=cs, gain="fit", error=errs, method=method, n_blocks=0
        )
        mine = sel[sel["method"] == method]
        # Every participant's rows (made in their own worker) and the group's, as the one
        # call over the study gives them.
        merged = mine.merge(direct, on=["participant", "model"], suffixes=("", "_ref"))
        assert len(merged) == len(direct) == 8
        for col in ("log_likelihood", "bic"):
            np.testing.assert_allclose(merged[col], merged[f"{col}_ref"], rtol=1e-9, err_msg=col)
        assert (merged["best_bic"] == merged["best_bic_ref"]).all()


@pytest.mark.parametrize(
    "spoil",
    [
        pytest.param(lambda y: np.full_like(y, np.nan), id="all-NaN"),
        pytest.param(
            lambda y: np.where(np.arange(y.size) == np.flatnonzero(np.isfinite(y))[0], y, np.nan),
            id="one measured trial",
        ),
    ],
)
def test_a_participant_em_cannot_fit_is_a_problem_row_and_the_rest_is_made(three, parts, spoil):
    bad = three["P02"].copy()
    bad["measured"] = spoil(bad["measured"].to_numpy(float))
    bad["error"] = np.nan
    settings = EMSettings(gain="fit")
    made = [parts["P01"], participant_statespace(bad, settings), parts["P03"]]
    curves = pd.concat([three["P01"], bad, three["P03"]], ignore_index=True)
    frames, problems = study_statespace(made, curves, settings)
    assert problems and all("P02" in p or "group" in p for p in problems), problems
    assert any(p.startswith("model comparison (em) of P02 not made:") for p in problems)
    fits = frames["fits_em"]
    assert "P02" not in set(fits["participant"])
    assert {"P01", "P03"} <= set(fits["participant"])
    assert not (frames["model_selection"]["participant"] == "P02").any()


def test_options_out_of_range_are_refused_in_one_line():
    from motorlab.errors import AnalysisError
    from motorlab.tasks.reaching.batch import ReachingOptions

    for bad, name in (
        ({"cv_blocks": 1}, "cv_blocks"),
        ({"cv_blocks": -3}, "cv_blocks"),
        ({"lrt_boot": -1}, "lrt_boot"),
        ({"lrt_boot": True}, "lrt_boot"),
        ({"cv_blocks": 2.5}, "cv_blocks"),
    ):
        with pytest.raises(AnalysisError, match=f"^{name}: expected") as info:
            ReachingOptions(**bad)
        assert "\n" not in str(info.value)
    assert ReachingOptions(cv_blocks=3, lrt_boot=5).cv_blocks == 3
    assert math.isfinite(ReachingOptions().lrt_boot)


# ------------------------------------------------------------------------------ the report


def _results(folder, fitted, parts, *, who=("P01", "P02", "P03"), study=None):
    """A reaching results folder of ``who``: the least-squares fits and curves of
    :func:`participant_fits` (``fitted``), the EM tables of :func:`study_statespace` (``study``
    when given: that call's result for these learners)."""
    from _reaching import write_results

    from motorlab.tasks.reaching.study import group_fits

    folder.mkdir(parents=True, exist_ok=True)
    fits = [row for p in who for row in fitted[p][0]]
    curves = pd.concat([fitted[p][1] for p in who], ignore_index=True)
    if study is None:
        study = study_statespace([parts[p] for p in who], curves, EMSettings(gain="fit"))
    frames, found = study
    if len(who) >= 2:
        rows, group, _ = group_fits(curves, n_boot=1, gain="fit")
        fits += rows
        curves = pd.concat([curves, group], ignore_index=True)
    tables = {
        "fits": pd.DataFrame(fits),
        "curves": curves,
        "problems": pd.DataFrame({"file": "", "problem": found}),
        **frames,
    }
    write_results(folder, tables, who)
    return folder


@pytest.fixture(scope="module")
def full(fitted, parts, study_of_three, tmp_path_factory):
    return _results(tmp_path_factory.mktemp("full") / "out", fitted, parts, study=study_of_three)


def _copy(full, to):
    import shutil

    return Path(shutil.copytree(full, to))


def _section(folder):
    from motorlab.report.document import Builder, Figure, Paragraph, Table
    from motorlab.tasks.reaching.report import load_reaching_results
    from motorlab.tasks.reaching.report_statespace import statespace_section

    b = Builder()
    statespace_section(b, load_reaching_results(folder))
    text = " ".join(x.text for x in b.blocks if isinstance(x, Paragraph))
    tables = [x for x in b.blocks if isinstance(x, Table)]
    figures = [x for x in b.blocks if isinstance(x, Figure)]
    return b, text, tables, figures


def test_the_section_sets_em_beside_least_squares_for_every_participant_and_the_group(full):
    folder = full
    b, text, tables, figures = _section(folder)
    assert "Not made" not in text  # every fit was made
    two = tables[0]
    assert two.columns[:6] == ("participant", "method", "τ fast", "τ slow", "B fast", "B slow")
    assert [r[:2] for r in two.rows[:2]] == [("group", "least squares"), ("group", "EM")]
    assert {r[0] for r in two.rows} == {"group", "P01", "P02", "P03"}
    em = pd.read_csv(folder / "fits_em.csv", dtype={"participant": str})
    p2 = em[(em["participant"] == "P02") & (em["model"] == "two-state")].iloc[0]
    row = next(r for r in two.rows if r[:2] == ("P02", "EM"))
    from motorlab.report.document import fmt

    assert row[3] == fmt(p2["tau_slow_trials"]) and row[7] == fmt(p2["q"])
    assert next(r for r in two.rows if r[:2] == ("P02", "least squares"))[7] == fmt(0.0)
    # One figure (group and 3 participants), the model-selection table with both methods.
    assert len(figures) == 1 and "Participants P01, P02, P03." in figures[0].caption
    sel = tables[-1]
    assert sel.columns[:6] == (
        "participant",
        "method",
        "BIC two",
        "BIC one",
        "ΔBIC",
        "preferred (BIC)",
    )
    assert len(sel.rows) == 8 and {r[1] for r in sel.rows} == {"least squares", "EM"}
    assert "--cv-blocks" in sel.caption and "--lrt-boot" in sel.caption
    assert not b.missing


def test_the_section_renders_with_one_participant(fitted, parts, tmp_path):
    from motorlab.report.html import render_html
    from motorlab.tasks.reaching.report import build_reaching_report, load_reaching_results

    folder = _results(tmp_path / "one", fitted, parts, who=("P03",))
    _, _, tables, figures = _section(folder)
    assert {r[0] for r in tables[0].rows} == {"P03"}
    assert len(figures) == 1 and "Participants P03." in figures[0].caption
    assert "group" not in figures[0].caption.lower().split("participants")[0].replace(
        "group's", ""
    )  # no group panel without a group
    html = render_html(build_reaching_report(load_reaching_results(folder)))
    assert "Least squares and EM with state noise" in html and "One state or two" in html


def test_a_fit_em_could_not_make_is_said_and_an_old_folder_names_its_missing_tables(full, tmp_path):
    line = "model comparison (em) of P02 not made: measured: no finite value"
    folder = _copy(full, tmp_path / "bad")
    pd.DataFrame({"file": [""], "problem": [line]}).to_csv(folder / "problems.csv", index=False)
    _, text, _, _ = _section(folder)
    assert f"Not made: {line}." in text
    old = _copy(full, tmp_path / "old")
    for name in ("fits_em", "states_em", "model_selection"):
        (old / f"{name}.csv").unlink()
    b, text, tables, figures = _section(old)
    assert not figures and not tables
    assert any(m.startswith("fits_em.csv is missing") for m in b.missing)
    assert any(m.startswith("model_selection.csv is missing") for m in b.missing)
    # A damaged table is a note naming it, not an error.
    (folder / "states_em.csv").write_text("participant,model\nP01\n")
    b, *_ = _section(folder)
    assert any(m.startswith("states_em.csv lacks column(s) run") for m in b.missing)


def test_many_participants_are_spread_over_figures_a_page_holds(full, tmp_path):
    from motorlab.tasks.reaching.report_statespace import PANELS_PER_FIGURE

    folder = _copy(full, tmp_path / "many")
    states = pd.read_csv(folder / "states_em.csv", dtype={"participant": str})
    one = states[states["participant"] == "P01"]
    copies = [one.assign(participant=f"Q{i:02d}") for i in range(PANELS_PER_FIGURE + 2)]
    pd.concat([states, *copies]).to_csv(folder / "states_em.csv", index=False)
    _, _, _, figures = _section(folder)
    assert len(figures) == 2
    assert figures[0].alt.endswith("(1 of 2)") and "Q14" not in figures[0].caption
    # P01-P03 and Q00-Q08 on the first, the rest on the second.
    assert "Participants Q09, Q10, Q11, Q12, Q13." in figures[1].caption


# ------------------------------------------------------------------------------ end to end


def test_analyze_writes_the_em_tables_and_the_report_shows_them(curl_analysis):
    # The shared analysis of tests/reaching/conftest.py: ``--bootstrap 2 --lrt-boot 1`` (and
    # ``--diagnose 2``, whose pinned.csv test_statespace_pinned.py reads), by main() in this
    # process; the analyze command's own process makes the shared study of conftest.py.
    out = curl_analysis.out
    fits = pd.read_csv(out / "fits_em.csv", dtype={"participant": str})
    assert tuple(fits.columns) == FITS_EM_COLUMNS
    assert sorted(set(fits["participant"])) == ["P01", "P02", "group"]
    states = pd.read_csv(out / "states_em.csv", dtype={"participant": str})
    assert len(states[(states["participant"] == "P01") & (states["model"] == "two-state")]) == 60
    sel = pd.read_csv(out / "model_selection.csv", dtype={"participant": str})
    assert len(sel) == 12 and sel["cv_log_likelihood"].isna().all()
    em_two = sel[(sel["method"] == "em") & (sel["model"] == "two-state")]
    assert em_two["lrt_p"].isin([0.5, 1.0]).all()  # (1 + #{LR* >= LR}) / (1 + 1)
    assert sel[sel["method"] == "lsq"]["lrt_p"].isna().all()
    html = curl_analysis.report.read_text()
    assert "LR statistic" in html and "CV ln L two" not in html and "Hidden states" in html


def test_the_comparison_table_shows_cross_validation_when_the_analysis_ran_it(full, tmp_path):
    folder = _copy(full, tmp_path / "cv")
    sel = pd.read_csv(folder / "model_selection.csv", dtype={"participant": str})
    sel["cv_log_likelihood"] = np.where(sel["model"] == "two-state", -10.0, -12.5)
    sel.to_csv(folder / "model_selection.csv", index=False)
    _, _, tables, _ = _section(folder)
    table = tables[-1]
    assert table.columns[6:] == ("CV ln L two", "CV ln L one", "preferred (CV)")
    assert {r[8] for r in table.rows} == {"two-state"}
    assert "LR statistic" not in table.columns and "--lrt-boot" in table.caption


@pytest.mark.parametrize("flag, value", [("--cv-blocks", "1"), ("--lrt-boot", "-2")])
def test_analyze_refuses_a_bad_comparison_option_in_one_line(
    curl_analysis, tmp_path, capsys, flag, value
):
    """A real process for the first option, ``main()`` in this process for the second."""
    from _cli import motorlab, motorlab_in_process, one_line_error

    args = ("analyze", curl_analysis.study, "--out", tmp_path / "x", flag, value)
    done = motorlab(*args) if flag == "--cv-blocks" else motorlab_in_process(*args, capsys=capsys)
    one_line_error(done)
    assert flag in done.stderr, done.stderr
