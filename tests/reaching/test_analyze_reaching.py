"""``motorlab analyze`` of a reaching study: the tables, their agreement with the raw files and
with the learner's truth, bad files, and the command's behaviour.

Studies are simulated (``motorlab simulate``) from shortened copies of the shipped protocols.
References: :func:`motorlab.tasks.reaching.measures.reach_measures` on the raw trial files (read with
:func:`motorlab.recording.read_trial`) for the per-trial measures, and the simulated learner's
own state ``x`` (``truth.csv``, written by the simulation, not by the analysis) for the
adaptation.
"""

from __future__ import annotations

import json
import math
import shutil
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process, one_line_error
from _reaching import SHIPPED_REACHING, shortened

from motorlab.analysis.study import study_task
from motorlab.analysis.tables import ANOVA_COLUMNS, PAIRWISE_COLUMNS
from motorlab.errors import AnalysisError
from motorlab.recording import read_trial
from motorlab.tasks.reaching.batch import (
    ReachingOptions,
    analyze_reaching_study,
    write_reaching_results,
)
from motorlab.tasks.reaching.layout import ReachPhase
from motorlab.tasks.reaching.measures import reach_measures
from motorlab.tasks.reaching.study import (
    BLOCKS_COLUMNS,
    CURVES_COLUMNS,
    FITS_COLUMNS,
    TRIALS_COLUMNS,
)

PROTOCOLS = {p.stem: p for p in SHIPPED_REACHING}
BOOT = 4  # the shared study's resamples (tests/reaching/conftest.py)


@pytest.fixture(scope="module")
def recovery(recovery_study):
    """A short spontaneous-recovery study of 3 participants, analysed by the command with
    ``BOOT`` resamples (tests/reaching/conftest.py, shared with the chain's test)."""
    return recovery_study.study, recovery_study.out


def read(out: Path, name: str) -> pd.DataFrame:
    return pd.read_csv(out / f"{name}.csv", keep_default_na=True)


def test_one_process_gives_every_table_of_the_commands_two_workers(recovery, tmp_path):
    # The command ran with -j 2: participants and the group's two models on two workers.
    # Here everything runs in this process, one after the other; the numbers may not differ.
    study, out = recovery
    res = analyze_reaching_study(study, options=ReachingOptions(bootstrap=BOOT), jobs=1)
    mine = write_reaching_results(res, tmp_path / "one")
    compared = 0
    for name, path in mine.items():
        if path.suffix == ".csv":
            assert path.read_bytes() == (out / path.name).read_bytes(), name
            compared += 1
    assert compared >= 8 and "group" in set(res.fits["participant"])


