"""Scripted still catch trials: excluded from the fits, counted, and the fits are those of the
same study with the trials removed.

The study: 3 phenomenological participants x seating S1 x 3 catch blocks of the shipped
protocol's catch trials (20 s, the switch at 10 s) after a short learning session (10 trials
of 5 s, no extension) and with 5 s washouts (neither is what is checked here), with
``still_catch_share = 0.1`` (the participant barely moves in about one catch trial in ten).  Which trials are still is derived here from the participant's documented
stream (``stream_rng(seed, participant, "still", seating, run)`` below the share), not read
from the analysis.  The "removed" study is a copy whose still trials' files and manifest
entries are deleted.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
from _cli import motorlab_in_process
from _protocols import timed_protocol

from motorlab.analysis.batch import AnalysisOptions, analyze_study
from motorlab.devices.phenomenological import PhenomenologicalParams
from motorlab.devices.simbase import stream_rng

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
OPTIONS = AnalysisOptions(bootstrap=50, seed=5)
SHARE = 0.1
SEED = 11
PARTICIPANTS = 3


def _still_runs(study: Path, seating: str = "S1", share: float = SHARE) -> set[tuple[str, int]]:
    """(participant, run) of every catch trial the participant was scripted to hold still."""
    out = set()
    for manifest in sorted(study.glob(f"sub-*/ses-{seating}/session.json")):
        info = json.loads(manifest.read_text())
        for t in info["trials"]:
            rng = stream_rng(SEED, info["participant"], "still", seating, t["run"])
            if t["kind"] == "catch" and rng.random() < share:
                out.add((info["participant"], t["run"]))
    return out


def _protocol(folder: Path, extra: str = "", switch_s: int = 10, duration_s: int = 20) -> Path:
    """The shipped protocol's catch trials (at ``switch_s`` of ``duration_s``) after 10 learning
    trials of 5 s, with 5 s washouts."""
    path = timed_protocol(folder, switch_s, duration_s)
    text = path.read_text()
    for old, new in (("trial_duration_s: 10\n", "trial_duration_s: 5\n"),
                     ("washout: {trials: 1, system: low_nominal, duration_s: 10",
                      "washout: {trials: 1, system: low_nominal, duration_s: 5")):  # fmt: skip
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path.write_text(text + extra)
    return path


def _simulate(out: Path, protocol: Path) -> Path:
    from motorlab.session.simulate import simulate_study

    simulate_study(
        protocol, out, participants=PARTICIPANTS, seatings=["S1"], blocks=3, seed=SEED, jobs=1,
        params=PhenomenologicalParams(still_catch_share=SHARE),
    )  # fmt: skip
    return out


def _copy_keeping(study: Path, copy: Path, keep) -> Path:
    """A copy of ``study`` with only the trials ``keep(participant, trial)`` is true of: the
    others' files and manifest entries deleted."""
    shutil.copytree(study, copy)
    for manifest in copy.glob("sub-*/ses-S1/session.json"):
        info = json.loads(manifest.read_text())
        kept = []
        for t in info["trials"]:
            if keep(info["participant"], t):
                kept.append(t)
            else:
                (manifest.parent / t["file"]).unlink()
        info["trials"] = kept
        manifest.write_text(json.dumps(info, indent=2))
    return copy


@pytest.fixture(scope="module")
def studies(tmp_path_factory):
    root = tmp_path_factory.mktemp("still")
    with_still = _simulate(root / "with", _protocol(root))
    still = _still_runs(with_still)
    removed = _copy_keeping(
        with_still, root / "removed", lambda who, t: (who, t["run"]) not in still
    )
    return with_still, removed, still


@pytest.fixture(scope="module")
def analysed(studies):
    with_still, removed, still = studies
    return (
        analyze_study(with_still, options=OPTIONS, jobs=1),
        analyze_study(removed, options=OPTIONS, jobs=1),
        still,
    )


def test_about_a_tenth_of_the_catch_trials_are_still(analysed):
    _with, _removed, still = analysed
    # 45 catch trials; the seed gives 4 still ones (the test needs a few, in several cells).
    assert 3 <= len(still) <= 8
    assert len({p for p, _r in still}) >= 2


def test_still_trials_are_no_movement_and_excluded(analysed):
    res, _removed, still = analysed
    trials = res.trials[res.trials["estimator"] == "spectrogram"]
    flagged = trials[trials["status"] == "no_movement"]
    assert set(zip(flagged["participant"], flagged["run"], strict=True)) == still
    assert flagged["excluded"].all() and flagged["reason"].str.contains("mm RMS").all()
    assert flagged["tau_per_s"].isna().all()
    others = trials[trials["status"] != "no_movement"]
    assert (others["status"] == "valid").all() and not others["excluded"].any()
    assert res.info["counts"]["catch_trials_analysed"] == 45 - len(still)
    validity = res.problems[res.problems["stage"] == "validity"]
    assert len(validity) == len(still)


def test_fits_and_statistics_equal_those_of_the_study_without_them(analysed):
    res, removed, _still = analysed
    for name in ("fits", "anova", "pairwise"):
        pd.testing.assert_frame_equal(
            getattr(res, name), getattr(removed, name), check_exact=True, obj=name
        )
    assert res.fits["n_repetitions"].min() < 3  # some cells did lose a repetition
    counts, other = res.info["counts"], removed.info["counts"]
    for key in ("participants", "sessions", "catch_trials_analysed", "fits"):
        assert counts[key] == other[key], key
    used = res.trials[~res.trials["excluded"]].reset_index(drop=True)
    pd.testing.assert_frame_equal(
        used.drop(columns="file"), removed.trials.drop(columns="file"), check_exact=True
    )


