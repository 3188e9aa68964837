"""`motorlab report`, run as a user would: both formats at once, and a wrong file type."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "report"))

from _cli import motorlab_in_process  # noqa: E402
from conftest import make_results  # noqa: E402


def test_report_writes_html_and_pdf(tmp_path, capsys):
    # main() in this process: tests/test_readme.py runs `report -o report.html -o report.pdf`
    # as a process, on an analysis of a simulated study (the PDF's browser is a process here
    # too).
    results = make_results(tmp_path / "RESULTS", participants=3, seatings=("S1",))
    html, pdf = tmp_path / "a.html", tmp_path / "b.pdf"
    out = motorlab_in_process("report", results, "-o", html, "-o", pdf,
                              "--protocol", ROOT / "protocols/erdogan2014-resonance.yaml",
                              capsys=capsys)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert f"wrote {html}" in out.stdout and f"wrote {pdf}" in out.stdout
    assert html.read_text().startswith("<!DOCTYPE html>")
    assert pdf.read_bytes().startswith(b"%PDF")


def test_report_errors_exit_2(tmp_path, capsys):
    # Refused before anything is read: main() in this process (tests/test_readme.py runs the
    # command as a process).
    out = motorlab_in_process("report", tmp_path, "-o", tmp_path / "r.docx", capsys=capsys)
    assert (
        out.returncode == 2 and "expected a report file name ending in .html or .pdf" in out.stderr
    )
    out = motorlab_in_process("report", tmp_path / "nothing", "-o", tmp_path / "r.html",
                              capsys=capsys)  # fmt: skip
    assert out.returncode == 2 and "expected an analysis results folder" in out.stderr
    assert "Traceback" not in out.stderr
