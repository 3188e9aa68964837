"""Text from a protocol reaches every renderer literally: HTML, the PDF and matplotlib.

A protocol is free text written by a lab, and a study's report must neither break on it nor
let it act as markup: ``x<y`` must not end the PDF build, a seating title holding ``<a href>``
must not become a live link in the PDF's contents, and ``$\\foo$`` in a system label must not
reach matplotlib's mathtext parser.
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from motorlab.analysis import catch_trial
from motorlab.protocol import load_protocol
from motorlab.protocol.describe import shipped_protocol_path
from motorlab.report import render_html, write_pdf
from motorlab.report.figures import save_bode
from motorlab.tasks.resonance.report import build_report
from motorlab.tasks.resonance.report_data import ExampleTrial, StudyExtras, load_results

TITLE = "Study <b>bold</b> & x<y"
SEATING_TITLE = '<a href="https://example.org/">click</a> x<y & <b>'
LABEL = r"$\foo$ x<y & <i>"


@pytest.fixture(scope="module")
def hostile(tmp_path_factory, results_maker):
    """The shipped protocol with markup in its title, a seating title and a system label, and
    the report of fake results made for it: seating S1 only, the one whose title and system
    label are hostile (a second seating's figures would only repeat the escaped title), three
    participants."""
    folder = tmp_path_factory.mktemp("hostile")
    text = shipped_protocol_path().read_text(encoding="utf-8")
    for old, new in (
        ("title: Effects of haptic feedback in adaptation to a rhythmic dynamic task",
         f"title: {json.dumps(TITLE)}"),
        ("title: Gain change", f"title: {json.dumps(SEATING_TITLE)}"),
        ('label: "G lowest"', f"label: {json.dumps(LABEL)}"),
    ):  # fmt: skip
        assert old in text
        text = text.replace(old, new)
    (folder / "protocol.yaml").write_text(text, encoding="utf-8")
    protocol = load_protocol(folder / "protocol.yaml")
    assert (protocol.title, protocol.seating("S1").title) == (TITLE, SEATING_TITLE)
    assert protocol.system("S1-G-lowest").label == LABEL
    results = results_maker(folder / "RESULTS", participants=3, seatings=("S1",),
                            protocol=protocol)  # fmt: skip
    trial = catch_trial(
        rng=np.random.default_rng(3),
        l0_hz=1.0,
        linf_hz=1.4,
        tau_per_s=1.5,
        t_catch_s=10.0,
        duration_s=20.0,
    )
    example = ExampleTrial(
        "P01", "S1", "S1-G-lowest", 41, trial.t_s, trial.x1_m, 500.0, switch_time_s=10.0
    )
    extras = StudyExtras("study", {"S1": example}, (), {}, "latin_square")
    report = build_report(load_results(results, protocol=protocol), extras)
    return protocol, report, folder


def test_figures_show_protocol_text_without_mathtext(hostile):
    protocol, report, folder = hostile
    # Before escaping, matplotlib raised "Unknown symbol: \foo" while building these.
    assert len(report.figures) >= 4
    out = save_bode(protocol, "S1", folder / "bode.png")
    assert out.stat().st_size > 10_000


def test_plain_text_round_trips_through_matplotlib():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from motorlab.report.figures import plain_text

    fig, ax = plt.subplots()
    for raw in (LABEL, r"a\$b", "$$", "cost $5 and $6", "back\\slash"):
        text = ax.set_title(plain_text(raw))
        fig.canvas.draw()  # the draw is where mathtext would parse (and fail)
        # what matplotlib renders: its own unescaping of a string without math mode
        shown, is_math = text._preprocess_math(text.get_text())
        assert (shown, is_math) == (raw, False)
    plt.close(fig)


def test_html_escapes_protocol_text(hostile):
    _, report, _ = hostile
    html = render_html(report)
    assert "<b>bold</b>" not in html and 'href="https://example.org/"' not in html
    assert "Study &lt;b&gt;bold&lt;/b&gt; &amp; x&lt;y" in html
    assert "&lt;a href=&#34;https://example.org/&#34;&gt;click&lt;/a&gt; x&lt;y &amp;" in html
    assert "<i>" not in html


def test_pdf_builds_and_its_contents_show_titles_as_text(hostile, tmp_path):
    from pypdf import PdfReader

    _, report, _ = hostile
    path = write_pdf(report, tmp_path / "report.pdf")
    reader = PdfReader(path)
    contents = reader.pages[0].extract_text()
    # the contents entry is the whole title, literally (before: "3 Seating S1: click x")
    assert re.search(r"Seating S1: " + re.escape(SEATING_TITLE), contents)
    assert TITLE in contents
    uris = [
        annot.get_object().get("/A", {}).get("/URI")
        for page in reader.pages
        for annot in page.get("/Annots") or []
    ]
    assert not [u for u in uris if u], "protocol text became a link"
    outline = [item.title for item in reader.outline if not isinstance(item, list)]
    assert any(SEATING_TITLE in t for t in outline)


@pytest.mark.parametrize("text", ["x<y", "<b>", "</a>", "x<y & <b>", LABEL])
def test_pdf_headings_of_any_text_build(tmp_path, text):
    from pypdf import PdfReader

    from motorlab.report.document import Heading, Paragraph, Report

    report = Report(text, text, "2026-01-01 00:00:00",
                    (Heading(1, f"1 Seating {text}", "s1"), Paragraph(text)))  # fmt: skip
    # before: ValueError "paragraph text '<para><a href="#s1">1 Seating x<y</a>..." for x<y
    reader = PdfReader(write_pdf(report, tmp_path / "r.pdf"))
    assert f"1 Seating {text}" in reader.pages[0].extract_text()
