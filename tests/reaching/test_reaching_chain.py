"""simulate -> analyze -> report of a reaching study through the real commands.

The report's own tests build its input tables with a fixture; this one feeds it what
``motorlab analyze`` wrote, so a change of the analysis's output that the report does not
follow fails here.  Shortened copies of two shipped protocols, with other phase lengths than
the shipped ones (and one with a phase dropped: three phases instead of four).
"""

from __future__ import annotations

import re

import pandas as pd
import pytest
from _cli import motorlab
from _reaching import SHIPPED_REACHING, shortened

PROTOCOLS = {p.stem: p for p in SHIPPED_REACHING}


@pytest.mark.parametrize(
    "name, lengths",
    [
        ("reaching-spontaneous-recovery", [16, 72, 8, 24]),
        ("reaching-rotation", [8, 40, 16]),  # its wash-out phase dropped
    ],
)
def test_the_report_reads_what_the_analysis_wrote(name, lengths, tmp_path):
    protocol = shortened(PROTOCOLS[name], tmp_path, lengths)
    study, results = tmp_path / "study", tmp_path / "results"
    for args in (
        ("simulate", protocol, "-n", "3", "-o", study, "-j", "1"),
        ("analyze", study, "--out", results, "-j", "1", "--bootstrap", "10"),
        ("report", results, "--study", study, "-o", tmp_path / "r.html", "-o", tmp_path / "r.pdf"),
    ):
        done = motorlab(*args)
        assert done.returncode == 0, (args[0], done.stderr)
        assert "Traceback" not in done.stderr and "Warning" not in done.stderr, done.stderr
    html = (tmp_path / "r.html").read_text(encoding="utf-8")
    assert (tmp_path / "r.pdf").stat().st_size > 10_000
    # nothing the analysis wrote went unread
    assert "is missing" not in html and "not a readable table" not in html
    # the figures and tables are there, with the analysis's numbers
    assert html.count("<img") >= 3
    fits = pd.read_csv(results / "fits.csv")
    group = fits[(fits["participant"] == "group") & (fits["model"] == "two-state")].iloc[0]
    text = re.sub(r"<[^>]+>", " ", html)
    assert f"{group['tau_fast_trials']:.3g}" in text  # the findings' fast time constant
    for phase in pd.read_csv(results / "trials.csv")["phase"].unique():
        assert phase in text
    n_trials = sum(lengths)
    assert f"{n_trials}" in text
    # The output gain: fitted for the curl protocol (with the direction errors), 1 for the
    # rotation; the fits table shows it either way.
    assert "gain: the output gain g" in text
    fitted = "reaching-rotation" not in name
    assert fits["gain_ci_low"].notna().any() == fitted