def test_every_output_file_has_its_columns(recovery):
    study, out = recovery
    expected = {
        "trials": TRIALS_COLUMNS,
        "fits": FITS_COLUMNS,
        "curves": CURVES_COLUMNS,
        "blocks": BLOCKS_COLUMNS,
        "anova": ANOVA_COLUMNS,
        "pairwise": PAIRWISE_COLUMNS,
        "problems": ("file", "problem"),
    }
    for name, columns in expected.items():
        assert tuple(read(out, name).columns) == tuple(columns), name
    # The names the report is written against, spelled out once more (not from the module).
    assert list(read(out, "trials").columns[:3]) == ["participant", "run", "phase"]
    assert {"a_fast_ci_low", "tau_slow_trials_ci_high", "aic", "bic", "n", "residual_sd"} <= set(
        read(out, "fits").columns
    )
    fits = read(out, "fits")
    assert sorted(set(fits["participant"])) == ["P01", "P02", "P03", "group"]
    assert set(fits["model"]) == {"two-state", "one-state"}
    assert read(out, "problems").empty
    anova = read(out, "anova")
    assert len(anova) == 1 and anova["method"].iloc[0] == "rm_anova"
    # de-adaptation has no channel trial: skipped.
    assert set(read(out, "pairwise")[["a", "b"]].stack()) == {
        "baseline",
        "adaptation",
        "error-clamp",
    }
    blocks = read(out, "blocks")
    assert blocks["n"].max() == 8  # default block: the number of target directions
    record = json.loads((out / "analysis.json").read_text())
    assert record["task"] == "reaching"
    assert record["protocol"]["name"] == "reaching-spontaneous-recovery"
    assert record["participants"] == ["P01", "P02", "P03"]
    # when it was made, for the report's provenance (it said "unknown" before)
    made = datetime.strptime(record["created_utc"], "%Y-%m-%d %H:%M:%S").replace(tzinfo=UTC)
    assert abs((datetime.now(UTC) - made).total_seconds()) < 3600
    assert record["settings"] == {
        "bootstrap": BOOT, "block_trials": 8, "seed": 0, "onset_speed_m_s": 0.02, "gain": "fit",
    }  # fmt: skip
    # Curl protocol: the gain is fitted with the direction errors of the non-channel trials.
    two = fits[fits["model"] == "two-state"]
    assert two["gain_ci_low"].notna().all() and (two["n_error"] > 0).all()
    curves = read(out, "curves")
    person = curves[curves["participant"] == "P01"]
    assert person.loc[person["clamped"], "error"].isna().all()
    assert person.loc[~person["clamped"], "error"].notna().all()
    assert record["study"] == str(study)
    assert record["problems"] == 0
    # The stamp every task's record carries (motorlab.analysis.results.HEADER_KEYS).
    assert record["format"] == "motorlab-analysis/2"
    assert record["options"]["bootstrap"] == BOOT and record["options"]["gain"] == "fit"
    assert record["counts"] == {
        "participants": 3, "sessions": 3, "trials": 462, "trials_analysed": 462,
        "trials_dropped": 0, "fits": len(fits), "problems": 0,
    }  # fmt: skip
    # the shipped protocol has no validity section: the reaching defaults
    assert record["validity"] == {
        "exclude": ["dropped", "force_saturated", "no_start", "timeout"],
        "warn_excluded_fraction": 0.2,
    }
    # the simulated 0.45 s reach is in the target a little before the protocol's 0.4 s:
    # some get 'too fast' feedback, which keeps their data by default
    trials = read(out, "trials")
    assert set(trials["status"]) <= {"valid", "too_fast", "too_slow"}
    assert not trials["excluded"].any()
    import hashlib

    # "files": the SHA-256 of every trial file read (the report's input digest), checked
    # against the files themselves.
    trial_files = sorted(study.glob("sub-*/ses-reach/*.mcap"))
    assert sorted(record["files"]) == [p.relative_to(study).as_posix() for p in trial_files]
    for name, sha in record["files"].items():
        assert hashlib.sha256((study / name).read_bytes()).hexdigest() == sha


