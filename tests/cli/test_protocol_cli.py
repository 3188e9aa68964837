"""`motorlab protocol ...` and `motorlab design equivalent`.

Run by ``main()`` in this process (:func:`motorlab_in_process`): every one of these commands
also runs as a process, as a user types it, in the README's study block (tests/test_readme.py),
and so does one refusal here (the malformed protocol "as a user runs it").
"""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import pytest
from _cli import motorlab, motorlab_here, motorlab_in_process

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "protocols" / "erdogan2014-resonance.yaml"
BAD = sorted((ROOT / "tests/data/protocols/bad").glob("*.yaml"))


@pytest.fixture()
def here(capsys):
    """``here(*args)``: ``motorlab ARGS`` by ``main()`` in this process."""
    return functools.partial(motorlab_in_process, capsys=capsys)


def test_show_json_lists_26_systems_with_derived_values(here):
    out = here("protocol", "show", SHIPPED, "--json")
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert len(rows) == 26
    keys = {
        "label",
        "m",
        "b",
        "k",
        "G",
        "fn_hz",
        "zeta",
        "fd_hz",
        "position_peak_hz",
        "impedance_peak_hz",
        "position_gain_at_fn",
        "impedance_gain_at_fn",
    }
    assert all(keys <= set(r) for r in rows)
    by = {r["name"]: r for r in rows}
    # docs/task.md §2 (Table 5.1 of the source): high nominal fn 1.4235 Hz, zeta 0.1677,
    # fd 1.4034 Hz; low nominal fn 1.0066 Hz (printed "1.066" in the source).
    high = by["high_nominal"]
    assert round(high["fn_hz"], 4) == 1.4235
    assert round(high["zeta"], 4) == 0.1677
    assert round(high["fd_hz"], 4) == 1.4034
    assert round(by["low_nominal"]["fn_hz"], 4) == 1.0066
    assert round(by["low_nominal"]["zeta"], 3) == 0.190
    assert round(by["S2-b-highest"]["zeta"], 3) == 0.363
    assert round(by["S3-highD-lowG"]["zeta"], 3) == 0.356
    assert by["S2-b-highest"]["impedance_peak_hz"] is None


def test_show_table_and_seating(here):
    out = here("protocol", "show", SHIPPED, "--seating", "S5")
    assert out.returncode == 0, out.stderr
    assert "S5-lowest" in out.stdout and "S1-G-lowest" not in out.stdout


def test_validate_ok(here):
    out = here("protocol", "validate", SHIPPED)
    assert out.returncode == 0 and "ok" in out.stdout


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_validate_rejects_malformed_protocols(path, capsys):
    # main() in this process: the command's code path without an interpreter start-up per
    # file (a minute for the lot on two loaded cores); an error that is not a motorlab error
    # propagates and fails the test as its traceback would.  The next test runs one as a user.
    code, out, err = motorlab_here("protocol", "validate", path, capsys=capsys)
    assert code == 2, (out, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err


def test_validate_rejects_a_malformed_protocol_in_one_line_as_a_user_runs_it():
    path = ROOT / "tests/data/protocols/bad/unknown-level.yaml"
    out = motorlab("protocol", "validate", path)
    assert out.returncode == 2, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {path}:"), out.stderr


def test_schedule_json_and_text(here):
    out = here("protocol", "schedule", SHIPPED, "--participant", "P03", "--seating", "S2", "--json")
    assert out.returncode == 0, out.stderr
    plan = json.loads(out.stdout)
    assert len(plan["block_orders"]) == 10 and plan["participant"] == "P03"
    text = here("protocol", "schedule", SHIPPED, "--participant", "P03", "--seating", "S2")
    assert "catch block 10" in text.stdout


def test_bode_writes_a_figure(here, tmp_path):
    out = here("protocol", "bode", SHIPPED, "--seating", "S1", "-o", tmp_path / "b.png")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "b.png").stat().st_size > 10_000
    bad = here("protocol", "bode", SHIPPED, "--seating", "S1", "-o", tmp_path / "b.txt")
    assert bad.returncode == 2 and "expected a .png" in bad.stderr


def test_design_equivalent_round_trips_through_the_loader(here, tmp_path):
    out = here(
        "design",
        "equivalent",
        "--from",
        "high_nominal",
        "--keep",
        "position",
        "--scales",
        "0.25,0.5,0.75,1.25",
    )
    assert out.returncode == 0, out.stderr
    assert "m: 0.2," in out.stdout and "k: 80," in out.stdout  # Seating 5 of Table 5.1
    inline = here(
        "design",
        "equivalent",
        "--from",
        "{m: 0.8, b: 2.4, k: 64, G: 0.32}",
        "--keep",
        "impedance",
        "--scales",
        "0.25,4",
    )
    assert inline.returncode == 0, inline.stderr
    assert "G: 0.08," in inline.stdout and "G: 1.28," in inline.stdout  # Seating 6
    bad = here("design", "equivalent", "--from", "high_nominal", "--keep", "force", "--scales", "2")
    assert bad.returncode == 2 and "--keep" in bad.stderr


def test_show_table_gives_units_of_m_b_k_under_their_columns(here):
    out = here("protocol", "show", SHIPPED, "--seating", "S1")
    assert out.returncode == 0, out.stderr
    header, units = out.stdout.splitlines()[1:3]
    # Units of docs/task.md §2 (Table 5.1 of the source): m kg, b N s/m, k N/m.  Each unit
    # ends in the same column as its column's name (the table is right-aligned).
    for name, unit in (("m", "kg"), ("b", "N s/m"), ("k", "N/m")):
        end = re.search(rf" {re.escape(name)} ", header).end() - 1
        assert units[:end].endswith(unit), (name, header, units)
