"""The reaching analysis gives the numbers it gave before it was made faster.

``tests/data/golden/reaching/small.json`` was written by ``tests/analysis/_reaching_golden.py``
with the code *before* the state-space bootstraps and the reach measures were reworked for
speed (the commit that adds it says so): a reference from outside the code under test.  The
bootstrap samples, and the intervals of ``fits.csv``, were written again when the refits moved
to the stacked least squares (:mod:`motorlab.analysis.statespace_solver`, whose minima
``tests/analysis/test_statespace_solver.py`` checks against scipy's on these curves); the
point fits, curves and trials are the earlier code's.  Every
bootstrap sample of the one- and two-state fits of three participants and of their group, and
``trials.csv``, ``fits.csv`` and ``curves.csv`` of a small simulated study, must agree to
1e-12 relative (the columns the golden file holds; tables may gain columns).
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _reaching_golden import (
    GOLDEN,
    analyse,
    build_study,
    files_sha256,
    fit_samples,
    table_numbers,
)

RTOL = 1e-12


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def _differences(got, want, where: str) -> list[str]:
    """Every value of ``got`` that is not ``want`` to RTOL (nested lists and dicts)."""
    if isinstance(want, dict):
        if set(got) != set(want):
            return [f"{where}: keys {sorted(got)} != {sorted(want)}"]
        return [d for k in want for d in _differences(got[k], want[k], f"{where}.{k}")]
    if isinstance(want, list):
        if not isinstance(got, list) or len(got) != len(want):
            return [f"{where}: {len(got)} items, golden {len(want)}"]
        return [d for i, (a, b) in enumerate(zip(got, want, strict=True))
                for d in _differences(a, b, f"{where}[{i}]")]  # fmt: skip
    if isinstance(want, float) and isinstance(got, float):
        ok = math.isclose(got, want, rel_tol=RTOL, abs_tol=0.0) or (
            math.isinf(want) and got == want
        )
        return [] if ok else [f"{where}: {got!r} != {want!r}"]
    return [] if got == want else [f"{where}: {got!r} != {want!r}"]


def test_every_bootstrap_sample_equals_the_golden_one(golden):
    got = fit_samples(golden["fit_inputs"])
    diffs = _differences(got, golden["fits"], "fits")
    assert not diffs, "\n".join(diffs[:10])


@pytest.fixture(scope="module")
def study_numbers(golden):
    with tempfile.TemporaryDirectory(prefix="motorlab-reaching-golden-") as folder:
        study = build_study(Path(folder))
        if files_sha256(study) != golden["study"]["files_sha256"]:
            # A failure, not a skip: a skipped golden test would let an analysis change pass.
            pytest.fail(
                "simulate now writes other trial files than those the golden study was made"
                " from: its tables cannot speak for the analysis (the bootstrap samples still"
                " do); regenerate with python tests/analysis/_reaching_golden.py from the"
                " analysis code as it was"
            )
        res = analyse(study)
    want = golden["study"]
    return {name: table_numbers(getattr(res, name), want[name]["columns"])
            for name in ("trials", "fits", "curves")}  # fmt: skip


@pytest.mark.parametrize("table", ["trials", "fits", "curves"])
def test_the_small_study_tables_equal_the_golden_ones(golden, study_numbers, table):
    diffs = _differences(study_numbers[table], golden["study"][table], table)
    assert not diffs, "\n".join(diffs[:10])


def test_the_comparison_sees_a_change_in_the_last_digits(golden):
    want = golden["fits"]["P01 two-state"]["samples"]
    moved = [row[:] for row in want]
    moved[3][1] *= 1 + 5e-12
    assert _differences(moved, want, "samples")
    assert not _differences([row[:] for row in want], want, "samples")
