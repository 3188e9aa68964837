"""The shared vocabulary of trial validity: the rule a protocol's section gives, the counts and
the warnings every task's report shows.

Reference values are counted by hand from the small tables written out in each test.
"""

from __future__ import annotations

import pandas as pd
import pytest
from pydantic import ValidationError

from motorlab.analysis.validity import (
    STATUS_COLUMNS,
    VALID,
    TrialStatus,
    ValidityRule,
    ValiditySettings,
    excluded_share_warnings,
    status_counts,
)


def _table(rows):
    """rows: (participant, phase, status, excluded)."""
    return pd.DataFrame(rows, columns=["participant", "phase", "status", "excluded"]).assign(
        reason=""
    )


def test_the_status_columns_and_a_valid_trial():
    assert STATUS_COLUMNS == ("status", "excluded", "reason")
    assert TrialStatus().valid and TrialStatus().status == VALID
    assert not TrialStatus("dropped", "stopped").valid


def test_the_rule_never_excludes_a_valid_trial_and_follows_the_settings():
    rule = ValidityRule(frozenset({"dropped", VALID}), 0.3)
    assert not rule.excludes(VALID)  # even when listed
    assert rule.excludes("dropped") and not rule.excludes("timeout")
    assert ValiditySettings().rule() == ValidityRule(frozenset({"dropped"}), 0.2)
    assert ValiditySettings(exclude=()).rule().exclude == frozenset()  # exclude nothing


@pytest.mark.parametrize(
    "bad",
    [
        {"exclude": ["bogus"]},
        {"warn_excluded_fraction": 1e300},
        {"warn_excluded_fraction": float("nan")},
        {"warn_excluded_fraction": -0.1},
        {"warn_excluded_fraction": "lots"},
        {"unknown": 1},
    ],
)
def test_hostile_settings_are_refused(bad):
    with pytest.raises(ValidationError):
        ValiditySettings(**bad)


def test_status_counts_per_participant_and_phase_by_hand():
    t = _table([
        ("P01", "a", "valid", False), ("P01", "a", "dropped", True), ("P01", "a", "valid", False),
        ("P01", "b", "timeout", True), ("P02", "a", "valid", False), ("P02", "b", "slow", False),
    ])  # fmt: skip
    c = status_counts(t)
    assert list(c.columns) == ["participant", "phase", "n", "valid", "dropped", "slow",
                               "timeout", "excluded", "excluded_fraction"]  # fmt: skip
    got = {(r.participant, r.phase): (r.n, r.valid, r.dropped, r.slow, r.timeout, r.excluded)
           for r in c.itertuples()}  # fmt: skip
    assert got == {
        ("P01", "a"): (3, 2, 1, 0, 0, 1),
        ("P01", "b"): (1, 0, 0, 0, 1, 1),
        ("P02", "a"): (1, 1, 0, 0, 0, 0),
        ("P02", "b"): (1, 0, 0, 1, 0, 0),
    }
    assert c["excluded_fraction"].tolist() == pytest.approx([1 / 3, 1.0, 0.0, 0.0])


def test_a_warning_names_each_participant_over_the_threshold_once_with_the_worst_share():
    # P01: 2 of 10 overall (20 %), 2 of 4 in phase b (50 %); P02: 1 of 10 (10 %), 1 of 5 in a.
    rows = [("P01", "a", "valid", False)] * 6 + [("P01", "b", "valid", False)] * 2
    rows += [("P01", "b", "timeout", True)] * 2
    rows += [("P02", "a", "valid", False)] * 4 + [("P02", "a", "dropped", True)]
    rows += [("P02", "b", "valid", False)] * 5
    t = _table(rows)
    lines = excluded_share_warnings(t, ValidityRule(frozenset({"timeout", "dropped"}), 0.25))
    assert lines == [
        "participant P01: 2 of 4 trials excluded in phase b (50%, above the protocol's 25%)"
    ]
    # a lower threshold also names P02, with its phase's 20 %
    lines = excluded_share_warnings(t, ValidityRule(frozenset(), 0.15))
    assert [line.split(":")[0] for line in lines] == ["participant P01", "participant P02"]
    assert "1 of 5 trials excluded in phase a (20%" in lines[1]
    # over the whole study only: P01's 20 % is not above 20 %
    assert excluded_share_warnings(t, ValidityRule(frozenset(), 0.2), phase=None) == []
    # at the threshold 1 nobody is warned of, even with every trial excluded
    everything = t.assign(excluded=True)
    assert excluded_share_warnings(everything, ValidityRule(frozenset(), 1.0)) == []
