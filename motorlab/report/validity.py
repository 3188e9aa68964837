"""The report's table of trial statuses, shared by every task's report."""

from __future__ import annotations

from collections.abc import Sequence

from motorlab.analysis.validity import status_counts
from motorlab.report.document import Builder, fmt

__all__ = ["status_table"]


def status_table(
    b: Builder,
    trials,
    by: Sequence[str],
    caption: str,
    *,
    headers: Sequence[str] | None = None,
) -> None:
    """Add the table of trials per status in each group of ``by`` (``status_counts``).

    Columns: the ``by`` columns (titled ``headers``, default their names), the trials, one
    column per status present, the excluded trials and their share in per cent.
    """
    by = tuple(by)
    counts = status_counts(trials, by)
    statuses = [c for c in counts.columns if c not in (*by, "n", "excluded", "excluded_fraction")]
    rows = [
        (*(str(r[c]) for c in by), fmt(int(r["n"])), *(fmt(int(r[s])) for s in statuses),
         fmt(int(r["excluded"])), f"{100 * r['excluded_fraction']:.0f}")
        for _, r in counts.iterrows()
    ]  # fmt: skip
    b.table(
        (*(headers or by), "trials", *statuses, "excluded", "excluded %"),
        rows,
        caption,
        numeric=(*(False,) * len(by), *(True,) * (len(statuses) + 3)),
        small=True,
    )
