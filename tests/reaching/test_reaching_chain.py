"""simulate -> analyze -> report of a reaching study through the real commands.

The report's own tests build its input tables with a fixture; this one feeds it what
``motorlab analyze`` wrote, so a change of the analysis's output that the report does not
follow fails here.  Shortened copies of two shipped protocols, with other phase lengths than
the shipped ones (and one with a phase dropped: three phases instead of four); the
spontaneous-recovery study is the one the analysis's tests read, made by the same commands as
real processes, and its report too (tests/reaching/conftest.py, the report the report's own
tests also read); the rotation study's three commands run by ``main()`` in this process (the
same code path without the interpreter's start-up and imports).
"""

from __future__ import annotations

import re
import warnings

import pandas as pd
import pytest
from _cli import motorlab, motorlab_in_process
from _reaching import SHIPPED_REACHING, shortened

PROTOCOLS = {p.stem: p for p in SHIPPED_REACHING}


#: The warnings Python's default filters show on a command's stderr (the others it hides).
HIDDEN = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def _simulated_and_analysed(name, request, tmp_path, run):
    """(phase lengths, study, results, stderr of simulate and analyze) of ``name``: the
    spontaneous-recovery study the analysis's tests read (tests/reaching/conftest.py, made by
    the same two commands with ``-j 2``), or a rotation study simulated and analysed by
    ``run`` with ``-j 1``, its wash-out phase dropped (three phases instead of four)."""
    if name == "reaching-spontaneous-recovery":
        shared = request.getfixturevalue("recovery_study")
        return shared.lengths, shared.study, shared.out, [shared.simulate_stderr,
                                                          shared.analyze_stderr]  # fmt: skip
    lengths = [8, 40, 16]
    protocol = shortened(PROTOCOLS[name], tmp_path, lengths)
    study, results = tmp_path / "study", tmp_path / "results"
    errors = []
    for args in (
        ("simulate", protocol, "-n", "3", "-o", study, "-j", "1"),
        ("analyze", study, "--out", results, "-j", "1", "--bootstrap", "4"),
    ):
        done = run(*args)
        assert done.returncode == 0, (args[0], done.stderr)
        errors.append(done.stderr)
    return lengths, study, results, errors


@pytest.mark.parametrize("name", ["reaching-spontaneous-recovery", "reaching-rotation"])
def test_the_report_reads_what_the_analysis_wrote(name, request, tmp_path, capsys):
    real = name == "reaching-spontaneous-recovery"
    with warnings.catch_warnings(record=True) as caught:
        # In this process a warning is not on stderr: it is caught here, as a process's
        # default filters would show it.
        warnings.simplefilter("always")

        def run(*args):
            return motorlab(*args) if real else motorlab_in_process(*args, capsys=capsys)

        lengths, study, results, errors = _simulated_and_analysed(name, request, tmp_path, run)
        if real:
            report = request.getfixturevalue("recovery_report")
            html_path, pdf_path, done = report.html, report.pdf, report.done
        else:
            html_path, pdf_path = tmp_path / "r.html", tmp_path / "r.pdf"
            done = run("report", results, "--study", study, "-o", html_path, "-o", pdf_path)
    assert done.returncode == 0, ("report", done.stderr)
    for stderr in (*errors, done.stderr):
        assert "Traceback" not in stderr and "Warning" not in stderr, stderr
    shown = [w for w in caught if not issubclass(w.category, HIDDEN)]
    assert not shown, [str(w.message) for w in shown]
    html = html_path.read_text(encoding="utf-8")
    assert pdf_path.stat().st_size > 10_000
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
