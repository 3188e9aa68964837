"""Trial validity in the resonance report: counts per participant, seating and phase, and a
warning on the first page for a participant whose excluded share passes the protocol's.

The results folder is the fake one of conftest.py with P01's first catch trials of S1 made
``no_movement`` (excluded): 6 of P01's 20 S1 catch trials (30 %; the fake gives each
estimator's rows their own run numbers), while P02 loses 1 of 20 (5 %, an unreadable trial),
under the protocol's 20 %.  Three participants and one seating: the counts and the warning
are per participant and seating, so more of either would only repeat them.  The report is built
once and read by every test that only reads it.
"""

from __future__ import annotations

import re

import pytest

from motorlab.protocol import load_protocol
from motorlab.protocol.describe import shipped_protocol_path
from motorlab.report.output import write_documents
from motorlab.tasks.resonance.report import build_report
from motorlab.tasks.resonance.report_data import load_results

SMALL = {"participants": 3, "seatings": ("S1",), "still": 6}


@pytest.fixture(scope="module")
def folder(results_maker, tmp_path_factory):
    return results_maker(tmp_path_factory.mktemp("still") / "RESULTS", **SMALL)


def _report(folder, protocol=None):
    return build_report(load_results(folder, protocol=protocol))


@pytest.fixture(scope="module")
def report(folder):
    return _report(folder)


def test_a_participant_over_the_threshold_is_warned_about(report):
    assert len(report.warnings) == 1
    (line,) = report.warnings
    assert line.startswith("participant P01: 6 of 20 trials excluded in phase S1 catch")
    assert "30%" in line and "20%" in line


def test_the_threshold_is_the_protocols(results_maker, tmp_path):
    text = shipped_protocol_path().read_text() + "\nvalidity: {warn_excluded_fraction: 0.04}\n"
    found = []
    for name, body in (("strict", text), ("loose", text.replace("0.04", "0.7"))):
        path = tmp_path / f"{name}.yaml"
        path.write_text(body)
        protocol = load_protocol(path)
        folder = results_maker(tmp_path / name, protocol=protocol, **SMALL)
        found.append([w.split(":")[0] for w in _report(folder, protocol).warnings])
    assert found == [["participant P01", "participant P02"], []]


def test_counts_per_participant_seating_and_phase(report):
    from motorlab.report.document import Table

    tables = [b for b in report.blocks if isinstance(b, Table)]
    (counts,) = [t for t in tables if "no_movement" in t.columns]
    cols = list(counts.columns)
    assert cols[:4] == ["participant", "seating", "phase", "trials"]
    rows = {(r[0], r[1], r[2]): dict(zip(cols, r, strict=True)) for r in counts.rows}
    p01 = rows[("P01", "S1", "catch")]
    assert (p01["trials"], p01["valid"], p01["no_movement"], p01["excluded"]) == (
        "20", "14", "6", "6",
    )  # fmt: skip
    assert p01["excluded %"] == "30"
    p02 = rows[("P02", "S1", "catch")]
    assert (p02["unreadable"], p02["excluded"], p02["excluded %"]) == ("1", "1", "5")
    assert rows[("P01", "S1", "learning")]["excluded"] == "0"
    (listed,) = [t for t in tables if t.columns[:5] == ("participant", "seating", "run", "kind",
                                                         "status")]  # fmt: skip
    assert sum(r[4] == "no_movement" for r in listed.rows) == 6


def test_the_warning_is_on_the_first_page_of_both_documents(report, tmp_path):
    from pypdf import PdfReader

    html, pdf = tmp_path / "r.html", tmp_path / "r.pdf"
    write_documents(report, [html, pdf])
    text = html.read_text()
    warning = text.index("participant P01: 6 of 20 trials excluded")
    assert warning < text.index("Contents") < text.index("Summary of findings</h")
    first = re.sub(r"\s+", " ", PdfReader(pdf).pages[0].extract_text())
    assert "Warning: participant P01: 6 of 20 trials excluded in phase S1 catch" in first
    assert "Warning: participant P02" not in first
