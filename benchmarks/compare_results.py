"""Compare two results folders of ``motorlab analyze``: are the numbers the same?

    python benchmarks/compare_results.py BEFORE AFTER [--rtol 1e-12]

Reads ``fits.csv``, ``anova.csv``, ``pairwise.csv``, every other table both folders have
(``trials.csv``; a reaching analysis's ``curves.csv``, ``blocks.csv``, ``recovery.csv``,
``problems.csv``) and ``analysis.json`` of both folders and prints JSON: per file, the number
of values compared, the largest relative difference and where it is, and any value that differs
in kind (text, a NaN on one side only, a missing row or column).  ``analysis.json`` is compared but for what
naturally differs between two runs: the creation time, the timings, the study path and the
worker options.  Exits 1 when anything differs by more than ``--rtol``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: The tables every results folder has; any other ``*.csv`` is compared when both have it.
TABLES = ("fits", "anova", "pairwise")
#: analysis.json entries that differ between two runs of the same analysis.
RUN_KEYS = {"created_utc", "timings_s", "study", "software_version"}
RUN_OPTIONS = {"jobs", "workers", "executor"}


class Tally:
    def __init__(self) -> None:
        self.values = 0
        self.max_rel = 0.0
        self.where = ""
        self.mismatches: list[str] = []

    def number(self, a: float, b: float, where: str) -> None:
        self.values += 1
        if math.isnan(a) or math.isnan(b):
            if math.isnan(a) != math.isnan(b):
                self.mismatches.append(f"{where}: {a!r} vs {b!r}")
            return
        if a == b:
            return
        rel = abs(a - b) / max(abs(a), abs(b))
        if rel > self.max_rel:
            self.max_rel, self.where = rel, where

    def other(self, a, b, where: str) -> None:
        self.values += 1
        if a != b:
            self.mismatches.append(f"{where}: {a!r} vs {b!r}")

    def value(self, a, b, where: str) -> None:
        numeric = (int, float)
        if isinstance(a, numeric) and isinstance(b, numeric) and not isinstance(a, bool):
            self.number(float(a), float(b), where)
        else:
            self.other(a, b, where)

    def summary(self) -> dict:
        return {
            "values": self.values,
            "max_rel_diff": self.max_rel,
            "at": self.where,
            "mismatches": self.mismatches[:20],
            "n_mismatches": len(self.mismatches),
        }


def compare_table(a: Path, b: Path) -> dict:
    import pandas as pd

    left, right = pd.read_csv(a), pd.read_csv(b)
    tally = Tally()
    if list(left.columns) != list(right.columns):
        tally.mismatches.append(f"columns {list(left.columns)} vs {list(right.columns)}")
        return tally.summary()
    if len(left) != len(right):
        tally.mismatches.append(f"{len(left)} rows vs {len(right)}")
        return tally.summary()
    for col in left.columns:
        x, y = left[col], right[col]
        numeric = pd.api.types.is_numeric_dtype(x) and pd.api.types.is_numeric_dtype(y)
        numeric = numeric and not pd.api.types.is_bool_dtype(x)
        for i, (u, v) in enumerate(zip(x.tolist(), y.tolist(), strict=True)):
            where = f"row {i} {col}"
            if numeric:
                tally.number(float(u), float(v), where)
            else:
                tally.other(None if u != u else u, None if v != v else v, where)
    return tally.summary()


def _walk(a, b, where: str, tally: Tally) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                tally.mismatches.append(f"{where}.{key}: only on one side")
            else:
                _walk(a[key], b[key], f"{where}.{key}", tally)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            tally.mismatches.append(f"{where}: {len(a)} items vs {len(b)}")
            return
        for i, (u, v) in enumerate(zip(a, b, strict=True)):
            _walk(u, v, f"{where}[{i}]", tally)
    else:
        a = math.nan if a is None and isinstance(b, float) else a
        b = math.nan if b is None and isinstance(a, float) else b
        tally.value(a, b, where)


def compare_record(a: Path, b: Path) -> dict:
    left, right = (json.loads(p.read_text()) for p in (a, b))
    for rec in (left, right):
        for key in RUN_KEYS:
            rec.pop(key, None)
        for key in RUN_OPTIONS:
            rec.get("options", {}).pop(key, None)
    tally = Tally()
    _walk(left, right, "analysis", tally)
    return tally.summary()


def compare_folders(before: Path, after: Path) -> dict:
    """Per file, what differs between two results folders (see the module notes)."""
    out = {}
    both = sorted({p.stem for p in before.glob("*.csv")} & {p.stem for p in after.glob("*.csv")})
    for name in (*TABLES, *(n for n in both if n not in TABLES)):
        out[f"{name}.csv"] = compare_table(before / f"{name}.csv", after / f"{name}.csv")
    out["analysis.json"] = compare_record(before / "analysis.json", after / "analysis.json")
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--rtol", type=float, default=1e-12)
    args = parser.parse_args()
    files = compare_folders(args.before, args.after)
    worst = max(f["max_rel_diff"] for f in files.values())
    equal = worst <= args.rtol and not any(f["n_mismatches"] for f in files.values())
    print(json.dumps({"rtol": args.rtol, "equal": equal, "max_rel_diff": worst, "files": files},
                     indent=1))  # fmt: skip
    return 0 if equal else 1


if __name__ == "__main__":
    sys.exit(main())
