"""The report: content, self-contained HTML (checked in headless Chromium), PDF (pdftoppm, pypdf).

The results folder is the fake one of conftest.py; the example catch trials are synthetic
(``motorlab.analysis.catch_trial``).  Chromium and pdftoppm are skipped when absent, except
under CI (``CI=true``), where their absence fails the test.
"""

from __future__ import annotations

import base64
import io
import os
import re
import shutil
import subprocess

import numpy as np
import pytest
from PIL import Image

from motorlab.errors import AnalysisError, ProtocolError
from motorlab.protocol import load_protocol
from motorlab.protocol.describe import shipped_protocol_path
from motorlab.report import render_html, write_html, write_pdf
from motorlab.report.document import Figure, Heading, Table
from motorlab.tasks.resonance.report import build_report
from motorlab.tasks.resonance.report_data import (
    ExampleTrial,
    StudyExtras,
    load_results,
)

ON_CI = os.environ.get("CI", "").lower() == "true"


def need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        if ON_CI:
            pytest.fail(f"{tool} is required under CI but is not installed")
        pytest.skip(f"{tool} not installed")
    return path


@pytest.fixture(scope="module")
def html_path(report, tmp_path_factory):
    return write_html(report, tmp_path_factory.mktemp("html") / "report.html")


@pytest.fixture(scope="module")
def pdf_path(report, tmp_path_factory):
    return write_pdf(report, tmp_path_factory.mktemp("pdf") / "report.pdf")


def test_missing_column_is_a_clear_error(results_dir, tmp_path):
    bad = tmp_path / "R"
    shutil.copytree(results_dir, bad)
    fits = (bad / "fits.csv").read_text().splitlines()
    (bad / "fits.csv").write_text("\n".join(line.rsplit(",", 1)[0] for line in fits) + "\n")
    with pytest.raises(AnalysisError, match="missing n_repetitions"):
        load_results(bad)
    with pytest.raises(AnalysisError, match=r"analysis\.json"):
        load_results(tmp_path)


def test_protocol_hash_must_match(results_dir, tmp_path):
    other = load_protocol(shipped_protocol_path()).source_text + "\n# changed\n"
    (tmp_path / "p.yaml").write_text(other)
    with pytest.raises(ProtocolError, match="SHA-256"):
        load_results(results_dir, protocol=load_protocol(tmp_path / "p.yaml"))


def test_content_has_every_section(report):
    texts = [h.text for h in report.headings]
    for wanted in (
        "Provenance",
        "Study overview",
        "Seating S1: Gain change",
        "Seating S5: Equivalent position transfer function",
        "Learning sessions",
        "Appendix: participants",
        "Participant P04",
    ):
        assert any(wanted in t for t in texts), wanted
    # per seating: Bode, example trial, tau/Linf boxes, power boxes; one learning figure each
    assert len(report.figures) == 2 * 4 + 2
    for fig in report.figures:
        image = Image.open(io.BytesIO(fig.png))
        assert image.size[0] > 400 and np.asarray(image.convert("L")).std() > 5
    tables = [b for b in report.blocks if isinstance(b, Table)]
    assert all(len(r) == len(t.columns) for t in tables for r in t.rows)
    anova = [t for t in tables if "Mauchly p" in t.columns]
    assert len(anova) == 2 and all("GG epsilon" in t.columns for t in anova)
    assert len({h.anchor for h in report.blocks if isinstance(h, Heading)}) == len(texts)


def test_significant_pairs_get_stars(report):
    # The fake S1 tau values fall steeply with the level: some Bonferroni pairs are significant.
    pairwise = [b for b in report.blocks if isinstance(b, Table) and "p (Bonferroni)" in b.columns]
    cells = [row[7] for row in pairwise[0].rows]
    assert any(c.endswith("*") for c in cells)


def test_html_is_self_contained(html_path):
    text = html_path.read_text()
    assert "<script" not in text.lower()
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:)?//""", text)
    sources = re.findall(r'<img src="([^"]+)"', text)
    assert len(sources) == 10
    for src in sources:
        assert src.startswith("data:image/png;base64,")
        Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1]))).verify()
    assert text.count("<table") >= 10 and "<th" in text


def test_html_renders_in_headless_chromium(html_path, tmp_path):
    chromium = need("chromium")
    shot = tmp_path / "shot.png"
    common = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--enable-logging=stderr",
        "--v=0",
        f"--user-data-dir={tmp_path / 'profile'}",
    ]
    url = html_path.resolve().as_uri()
    out = subprocess.run(
        [*common, f"--screenshot={shot}", "--window-size=1280,2000", url],
        capture_output=True,
        text=True,
        timeout=90,
    )
    assert shot.is_file(), out.stderr[-2000:]
    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.std() > 10, "screenshot is blank"
    console = [ln for ln in out.stderr.splitlines() if "CONSOLE" in ln or "Uncaught" in ln]
    assert not console, console
    # Every image decoded: the DOM after layout still holds the data: sources (Chromium drops
    # nothing), and the screenshot shows figure pixels (colour) in the first screen.
    dom = subprocess.run(
        [*common, "--dump-dom", url], capture_output=True, text=True, timeout=90
    ).stdout
    assert dom.count('src="data:image/png;base64,') == 10
    rgb = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert (rgb.max(axis=2) - rgb.min(axis=2)).max() > 60  # coloured pixels: title, links