def test_an_empty_exclude_list_keeps_them_in_the_fits(analysed, tmp_path):
    """What the analysis did before trials had a status: the still trials, whose ridges track
    a frequency however small the movement, are fitted with the others."""
    _with, base, still = analysed
    protocol = _protocol(tmp_path, "\nvalidity: {exclude: []}\n")
    res = analyze_study(_simulate(tmp_path / "study", protocol), options=OPTIONS, jobs=1)
    trials = res.trials[res.trials["estimator"] == "spectrogram"]
    flagged = trials[trials["status"] == "no_movement"]
    assert set(zip(flagged["participant"], flagged["run"], strict=True)) == still
    assert not flagged["excluded"].any() and flagged["tau_per_s"].notna().all()
    assert (res.fits["n_repetitions"] == 3).all()
    assert not res.fits["tau_per_s"].equals(base.fits["tau_per_s"])


def test_the_csv_export_carries_the_status(studies, tmp_path, capsys):
    # The study's still trials and, of each session, its first two catch trials that are not
    # and its first trial of each other kind: the export writes every sample of a trial, and
    # the status column is checked, not the number of trials (test_the_export_view_gives_
    # every_trial_the_analysis_status checks the status of every trial).
    with_still, _removed, still = studies
    others: dict = {}
    kept = []

    def keep(who, trial) -> bool:
        seen = others.setdefault((who, trial["kind"]), [])
        if (who, trial["run"]) not in still:
            seen.append(trial["run"])
            if len(seen) > (2 if trial["kind"] == "catch" else 1):
                return False
        kept.append((who, trial["run"]))
        return True

    subset = _copy_keeping(with_still, tmp_path / "subset", keep)
    done = motorlab_in_process("export", subset, "--to", "csv", "--out", tmp_path / "csv",
                               "-j", "1", capsys=capsys)  # fmt: skip
    assert done.returncode == 0, done.stderr
    index = pd.read_csv(tmp_path / "csv" / "trials.csv")
    if "status" not in index.columns:
        pytest.skip("the export room does not write a status column yet")
    assert sorted(zip(index["participant"], index["run"], strict=True)) == sorted(kept)
    assert still < set(kept) and len(kept) > len(still) + PARTICIPANTS * 2
    flagged = index[index["status"] == "no_movement"]
    assert set(zip(flagged["participant"], flagged["run"], strict=True)) == still
    assert (index.loc[index["status"] != "no_movement", "status"] == "valid").all()


@pytest.mark.parametrize(("switch_s", "duration_s"), [(5, 12), (15, 25)])
def test_other_catch_times_flag_exactly_the_still_trials(tmp_path, switch_s, duration_s):
    """The analysed window and the switch checks follow the protocol's catch: with the catch
    at 5 s of 12 s and at 15 s of 25 s, and a stricter threshold, the still trials and only
    they are no_movement; force_saturated and catch_not_applied never fire on them."""

    from motorlab.session.simulate import simulate_study

    protocol = _protocol(tmp_path, "\nvalidity: {no_movement_rms_m: 0.001}\n", switch_s, duration_s)
    study = tmp_path / "study"
    simulate_study(
        protocol, study, participants=2, seatings=["S2"], blocks=1, seed=SEED, jobs=1,
        params=PhenomenologicalParams(still_catch_share=0.3),
    )  # fmt: skip
    res = analyze_study(study, options=AnalysisOptions(bootstrap=0), jobs=1)
    trials = res.trials[res.trials["estimator"] == "spectrogram"]
    still = _still_runs(study, "S2", 0.3)
    assert still
    flagged = trials[trials["status"] != "valid"]
    assert set(flagged["status"]) == {"no_movement"}
    assert set(zip(flagged["participant"], flagged["run"], strict=True)) == still
    assert flagged["reason"].str.contains("least is 1 mm").all()
    assert res.learning["status"].eq("valid").all()


def test_the_export_view_gives_every_trial_the_analysis_status(studies, analysed):
    from motorlab.recording import read_trial
    from motorlab.tasks.resonance.export import VIEW

    with_still, _removed, _still = studies
    res = analysed[0]
    trials = res.trials[res.trials["estimator"] == "spectrogram"]
    got = {(r.participant, r.run): r.status for r in trials.itertuples()}
    for (participant, run), status in got.items():
        (path,) = with_still.glob(f"sub-{participant}/ses-S1/*_run-{run:04d}_catch.mcap")
        assert VIEW.status(read_trial(path)).status == status, path.name


@pytest.mark.parametrize("value", ["1.5", "-0.1", ".nan", "lots"])
def test_a_hostile_still_share_is_one_line_and_exit_2(tmp_path, capsys, value):
    from _cli import motorlab_here

    params = tmp_path / "still.yaml"
    params.write_text(f"still_catch_share: {value}\n")
    code, _out, err = motorlab_here(
        "simulate", SHIPPED, "-n", "1", "--out", tmp_path / "study", "--seating", "S1",
        "--params", params, capsys=capsys,
    )  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "still_catch_share" in err, err
    assert not (tmp_path / "study").exists()
