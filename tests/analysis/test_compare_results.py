"""benchmarks/compare_results.py: two results folders are equal to 1e-12, or it says where not."""

from __future__ import annotations

import json
from pathlib import Path

from _benchmarks import load_benchmark

compare_folders = load_benchmark("compare_results").compare_folders

FITS = "participant,seating,tau_per_s,within_jnd\nP01,S1,{tau!r},True\nP02,S1,,False\n"


def _folder(root: Path, tau: float, created: str) -> Path:
    root.mkdir()
    (root / "fits.csv").write_text(FITS.format(tau=tau))
    for name in ("anova", "pairwise"):
        (root / f"{name}.csv").write_text("seating,F\nS1,2.5\n")
    record = {"created_utc": created, "timings_s": {"total_s": 1.0}, "counts": {"fits": 2},
              "options": {"jobs": 2, "seed": 0}}  # fmt: skip
    (root / "analysis.json").write_text(json.dumps(record))
    return root


def test_equal_folders_differ_only_in_what_runs_change(tmp_path):
    a = _folder(tmp_path / "a", 1.2345678901234, "2026-01-01")
    b = _folder(tmp_path / "b", 1.2345678901234, "2026-02-02")
    files = compare_folders(a, b)
    assert all(f["max_rel_diff"] == 0 and f["n_mismatches"] == 0 for f in files.values())
    assert files["fits.csv"]["values"] == 8


def test_a_change_in_the_twelfth_digit_and_a_nan_on_one_side_are_found(tmp_path):
    a = _folder(tmp_path / "a", 1.2345678901234, "x")
    b = _folder(tmp_path / "b", 1.2345678901234 * (1 + 5e-12), "x")
    fits = compare_folders(a, b)["fits.csv"]
    assert 4e-12 < fits["max_rel_diff"] < 6e-12
    assert fits["at"] == "row 0 tau_per_s"
    (b / "fits.csv").write_text(FITS.format(tau=float("nan")))
    assert compare_folders(a, b)["fits.csv"]["n_mismatches"] == 1


def test_every_table_both_folders_have_is_compared(tmp_path):
    # a reaching results folder: its curves are compared as the fits are
    a = _folder(tmp_path / "a", 1.5, "x")
    b = _folder(tmp_path / "b", 1.5, "x")
    (a / "curves.csv").write_text("participant,run,fitted_two_state\nP01,1,0.25\n")
    (b / "curves.csv").write_text("participant,run,fitted_two_state\nP01,1,0.2500000000001\n")
    (a / "blocks.csv").write_text("block,adaptation\n1,0.5\n")  # only one side: not compared
    files = compare_folders(a, b)
    assert files["curves.csv"]["values"] == 3
    assert files["curves.csv"]["max_rel_diff"] > 1e-13
    assert files["curves.csv"]["at"] == "row 0 fitted_two_state"
    assert "blocks.csv" not in files
