"""The batch analysis end to end on a small simulated study.

One study (3 phenomenological participants x seating S1 x 3 catch blocks of the shipped
protocol) is simulated once for the module; every test analyses it (or a damaged copy).
Column lists are the documented output contract (docs/analysis.md); reference statistics from pingouin (test dependency).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pingouin as pg
import pytest

from motorlab.analysis.batch import AnalysisOptions, analyze_study, write_results
from motorlab.errors import AnalysisError

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
OPTIONS = AnalysisOptions(bootstrap=200, seed=5)
#: For the analyses whose checks are of counts, states and point values, not of the intervals.
FEW_RESAMPLES = AnalysisOptions(bootstrap=10, seed=5)

# The leading columns of every table, in order (the output contract).
ISSUE_COLUMNS = {
    "trials": "participant, seating, run, kind, system, repetition, estimator, l0_hz, linf_hz, "
    "tau_per_s, power_w, status, excluded, reason",
    "fits": "participant, seating, system, estimator, l0_hz, linf_hz, tau_per_s, tau_ci_low, "
    "tau_ci_high, ss_error_hz, within_jnd, power_w, n_repetitions",
    "anova": "seating, metric, estimator, method, F, df1, df2, p_unc, eps_gg, p_gg, np2, ng2, "
    "sphericity_p, n_participants",
    "pairwise": "seating, metric, estimator, a, b, t, df, p_unc, p_bonf, hedges_g",
    "problems": "file, problem",
}


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    from motorlab.session.simulate import simulate_study

    out = tmp_path_factory.mktemp("batch") / "study"
    simulate_study(SHIPPED, out, participants=3, seatings=["S1"], blocks=3, seed=3, jobs=2)
    return out


@pytest.fixture(scope="module")
def results(study):
    return analyze_study(study, options=OPTIONS, jobs=1)


def test_tables_start_with_the_issue_columns(results, tmp_path):
    written = write_results(results, tmp_path / "res")
    for name, cols in ISSUE_COLUMNS.items():
        header = pd.read_csv(written[name], nrows=0).columns.tolist()
        expected = cols.split(", ")
        assert header[: len(expected)] == expected, name
    for name in ("learning", "sessions", "analysis"):
        assert written[name].exists()


def test_complete_study_gives_rm_anova_with_df_4_8(results):
    fits = results.fits
    # 3 participants x 5 systems x 2 estimators, each from its 3 repetitions.
    assert len(fits) == 30 and (fits["n_repetitions"] == 3).all()
    assert fits["converged"].all()
    assert (fits["tau_ci_low"] < fits["tau_per_s"]).all()
    assert (fits["tau_per_s"] < fits["tau_ci_high"]).all()
    anova = results.anova
    assert len(anova) == 3 * 2  # metrics x estimators
    assert (anova["method"] == "rm_anova").all()
    assert (anova["df1"] == 4).all() and (anova["df2"] == 8).all()
    assert (results.pairwise.groupby(["metric", "estimator"]).size() == 10).all()
    assert results.problems.empty
    trials = results.trials
    assert len(trials) == 3 * 15 * 2 and not trials["excluded"].any()
    assert sorted(trials["repetition"].unique()) == [1, 2, 3]
    assert (trials["power_w"] > 0).all()


def test_statistics_equal_pingouin(results):
    fits = results.fits
    for metric in ("tau_per_s", "linf_hz", "power_w"):
        data = fits[fits["estimator"] == "hilbert"]
        row = results.anova.query("metric == @metric and estimator == 'hilbert'").iloc[0]
        ref = pg.rm_anova(data, dv=metric, within="system", subject="participant", effsize="np2")
        assert row["F"] == pytest.approx(ref["F"].iloc[0], rel=1e-8)
        assert row["p_unc"] == pytest.approx(ref["p_unc"].iloc[0], rel=1e-8)
        assert row["np2"] == pytest.approx(ref["np2"].iloc[0], rel=1e-8)
        pw = pg.pairwise_tests(
            data, dv=metric, within="system", subject="participant", padjust="bonf"
        )
        mine = results.pairwise.query("metric == @metric and estimator == 'hilbert'")
        got = {(r.a, r.b): r for r in mine.itertuples()}
        for r in pw.itertuples():
            key = (r.A, r.B) if (r.A, r.B) in got else (r.B, r.A)
            sign = 1 if key == (r.A, r.B) else -1
            assert got[key].t == pytest.approx(sign * r.T, rel=1e-8)
            assert got[key].p_bonf == pytest.approx(r.p_corr, rel=1e-8)
            assert got[key].hedges_g == pytest.approx(sign * r.hedges, rel=1e-8)


def test_learning_table_reproduces_the_recorded_verdicts(results, study):
    learning = results.learning
    assert set(learning["kind"]) == {"learning", "washout"}
    assert (learning["verdict"] == learning["recorded_verdict"]).all()
    np.testing.assert_allclose(
        learning["frequency_hz"], learning["recorded_frequency_hz"], rtol=1e-12
    )
    for row in results.sessions.itertuples():
        manifest = json.loads(
            (study / f"sub-{row.participant}/ses-{row.seating}/session.json").read_text()
        )
        crit = manifest["criterion"]
        assert row.learning_trials == crit["learning_trials"]
        assert row.criterion_outcome == crit["outcome"]
        if crit["outcome"] == "met":
            assert row.trials_to_criterion == crit["learning_trials"]


def _frames(res):
    return {name: getattr(res, name) for name in res.TABLES}


def test_results_identical_for_any_jobs_and_dask(study, results):
    pool = analyze_study(study, options=OPTIONS, jobs=2)
    dask = analyze_study(
        study,
        options=OPTIONS,
        jobs=2,
        executor="dask",
        cluster_kwargs={"processes": False, "n_workers": 1, "threads_per_worker": 2},
    )
    assert dask.info["options"]["executor"] == "dask"
    base = _frames(results)
    for other in (pool, dask):
        for name, frame in _frames(other).items():
            pd.testing.assert_frame_equal(frame, base[name], check_exact=True, obj=name)
        assert other.info["inputs"] == results.info["inputs"]


def test_analysis_json_records_options_checksums_and_timings(results, tmp_path):
    write_results(results, tmp_path)
    info = json.loads((tmp_path / "analysis.json").read_text())
    assert info["options"]["estimators"] == ["spectrogram", "hilbert"]
    assert info["options"]["bootstrap"] == 200 and info["options"]["seed"] == 5
    assert info["protocol"]["name"] == "erdogan2014-resonance"
    files = info["inputs"]["files_sha256"]
    assert len(files) == info["counts"]["trials"] and len(info["inputs"]["digest_sha256"]) == 64
    assert info["counts"]["catch_trials"] == 45 == info["counts"]["catch_trials_analysed"]
    for stage in ("read_cpu_s", "track_cpu_s", "sessions_wall_s", "statistics_s", "total_s"):
        assert info["timings_s"][stage] >= 0


# ------------------------------------------------------------------------------ damage


@pytest.fixture(scope="module")
def damaged(study, tmp_path_factory):
    """A copy with one file truncated, one with flipped bytes, one deleted, one cell emptied."""
    copy = tmp_path_factory.mktemp("damaged") / "study"
    shutil.copytree(study, copy)
    ses = copy / "sub-P01" / "ses-S1"
    catch = sorted(ses.glob("*_catch.mcap"))
    truncated, flipped, deleted = catch[0], catch[1], catch[2]
    truncated.write_bytes(truncated.read_bytes()[: truncated.stat().st_size // 2])
    raw = bytearray(flipped.read_bytes())
    for i in range(len(raw) // 3, len(raw) // 3 + 16):
        raw[i] ^= 0xFF
    flipped.write_bytes(bytes(raw))
    deleted.unlink()
    # P02 loses every repetition of one system: the cell is missing, the mixed model takes over.
    manifest = json.loads((copy / "sub-P02/ses-S1/session.json").read_text())
    gone = [t for t in manifest["trials"] if t["systems"][-1] == "S1-G-lowest"]
    for t in gone:
        (copy / "sub-P02/ses-S1" / t["file"]).unlink()
    names = {
        "truncated": f"sub-P01/ses-S1/{truncated.name}",
        "flipped": f"sub-P01/ses-S1/{flipped.name}",
        "deleted": f"sub-P01/ses-S1/{deleted.name}",
    }
    res = analyze_study(copy, options=FEW_RESAMPLES, jobs=2)
    return res, names, [f"sub-P02/ses-S1/{t['file']}" for t in gone]


def test_damaged_files_are_listed_and_the_rest_analysed(damaged, tmp_path):
    res, names, gone = damaged
    write_results(res, tmp_path)
    problems = pd.read_csv(tmp_path / "problems.csv")
    by_file = problems.groupby("file")["problem"].apply(" | ".join)
    assert "damaged" in by_file[names["truncated"]] or "SHA-256" in by_file[names["truncated"]]
    assert "SHA-256" in by_file[names["flipped"]]
    assert "missing" in by_file[names["deleted"]]
    for f in gone:
        assert "missing" in by_file[f]
    trials = res.trials
    bad = trials[trials["file"].isin([*names.values(), *gone])]
    assert bad["excluded"].all() and (bad["reason"] != "").all()
    good = trials[~trials["file"].isin([*names.values(), *gone])]
    assert not good["excluded"].any() and len(good) == (45 - 6) * 2
    assert res.info["counts"]["catch_trials_analysed"] == 45 - 6
    # Each damaged P01 file takes one repetition from its cell; the rest keep all three.
    p01 = res.fits[res.fits["participant"] == "P01"]
    assert sorted(p01.groupby("system")["n_repetitions"].first()) == [2, 2, 2, 3, 3]
    missing = res.fits.query("participant == 'P02' and system == 'S1-G-lowest'")
    assert (missing["n_repetitions"] == 0).all() and missing["tau_per_s"].isna().all()


def test_missing_cell_switches_to_the_mixed_model_and_says_who(damaged):
    res, _names, _gone = damaged
    assert (res.anova["method"] == "mixedlm_lr").all()
    assert (res.anova["incomplete"] == "P02").all()
    assert (res.anova["n_participants"] == 3).all()
    stats = res.problems[res.problems["stage"] == "statistics"]
    assert set(stats["participant"]) == {"P02"}
    assert stats["problem"].str.contains("no usable repetition|lacks some levels").all()
    # Pairwise tests keep P02 wherever it has both levels.
    pw = res.pairwise.query("metric == 'tau_per_s' and estimator == 'hilbert'")
    with_missing = (pw["a"] == "S1-G-lowest") | (pw["b"] == "S1-G-lowest")
    assert (pw.loc[with_missing, "n"] == 2).all() and (pw.loc[~with_missing, "n"] == 3).all()


# ------------------------------------------------------------------------------ errors


def test_a_folder_that_is_not_a_study_is_a_clear_error(tmp_path):
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(AnalysisError, match="not a motorlab study"):
        analyze_study(tmp_path, jobs=1)
    with pytest.raises(AnalysisError, match="expected a study folder, found nothing there"):
        analyze_study(tmp_path / "nope", jobs=1)


def test_an_empty_study_is_a_clear_error(tmp_path):
    (tmp_path / "participants.tsv").write_text("participant_id\n")
    with pytest.raises(AnalysisError, match="empty study"):
        analyze_study(tmp_path, jobs=1)
    (tmp_path / "sub-P01" / "ses-S1").mkdir(parents=True)
    with pytest.raises(AnalysisError, match=r"empty study.*no trials"):
        analyze_study(tmp_path, jobs=1)


def test_mixed_protocol_versions_are_a_clear_error(study, tmp_path):
    copy = tmp_path / "study"
    shutil.copytree(study, copy, ignore=shutil.ignore_patterns("*.mcap"))
    path = copy / "sub-P02/ses-S1/session.json"
    manifest = json.loads(path.read_text())
    manifest["protocol"]["sha256"] = "0" * 64
    path.write_text(json.dumps(manifest))
    with pytest.raises(AnalysisError, match="2 versions of protocol erdogan2014-resonance"):
        analyze_study(copy, jobs=1)


def test_bad_options_are_clear_errors():
    with pytest.raises(AnalysisError, match="did you mean 'hilbert'"):
        AnalysisOptions(estimators=("hilbrt",))
    # The library names its parameters; only the CLI speaks of flags (tests/cli).
    with pytest.raises(AnalysisError, match=r"^reference: "):
        AnalysisOptions(reference="peak")
    with pytest.raises(AnalysisError, match=r"^bootstrap: "):
        AnalysisOptions(bootstrap=-1)
    with pytest.raises(AnalysisError, match=r"^executor: "):
        analyze_study(ROOT, executor="spark")


def test_cli_names_the_flag_of_a_bad_option(study, tmp_path, capsys):
    # the command's main() in this process: both are refused before any analysis, and the
    # chains of tests/tasks and tests/reaching run ``analyze`` as a process
    from _cli import motorlab_in_process

    res = motorlab_in_process(
        "analyze", study, "--out", tmp_path / "r", "--bootstrap", "-1", capsys=capsys
    )
    assert res.returncode == 2 and res.stderr.startswith("error: --bootstrap: expected")
    (tmp_path / "file").write_text("")
    res = motorlab_in_process(
        "analyze", study, "--out", tmp_path / "file", "--bootstrap", "0", capsys=capsys
    )
    assert res.returncode == 2 and res.stderr.startswith("error: --out "), res.stderr


def test_loop_quality_of_a_trial_and_a_session():
    from motorlab.analysis.session_work import TrialOutcome
    from motorlab.analysis.tables import _session_quality, loop_quality
    from motorlab.recording import empty_timing

    timing = empty_timing(1001)
    timing["period_s"] = 0.002
    timing["period_s"][500] = 0.030  # one stall
    timing["overrun"][500] = 1
    events = [{"type": "start"}, {"type": "watchdog"}, {"type": "abort"}, {"type": "end"}]
    q = loop_quality(timing, events)
    assert q["timed_ticks"] == 1000 and q["period_median_s"] == 0.002
    assert q["period_max_s"] == 0.030 and q["overruns"] == 1
    assert (q["safety_events"], q["aborts"]) == (1, 1)
    unpaced = loop_quality(empty_timing(0), [{"type": "end"}])
    assert unpaced["timed_ticks"] == 0 and math.isnan(unpaced["period_median_s"])
    session = _session_quality([TrialOutcome(0, quality=q), TrialOutcome(1, quality=unpaced)])
    assert session["period_max_s"] == 0.030 and session["overruns"] == 1


def test_simulated_sessions_have_no_loop_timing(results):
    sessions = results.sessions
    assert sessions["period_median_s"].isna().all() and (sessions["overruns"] == 0).all()


def test_any_failure_inside_one_trial_becomes_its_problem_row(study, monkeypatch):
    # A bug or an unforeseen exception while measuring one trial must not end the batch: that
    # trial becomes a problems.csv row naming the error's type, the others are analysed.
    import motorlab.analysis.session_work as work

    real = work._analyze_trial
    broken = {}

    def flaky(job, *args):
        if job.task.kind == "catch" and not broken:
            broken["file"] = job.task.file
            raise TypeError("unsupported operand type(s)")
        return real(job, *args)

    monkeypatch.setattr(work, "_analyze_trial", flaky)
    out = analyze_study(study, options=FEW_RESAMPLES, jobs=1)
    rows = out.problems[out.problems["file"] == broken["file"]]
    assert len(rows) == 1
    assert rows.iloc[0]["problem"].startswith("cannot be analysed (unsupported operand")
    assert rows.iloc[0]["error_type"] == "TypeError"
    assert len(out.fits) > 0


def _session_jobs(study):
    from motorlab.analysis.batch import SessionJob, TrialJob, _load_protocol
    from motorlab.analysis.settings import study_settings
    from motorlab.analysis.study import scan_study

    scan = scan_study(study)
    settings = study_settings(_load_protocol(scan, scan.tasks))
    jobs = [
        TrialJob(t, OPTIONS.estimators, 50.0, settings.get(t.seating), scan.protocol_sha256)
        for t in scan.tasks
    ]
    first = [j for j in jobs if j.task.participant == scan.tasks[0].participant]
    return first, SessionJob(tuple(first), OPTIONS)


def test_a_session_tracked_as_rows_equals_its_trials_measured_alone(study):
    # analyze_session tracks a session's trials as rows of one array and fits them in one
    # call; every number must be what analyze_trial gives the trial alone, to the bit.
    from motorlab.analysis.batch import analyze_session, analyze_trial

    trials, job = _session_jobs(study)
    together = analyze_session(job).outcomes
    assert sum(t.task.kind == "catch" for t in trials) >= 9 and len(together) == len(trials)
    for trial, got in zip(trials, together, strict=True):
        alone = analyze_trial(trial)
        assert got.problem == alone.problem and got.index == alone.index
        assert got.fits == alone.fits, trial.task.file
        assert got.power_w == alone.power_w or math.isnan(alone.power_w)
        assert got.frequency_hz == alone.frequency_hz or math.isnan(alone.frequency_hz)
        assert got.ridges == {}  # the cells were fitted in the worker; nothing goes back
    assert any(math.isfinite(o.frequency_hz) for o in together)


def test_an_error_inside_a_batch_of_rows_is_only_its_own_trials(study, monkeypatch):
    # When tracking the rows of a session raises, the trials are redone one by one, so that
    # only the trial that raises becomes a problem, as when each trial is measured alone.
    import motorlab.analysis.session_work as work

    trials, job = _session_jobs(study)
    victim = next(t for t in trials if t.task.kind == "catch").task.index
    real = work._track_catch_rows

    def fragile(outs, rows, estimators):
        if any(o.index == victim for o in outs):
            raise ValueError("a ridge that cannot be fitted")
        return real(outs, rows, estimators)

    monkeypatch.setattr(work, "_track_catch_rows", fragile)
    out = work.analyze_session(job)
    bad = [o for o in out.outcomes if o.problem]
    assert [o.index for o in bad] == [victim]
    assert bad[0].problem == "cannot be analysed (a ridge that cannot be fitted)"
    assert all(o.fits for o in out.outcomes if o.meta.kind == "catch" and o.index != victim)
    # the victim's cell is fitted from the other repetitions
    assert all(c["row"] is not None for c in out.cells)


def test_an_unexpected_error_in_a_batch_replaces_that_trials_outcome(study, monkeypatch):
    import motorlab.analysis.session_work as work

    trials, job = _session_jobs(study)
    victim = next(t for t in trials if t.task.kind == "learning").task.index
    real = work._track_learning_rows

    def broken(outs, members, rate):
        if any(o.index == victim for o in outs):
            raise ZeroDivisionError("division by zero")
        return real(outs, members, rate)

    monkeypatch.setattr(work, "_track_learning_rows", broken)
    out = work.analyze_session(job)
    bad = [o for o in out.outcomes if o.problem]
    assert [(o.index, o.error_type, o.meta) for o in bad] == [(victim, "ZeroDivisionError", None)]
    assert [o.index for o in out.outcomes] == [t.task.index for t in trials]
