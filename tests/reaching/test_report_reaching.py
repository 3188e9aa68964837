"""``motorlab report`` of a reaching study: both files, every section, captions from the data.

Two designs, with different trial counts and participants, so that a caption copied from one
study would be wrong for the other: four phases (with the error clamp), the reaching tests'
shared study simulated and analysed by the real commands, and its report written by the real
command (tests/reaching/conftest.py); and three (without the error clamp), the fixture of
``tests/_reach_results.py``: a small study simulated (in this process) from a shortened
spontaneous-recovery protocol, its tables written from the learner's truth and
``fit_state_space``.  Chromium and pdftoppm are skipped when absent, except under
CI (``CI=true``).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from _cli import motorlab_in_process
from _reach_results import short_protocol, simulate, write_results

from motorlab.recording import read_trial
from motorlab.report.html import render_html
from motorlab.tasks.reaching.report import (
    PATH_GROUPS,
    build_reaching_report,
    load_reaching_results,
)

#: The shared study's phases (tests/reaching/conftest.py).
FOUR = {"baseline": 16, "adaptation": 96, "de-adaptation": 10, "error-clamp": 32}
THREE = {"baseline": 16, "adaptation": 48, "de-adaptation": 6}
SECTIONS = (
    "Summary of findings",
    "Provenance",
    "Analysis options",
    "Problems found",
    "Study overview",
    "Learning curves",
    "Adaptation and the state-space fits",
    "Lateral error per block",
    "Trajectories",
    "State-space fits",
    "Two-state model",
    "One-state comparison",
    "Least squares and EM with state noise",
    "Hidden states",
    "One state or two",
    "Statistics",
)


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"{tool} is required under CI")
        pytest.skip(f"{tool} not installed")
    return path


@pytest.fixture(scope="module")
def four(recovery_study):
    """(study, results) of the shared study: 3 participants, the phases of ``FOUR``."""
    assert recovery_study.lengths == list(FOUR.values())
    return recovery_study.study, recovery_study.out


@pytest.fixture(scope="module")
def three(tmp_path_factory):
    folder = tmp_path_factory.mktemp("three")
    protocol = short_protocol(folder, THREE, drop=("error-clamp",))
    study = simulate(folder, protocol, participants=2)
    return study, write_results(study, folder / "results")


@pytest.fixture(scope="module")
def written(recovery_report):
    """(the real ``motorlab report`` run, its folder) of ``four``'s report, HTML and PDF."""
    assert recovery_report.pdf.parent == recovery_report.html.parent
    return recovery_report.done, recovery_report.html.parent


def test_report_command_writes_html_and_pdf(written):
    done, out = written
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [
        f"wrote {out / 'report.html'}",
        f"wrote {out / 'report.pdf'}",
    ]
    assert done.stderr == ""  # nothing left out: every table and the study were there
    assert (out / "report.pdf").read_bytes().startswith(b"%PDF")
    html = (out / "report.html").read_text()
    # learning curves, lateral error, hand paths, hidden states
    assert html.count("<img") == 4 and "data:image/png;base64," in html
    assert "<script" not in html and "http://" not in html.replace("http://www.w3.org", "")


def test_every_section_is_in_both_files(written):
    from pypdf import PdfReader

    _, out = written
    html = (out / "report.html").read_text()
    pdf = PdfReader(out / "report.pdf")
    outline = [item.title for item in _flat(pdf.outline)]
    for section in SECTIONS:
        assert section in html, section
        assert any(section in title for title in outline), (section, outline)


def _flat(items):
    for item in items:
        if isinstance(item, list):
            yield from _flat(item)
        else:
            yield item


def _paragraphs(report) -> str:
    from motorlab.report.document import Figure, Paragraph, Table

    parts = []
    for b in report.blocks:
        if isinstance(b, Paragraph):
            parts.append(b.text)
        elif isinstance(b, Figure | Table):
            parts.append(b.caption)
    return "\n".join(parts)


def _html_text(path) -> str:
    """The text of an HTML report: tags dropped, entities decoded, spaces collapsed."""
    import html

    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", "", path.read_text())))


