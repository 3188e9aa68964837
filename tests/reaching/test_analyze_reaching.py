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
from _cli import motorlab
from _reaching import SHIPPED_REACHING, shortened

from motorlab.analysis.tables import ANOVA_COLUMNS, PAIRWISE_COLUMNS
from motorlab.errors import AnalysisError
from motorlab.recording import read_trial
from motorlab.tasks.reaching.batch import (
    ReachingOptions,
    analyze_reaching_study,
    study_task,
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
BOOT = 10


def simulate(protocol: Path, study: Path, n: int) -> Path:
    done = motorlab("simulate", protocol, "-n", n, "-o", study, "-j", "2")
    assert done.returncode == 0, done.stderr
    return study


@pytest.fixture(scope="module")
def recovery(tmp_path_factory):
    """A short spontaneous-recovery study of 3 participants, analysed by the command."""
    folder = tmp_path_factory.mktemp("sr")
    # baseline 16, exposure 96, counter-exposure 10, error clamp 32: long enough an exposure
    # for the slow state to carry the recovery.
    proto = shortened(PROTOCOLS["reaching-spontaneous-recovery"], folder, [16, 96, 10, 32])
    study = simulate(proto, folder / "study", 3)
    out = folder / "out"
    done = motorlab("analyze", study, "--out", out, "--bootstrap", BOOT, "-j", "2")
    assert done.returncode == 0, done.stderr
    assert "analysed 462 reaching trials of 3 participants" in done.stdout
    return study, out


def read(out: Path, name: str) -> pd.DataFrame:
    return pd.read_csv(out / f"{name}.csv", keep_default_na=True)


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
    import hashlib

    for name, sha in record["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == sha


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
    copy = tmp_path / "study"
    shutil.copytree(study, copy)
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
    assert len(res.trials) == 462 - 2
    assert not set(res.trials["file"]) & bad
    p2 = res.curves[res.curves["participant"] == "P02"]
    assert len(p2) == 154  # the runs of the bad files stay in the model's schedule
    assert set(res.fits["participant"]) == {"P01", "P02", "P03", "group"}


def test_rotation_adaptation_from_hand_direction_tracks_truth(tmp_path):
    proto = shortened(PROTOCOLS["reaching-rotation"], tmp_path, [16, 64, 24, 16])
    study = simulate(proto, tmp_path / "study", 2)
    res = analyze_reaching_study(study, options=ReachingOptions(bootstrap=3), jobs=2)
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


def test_cli_refuses_to_overwrite_and_bad_input(recovery, tmp_path):
    study, out = recovery
    before = (out / "trials.csv").read_bytes()
    done = motorlab("analyze", study, "--out", out, "--bootstrap", 2)
    assert done.returncode == 2
    assert "--overwrite" in done.stderr and len(done.stderr.strip().splitlines()) == 1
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
    done = motorlab("analyze", mixed, "--out", tmp_path / "o")
    assert done.returncode == 2 and "mixed tasks" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_cli_refuses_an_unknown_gain(recovery, tmp_path):
    study, _ = recovery
    done = motorlab("analyze", study, "--out", tmp_path / "o", "--gain", "free")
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


def test_overwrite_replaces_the_files(recovery, tmp_path):
    study, out = recovery
    target = tmp_path / "o"
    shutil.copytree(out, target)
    res = analyze_reaching_study(
        study, options=ReachingOptions(bootstrap=2, block_trials=5), jobs=1
    )
    with pytest.raises(FileExistsError):
        write_reaching_results(res, target)
    write_reaching_results(res, target, overwrite=True)
    assert json.loads((target / "analysis.json").read_text())["settings"]["block_trials"] == 5
    assert read(target, "blocks")["n"].max() == 5
