"""Hostile input and output paths, as a new user tries them: a FIFO or a folder where a file is
written, a FIFO where a table is read, a binary file where a text file is read, an effect size
that overflows.  Each is one ``error: ...`` line naming the option or the path, exit code 2,
no traceback and nothing written; an output check comes before any long work.

A case that used to hang (a FIFO opened to read or write) runs as a process with a timeout,
so that a regression fails its test instead of holding the suite; the others run ``main()`` in
this process."""

from __future__ import annotations

import os
import random
import stat
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "report"))

from _cli import motorlab, motorlab_in_process, one_line_error  # noqa: E402
from conftest import make_results  # noqa: E402

from motorlab.recording.layout import update_participant  # noqa: E402

SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
MINIMAL = ROOT / "tests" / "data" / "protocols" / "minimal.yaml"
#: A refusal takes the interpreter's start-up and imports; a hang is stopped after this.
HANG_S = 120

pytestmark = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")


def _binary(path: Path) -> Path:
    """4 KB of random bytes (the first one never starts UTF-8 text)."""
    path.write_bytes(b"\xff" + random.Random(4096).randbytes(4095))
    return path


def _in_the_way(path: Path, kind: str) -> Path:
    """A FIFO or a folder at ``path``, where a command writes a file."""
    if kind == "fifo":
        os.mkfifo(path)
    else:
        path.mkdir()
    return path


def _untouched(path: Path, kind: str) -> None:
    mode = path.stat().st_mode
    assert (
        stat.S_ISFIFO(mode) if kind == "fifo" else (stat.S_ISDIR(mode) and not any(path.iterdir()))
    )


def _run(kind: str, *args, capsys):
    """A FIFO case as a process with a timeout (it used to hang); the others in this process."""
    if kind == "fifo":
        return motorlab(*args, timeout=HANG_S)
    return motorlab_in_process(*args, capsys=capsys)


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_report_refuses_an_output_that_is_not_a_regular_file(tmp_path, kind, capsys):
    results = make_results(tmp_path / "RESULTS", participants=2, seatings=("S1",))
    target = _in_the_way(tmp_path / "ff.html", kind)
    other = tmp_path / "other.html"
    done = _run(kind, "report", results, "-o", other, "-o", target, "--protocol", SHIPPED,
                capsys=capsys)  # fmt: skip
    line = one_line_error(done)
    assert "-o/--output" in line and str(target) in line
    _untouched(target, kind)
    assert not other.exists()  # refused before the first report was written


@pytest.mark.parametrize("kind", ["fifo", "folder"])
def test_protocol_bode_refuses_an_output_that_is_not_a_regular_file(tmp_path, kind, capsys):
    target = _in_the_way(tmp_path / "ff.png", kind)
    done = _run(kind, "protocol", "bode", SHIPPED, "--seating", "S1", "-o", target, capsys=capsys)
    line = one_line_error(done)
    assert "-o/--out" in line and str(target) in line
    _untouched(target, kind)


def test_participant_refuses_a_participants_table_that_is_a_fifo(tmp_path):
    study = tmp_path / "study"
    (study / "sub-P01").mkdir(parents=True)
    table = study / "participants.tsv"
    update_participant(table, "P01", {"device": "sim"})
    table.unlink()
    os.mkfifo(table)
    before = sorted(p.name for p in study.iterdir())
    line = one_line_error(motorlab("participant", study, "P01", "--age", "3", timeout=HANG_S))
    assert str(table) in line and "FIFO" in line
    assert stat.S_ISFIFO(table.stat().st_mode)
    assert sorted(p.name for p in study.iterdir()) == before


@pytest.fixture
def no_simulations(monkeypatch):
    """Fail a test whose command starts the simulations (every refusal comes before them)."""

    def simulated(*_args, **_kwargs):
        raise AssertionError("the simulations ran before the refusal")

    monkeypatch.setattr("motorlab.planning.power.power_table", simulated)


POWER = ("power", SHIPPED, "--seating", "S1", "--participants", "2", "--sims", "2", "-j", "1")


@pytest.mark.parametrize(
    ("option", "kind"),
    [("-o", "folder"), ("-o", "fifo"), ("--plot", "folder"), ("--plot", "fifo")],
)
def test_power_checks_its_outputs_before_simulating(tmp_path, option, kind, capsys,
                                                    no_simulations):  # fmt: skip
    # A FIFO runs in this process too: the simulations, after which the old code opened it,
    # are replaced by a failure.
    target = _in_the_way(tmp_path / ("x.csv" if option == "-o" else "x.png"), kind)
    line = one_line_error(motorlab_in_process(*POWER, option, target, capsys=capsys))
    assert option in line and str(target) in line
    _untouched(target, kind)


def test_power_makes_a_missing_output_folder_as_report_does(tmp_path, capsys):
    out, plot = tmp_path / "new" / "deeper" / "x.csv", tmp_path / "new" / "x.png"
    done = motorlab_in_process(*POWER, "--precision", "0", "-o", out, "--plot", plot,
                               capsys=capsys)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert out.read_text().startswith("participants,") and plot.stat().st_size > 1000


@pytest.mark.parametrize(
    ("option", "value", "words"),
    [
        ("--calibrate", "binary", "not UTF-8 text"),
        ("--effect", "law:1e308", "law:1e308"),
        ("--effect", "law:-1e5", "law:-1e5"),
    ],
)
def test_power_refuses_a_binary_calibration_or_an_overflowing_effect(
    tmp_path, option, value, words, capsys, no_simulations
):
    if value == "binary":
        value = _binary(tmp_path / "fits.yaml")
    out = tmp_path / "x.csv"
    line = one_line_error(motorlab_in_process(*POWER, option, value, "-o", out, capsys=capsys))
    assert option in line and words in line and str(value) in line
    assert not out.exists()


@pytest.mark.parametrize("protocol", [SHIPPED, MINIMAL])
def test_design_equivalent_refuses_a_binary_system_file(tmp_path, protocol, capsys):
    source = _binary(tmp_path / "system.yaml")
    done = motorlab_in_process("design", "equivalent", "--from", source, "--keep", "position",
                               "--scales", "2", "--protocol", protocol, capsys=capsys)  # fmt: skip
    line = one_line_error(done)
    assert "--from" in line and str(source) in line and "not UTF-8 text" in line
    assert done.stdout == ""