def test_captions_come_from_the_data(four, three, written):
    # ``four``'s captions as the command wrote them (its HTML), ``three``'s as built here.
    _, out = written
    text4 = _html_text(out / "report.html")
    text3 = _paragraphs(build_reaching_report(load_reaching_results(three[1])))
    assert (
        "3 participant(s), 4 phases: baseline (16 trials), adaptation (96 trials), "
        "de-adaptation (10 trials), error-clamp (32 trials)."
    ) in text4
    assert (
        "2 participant(s), 3 phases: baseline (16 trials), adaptation (48 trials), "
        "de-adaptation (6 trials)."
    ) in text3
    assert "in the error-clamp phase 'error-clamp' (32 trials)" in text4
    assert "Spontaneous recovery appears" in text4 or "Spontaneous recovery does not" in text4
    assert "no error-clamp phase (3 phases: baseline, adaptation, de-adaptation)" in text3
    assert "spontaneous recovery cannot be assessed" in text3
    # Figure captions count what is there.
    assert (
        "Shaded: the 4 phases (baseline 16, adaptation 96, de-adaptation 10, error-clamp "
        "32 trials)" in text4
    )
    assert "Shaded: the 3 phases (baseline 16, adaptation 48, de-adaptation 6 trials)" in text3
    assert "mean over 3 participants" in text4 and "mean over 2 participants" in text3
    # The time constants and the ANOVA are the tables' own numbers.
    import pandas as pd

    from motorlab.report.document import fmt

    fits = pd.read_csv(four[1] / "fits.csv")
    group = fits[(fits.participant == "group") & (fits.model == "two-state")].iloc[0]
    assert f"slow time constant {fmt(group.tau_slow_trials)} [" in text4
    assert f"fast time constant {fmt(group.tau_fast_trials)} [" in text4
    anova = pd.read_csv(four[1] / "anova.csv").iloc[0]
    assert f"F({fmt(anova.df1)}, {fmt(anova.df2)}) = {fmt(anova.F)}" in text4


def test_missing_tables_are_named_not_fatal(four, tmp_path, capsys):
    # main() in this process: the command's own process runs in the fixture ``written``.
    study, results = four
    partial = tmp_path / "results"
    shutil.copytree(results, partial)
    for name in ("curves", "blocks", "anova", "pairwise"):
        (partial / f"{name}.csv").unlink()
    args = ("report", partial, "--study", study, "-o", tmp_path / "r.html")
    done = motorlab_in_process(*args, capsys=capsys)
    assert done.returncode == 0, done.stderr
    left = [line for line in done.stderr.splitlines() if line.startswith("left out: ")]
    for name in ("curves.csv", "blocks.csv", "anova.csv", "pairwise.csv"):
        assert any(name in line and "missing" in line for line in left), (name, left)
    html = (tmp_path / "r.html").read_text()
    assert "curves.csv is missing, so the learning curves are left out." in html
    assert "State-space fits" in html and "Trajectories" in html  # the rest is still there


def test_without_the_study_the_paths_are_left_out(four, tmp_path, capsys):
    _, results = four
    args = ("report", results, "--study", tmp_path / "gone", "-o", tmp_path / "r.html")
    done = motorlab_in_process(*args, capsys=capsys)
    assert done.returncode == 0, done.stderr
    assert "left out: The study folder" in done.stderr and "hand paths" in done.stderr
    assert (tmp_path / "r.html").read_text().count("<img") == 3  # no hand paths


def test_hand_paths_are_the_trial_files_samples(four):
    from motorlab.tasks.reaching.report import reaching_extras

    study, results = four
    data = load_reaching_results(results)
    extras = reaching_extras(study, data)
    assert extras.notes == ()
    assert [g for g in PATH_GROUPS if any(p.group == g for p in extras.paths)] == list(PATH_GROUPS)
    first_counter = [p for p in extras.paths if p.group == "first counter-exposure trial"]
    t = data.trials
    counter = t[(t.participant == "P01") & (t.phase_kind == "counter_exposure")]
    assert [p.run for p in first_counter] == [int(counter.run.min())]
    for p in extras.paths[:3]:
        record = read_trial(
            study / f"sub-{p.participant}/ses-reach/"
            f"sub-{p.participant}_ses-reach_run-{p.run:04d}_reach.mcap"
        )
        np.testing.assert_array_equal(p.x_m, record.samples["x_m"])
        assert p.target_m == tuple(record.metadata["target_m"])
        assert p.target_radius_m == 0.006  # the protocol's target circle


def test_resonance_results_still_get_the_resonance_report(tmp_path):
    from motorlab.tasks.reaching.report import read_task

    (tmp_path / "analysis.json").write_text('{"format": "motorlab-analysis/2"}')
    assert read_task(tmp_path) == "resonance"
    (tmp_path / "analysis.json").write_text('{"task": "reaching"}')
    assert read_task(tmp_path) == "reaching"


def test_html_and_pdf_render(written, tmp_path):
    chromium, pdftoppm = need("chromium"), need("pdftoppm")
    _, out = written
    shot = tmp_path / "shot.png"
    subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--hide-scrollbars",
            "--window-size=1100,4000",
            f"--screenshot={shot}",
            (out / "report.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=False,
    )
    assert shot.is_file() and shot.stat().st_size > 50_000
    subprocess.run(
        [pdftoppm, "-r", "40", "-png", out / "report.pdf", tmp_path / "page"],
        check=True,
        timeout=120,
    )
    assert len(list(tmp_path.glob("page-*.png"))) >= 4
    assert render_html  # the same renderer the resonance report uses
