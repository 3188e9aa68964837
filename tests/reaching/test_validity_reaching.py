"""Trial validity of reaching: each status from what the trial recorded, the protocol's rule,
and a simulated study with scripted no-starts and timeouts through analysis, report and exports.

References are outside the code under test: the trial files' own events (read with
:func:`motorlab.recording.read_trial`), the manifests' ``trial_dropped`` events, the force
values written into a trial by the test, and the analysis of the same study with the invalid
trials removed (files deleted, manifest entries left; no-start events taken out).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process, one_line_error
from _reaching import SMALL, reaching_text

from motorlab.analysis.validity import ValidityRule
from motorlab.recording import StudyLayout, read_trial
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.learner import (
    ReachingLearner,
    ReachingLearnerParams,
    exposure_perturbation,
    scripted_outcome,
    target_position_m,
)
from motorlab.tasks.reaching.live import feedback_message
from motorlab.tasks.reaching.schedule import compile_reaching_schedule
from motorlab.tasks.reaching.simulate import reach_samples
from motorlab.tasks.reaching.study import (
    TRIALS_COLUMNS,
    dropped_rows,
    for_fits,
    participant_fits,
    trials_table,
)
from motorlab.tasks.reaching.validity import (
    SATURATED_MIN_S,
    ReachChecks,
    ReachingValidity,
    reach_status,
    speed_verdict,
)

#: Resamples of the analyses: the checks read the point estimates (a wrong exclusion moves
#: ``residual_sd``, test_the_same_trials_kept_in_would_change_the_fits) and compare the
#: interval columns of two analyses for equality, which a few resamples do as well as many.
BOOT = 3
PARTICIPANTS = 2
SCRIPTED = {"no_start_fraction": 0.05, "timeout_fraction": 0.05}  # 10 % of the reaches


# ------------------------------------------------------------------------- one reach


@pytest.fixture(scope="module")
def protocol():
    return load_protocol(SMALL, task="reaching")


def _reach(protocol, rendered: str, *, duration_s=None):
    """(samples, metadata, events) of the first simulated reach of ``rendered``."""
    plan = compile_reaching_schedule(protocol, "P01", seed=3)
    learner = ReachingLearner(ReachingLearnerParams(), participant="P01", seed=3,
                              exposure=exposure_perturbation(plan.trials))  # fmt: skip
    trial = next(t for t in plan.trials if t.rendered == rendered)
    target = target_position_m(trial.direction_deg, protocol.targets.distance_m)
    result = learner.reach(trial, start_m=np.zeros(2), target_m=target,
                           rate_hz=protocol.rates.haptic_hz, duration_s=duration_s)  # fmt: skip
    samples, events = reach_samples(protocol, result, go_delay_s=0.2)
    return samples, {"rate_hz": float(protocol.rates.haptic_hz)}, events


def test_the_statuses_literal_and_the_defaults_agree():
    literal = ReachingValidity.model_fields["exclude"].annotation.__args__[0].__args__[0]
    assert set(literal.__args__) == set(ReachingValidity.STATUSES)
    assert ReachingValidity().rule().exclude == {"no_start", "dropped", "timeout",
                                                 "force_saturated"}  # fmt: skip


def test_a_good_reach_is_valid_and_speed_feedback_gives_too_fast_or_too_slow(protocol):
    samples, meta, events = _reach(protocol, "none")
    checks = ReachChecks.of(protocol)  # too_fast 0.3 s, too_slow 0.6 s: the 0.4 s reach is good
    assert reach_status(samples, meta, events, checks).status == "valid"
    fast = ReachChecks(too_fast_s=5.0)
    slow = ReachChecks(too_slow_s=0.01)
    assert reach_status(samples, meta, events, fast).status == "too_fast"
    assert reach_status(samples, meta, events, slow).status == "too_slow"
    # the live feedback the participant saw is the same verdict
    for checks, word in ((fast, "Too fast"), (slow, "Too slow")):
        timing = protocol.timing.model_copy(update={"too_fast_s": checks.too_fast_s,
                                                    "too_slow_s": checks.too_slow_s})  # fmt: skip
        shown = feedback_message(protocol.model_copy(update={"timing": timing}), samples,
                                 meta["rate_hz"])  # fmt: skip
        assert shown == word
        assert speed_verdict(timing, samples, meta["rate_hz"]) == word.lower().replace(" ", "_")
    # a peak-speed window decides instead of the movement time
    window = ReachChecks(too_fast_s=5.0, peak_speed_m_s=(0.01, 10.0))
    assert reach_status(samples, meta, events, window).status == "valid"


def test_a_slow_reach_times_out_as_a_live_one_and_timeout_comes_before_force(protocol):
    samples, meta, events = _reach(protocol, "curl", duration_s=4.5)
    types = [e["type"] for e in events]
    assert "timeout" in types and "movement_s" not in events[-1]
    rate = meta["rate_hz"]
    # the file ends at the first late tick, max_movement_s after the go cue
    go = next(e["t_s"] for e in events if e["type"] == "go")
    assert samples["t_s"][-1] - go == pytest.approx(protocol.timing.max_movement_s + 1 / rate)
    status = reach_status(samples, meta, events, ReachChecks(saturated_s=1e-3))
    assert status.status == "timeout" and "1.5 s" not in status.reason  # no limit given
    # a file written before the event was: the TIMEOUT state code says it
    old = [e for e in events if e["type"] != "timeout"]
    assert reach_status(samples, meta, old, ReachChecks()).status == "timeout"
    assert reach_status(samples, meta, [{"type": "no_start"}], ReachChecks()).status == "no_start"


def test_force_saturated_needs_ticks_at_the_cap_for_10_ms(protocol):
    samples, meta, events = _reach(protocol, "curl")
    checks = ReachChecks.of(protocol)
    assert checks.saturated_s == SATURATED_MIN_S
    # a simulated reach records the field's force as sent (no guard): never held back
    assert float(np.hypot(samples["force_x_n"], samples["force_y_n"]).max()) > 2.0
    assert reach_status(samples, meta, events, checks).valid
    # written ticks where the guard sent 4 N of the field's 8 N at a full envelope: one short
    # of 10 ms is no saturation, 10 ms is
    flat = samples.copy()
    for name in ("force_x_n", "force_y_n", "field_x_n", "field_y_n"):
        flat[name] = 0.0
    flat["envelope"] = 1.0
    need = round(SATURATED_MIN_S * meta["rate_hz"])
    flat["field_x_n"][100 : 100 + need] = 8.0
    flat["force_x_n"][100 : 100 + need - 1] = 4.0
    flat["force_x_n"][100 + need - 1] = 8.0
    assert reach_status(flat, meta, events, checks).valid
    flat["force_x_n"][100 : 100 + need] = 4.0
    got = reach_status(flat, meta, events, checks)
    assert got.status == "force_saturated" and "0.01 s" in got.reason
    # a fade or the guard's ramp-down is no hold; the guard's own recorded count is evidence
    faded = flat.copy()
    faded["envelope"][100] = 0.5
    assert reach_status(faded, meta, events, checks).valid
    assert reach_status(faded, {**meta, "force_saturated_ticks": need}, events, checks).status == (
        "force_saturated"
    )


def test_dropped_rows_take_the_sessions_reason_and_survive_junk_events():
    rule = ReachingValidity().rule()
    entries = [{"run": 3, "phase": "exposure", "phase_kind": "exposure", "catch": None}]
    events = [
        {"type": "trial_dropped", "run": 3, "reason": "no_start"},
        {"type": "trial_dropped", "run": 3, "reason": "escape", "phase": "exposure"},
        {"type": "trial_dropped", "run": "3", "reason": "no_start"},  # junk: no row
        {"type": "trial_dropped", "run": True},  # junk
        {"type": "trial_dropped", "run": 9},  # no reason, no entry
        "not an event",
        {"type": "paused", "run": 3},
    ]
    rows = dropped_rows("P01", events, entries, rule)
    assert [(r["run"], r["status"], r["excluded"], r["phase"]) for r in rows] == [
        (3, "no_start", True, "exposure"), (3, "dropped", True, "exposure"),
        (9, "dropped", True, None),
    ]  # fmt: skip
    assert "escape" in rows[1]["reason"] and "no reason" in rows[2]["reason"]
    # under a rule that keeps dropped trials they are still no trial of the fits' schedule
    keep = dropped_rows("P01", events[:1], entries, ValidityRule(frozenset(), 0.2))
    table = trials_table(keep)
    assert list(table.columns) == list(TRIALS_COLUMNS) and not table["excluded"].any()
    assert len(for_fits(table)) == 0


# ---------------------------------------------------------------------- the protocol


def _cli(first: bool, *args, capsys):
    """``motorlab ARGS`` as a real process for the first case of a parametrized test (the
    command's exit code and stderr as a user sees them), in this process for the others."""
    return motorlab(*args) if first else motorlab_in_process(*args, capsys=capsys)


HOSTILE_SECTIONS = [
    ({"exclude": ["bogus"]}, "validity.exclude[0]: expected 'no_start'"),
    ({"exclude": "timeout"}, "validity.exclude: expected a list"),
    ({"warn_excluded_fraction": 1e300}, "validity.warn_excluded_fraction: expected a number"),
    ({"warn_excluded_fraction": float("nan")}, "expected a finite number"),
    ({"warn_excluded_fraction": "lots"}, "found the text 'lots'"),
    ("everything", "validity: expected a mapping"),
    ({"exclude": ["timeout"], "threshold": 0.1}, "validity.threshold: unknown key"),
]


@pytest.mark.parametrize(("section", "expected"), HOSTILE_SECTIONS)
def test_a_hostile_validity_section_is_one_located_line(tmp_path, capsys, section, expected):
    path = tmp_path / "p.yaml"
    path.write_text(reaching_text({("validity",): section}))
    first = (section, expected) == HOSTILE_SECTIONS[0]
    line = one_line_error(_cli(first, "protocol", "validate", path, capsys=capsys))
    lines = path.read_text().splitlines()
    at = next(i for i, text in enumerate(lines, 1) if text.startswith("validity:"))
    end = next((i for i, text in enumerate(lines, 1) if i > at and text[:1].isalpha()),
               len(lines) + 1)  # fmt: skip
    named = int(line.split("p.yaml:", 1)[1].split(":", 1)[0])
    assert at <= named < end, line  # a line of the validity section
    assert expected in line, line


HOSTILE_SHARES = [
    "no_start_fraction: 1.0e300\n",
    "timeout_fraction: .nan\n",
    "timeout_fraction: lots\n",
    "no_start_fraction: -0.1\n",
    "no_start_fraction: 0.6\ntimeout_fraction: 0.6\n",
]


@pytest.mark.parametrize("params", HOSTILE_SHARES)
def test_hostile_scripted_shares_are_refused_in_one_line(tmp_path, capsys, params):
    (tmp_path / "params.yaml").write_text(params)
    done = _cli(params == HOSTILE_SHARES[0], "simulate", SMALL, "-n", 1, "-o", tmp_path / "s",
                "--params", tmp_path / "params.yaml", capsys=capsys)  # fmt: skip
    assert "fraction" in one_line_error(done)
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").rglob("*.mcap"))


# ---------------------------------------------------- a study with scripted invalid trials


def _simulate(protocol_path: Path, study: Path, n: int, params: dict) -> Path:
    """The study simulated by a real ``motorlab simulate --params`` process (the one run of a
    successful reaching ``--params`` on the command line)."""
    (study.parent / "params.yaml").write_text("".join(f"{k}: {v}\n" for k, v in params.items()))
    done = motorlab("simulate", protocol_path, "-n", n, "-o", study, "-j", "1", "--params",
                    study.parent / "params.yaml", "--seed", 5)  # fmt: skip
    assert done.returncode == 0, done.stderr
    return study


def _analyze(study: Path, out: Path) -> Path:
    """What ``motorlab analyze STUDY --out OUT --bootstrap BOOT`` writes, in this process (the
    command's own process path is test_analyze_reaching.py's)."""
    from motorlab.tasks.reaching.batch import (
        ReachingOptions,
        analyze_reaching_study,
        write_reaching_results,
    )

    results = analyze_reaching_study(study, options=ReachingOptions(bootstrap=BOOT), jobs=1)
    write_reaching_results(results, out)
    return out


def _manifests(study: Path):
    return sorted(study.glob("sub-*/ses-reach/session.json"))


def _recorded_statuses(study: Path) -> dict:
    """(participant, run) -> 'timeout' for every trial file that recorded a timeout event."""
    out = {}
    for f in StudyLayout(study).iter_trial_files():
        if any(e["type"] == "timeout" for e in read_trial(f.path).events):
            out[(f.participant, f.run)] = "timeout"
    return out


def _no_starts(study: Path) -> list:
    found = []
    for path in _manifests(study):
        m = json.loads(path.read_text())
        found += [(m["participant"], e["run"]) for e in m["events"]
                  if e.get("type") == "trial_dropped" and e.get("reason") == "no_start"]  # fmt: skip
    return sorted(found)


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """A 2-participant study of the small protocol with 10 % scripted invalid reaches, and the
    same study with those trials removed, both analysed."""
    folder = tmp_path_factory.mktemp("validity")
    study = _simulate(SMALL, folder / "study", PARTICIPANTS, SCRIPTED)
    removed = folder / "removed"
    shutil.copytree(study, removed)
    for participant, run in _recorded_statuses(study):
        next(removed.glob(f"sub-{participant}/ses-reach/*run-{run:04d}_reach.mcap")).unlink()
    for path in _manifests(removed):
        m = json.loads(path.read_text())
        m["events"] = [e for e in m["events"] if e.get("type") != "trial_dropped"]
        path.write_text(json.dumps(m))
    return study, _analyze(study, folder / "out"), removed, _analyze(removed, folder / "out-r")


def test_about_a_tenth_of_the_reaches_are_scripted_and_the_trials_table_has_each(scripted):
    study, out, _, _ = scripted
    timeouts, no_starts = _recorded_statuses(study), _no_starts(study)
    planned = PARTICIPANTS * 54
    assert 0.05 * planned <= len(timeouts) + len(no_starts) <= 0.16 * planned
    assert timeouts and no_starts
    # the draws are the learner's scripted outcomes for those runs, and nothing else
    params = ReachingLearnerParams(**SCRIPTED)
    for participant, run in no_starts:
        assert scripted_outcome(params, 5, participant, run) == "no_start"
    t = pd.read_csv(out / "trials.csv", keep_default_na=False)
    got = {(r.participant, r.run): r.status for r in t.itertuples() if r.status != "valid"}
    assert sorted(k for k, v in got.items() if v == "no_start") == no_starts
    assert {k: v for k, v in got.items() if v == "timeout"} == timeouts
    assert set(got.values()) == {"no_start", "timeout"}
    bad = t[t["status"] != "valid"]
    assert bad["excluded"].map(str).eq("True").all() and bad["reason"].ne("").all()
    assert t[t["status"] == "valid"]["reason"].eq("").all()
    assert (t[t["status"] == "no_start"]["file"] == "").all()
    assert len(t) == planned + len(no_starts)


def test_excluded_trials_are_out_of_the_fits_which_equal_those_without_them(scripted):
    _, out, _, out_removed = scripted
    fits = pd.read_csv(out / "fits.csv")
    fits_removed = pd.read_csv(out_removed / "fits.csv")
    assert len(fits) == 2 * (PARTICIPANTS + 1)  # two models for each participant and the group
    pd.testing.assert_frame_equal(fits, fits_removed)
    curves = pd.read_csv(out / "curves.csv")
    pd.testing.assert_frame_equal(curves, pd.read_csv(out_removed / "curves.csv"))
    t = pd.read_csv(out / "trials.csv", keep_default_na=False)
    timeouts = t[t["status"] == "timeout"]
    merged = curves.merge(timeouts[["participant", "run"]], on=["participant", "run"])
    assert len(merged) == len(timeouts) and merged["measured"].isna().all()
    assert merged["error"].isna().all()


def test_the_same_trials_kept_in_would_change_the_fits(scripted):
    """What the analysis did before trials had a status: every recorded trial measured."""
    _, out, _, out_removed = scripted
    t = pd.read_csv(out / "trials.csv", keep_default_na=True)
    t["catch"] = t["catch"].where(t["catch"].notna(), None)
    recorded = t[t["file"].notna()]
    who = recorded[recorded["participant"] == recorded.loc[recorded["status"] == "timeout",
                                                            "participant"].iloc[0]]  # fmt: skip
    kept, _, _ = participant_fits(who.assign(excluded=False), n_boot=BOOT, seed=0, gain="fit")
    removed = pd.read_csv(out_removed / "fits.csv")
    mine = removed[removed["participant"] == who["participant"].iloc[0]]
    two = next(r for r in kept if r["model"] == "two-state")
    assert not math.isclose(two["residual_sd"], float(mine[mine.model == "two-state"]
                                                      ["residual_sd"].iloc[0]), rel_tol=1e-9)  # fmt: skip


def test_blocks_leave_the_excluded_trials_out_but_keep_their_places(scripted):
    _, out, _, _ = scripted
    t = pd.read_csv(out / "trials.csv", keep_default_na=True)
    blocks = pd.read_csv(out / "blocks.csv")
    recorded = t[t["file"].notna()].sort_values("run")
    checked = 0
    for (participant, phase), sub in recorded.groupby(["participant", "phase"]):
        block = np.arange(len(sub)) // 4 + 1  # block_trials: the protocol's 4 directions
        for b in np.unique(block):
            at = sub[(block == b) & ~sub["excluded"].to_numpy(bool)]["adaptation"].dropna()
            row = blocks[(blocks.participant == participant) & (blocks.phase == phase)
                         & (blocks.block == b)]  # fmt: skip
            assert int(row["n"].iloc[0]) == int((block == b).sum())
            expected = at.mean() if len(at) else math.nan
            assert np.isclose(row["adaptation"].iloc[0], expected, rtol=1e-12, equal_nan=True)
            checked += 1
    assert checked == len(blocks)


def test_the_report_counts_them_and_warns_on_its_first_page(scripted, tmp_path):
    from motorlab.analysis.validity import status_counts
    from motorlab.report.output import write_documents
    from motorlab.tasks.reaching.report import build_reaching_report, load_reaching_results

    _, out, _, _ = scripted
    data = load_reaching_results(out)
    report = build_reaching_report(data)
    table = next(b for b in report.blocks if getattr(b, "caption", "").startswith(
        "Trials per validity status"))  # fmt: skip
    t = pd.read_csv(out / "trials.csv", keep_default_na=False)
    by_hand = t.groupby(["participant", "phase"], sort=False)["status"]
    for row in table.rows:
        statuses = by_hand.get_group((row[0], row[1])).value_counts()
        cells = dict(zip(table.columns, row, strict=True))
        assert int(cells["trials"]) == statuses.sum()
        for status in ("valid", "no_start", "timeout"):
            assert int(cells.get(status, 0)) == statuses.get(status, 0)
    # the protocol's threshold (20 %) against the counts: a warning for each participant over it
    counts = status_counts(t.assign(excluded=t["excluded"].astype(str).eq("True")))
    over = sorted(set(counts[counts["excluded_fraction"] > 0.2]["participant"]))
    assert [w.split(":")[0] for w in report.warnings] == [f"participant {p}" for p in over]
    # a lower threshold in the record: every participant with an exclusion is warned of
    record = json.loads((out / "analysis.json").read_text())
    record["validity"]["warn_excluded_fraction"] = 0.01
    low = tmp_path / "out"
    shutil.copytree(out, low)
    (low / "analysis.json").write_text(json.dumps(record))
    low_report = build_reaching_report(load_reaching_results(low))
    write_documents(low_report, [tmp_path / "r.html", tmp_path / "r.pdf"])
    warned = low_report.warnings
    assert len(warned) == PARTICIPANTS
    html = (tmp_path / "r.html").read_text()
    assert html.index(warned[0].replace("'", "&#39;")) < html.index('<nav class="toc"')
    page1 = _pdf_page_text(tmp_path / "r.pdf", 1)
    assert "Warning: participant P01" in page1 and "Contents" in page1


def _pdf_page_text(path: Path, page: int) -> str:
    from pypdf import PdfReader

    return PdfReader(str(path)).pages[page - 1].extract_text()


def test_every_export_carries_the_status_of_every_trial(scripted, tmp_path, capsys):
    from scipy.io import loadmat

    study, _, _, _ = scripted
    timeouts = _recorded_statuses(study)
    for fmt in ("csv", "mat", "bids-motion"):
        done = motorlab_in_process("export", study, "--to", fmt, "--out", tmp_path / fmt,
                                   "-j", "1", capsys=capsys)  # fmt: skip
        assert done.returncode == 0, done.stderr
    index = pd.read_csv(tmp_path / "csv" / "reaches.csv", keep_default_na=False)
    got = {(r.participant, r.run): r.status for r in index.itertuples() if r.file}
    assert {k: v for k, v in got.items() if v != "valid"} == timeouts
    # the no-starts the sessions dropped: rows without a file (tests/export/test_dropped_export.py)
    no_file = index[index.file == ""]
    assert sorted(zip(no_file.participant, no_file.run, strict=True)) == _no_starts(study)
    assert set(no_file.status) == {"dropped"}
    assert index[index.status == "timeout"]["reason"].str.contains("did not reach").all()
    assert index[index.status == "valid"]["reason"].eq("").all()
    participant, run = next(iter(timeouts))
    mat = loadmat(tmp_path / "mat" / f"sub-{participant}_ses-reach.mat")
    trial = mat[f"run{run:04d}_reach"]
    assert str(trial["status"][0, 0][0]) == "timeout"
    assert "did not reach" in str(trial["status_reason"][0, 0][0])
    events = next((tmp_path / "bids-motion").glob(
        f"sub-{participant}/ses-reach/motion/*run-{run:04d}_events.tsv"))  # fmt: skip
    table = pd.read_csv(events, sep="\t")
    assert set(table["trial_status"]) == {"timeout"}
    sidecar = json.loads(next((tmp_path / "bids-motion").glob("task-*_events.json")).read_text())
    assert "trial_status" in sidecar and "trial_status_reason" in sidecar


def test_a_protocols_own_rule_decides_what_is_excluded_and_when_to_warn(tmp_path):
    """Not the shipped defaults: too fast reaches excluded, timeouts kept, a 5 % threshold (on
    the small protocol cut to 24 trials: the rule, not the fits, is what is checked)."""
    from _reaching import shortened

    from motorlab.tasks.reaching.batch import (
        ReachingOptions,
        analyze_reaching_study,
        write_reaching_results,
    )
    from motorlab.tasks.reaching.report import build_reaching_report, load_reaching_results
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    path = tmp_path / "p.yaml"
    path.write_text(reaching_text({
        ("timing", "too_fast_s"): 0.4,  # about half of the simulated 0.4 s reaches
        ("validity",): {"exclude": ["too_fast", "no_start"], "warn_excluded_fraction": 0.05},
    }, base=shortened(SMALL, tmp_path, [4, 8, 4, 4, 4])))  # fmt: skip
    simulate_reaching_study(path, tmp_path / "s", participants=2, seed=2, jobs=1,
                            params=ReachingLearnerParams(timeout_fraction=0.1))  # fmt: skip
    results = analyze_reaching_study(tmp_path / "s", options=ReachingOptions(bootstrap=2), jobs=1)
    t = results.trials
    statuses = set(t["status"])
    assert {"too_fast", "timeout"} <= statuses
    assert t["excluded"].eq(t["status"].eq("too_fast")).all()  # timeouts kept, by this rule
    assert results.record["validity"] == {"exclude": ["no_start", "too_fast"],
                                          "warn_excluded_fraction": 0.05}  # fmt: skip
    curves = results.curves
    fast = t[t["status"] == "too_fast"][["participant", "run"]]
    kept = t[t["status"] == "timeout"][["participant", "run", "adaptation"]]
    assert curves.merge(fast, on=["participant", "run"])["measured"].isna().all()
    merged = curves.merge(kept, on=["participant", "run"])
    assert np.array_equal(merged["measured"], merged["adaptation"], equal_nan=True)
    write_reaching_results(results, tmp_path / "out")
    warnings = build_reaching_report(load_reaching_results(tmp_path / "out")).warnings
    assert [w.split(":")[0] for w in warnings] == ["participant P01", "participant P02"]
    assert all("above the protocol's 5%" in w for w in warnings)


@pytest.mark.parametrize(
    "junk", [[1, "x", None, {"type": "trial_dropped", "run": "2"}], "junk", {}]
)
def test_hostile_manifest_events_give_no_rows_and_never_stop_the_analysis(tmp_path, junk):
    from _reaching import shortened

    from motorlab.tasks.reaching.batch import ReachingOptions, analyze_reaching_study
    from motorlab.tasks.reaching.simulate import simulate_reaching_study

    protocol = shortened(SMALL, tmp_path, [2, 2, 1, 1, 1])
    simulate_reaching_study(protocol, tmp_path / "s", participants=1, seed=3, jobs=1)
    manifest = next(iter(_manifests(tmp_path / "s")))
    m = json.loads(manifest.read_text())
    good = {"type": "trial_dropped", "run": 3, "reason": "escape", "ticks": 10, "events": []}
    m["events"] = [*junk, good] if isinstance(junk, list) else junk
    manifest.write_text(json.dumps(m))
    results = analyze_reaching_study(tmp_path / "s", options=ReachingOptions(bootstrap=2), jobs=1)
    t = results.trials
    expected = 1 if isinstance(junk, list) else 0
    assert int((t["status"] == "dropped").sum()) == expected
    assert len(t) == 7 + expected and t["file"].ne("").sum() == 7
    if expected:
        row = t[t["status"] == "dropped"].iloc[0]
        assert (row["run"], row["phase"], bool(row["excluded"])) == (3, "exposure", True)
        assert "escape" in row["reason"]
        assert "trials (and 1 dropped attempt) of 1 participants" in results.summary()
