"""Tracking trial validity: the rule on trials built here, the protocol's section, and a
simulated study whose protocol excludes trials, through analyze and report.

The rule's trials are written out from their definition (a hand on a 1 Hz sine of known
amplitude, a force cut at a known level on known ticks), so the expected status follows from the
numbers in the test.  Rates, lead-in and period are not the shipped protocols'.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab, motorlab_here, motorlab_in_process

from motorlab.tasks.tracking.layout import LAYOUT, PHASE_ANALYSED
from motorlab.tasks.tracking.validity import TrackingValidity, record_status

ROOT = Path(__file__).resolve().parents[3]
SYSTEM = ROOT / "protocols" / "tracking-system.yaml"
RATE, LEAD, PERIOD = 400.0, 2.0, 5.0
META = {"rate_hz": RATE, "lead_in_s": LEAD, "period_s": PERIOD}


def trial(amplitude_m: float = 0.02, *, before_lead_m: float = 0.05) -> np.ndarray:
    """12 s: a 2 s lead-in, then two 5 s periods; the hand x on a 1 Hz sine (RMS A/sqrt 2),
    a large sweep during the lead-in only (not analysed)."""
    n = int(12 * RATE)
    s = np.zeros(n, dtype=LAYOUT.dtype)
    t = np.arange(n) / RATE
    s["t_s"] = t
    s["hand_x_m"] = np.where(t < LEAD, before_lead_m, amplitude_m) * np.sin(2 * np.pi * t)
    s["phase"] = np.where(t < LEAD, 0, PHASE_ANALYSED)
    s["envelope"] = 1.0
    return s


def status(samples, events=(), **validity):
    return record_status(samples, META, list(events), validity=TrackingValidity(**validity))


def test_a_moving_hand_is_valid():
    assert status(trial()).valid


def test_no_movement_is_the_rms_excursion_in_the_analysed_window():
    # 2.5 mm amplitude is 1.77 mm RMS: below the default 2 mm; the lead-in's sweep is ignored.
    got = status(trial(0.0025))
    assert got.status == "no_movement" and "1.8 mm RMS" in got.reason
    assert status(trial(0.0025), no_movement_rms_m=0.0017).valid
    # Both axes count: the same sine on y too is 2.5 mm RMS.
    s = trial(0.0025)
    s["hand_y_m"] = s["hand_x_m"]
    assert status(s).valid


def test_force_saturated_is_the_time_the_guard_held_the_plants_force_back():
    s = trial()
    s["render_x_n"] = 2.0
    s["force_x_n"] = 2.0
    s["render_x_n"][1000:1099], s["force_x_n"][1000:1099] = 9.0, 8.0  # 99 ticks: 0.2475 s
    assert status(s).valid
    s["render_y_n"][1099], s["force_y_n"][1099] = 9.0, 8.0  # the 100th tick, on y
    got = status(s)
    assert got.status == "force_saturated" and "0.25 s" in got.reason
    assert status(s, saturated_s=0.26).valid
    s["envelope"][1000:1100] = 0.5  # a fade is not the guard holding the force back
    assert status(s).valid


def test_an_abort_is_dropped_first():
    got = status(trial(0.0), [{"t_s": 3.0, "type": "abort"}])
    assert got.status == "dropped"


def test_the_rule_and_its_defaults():
    rule = TrackingValidity().rule()
    assert rule.exclude == {"no_movement", "force_saturated", "dropped"}
    assert TrackingValidity(exclude=["dropped"]).rule().exclude == {"dropped"}


@pytest.mark.parametrize(
    ("section", "expected"),
    [
        ("{exclude: [no_move]}", "validity: "),
        ("{exclude: [catch_not_applied]}", "validity: "),
        ("{no_movement_rms_m: 1e300}", "validity.no_movement_rms_m: expected a number <= 1"),
        ("{no_movement_rms_m: .nan}", "validity.no_movement_rms_m: expected a finite number"),
        ("{saturated_s: 1e300}", "validity.saturated_s: expected a number <= 120"),
        ("{warn_excluded_fraction: -1}", "validity.warn_excluded_fraction: expected a number"),
        ("{warn_excluded_fraction: half}", "validity.warn_excluded_fraction: expected a number"),
        ("nothing", "validity: expected a mapping"),
    ],
)
def test_hostile_sections_are_one_located_line_and_exit_2(tmp_path, capsys, section, expected):
    text = SYSTEM.read_text()
    path = tmp_path / "p.yaml"
    path.write_text(text + f"\nvalidity: {section}\n")
    code, out, err = motorlab_here("protocol", "validate", path, capsys=capsys)
    line = len(text.splitlines()) + 2
    assert code == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert f"p.yaml:{line}: {expected}" in err, err


#: The shipped system protocol's plants and phases, its trials cut from 30 s (10 s lead-in,
#: one 20 s period) to 7.5 s (2.5 s lead-in, one 5 s period; the sines on prime multiples of 0.2 Hz)
#: and its phases from 4 + 8 + 4 trials to 1 + 2 + 1: the rule is checked, not the fits.
SHORT = (
    ("trial_s: 30.0", "trial_s: 7.5"),
    ("period_s: 20.0", "period_s: 5.0"),
    ("lead_in_s: 10.0", "lead_in_s: 2.5"),
    ("[0.25, 0.55, 0.85, 1.15, 1.55, 2.05]", "[0.4, 0.6, 1.0, 1.4, 2.2, 2.6]"),
    ("name: baseline, trials: 4", "name: baseline, trials: 1"),
    ("name: exposure, trials: 8", "name: exposure, trials: 2"),
    ("name: after-effect, trials: 4", "name: after-effect, trials: 1"),
)
TRIALS_EACH = 4


@pytest.fixture(scope="module")
def strict(tmp_path_factory):
    """The system protocol (shortened) asking for more movement than the simulated trackers
    make (their hands move about 15 mm RMS): every trial is no_movement under a 50 mm
    threshold, none under the default 2 mm (test_chain.py's studies).  Simulated in this
    process; analysed by a real ``motorlab analyze`` process, whose summary line is checked."""
    from motorlab.tasks.tracking.simulate import simulate_tracking_study

    work = tmp_path_factory.mktemp("strict")
    text = SYSTEM.read_text()
    for old, new in SHORT:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    protocol = work / "strict.yaml"
    protocol.write_text(text + "\nvalidity: {no_movement_rms_m: 0.05}\n")
    simulate_tracking_study(protocol, work / "study", participants=2, seed=3)
    done = motorlab("analyze", work / "study", "--out", work / "results", "--bootstrap", "5")
    assert done.returncode == 0, done.stderr
    return work, done


def test_excluded_trials_keep_their_rows_and_leave_the_fits(strict):
    work, done = strict
    trials = pd.read_csv(work / "results" / "trials.csv")
    n = 2 * TRIALS_EACH
    assert len(trials) == n and (trials["status"] == "no_movement").all()
    assert trials["excluded"].all() and trials["rms_error_m"].isna().all()
    assert trials["reason"].str.contains("least is 50 mm").all()
    assert f"analysed 0 tracking trials of 2 participants; {n} excluded" in done.stdout
    blocks = work / "results" / "blocks.csv"
    assert not blocks.exists() or blocks.stat().st_size <= 1


def test_the_report_warns_on_its_first_page(strict, capsys):
    from pypdf import PdfReader

    work, _done = strict
    done = motorlab_in_process("report", work / "results", "-o", work / "r.html", "-o",
                               work / "r.pdf", capsys=capsys)  # fmt: skip
    assert done.returncode == 0, done.stderr
    html = (work / "r.html").read_text()
    n = TRIALS_EACH
    assert html.index(f"participant P01: {n} of {n} trials excluded") < html.index("Contents")
    first = re.sub(r"\s+", " ", PdfReader(work / "r.pdf").pages[0].extract_text())
    assert f"Warning: participant P02: {n} of {n} trials excluded" in first
    assert "Trials and their validity" in html and "no_movement" in html


def test_the_export_view_gives_the_analysis_status(strict):
    from motorlab.recording import read_trial
    from motorlab.tasks.tracking.export import VIEW

    work, _done = strict
    files = sorted((work / "study").rglob("*.mcap"))
    assert files and all(VIEW.status(read_trial(f)).status == "no_movement" for f in files[:3])