def test_pdf_pages_and_table_of_contents(pdf_path, tmp_path):
    from pypdf import PdfReader

    reader = PdfReader(pdf_path)
    pages = len(reader.pages)
    assert 8 <= pages <= 40
    first = reader.pages[0].extract_text()
    assert "Contents" in first
    for wanted in ("Seating S1: Gain change", "Seating S5", "Learning sessions", "Appendix"):
        assert wanted in first, wanted
    assert re.search(r"1 Summary of findings[\s.]*\d", first)
    assert re.search(r"2 Provenance[\s.]*\d", first)
    outline = [item.title for item in reader.outline if not isinstance(item, list)]
    assert any(t.startswith("4 Seating S1") for t in outline)
    assert "page 2" in reader.pages[1].extract_text()
    need("pdftoppm")
    subprocess.run(
        ["pdftoppm", "-r", "30", "-png", str(pdf_path), str(tmp_path / "page")],
        check=True,
        capture_output=True,
        timeout=120,
    )
    pngs = sorted(tmp_path.glob("page-*.png"))
    assert len(pngs) == pages
    for png in pngs:
        assert np.asarray(Image.open(png).convert("L"), dtype=float).std() > 3


def test_pdf_streams_are_binary_and_reportlabs_setting_is_left_as_found(report, tmp_path):
    # write_pdf turns reportlab's ASCII85 armour off for its own build only: no stream of the
    # file is armoured, and the process-wide setting is what it was before, whatever it was.
    from reportlab import rl_config

    before = rl_config.useA85
    try:
        for setting in (1, 0):
            rl_config.useA85 = setting
            data = write_pdf(report, tmp_path / f"report-{setting}.pdf").read_bytes()
            assert b"/ASCII85Decode" not in data and b"/FlateDecode" in data
            assert rl_config.useA85 == setting
    finally:
        rl_config.useA85 = before


def test_report_without_study_or_protocol_says_what_is_missing(results_maker, tmp_path):
    # Three participants and one seating: what is missing is said once a report, so more of
    # either would only draw more figures
    folder = results_maker(tmp_path / "results", participants=3, seatings=("S1",))
    report = build_report(load_results(folder))
    notes = " ".join(b.text for b in report.blocks if hasattr(b, "text") and hasattr(b, "style"))
    assert "protocol was not available" in notes
    assert "No example catch trial" in notes
    assert "<img" in render_html(report)
    assert all(isinstance(f, Figure) for f in report.figures)


def test_mauchly_is_na_with_no_more_participants_than_levels_minus_one(report, results_dir):
    # The fake results have 4 participants and 5 levels per seating: n <= k - 1, where
    # Mauchly's test is undefined. The report says so; the GG epsilon and p are still shown.
    import pandas as pd

    anova = pd.read_csv(results_dir / "anova.csv")
    rm = anova[anova["method"] == "rm_anova"]
    assert len(rm) and rm["sphericity_p"].isna().all()
    assert rm["eps_gg"].notna().all() and rm["p_gg"].notna().all()
    tables = [b for b in report.blocks if isinstance(b, Table) and "Mauchly p" in b.columns]
    col = tables[0].columns.index("Mauchly p")
    gg = tables[0].columns.index("GG epsilon")
    assert all(row[col] == "n/a (n <= k - 1)" for t in tables for row in t.rows)
    assert all(row[gg] not in ("", "–", "n/a (n <= k - 1)") for t in tables for row in t.rows)


def test_analysis_json_of_another_format_is_refused(results_dir, tmp_path):
    import json

    bad = tmp_path / "R"
    shutil.copytree(results_dir, bad)
    info = json.loads((bad / "analysis.json").read_text())
    info["format"] = "motorlab-analysis/1"
    (bad / "analysis.json").write_text(json.dumps(info))
    with pytest.raises(AnalysisError, match="expected format 'motorlab-analysis/2'"):
        load_results(bad)
    del info["format"]
    info["protocol_sha256"] = info.pop("protocol")["sha256"]  # an alias the reader once guessed
    (bad / "analysis.json").write_text(json.dumps(info))
    with pytest.raises(AnalysisError, match="format"):
        load_results(bad)


def test_catch_trial_shorter_than_the_spectrogram_window_is_na(results_maker, protocol, tmp_path):
    # A 2 s catch trial (the suite's short protocol) is shorter than the 2.58 s window: the
    # example picture is n/a with a note, not a ValueError from the spectrogram.  Results of
    # seating S1 only, the example's: the figures of a second seating would add nothing.
    t = np.arange(1000) / 500.0
    x1 = 0.03 * np.sin(2 * np.pi * 1.2 * t)
    extras = StudyExtras(
        "study", {"S1": ExampleTrial("P01", "S1", "S1-G-lowest", 5, t, x1, 500.0, 1.0)}
    )
    folder = results_maker(tmp_path / "results", seatings=("S1",), protocol=protocol)
    report = build_report(load_results(folder, protocol=protocol), extras)
    notes = [b.text for b in report.blocks if getattr(b, "style", "") == "note"]
    assert any("Example catch trial: n/a" in n and "2.58 s spectrogram window" in n for n in notes)


def test_example_fit_uses_the_seating_l0_window(report):
    # The caption names the L0 window the analysis recorded for the seating (8-10 s for the
    # shipped protocol's catch at 10 s): the module's report, of the shipped protocol's results
    # with an example trial a seating.
    captions = [f.caption for f in report.figures if "Time-frequency" in (f.alt or "")]
    assert captions and all("L0 over 8-10 s" in c for c in captions)
