"""`motorlab demo`: simulate, analyse and report end to end (a smaller study than the default)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from _cli import motorlab, motorlab_in_process
from pypdf import PdfReader

from motorlab.tasks.registry import get_task, installed

ROOT = Path(__file__).resolve().parents[2]


def test_demo_writes_both_reports_and_refuses_to_overwrite(tmp_path, capsys):
    from _protocols import timed_protocol

    # The shipped protocol with a learning session of 10 trials (40 and up to 30 extension
    # trials in the shipped one: most of what the demo simulated) and 12 s catch trials
    # switching at 5 s, so that the test takes seconds; its name and seatings are the shipped
    # ones, and the defaults are what `demo` runs.  One process (--jobs 1): a pool's workers
    # cost 3 s of CPU in imports for 3 participants (tests/cli/test_analyze_cli.py and
    # tests/session run the pools).
    protocol = timed_protocol(tmp_path, 5, 12)
    out_dir = tmp_path / "demo"
    args = ("demo", "--out", out_dir, "--participants", 3, "--blocks", 1, "--seating", "S5",
            "--protocol", protocol, "--jobs", 1)  # fmt: skip
    out = motorlab(*args)
    assert out.returncode == 0, out.stderr
    html, pdf = out_dir / "report.html", out_dir / "report.pdf"
    assert f"HTML report: {html}" in out.stdout and f"PDF report:  {pdf}" in out.stdout
    text = html.read_text()
    # The real analysis output feeds every part: the example trial, stats and provenance.
    assert "Time-frequency picture of a catch trial of seating S5" in text
    assert "Mauchly p" in text and "erdogan2014-resonance" in text
    assert "No example catch trial" not in text and "protocol was not available" not in text
    toc = PdfReader(pdf).pages[0].extract_text()
    assert "Seating S5" in toc and "Appendix" in toc
    # refused before anything is simulated: main() in this process
    again = motorlab_in_process(*args, capsys=capsys)
    assert again.returncode == 2 and "--force" in again.stderr
    assert (out_dir / "study").is_dir() and (out_dir / "results" / "fits.csv").is_file()


def test_reaching_demo_simulates_analyses_and_reports_a_reaching_study(tmp_path, capsys):
    from _reaching import shortened

    # The demo's own protocol with its phases shortened (baseline 8, rotation 40, clamp 16,
    # wash-out 8), 2 participants and 20 resamples instead of 200, in one process (--jobs 1,
    # as above), so that the test takes seconds; the defaults are what `demo --task reaching`
    # runs.
    shipped = ROOT / "protocols" / f"{get_task('reaching').shipped_protocol}.yaml"
    protocol = shortened(shipped, tmp_path, [8, 40, 16, 8])
    out_dir = tmp_path / "demo"
    args = ("demo", "--task", "reaching", "--out", out_dir, "--participants", 2,
            "--protocol", protocol, "--bootstrap", 20, "--jobs", 1)  # fmt: skip
    out = motorlab(*args)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr and "Warning" not in out.stderr, out.stderr
    html, pdf = out_dir / "report.html", out_dir / "report.pdf"
    lines = out.stdout.splitlines()
    assert lines[0] == f"simulating, analysing and reporting into {out_dir} ..."
    assert lines[1].startswith("simulated in ") and " s in all)" in lines[1]
    assert lines[2:] == [
        f"study:   {out_dir / 'study'}",
        f"results: {out_dir / 'results'}",
        f"HTML report: {html}",
        f"PDF report:  {pdf}",
    ]
    # the reaching chain: the simulation's sessions, the reaching analysis, the reaching report
    assert len(list((out_dir / "study").glob("sub-P0[12]/ses-reach/session.json"))) == 2
    analysis = json.loads((out_dir / "results" / "analysis.json").read_text())
    assert analysis["task"] == "reaching" and analysis["protocol"]["name"] == "reaching-rotation"
    assert analysis["settings"]["bootstrap"] == 20
    text = html.read_text(encoding="utf-8")
    assert "Reaching study report" in text and "Learning curves" in text
    assert text.count("<img") >= 3  # learning curves, lateral error, hand paths
    assert "hand paths are left out" not in text and "is missing" not in text
    toc = PdfReader(pdf).pages[0].extract_text()
    assert "Learning curves" in toc and "Trajectories" in toc
    # an existing demo is never overwritten without --force (refused before anything is
    # simulated: main() in this process)
    again = motorlab_in_process(*args, capsys=capsys)
    assert again.returncode == 2 and "--force" in again.stderr
    assert (out_dir / "results" / "fits.csv").is_file()


def test_demo_refuses_an_unknown_task_or_options_the_task_lacks_in_one_line(tmp_path, capsys):
    # Each refusal comes before anything is simulated: main() in this process (the tests above
    # run the demo as real commands).
    out_dir = tmp_path / "demo"
    for extra, message in (
        (("--task", "foo"), "error: --task: expected one of resonance, reaching, tracking, found 'foo'"),
        (("--task", "Reaching"), "did you mean 'reaching'?"),
        (("--task", "reaching", "--seating", "S1"), "error: --seating: a reaching study has"),
        (("--task", "reaching", "--blocks", "2"), "error: --blocks: a reaching study has"),
        # the hidden options are checked before anything is written, too
        (("--task", "reaching", "--protocol", ROOT / "protocols" / "erdogan2014-resonance.yaml"),
         "expected a reaching protocol here"),
        (("--protocol", ROOT / "protocols" / "reaching-rotation.yaml"),
         "expected a resonance protocol here"),
        (("--task", "reaching", "--protocol", tmp_path / "none.yaml"), "cannot read protocol"),
        (("--participants", "0"), "error: --participants: expected at least 1, found 0"),
        (("--task", "reaching", "--bootstrap", "-3"), "error: --bootstrap: expected 1 to 10000"),
    ):  # fmt: skip
        out = motorlab_in_process("demo", "--out", out_dir, *extra, capsys=capsys)
        assert out.returncode == 2, out.stderr
        assert len(out.stderr.strip().splitlines()) == 1 and message in out.stderr, out.stderr
        assert out.stdout == "" and not out_dir.exists()


def test_the_reaching_demo_runs_a_shipped_reaching_protocol():
    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.tasks import load_protocol
    from motorlab.tasks.registry import get_task

    protocol = load_protocol(
        shipped_protocol_path(get_task("reaching").shipped_protocol), task="reaching"
    )
    kinds = [phase.kind for phase in protocol.phases]
    assert kinds[0] == "baseline" and "exposure" in kinds  # a learning curve to show


class _Stop(Exception):
    """Raised by a stand-in simulation: the demo stops there, before any analysis."""


@pytest.mark.parametrize("name", sorted(installed()))
def test_the_demo_takes_its_size_and_protocol_from_the_task(tmp_path, monkeypatch, name):
    # Before the task interface the demo's sizes were constants of the pipeline, one branch
    # per task name; a task's declaration changed nothing.
    from motorlab.pipeline import run_demo

    task = get_task(name)
    seen = {}

    def simulate(protocol_path, out, **options):
        seen.update(options, protocol=Path(protocol_path))
        raise _Stop

    monkeypatch.setattr(type(task), "demo_participants", 7)
    monkeypatch.setattr(task, "simulate_study", simulate)
    with pytest.raises(_Stop):
        run_demo(tmp_path / "demo", task=name, seed=5)
    assert seen.pop("protocol").name == f"{task.shipped_protocol}.yaml"
    expected = {"participants": 7, "seed": 5, "jobs": None}
    if "seating" in task.simulate_options:
        expected["seatings"] = list(task.demo_seatings)
    if "blocks" in task.simulate_options:
        expected["blocks"] = task.demo_blocks
    assert seen == expected


def test_every_task_ships_the_protocol_it_declares():
    # The resonance task declared 'resonance-catch', a file that never shipped.
    from motorlab.tasks import load_protocol

    for name in installed():
        task = get_task(name)
        protocol = load_protocol(task.shipped_protocol_path(), task=name)
        assert protocol.name == task.shipped_protocol
