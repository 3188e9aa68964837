"""The report leads with findings, says what it leaves out, and takes its words from the data.

Results are the fake ones of conftest.py (their ANOVA and pairwise tables computed with
motorlab's statistics); the checks read those CSVs, never a fixed text.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from _cli import motorlab_in_process
from ruamel.yaml import YAML

from motorlab.errors import UsageError
from motorlab.protocol import load_protocol
from motorlab.protocol.describe import shipped_protocol_path
from motorlab.report import render_html
from motorlab.report.document import Figure, Heading, Paragraph, Table
from motorlab.tasks.resonance.report import build_report
from motorlab.tasks.resonance.report_data import load_results
from motorlab.tasks.resonance.report_study import example_choices, parse_example

ALPHA = 0.05


def _section(report, title: str) -> list:
    """The blocks of the level-1 section whose heading ends with ``title``."""
    out, inside = [], False
    for block in report.blocks:
        if isinstance(block, Heading) and block.level == 1:
            inside = block.text.endswith(title)
            continue
        if inside:
            out.append(block)
    return out


def test_summary_comes_first_and_names_every_significant_effect(report, results_dir, protocol):
    first = next(b for b in report.blocks if isinstance(b, Heading))
    assert first.text == "1 Summary of findings"
    paragraphs = [b for b in _section(report, "Summary of findings") if isinstance(b, Paragraph)]
    by_seating = {m.group(1): p for p in paragraphs if (m := re.match(r"Seating (\w+)", p.text))}
    anova = pd.read_csv(results_dir / "anova.csv")
    pairwise = pd.read_csv(results_dir / "pairwise.csv")
    assert set(by_seating) == set(anova["seating"])
    anchors = {h.anchor for h in report.headings}
    label = {name: (s.label or name) for name, s in protocol.systems.items()}
    significant = 0
    for row in anova.itertuples():
        p = row.p_unc if row.sphericity_p >= ALPHA else row.p_gg  # GG unless sphericity holds
        if p < ALPHA:
            significant += 1
            text = by_seating[row.seating].text
            assert f"F({row.df1:.0f}, {row.df2:.0f}) = {row.F:.2f}" in text, (row, text)
    for row in pairwise[pairwise["p_bonf"] < ALPHA].itertuples():
        assert f"{label[row.a]} vs {label[row.b]}" in by_seating[row.seating].text
    assert significant >= 2
    for seating, paragraph in by_seating.items():  # a link to the seating's own section
        assert paragraph.link in anchors and seating in paragraph.link_text
    html = render_html(report)
    assert f'<a href="#{by_seating["S1"].link}">' in html


def _three_system_protocol(tmp_path: Path):
    """The shipped protocol with S1 cut to 3 catch systems and a 6 s catch trial (switch 3 s)."""
    yaml = YAML()
    doc = yaml.load(shipped_protocol_path().read_text(encoding="utf-8"))
    doc["defaults"]["catch"].update(trial_duration_s=6, switch_time_s=3)
    doc["seatings"][0]["levels"] = ["S1-G-lowest", "high_nominal", "S1-G-highest"]
    path = tmp_path / "three.yaml"
    with path.open("w", encoding="utf-8") as f:
        yaml.dump(doc, f)
    return load_protocol(path)


def test_captions_and_counts_come_from_the_protocol_and_the_analysis(tmp_path, results_maker):
    protocol = _three_system_protocol(tmp_path)
    folder = results_maker(tmp_path / "results", participants=3, seatings=("S1",),
                          protocol=protocol, jnd=0.05)  # fmt: skip
    report = build_report(load_results(folder, protocol=protocol))
    captions = [b.caption for b in report.blocks if isinstance(b, Figure | Table)]
    text = (
        " ".join(captions)
        + " "
        + " ".join(" ".join(b.columns) for b in report.blocks if isinstance(b, Table))
    )
    assert "The 3 catch systems of seating S1" in text
    assert "from the catch to the end of the trial (3-6 s)" in text
    assert "within 5 % JND" in text  # the analysis' JND, not a fixed 4 %
    assert "3 participants" in text
    for fixed in ("five", "10-20 s", "4 % JND", "Dashed dashes", "two estimators"):
        assert fixed not in text, fixed
    overview = [b for b in report.blocks if isinstance(b, Table) and "catch trials" in b.columns]
    assert "other trials" not in overview[0].columns


def test_learning_plots_count_trials_in_whole_numbers():
    from motorlab.report import figures

    series = {"P01": (np.arange(1, 8, dtype=float), np.linspace(1.2, 1.0, 7))}
    fig = figures.learning_figure(series, target_hz=1.0066, tolerance=0.05)  # the shipped criterion
    ticks = fig.axes[0].get_xticks()
    assert len(ticks) and np.allclose(ticks, np.round(ticks))


def test_example_trial_is_the_one_closest_to_the_median_tau(results_dir, protocol):
    data = load_results(results_dir, protocol=protocol)
    chosen = example_choices(data)
    t = data.trials
    for seating, (pid, run) in chosen.items():
        # From trials.csv by hand: analysed catch trials of the first estimator, not to the
        # nominal system; the one nearest the median of their tau.
        rows = t[(t.seating == seating) & (t.kind == "catch") & ~t.excluded
                 & (t.estimator == data.estimators[0])
                 & (t.system != protocol.seating(seating).nominal)]  # fmt: skip
        distance = (rows.tau_per_s - rows.tau_per_s.median()).abs()
        best = rows[distance == distance.min()].sort_values(["participant", "run"]).iloc[0]
        assert (pid, run) == (best.participant, best.run)
    mine = t[(t.seating == "S5") & (t.kind == "catch") & ~t.excluded]
    pick = mine[mine.estimator == data.estimators[0]].iloc[-1]
    again = example_choices(data, example=(pick.participant, "S5", int(pick.run)))
    assert again["S5"] == (pick.participant, int(pick.run)) and again["S1"] == chosen["S1"]
    with pytest.raises(UsageError, match="no analysed catch trial"):
        example_choices(data, example=("P01", "S1", 9999))
    for bad in ("P01:S1", "P01:S1:x", "P01::3", "P01:S1:0"):
        with pytest.raises(UsageError, match="PARTICIPANT:SEATING:RUN"):
            parse_example(bad)
    assert parse_example("P03:S1:45") == ("P03", "S1", 45)


def test_terminal_says_what_is_missing_and_what_was_replaced(results_maker, tmp_path, capsys):
    # One run, two outputs: a new file and one that exists (a second run of the command would
    # only draw the same figures again to replace its own file).  Both runs are the command's
    # main() in this process: tests/cli/test_report_cli.py runs the report as a process.  The
    # results of one seating and three participants: what the terminal says is per seating and
    # per output, so more of them would only draw more figures.
    results_dir = results_maker(tmp_path / "results", participants=3, seatings=("S1",))
    html, earlier = tmp_path / "report.html", tmp_path / "earlier" / "report.html"
    earlier.parent.mkdir()
    earlier.write_text("an earlier report", encoding="utf-8")
    args = ("report", results_dir, "-o", html, "-o", earlier, "--study", tmp_path / "moved-away")
    first = motorlab_in_process(*args, capsys=capsys)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip().splitlines() == [f"wrote {html}", f"replaced {earlier}"]
    assert earlier.read_bytes() == html.read_bytes()  # replaced by the same report
    lines = first.stderr.strip().splitlines()
    assert any("No example catch trial for seating S1" in ln for ln in lines), lines
    assert any("data quality" in ln for ln in lines), lines
    assert all(ln.startswith("left out: ") and "moved-away" in ln for ln in lines[1:]), lines
    bad = motorlab_in_process(
        "report", results_dir, "-o", tmp_path / "x.html", "--example", "P01-S1-3", capsys=capsys
    )
    assert bad.returncode == 2 and "PARTICIPANT:SEATING:RUN" in bad.stderr
    assert not (tmp_path / "x.html").exists()


def test_wide_tables_fit_the_page_at_1100_px(report, tmp_path):
    # conftest's report: its data-quality table, with loop timing and five-digit counts, is
    # the widest the report draws
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("chromium not installed")
    html = render_html(report)
    # A copy with a measuring script (the report itself has none): the page's scroll width.
    probe = html.replace(
        "</body>",
        "<script>document.title = 'W' + document.documentElement.scrollWidth + ' ' + "
        "window.innerWidth;</script></body>",
    )
    page = tmp_path / "probe.html"
    page.write_text(probe, encoding="utf-8")
    dom = subprocess.run(
        [chromium, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}",
         "--window-size=1100,1400", "--dump-dom", page.as_uri()],
        capture_output=True, text=True, timeout=120,
    ).stdout  # fmt: skip
    found = re.search(r"<title>W(\d+) (\d+)</title>", dom)
    assert found, dom[:500]
    scroll, inner = map(int, found.groups())
    assert scroll <= inner == 1100