def test_trial_measures_equal_reach_measures_on_the_raw_files(recovery):
    study, out = recovery
    trials = read(out, "trials")
    for _, row in trials.iloc[:: len(trials) // 12].iterrows():
        record = read_trial(study / row["file"])
        s = record.samples[record.samples["phase"] == int(ReachPhase.MOVEMENT)]
        m = reach_measures(
            s["t_s"],
            np.column_stack([s["x_m"], s["y_m"]]),
            np.column_stack([s["vx_m_s"], s["vy_m_s"]]),
            record.metadata["start_m"],
            record.metadata["target_m"],
        )
        for col in ("peak_speed_m_s", "movement_time_s", "max_perpendicular_error_m",
                    "initial_direction_error_deg"):  # fmt: skip
            assert row[col] == pytest.approx(getattr(m, col), rel=1e-12, abs=1e-15), col
        assert row["run"] == record.metadata["run"]
        assert row["phase"] == record.metadata["phase"]


def test_channel_adaptation_tracks_the_learners_truth(recovery):
    study, out = recovery
    trials = read(out, "trials")
    truth = pd.read_csv(study / "truth.csv")
    m = trials.merge(truth[["participant", "run", "x", "clamped"]], on=["participant", "run"])
    assert (m["clamped_x"] == m["clamped_y"]).all()  # the analysis' clamp mask is the truth's
    ch = m[m["rendered"] == "channel"]
    assert (
        ch["adaptation"].notna().all() and m[m["rendered"] != "channel"]["adaptation"].isna().all()
    )
    r = np.corrcoef(ch["adaptation"], ch["x"])[0, 1]
    slope = np.polyfit(ch["x"], ch["adaptation"], 1)[0]
    # Seen at writing: r = 0.8 (learner noise is on each channel reading), slope 0.9: the
    # learner's channel reads about 0.92 of its push.
    assert r > 0.7
    assert 0.75 < slope < 1.05
    # The perturbation f per trial is the truth's.
    f = trials.merge(truth[["participant", "run", "perturbation"]], on=["participant", "run"])
    np.testing.assert_allclose(f["perturbation_x"], f["perturbation_y"], atol=1e-12)


def test_group_curve_shows_spontaneous_recovery_in_the_clamp_phase(recovery):
    _, out = recovery
    curves = read(out, "curves")
    group = curves[curves["participant"] == "group"]
    clamp = group[group["phase"] == "error-clamp"]
    assert clamp["clamped"].all()
    first, later = clamp["measured"].iloc[:5].mean(), clamp["measured"].iloc[10:].mean()
    # Seen at writing: 0.02 -> 0.07, the learner's own x goes from about 0 to 0.07 (x 0.92).
    assert later > first + 0.03  # measured: adaptation rises back towards the exposure
    two = clamp["fitted_two_state"].to_numpy()
    one = clamp["fitted_one_state"].to_numpy()
    assert two.max() > two[0] + 0.03  # the two-state fit rebounds ...
    assert np.all(np.diff(np.abs(one)) <= 1e-12)  # ... a one-state fit can only decay


def test_damaged_file_gives_a_problem_row_and_the_rest_is_analysed(recovery, tmp_path):
    study, _ = recovery
    copy = _copy_participants(study, tmp_path / "study")
    files = sorted((copy / "sub-P02" / "ses-reach").glob("*.mcap"))
    damaged = files[40]
    data = damaged.read_bytes()
    damaged.write_bytes(data[: len(data) // 2])  # truncated: also fails its SHA-256
    changed = files[41]
    buf = bytearray(changed.read_bytes())
    buf[len(buf) // 2] ^= 0xFF
    changed.write_bytes(bytes(buf))
    res = analyze_reaching_study(copy, options=ReachingOptions(bootstrap=3), jobs=1)
    problems = res.problems
    bad = {f"sub-P02/ses-reach/{p.name}" for p in (damaged, changed)}
    assert bad <= set(problems["file"])
    assert len(res.trials) == 2 * 154 - 2
    assert not set(res.trials["file"]) & bad
    p2 = res.curves[res.curves["participant"] == "P02"]
    assert len(p2) == 154  # the runs of the bad files stay in the model's schedule
    assert set(res.fits["participant"]) == {"P01", "P02", "group"}


def test_rotation_adaptation_from_hand_direction_tracks_truth(tmp_path):
    # Simulated in this process, with the command's default seed (0): what is checked is the
    # analysis (the command's own process makes the shared study).
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    proto = shortened(PROTOCOLS["reaching-rotation"], tmp_path, [16, 64, 24, 16])
    study = tmp_path / "study"
    simulate_reaching_study(proto, study, participants=2, seed=0, jobs=1)
    res = analyze_reaching_study(study, options=ReachingOptions(bootstrap=3), jobs=1)
    truth = pd.read_csv(study / "truth.csv")
    m = res.trials.merge(truth[["participant", "run", "x"]], on=["participant", "run"])
    assert m["adaptation"].notna().all()  # measured on every trial
    assert set(m.loc[m["clamped"], "rendered"]) == {"clamp"}
    assert m.loc[m["phase"] == "clamp", "clamped"].all()
    assert m["adaptation_index"].isna().all()
    r = np.corrcoef(m["adaptation"], m["x"])[0, 1]
    # Seen at writing: r = 0.74; the learner's 2 deg aim noise is 0.07 of the 30 deg rotation
    # on every trial, against a spread of x of about 0.1.  Unbiased: phase means agree.
    assert r > 0.6
    means = m.groupby("phase")[["adaptation", "x"]].mean()
    np.testing.assert_allclose(means["adaptation"], means["x"], atol=0.05)
    assert res.anova["estimator"].iloc[0] == "hand_direction"
    # The hand direction is on the rotation's scale by construction and is the only measure
    # (the cursor's error is the same measurement again): the gain stays 1, no error measure.
    assert (res.fits["gain"] == 1.0).all() and res.fits["gain_ci_low"].isna().all()
    assert (res.fits["n_error"] == 0).all() and res.curves["error"].isna().all()


def test_cli_refuses_to_overwrite_and_bad_input(recovery, tmp_path, capsys):
    # Refused before any work: main() in this process (the study's fixture runs the command).
    study, out = recovery
    before = (out / "trials.csv").read_bytes()
    done = motorlab_in_process("analyze", study, "--out", out, "--bootstrap", 2, capsys=capsys)
    assert done.returncode == 2
    assert "--force" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert (out / "trials.csv").read_bytes() == before
    # A study holding a resonance session too: one line, exit 2.
    mixed = tmp_path / "mixed"
    shutil.copytree(study / "sub-P01", mixed / "sub-P01")
    (mixed / "sub-X01" / "ses-a").mkdir(parents=True)
    (mixed / "sub-X01" / "ses-a" / "session.json").write_text(
        json.dumps({"format": "motorlab-session/1", "participant": "X01"})
    )
    with pytest.raises(AnalysisError, match="mixed tasks"):
        study_task(mixed)
    done = motorlab_in_process("analyze", mixed, "--out", tmp_path / "o", capsys=capsys)
    assert done.returncode == 2 and "mixed tasks" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_cli_refuses_an_unknown_gain(recovery, tmp_path, capsys):
    study, _ = recovery
    done = motorlab_in_process("analyze", study, "--out", tmp_path / "o", "--gain", "free",
                               capsys=capsys)  # fmt: skip
    assert done.returncode == 2
    assert "--gain: expected fit or fixed, found 'free'" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and not (tmp_path / "o").exists()


def _loop(f, clamp, af, bf, as_, bs):
    """Smith et al. (2006)'s two-state equations as a plain loop (the reference)."""
    xf = xs = 0.0
    out = []
    for n in range(len(f)):
        out.append(xf + xs)
        e = 0.0 if clamp[n] else f[n] - (xf + xs)
        xf, xs = af * xf + bf * e, as_ * xs + bs * e
    return np.array(out)


SMITH = (0.92, 0.03, 0.996, 0.004)


def _trials(participant, rng, *, gain=0.9, lengths=(30, 240, 12, 60)):
    """Rows of trials.csv for one noiseless curl-protocol participant: channel trials at
    20 % of the baseline and exposure and on every clamp-phase trial measure ``gain x``,
    the other trials' initial direction error is ``atan(0.35 (f - x))``."""
    base, expo, counter, clamp_n = lengths
    f = np.r_[np.zeros(base), np.ones(expo), -np.ones(counter), np.zeros(clamp_n)]
    phase = np.repeat(["baseline", "adaptation", "de-adaptation", "error-clamp"], lengths)
    channel = rng.random(f.size) < 0.2
    channel[base + expo + counter :] = True
    channel[base + expo : base + expo + counter] = False
    x = _loop(f, channel, *SMITH)
    return pd.DataFrame(
        {
            "participant": participant,
            "run": np.arange(1, f.size + 1),
            "phase": phase,
            "catch": np.where(channel & (phase != "error-clamp"), "channel", None),
            "perturbation": np.where(channel, 0.0, f),
            "clamped": channel,
            "initial_direction_error_deg": np.degrees(np.arctan(0.35 * (f - x))),
            "adaptation": np.where(channel, gain * x, np.nan),
        }
    )


def test_model_error_is_the_direction_errors_tangent_where_adaptation_is_read_on_channels():
    from motorlab.tasks.reaching.study import model_error

    t = _trials("P01", np.random.default_rng(1))
    z = model_error(t)
    assert np.isnan(z[t["clamped"]]).all()
    np.testing.assert_allclose(
        z[~t["clamped"]], np.tan(np.radians(t.loc[~t["clamped"], "initial_direction_error_deg"]))
    )
    # Adaptation read on trials with an error (a rotation protocol's hand direction): none.
    t["adaptation"] = 0.1
    assert np.isnan(model_error(t)).all()


def test_participant_fits_with_the_gain_fixed_are_the_fits_before_the_gain():
    from motorlab.analysis.statespace import fit_state_space
    from motorlab.tasks.reaching.study import participant_fits

    t = _trials("P01", np.random.default_rng(2))
    rows, _, problems = participant_fits(t, n_boot=1, gain=None)
    assert problems == []
    two = next(r for r in rows if r["model"] == "two-state")
    assert two["gain"] == 1.0 and math.isnan(two["gain_ci_low"]) and two["n_error"] == 0
    before = fit_state_space(t["perturbation"], t["adaptation"], clamp=t["clamped"].to_numpy(bool))
    for name, value in before.params.items():
        assert two[name] == value, name
    # With the gain fitted, the noiseless participant's own gain and parameters come back.
    rows, _, _ = participant_fits(t, n_boot=1, gain="fit")
    two = next(r for r in rows if r["model"] == "two-state")
    assert two["gain"] == pytest.approx(0.9, rel=1e-4)
    for name, value in zip(("a_fast", "b_fast", "a_slow", "b_slow"), SMITH, strict=True):
        assert two[name] == pytest.approx(value, rel=1e-4), name


def test_group_fit_runs_every_participant_on_their_own_schedule():
    # 24 noiseless participants, channel trials on different exposure trials.  The mean of
    # their curves is the model on each one's own schedule (the error weighted per trial by
    # the fraction not clamped), not on the most common one: the learning rates come back
    # (seen at writing: within 0.3 %; on the most common schedule, even with the gain fixed at
    # the truth, B_s came out 28 % and B_f 12 % low).
    from motorlab.tasks.reaching.study import GROUP, group_fits, model_error

    rng = np.random.default_rng(3)
    curves = []
    for i in range(24):
        t = _trials(f"P{i:02d}", rng)
        curves.append(t.rename(columns={"adaptation": "measured"}).assign(error=model_error(t)))
    rows, group, problems = group_fits(pd.concat(curves), n_boot=1, gain="fit")
    assert problems == []
    two = next(r for r in rows if r["model"] == "two-state" and r["participant"] == GROUP)
    assert two["gain"] == pytest.approx(0.9, rel=0.01)
    for name, value in zip(("a_fast", "b_fast", "a_slow", "b_slow"), SMITH, strict=True):
        assert two[name] == pytest.approx(value, rel=0.02), name
    assert group["error"].notna().sum() > 0 and len(group) == 342


def test_force_replaces_the_files(recovery, tmp_path):
    study, out = recovery
    target = tmp_path / "o"
    shutil.copytree(out, target)
    # One participant: what is checked is the writing, not the group.
    res = analyze_reaching_study(
        _copy_participants(study, tmp_path / "study", subs=("sub-P01",)),
        options=ReachingOptions(bootstrap=2, block_trials=5),
        jobs=1,
    )
    with pytest.raises(FileExistsError):
        write_reaching_results(res, target)
    write_reaching_results(res, target, force=True)
    assert json.loads((target / "analysis.json").read_text())["settings"]["block_trials"] == 5
    assert read(target, "blocks")["n"].max() == 5


@pytest.mark.parametrize(("flag", "value"), [("--estimator", "hilbert"), ("--reference", "fn")])
def test_a_resonance_option_on_a_reaching_study_is_refused_not_ignored(
    recovery, tmp_path, capsys, flag, value
):
    study, _ = recovery
    # Before: accepted and silently ignored (exit 0).  A real process for the first option,
    # main() in this process for the second.
    args = ("analyze", study, "--out", tmp_path / "o", flag, value)
    first = flag == "--estimator"
    line = one_line_error(motorlab(*args) if first else motorlab_in_process(*args, capsys=capsys))
    assert line.startswith(f"error: {flag}: does not apply to a reaching study")
    assert "--gain" in line and not (tmp_path / "o").exists()


def _copy_participants(study: Path, copy: Path, subs=("sub-P01", "sub-P02")) -> Path:
    """``study``'s participants ``subs`` (P01 and P02) copied into ``copy``."""
    for sub in subs:
        shutil.copytree(study / sub, copy / sub)
    shutil.copy(study / "participants.tsv", copy / "participants.tsv")
    return copy


def test_a_trial_file_linked_from_outside_the_study_is_not_read_unless_follow_links(
    recovery, tmp_path, capsys
):
    study, _ = recovery
    # One participant: what is checked is the file scan, not the group.
    copy = _copy_participants(study, tmp_path / "study", subs=("sub-P02",))
    target = sorted((copy / "sub-P02" / "ses-reach").glob("*.mcap"))[10]
    outside = tmp_path / "elsewhere" / target.name
    outside.parent.mkdir()
    target.rename(outside)
    target.symlink_to(outside)
    rel = target.relative_to(copy).as_posix()
    options = ReachingOptions(bootstrap=2)
    res = analyze_reaching_study(copy, options=options, jobs=1)
    # Before: the reaching scan read it (154 trials, no problem row).
    assert len(res.trials) == 154 - 1 and rel not in set(res.trials["file"])
    row = res.problems[res.problems["file"] == rel]
    assert len(row) == 1 and "leading outside the study folder" in row["problem"].iloc[0]
    # --follow-links on the command line (main() in this process: the command's own process
    # makes the shared study) is the analysis that follows the link.
    out = tmp_path / "o"
    args = ("analyze", copy, "--out", out, "--bootstrap", 2, "-j", 1, "--follow-links")
    done = motorlab_in_process(*args, capsys=capsys)
    assert done.returncode == 0, done.stderr
    assert json.loads((out / "analysis.json").read_text())["options"]["follow_links"] is True
    assert len(read(out, "trials")) == 154 and rel not in set(read(out, "problems")["file"])


def test_recovery_table_holds_the_finding_and_the_report_reads_it(recovery, tmp_path):
    from motorlab.tasks.reaching.report import load_reaching_results, spontaneous_recovery
    from motorlab.tasks.reaching.study import RECOVERY_COLUMNS

    _, out = recovery
    table = read(out, "recovery")
    assert tuple(table.columns) == RECOVERY_COLUMNS
    assert sorted(table["participant"]) == ["P01", "P02", "P03", "group"]
    # Reference: the group's curve as written in curves.csv, the running mean by hand.
    curves = read(out, "curves")
    trials = read(out, "trials")
    clamp_runs = trials.loc[trials["phase_kind"] == "error_clamp", "run"]
    group = curves[(curves["participant"] == "group") & curves["run"].isin(clamp_runs)]
    y = group.sort_values("run")["measured"].to_numpy(float)
    y = y[np.isfinite(y)]
    means = [y[i : i + 5].mean() for i in range(len(y) - 4)]
    row = table[table["participant"] == "group"].iloc[0]
    assert row["phase"] == "error-clamp" and row["trials"] == clamp_runs.nunique()
    assert row["start"] == pytest.approx(means[0], rel=1e-12)
    assert row["peak"] == pytest.approx(max(means[5:]), rel=1e-12)
    fits = read(out, "fits")
    sd = fits[(fits["participant"] == "group") & (fits["model"] == "two-state")]["residual_sd"]
    assert row["margin"] == pytest.approx(2 * sd.iloc[0] / math.sqrt(5), rel=1e-12)
    assert bool(row["appears"]) is True  # the shortened protocol shows the rebound
    # The report's finding is the table's row: change the row, the report changes.
    copy = tmp_path / "res"
    shutil.copytree(out, copy)
    table.loc[table["participant"] == "group", "peak"] = 123.0
    table.to_csv(copy / "recovery.csv", index=False)
    found = spontaneous_recovery(load_reaching_results(copy))
    assert found is not None and found.peak == 123.0 and found.start == row["start"]


def _legacy(out: Path, folder: Path) -> Path:
    """``out`` as the reaching analysis wrote it before the stamp: no format, options, counts
    or recovery.csv; ``files`` the output tables' checksums."""
    shutil.copytree(out, folder)
    (folder / "recovery.csv").unlink()
    record = json.loads((folder / "analysis.json").read_text())
    for key in ("format", "options", "counts"):
        record.pop(key)
    record["files"] = {"trials.csv": "0" * 64}
    (folder / "analysis.json").write_text(json.dumps(record))
    return folder


def test_an_old_reaching_results_folder_still_loads_for_the_report(recovery, tmp_path, capsys):
    from motorlab.tasks.reaching.report import (
        load_reaching_results,
        read_task,
        spontaneous_recovery,
    )

    study, out = recovery
    old = _legacy(out, tmp_path / "old")
    assert read_task(old) == "reaching"
    data = load_reaching_results(old)
    assert data.missing == () and data.record.participants == ("P01", "P02", "P03")
    # Its finding comes from its curves, by the analysis's own function: the same row.
    new = spontaneous_recovery(load_reaching_results(out))
    assert spontaneous_recovery(data) == new and new is not None
    # main() in this process: the report command's own process runs in test_reaching_chain.py.
    done = motorlab_in_process("report", old, "--study", study, "-o", tmp_path / "r.html",
                               capsys=capsys)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "Spontaneous recovery appears" in (tmp_path / "r.html").read_text()


@pytest.mark.parametrize("task", ["hold", 12345, "x" * 5000])
def test_a_results_folder_naming_an_unknown_task_is_refused_in_one_line(
    recovery, tmp_path, capsys, task
):
    _, out = recovery
    copy = tmp_path / "res"
    shutil.copytree(out, copy)
    record = json.loads((copy / "analysis.json").read_text())
    (copy / "analysis.json").write_text(json.dumps({**record, "task": task}))
    # Before: any task but reaching was read as a resonance record (and failed on its keys).
    # A real process for the first task, main() in this process for the others.
    args = ("report", copy, "-o", tmp_path / "r.html")
    line = one_line_error(
        motorlab(*args) if task == "hold" else motorlab_in_process(*args, capsys=capsys)
    )
    assert str(copy / "analysis.json") in line and "installed tasks: reaching, resonance, tracking" in line
    assert len(line) < 400 and not (tmp_path / "r.html").exists()


def test_a_reaching_study_naming_an_unknown_task_is_refused_in_one_line(recovery, tmp_path):
    study, _ = recovery
    copy = _copy_participants(study, tmp_path / "study")
    for manifest in copy.glob("sub-*/ses-*/session.json"):
        data = json.loads(manifest.read_text())
        manifest.write_text(json.dumps({**data, "task": "hold"}))
    # Before: any manifest of format motorlab-reach-session/1 was a reaching one (exit 0).
    line = one_line_error(motorlab("analyze", copy, "--out", tmp_path / "o"))
    assert "task 'hold' is not installed; installed tasks: reaching, resonance, tracking" in line
    from motorlab.tasks.registry import UnknownTaskError

    with pytest.raises(UnknownTaskError, match="task 'hold' is not installed"):
        analyze_reaching_study(copy, options=ReachingOptions(bootstrap=2), jobs=1)


def test_each_results_class_name_means_one_thing():
    """Before: two different classes were called ReachingResults (the analysis's output and
    the report's view of a folder)."""
    import ast
    from collections import Counter

    package = Path(__file__).resolve().parents[2] / "motorlab"
    names = Counter(
        node.name
        for path in package.rglob("*.py")
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ClassDef) and node.name.endswith(("Results", "Record"))
    )
    assert names["ReachingResults"] == 1 and names["ReachingStudyResults"] == 1
    assert [n for n, c in names.items() if c > 1] == []


def test_gain_fixed_is_the_gain_fixed_at_1():
    assert ReachingOptions(gain="fixed").gain is None
    assert ReachingOptions(gain="fixed") == ReachingOptions(gain=None)
    with pytest.raises(AnalysisError, match="gain: expected fit or fixed, found 'free'"):
        ReachingOptions(gain="free")
