"""Noise parameters of the participant model estimated from an existing study's fits.

A study's ``fits.csv`` holds one adaptation fit per participant, seating, catch system and
estimator.  Within a seating, the log of a fitted value splits into a level mean, a
participant effect and a residual (two-way layout without replication).  The between-participant
variance is (MS_participants - MS_residual) / levels, floored at zero; the residual variance is
what a participant x system effect and the trial noise left after averaging the repetitions
contribute, so the participant x system spread is taken as
sqrt(max(0, MS_residual - sd_trial^2 / repetitions)) with the model's trial sd kept.  That last
step is an approximation (a fit of an averaged curve is not the average of the trials' log
values), good enough to put the simulated spread where the study's was.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from motorlab.devices.phenomenological import PhenomenologicalParams
from motorlab.errors import UsageError

__all__ = ["FITS_COLUMNS", "calibrate_params", "variance_components"]

#: Columns ``calibrate_params`` needs in a fits table.
FITS_COLUMNS = ("participant", "seating", "system", "l0_hz", "linf_hz", "tau_per_s")


def variance_components(fits: Any, column: str) -> tuple[float, float, int]:
    """Between-participant and residual sd of log(``column``), pooled over seatings.

    Parameters
    ----------
    fits : pandas.DataFrame
        Columns ``participant``, ``seating``, ``system`` and ``column`` (positive values).
    column : str

    Returns
    -------
    sd_between : float
        sqrt(max(0, (MS_participants - MS_residual) / levels)), log scale.
    sd_residual : float
        sqrt(MS_residual), log scale.
    n_participants : int
        Participants with every level of their seating (the others are left out).
    """
    ss_subj = ss_res = 0.0
    df_subj = df_res = 0
    k_weighted = 0.0
    people = set()
    for _, group in fits.groupby("seating", sort=True):
        vals = np.log(group[column].astype(float).where(group[column].astype(float) > 0))
        wide = (
            group.assign(_y=vals)
            .groupby(["participant", "system"], sort=True)["_y"]
            .mean()
            .unstack("system")
            .dropna(axis=0, how="any")
        )
        n, k = wide.shape
        if n < 2 or k < 2:
            continue
        y = wide.to_numpy(dtype=float)
        grand = y.mean()
        row = y.mean(axis=1, keepdims=True)
        col = y.mean(axis=0, keepdims=True)
        ss_subj += k * float(((row - grand) ** 2).sum())
        ss_res += float(((y - row - col + grand) ** 2).sum())
        df_subj += n - 1
        df_res += (n - 1) * (k - 1)
        k_weighted += k * (n - 1)
        people.update(str(p) for p in wide.index)
    if df_res == 0:
        raise UsageError(
            f"fits: expected at least 2 participants with every level of a seating and "
            f"positive {column!r}, found none"
        )
    ms_subj = ss_subj / df_subj
    ms_res = ss_res / df_res
    k_mean = k_weighted / df_subj
    return math.sqrt(max(0.0, (ms_subj - ms_res) / k_mean)), math.sqrt(ms_res), len(people)


def calibrate_params(
    fits: Any,
    params: PhenomenologicalParams | None = None,
    *,
    seating: str | None = None,
    estimator: str | None = None,
    n_repetitions: int,
) -> tuple[PhenomenologicalParams, dict[str, float]]:
    """Participant-model spreads (tau, Linf, L0) estimated from a study's fits table.

    Parameters
    ----------
    fits : pandas.DataFrame
        A study's fits.csv: ``participant``, ``seating``, ``system``, ``l0_hz``, ``linf_hz``,
        ``tau_per_s`` (and optionally ``estimator``).
    params : PhenomenologicalParams, optional
        The parameters to start from (default ``PhenomenologicalParams()``); means and every
        spread not estimated here are kept.
    seating : str, optional
        Use only this seating's rows when the table has them (otherwise every seating, each
        with its own level means).
    estimator : str, optional
        Use only this estimator's rows when the table has an ``estimator`` column holding it.
    n_repetitions : int
        Repetitions averaged per fit (the protocol's ``catch.blocks``).

    Returns
    -------
    params : PhenomenologicalParams
        With ``tau_sd_between``, ``tau_sd_system``, ``linf_bias_sd_between``,
        ``linf_bias_sd_system`` and ``l0_bias_sd_between`` replaced.
    summary : dict
        The estimates (log scale, i.e. relative for Linf and L0) and ``n_participants``.
    """
    base = params if params is not None else PhenomenologicalParams()
    missing = [c for c in FITS_COLUMNS if c not in fits.columns]
    if missing:
        raise UsageError(
            f"fits: expected columns {', '.join(FITS_COLUMNS)}; missing {', '.join(missing)}"
        )
    rows = fits
    if estimator is not None and "estimator" in rows.columns:
        if (rows["estimator"] == estimator).any():
            rows = rows[rows["estimator"] == estimator]
    if seating is not None and (rows["seating"].astype(str) == str(seating)).any():
        rows = rows[rows["seating"].astype(str) == str(seating)]
    tau_b, tau_r, n_tau = variance_components(rows, "tau_per_s")
    linf_b, linf_r, _ = variance_components(rows, "linf_hz")
    l0_b, _, _ = variance_components(rows, "l0_hz")
    reps = max(1, int(n_repetitions))
    tau_sys = math.sqrt(max(0.0, tau_r**2 - base.tau_sd_trial**2 / reps))
    linf_sys = math.sqrt(max(0.0, linf_r**2 - base.linf_sd_trial**2 / reps))
    out = replace(
        base,
        tau_sd_between=tau_b,
        tau_sd_system=tau_sys,
        linf_bias_sd_between=linf_b,
        linf_bias_sd_system=linf_sys,
        l0_bias_sd_between=l0_b,
    )
    summary = {
        "tau_sd_between": tau_b,
        "tau_sd_residual": tau_r,
        "tau_sd_system": tau_sys,
        "linf_bias_sd_between": linf_b,
        "linf_sd_residual": linf_r,
        "linf_bias_sd_system": linf_sys,
        "l0_bias_sd_between": l0_b,
        "n_participants": float(n_tau),
    }
    return out, summary


def calibrate_from_file(path: Any, protocol: Any, seating: str, *, estimator: str):
    """:func:`calibrate_params` on a study's ``fits.csv``, with the seating's repetition count.

    Returns ``(params, summary)``; a missing file is a :class:`~motorlab.errors.UsageError`.
    """
    from pathlib import Path

    import pandas as pd

    path = Path(path)
    if not path.is_file():
        raise UsageError(f"path: expected a fits.csv file, found no file {path}")
    blocks = protocol.seating(seating).settings.catch.blocks
    return calibrate_params(
        pd.read_csv(path), seating=seating, estimator=estimator, n_repetitions=blocks
    )
