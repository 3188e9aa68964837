"""The batch analysis of a small synthetic study gives the numbers it gave before it was sped up.

The golden file ``tests/data/golden/analysis-small.json`` was written by
``tests/analysis/_golden_study.py`` with the analysis code *before* the per-trial and per-cell
work was restructured for speed (the commit that adds it says so), so it is a reference from
outside the code under test: fits (with their bootstrap intervals, same seed), the omnibus
tests, the pairwise comparisons and the per-trial fits must agree to 1e-12 relative.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _golden_study import GOLDEN, TABLES, analyse, build_study, results_numbers

RTOL = 1e-12


@pytest.fixture(scope="module")
def numbers():
    # Outside pytest's temporary folder: its trials are synthetic hand paths and forces written
    # straight through the recorder, never through a safety guard, so the suite's force-step
    # check of recorded sessions (tests/conftest.py) is not for them.
    with tempfile.TemporaryDirectory(prefix="motorlab-golden-") as folder:
        study = build_study(Path(folder) / "study")
        return results_numbers(analyse(study, jobs=1))


def _differences(got: dict, want: dict, rtol: float = RTOL) -> list[str]:
    out = []
    if got["columns"] != want["columns"]:
        return [f"columns {got['columns']} != {want['columns']}"]
    if len(got["rows"]) != len(want["rows"]):
        return [f"{len(got['rows'])} rows, golden {len(want['rows'])}"]
    for i, (a, b) in enumerate(zip(got["rows"], want["rows"], strict=True)):
        for col, x, y in zip(got["columns"], a, b, strict=True):
            if isinstance(x, float) and isinstance(y, float):
                if not math.isclose(x, y, rel_tol=rtol, abs_tol=0.0):
                    out.append(f"row {i} {col}: {x!r} != {y!r}")
            elif x != y:
                out.append(f"row {i} {col}: {x!r} != {y!r}")
    return out


@pytest.mark.parametrize("table", TABLES)
def test_small_study_numbers_equal_the_golden_ones(numbers, table):
    want = json.loads(GOLDEN.read_text())[table]
    diffs = _differences(numbers[table], want)
    assert not diffs, "\n".join(diffs[:10])


def test_the_comparison_sees_a_change_in_the_last_digits(numbers):
    """The check above can fail: a bootstrap bound moved by 1e-11 relative is caught."""
    want = json.loads(GOLDEN.read_text())["fits"]
    col = want["columns"].index("tau_ci_low")
    moved = {"columns": want["columns"], "rows": [list(r) for r in want["rows"]]}
    moved["rows"][0][col] *= 1 + 1e-11
    assert _differences(moved, want)
    assert not _differences(want, want)
