"""The reaching tests' shared study: one short spontaneous-recovery study, simulated and
analysed by the real commands once per test process, read by the analysis's tests and the
simulate -> analyze -> report chain (tests that change it work on a copy), and its report,
written once by the real command and read by the chain's and the report's tests."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import NamedTuple

import pytest


class CommandStudy(NamedTuple):
    """A study and its results folder, and the ``motorlab`` runs that wrote them."""

    lengths: list[int]
    study: Path
    out: Path
    simulate_stderr: str
    analyze_stderr: str


@pytest.fixture(scope="session")
def recovery_study(tmp_path_factory) -> CommandStudy:
    """A short spontaneous-recovery study of 3 participants, simulated and analysed by the
    commands (``-j 2``, 4 resamples: the tests read the point estimates, and the intervals
    only for being there)."""
    from _cli import motorlab
    from _reaching import SHIPPED_REACHING, shortened

    folder = tmp_path_factory.mktemp("sr")
    # baseline 16, exposure 96, counter-exposure 10, error clamp 32: long enough an exposure
    # for the slow state to carry the recovery.
    lengths = [16, 96, 10, 32]
    shipped = {p.stem: p for p in SHIPPED_REACHING}["reaching-spontaneous-recovery"]
    proto = shortened(shipped, folder, lengths)
    study, out = folder / "study", folder / "out"
    simulated = motorlab("simulate", proto, "-n", 3, "-o", study, "-j", "2")
    assert simulated.returncode == 0, simulated.stderr
    analysed = motorlab("analyze", study, "--out", out, "--bootstrap", 4, "-j", "2")
    assert analysed.returncode == 0, analysed.stderr
    assert "analysed 462 reaching trials of 3 participants" in analysed.stdout
    return CommandStudy(lengths, study, out, simulated.stderr, analysed.stderr)


class CommandReport(NamedTuple):
    """The shared study's report files and the ``motorlab report`` run that wrote them."""

    html: Path
    pdf: Path
    done: subprocess.CompletedProcess


@pytest.fixture(scope="session")
def recovery_report(recovery_study, tmp_path_factory) -> CommandReport:
    """:func:`recovery_study`'s results, reported (HTML and PDF, the study's hand paths
    included) by the command as a real process: the one end-to-end run of the reaching
    report's command path, read by the chain's test and the report's tests."""
    from _cli import motorlab

    folder = tmp_path_factory.mktemp("sr-report")
    html, pdf = folder / "report.html", folder / "report.pdf"
    args = ("report", recovery_study.out, "--study", recovery_study.study, "-o", html, "-o", pdf)
    return CommandReport(html, pdf, motorlab(*args))


class CurlAnalysis(NamedTuple):
    """A short curl-channel study, its analysis with the model comparison's and the
    diagnosis's options, and that analysis's report."""

    study: Path
    out: Path
    report: Path
    analyze_stderr: str
    report_stderr: str


@pytest.fixture(scope="session")
def curl_analysis(tmp_path_factory) -> CurlAnalysis:
    """A curl-channel study cut to block lengths of no shipped protocol (10, 40, 10 trials),
    2 participants, simulated in this process; analysed by ``main()`` in this process with 2
    resamples, one likelihood-ratio data set and 2 simulated refits per fit (``--lrt-boot 1
    --diagnose 2``), and reported (HTML): what is checked is what the analysis writes with
    those options and what the report shows of it (the commands' own processes run in
    :func:`recovery_study` and :func:`recovery_report`)."""
    from _cli import motorlab_here
    from _reaching import short_curl_study

    folder = tmp_path_factory.mktemp("curl")
    study = short_curl_study(folder, [10, 40, 10], participants=2)
    out, report = folder / "out", folder / "report.html"
    args = ("analyze", study, "--out", out, "--bootstrap", 2, "-j", 1)
    code, _, analyze_stderr = motorlab_here(*args, "--lrt-boot", 1, "--diagnose", 2)
    assert code == 0, analyze_stderr
    code, _, report_stderr = motorlab_here("report", out, "-o", report)
    assert code == 0, report_stderr
    return CurlAnalysis(study, out, report, analyze_stderr, report_stderr)
