"""The hold task's analysis: drift per trial, and per participant and group summaries (pure)."""

from __future__ import annotations

import numpy as np
import pandas as pd


def trial_drift(samples: np.ndarray, target_x_m: float) -> dict:
    """Drift of one trial: the mean offset from the target over the trial's second half, m,
    and the hand's spread (standard deviation) there, m."""
    x = np.asarray(samples["x_m"], dtype=float)
    half = x[len(x) // 2 :] - target_x_m
    return {"drift_m": float(np.mean(half)), "spread_m": float(np.std(half))}


def participant_summary(trials: pd.DataFrame) -> pd.DataFrame:
    """Per participant: the first and last exposure drifts, and the first wash-out drift.

    ``trials`` has one row per trial with ``participant, phase, index_in_phase, bias_n,
    drift_m``; the exposure is the phase with the largest bias, the wash-out the phase after it.
    """
    rows = []
    for pid, one in trials.groupby("participant", sort=True):
        phases = list(dict.fromkeys(one["phase"]))
        bias = one.groupby("phase", sort=False)["bias_n"].apply(lambda b: float(np.max(np.abs(b))))
        exposure = max(phases, key=lambda p: bias[p])
        after = (
            phases[phases.index(exposure) + 1] if phases.index(exposure) + 1 < len(phases) else None
        )
        exp = one[one["phase"] == exposure].sort_values("index_in_phase")["drift_m"].to_numpy()
        wash = (
            one[one["phase"] == after].sort_values("index_in_phase")["drift_m"].to_numpy()
            if after
            else np.array([np.nan])
        )
        rows.append(
            {
                "participant": pid,
                "exposure": exposure,
                "first_drift_m": exp[0],
                "last_drift_m": float(np.mean(exp[-3:])),
                "reduction": 1.0 - float(np.mean(exp[-3:])) / exp[0] if exp[0] else np.nan,
                "aftereffect_m": wash[0],
            }
        )
    return pd.DataFrame(rows)


def group_test(summary: pd.DataFrame) -> dict:
    """Paired t-test of the first against the last exposure drift over participants."""
    from scipy import stats

    first, last = summary["first_drift_m"].to_numpy(), summary["last_drift_m"].to_numpy()
    if len(first) < 2:
        return {"n": len(first), "t": np.nan, "df": np.nan, "p": np.nan}
    result = stats.ttest_rel(first, last)
    return {"n": len(first), "t": float(result.statistic), "df": int(len(first) - 1),
            "p": float(result.pvalue)}  # fmt: skip
