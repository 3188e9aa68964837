"""Tables of a reaching study: per-trial measures, state-space fits, curves, blocks, statistics.

Pure functions (no file access): :func:`trial_row` turns one trial's samples and metadata
(the arrays and dict of a :class:`~motorlab.recording.TrialRecord`) into one row;
:func:`trials_table`, :func:`fits_and_curves`, :func:`blocks_table`, :func:`recovery_table` and
:func:`phase_statistics` build the tidy tables ``motorlab analyze`` writes for a reaching study
(``docs/reaching.md``, "Analysis").  Reading the files is :mod:`motorlab.tasks.reaching.batch`.

The adaptation fed to the model, per trial, in units of the exposure:

- curl protocols: the adaptation index of channel trials (B = the exposure's
  ``exposure_B_n_s_per_m``), NaN on every other trial;
- rotation protocols: ``-initial_direction_error_deg / exposure_angle_deg`` of the HAND on
  every trial (the hand's aim change in units of the full rotation; the hand turns against a
  counter-clockwise rotation, hence the sign).

The perturbation ``f`` is 1 on trials rendering the exposure, -1 its opposite, 0 where nothing
(or a channel, a clamp, a null trial) is rendered; ``clamped`` is True on channel and clamp
trials (every error-clamp trial among them), where the model sees no error.

Every row has the trial's validity (``status``, ``excluded``, ``reason``:
:mod:`motorlab.tasks.reaching.validity`); the fits, curves, blocks and statistics take the rows
:func:`for_fits` gives (a run's dropped attempts left out, the excluded trials' measures NaN).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from motorlab.analysis.validity import VALID
from motorlab.errors import AnalysisError

__all__ = [
    "ADDED_COLUMNS",
    "BLOCKS_COLUMNS",
    "CURVES_COLUMNS",
    "FITS_COLUMNS",
    "RECOVERY_COLUMNS",
    "RECOVERY_WINDOW",
    "TRIALS_COLUMNS",
    "blocks_table",
    "dropped_rows",
    "fits_and_curves",
    "for_fits",
    "model_error",
    "perturbation_size",
    "phase_spans",
    "phase_statistics",
    "recovery_table",
    "trial_row",
    "trials_table",
    "with_status",
]

TRIALS_COLUMNS = (
    "participant", "run", "phase", "phase_kind", "index_in_phase", "direction_deg", "rendered",
    "catch", "perturbation", "clamped", "peak_speed_m_s", "movement_time_s",
    "max_perpendicular_error_m", "initial_direction_error_deg", "adaptation_index",
    "adaptation", "status", "excluded", "reason", "file",
)  # fmt: skip
_PARAMS = ("a_fast", "b_fast", "a_slow", "b_slow", "a", "b", "gain")
_TAUS = ("tau_fast_trials", "tau_slow_trials", "tau_trials")
FITS_COLUMNS = (
    "participant", "model", *_PARAMS, *_TAUS,
    *(f"{n}_{end}" for n in (*_PARAMS, *_TAUS) for end in ("ci_low", "ci_high")),
    "aic", "bic", "n", "residual_sd", "n_error", "error_residual_sd",
)  # fmt: skip
CURVES_COLUMNS = (
    "participant", "run", "phase", "perturbation", "clamped", "measured", "error",
    "fitted_two_state", "fitted_one_state",
)  # fmt: skip
#: Columns that tables written before the output gain existed lack; a reader can do without.
ADDED_COLUMNS = {
    "fits": ("gain", "gain_ci_low", "gain_ci_high", "n_error", "error_residual_sd"),
    "curves": ("error",),
    "trials": ("status", "excluded", "reason"),
}
BLOCKS_COLUMNS = (
    "participant", "phase", "block", "n", "lateral_error_m", "direction_error_deg",
    "adaptation",
)  # fmt: skip
RECOVERY_COLUMNS = (
    "participant", "phase", "trials", "start", "peak", "margin", "predicted_rise", "appears",
)  # fmt: skip
#: Trials of a running mean when looking for spontaneous recovery in the error clamp.
RECOVERY_WINDOW = 5
GROUP = "group"
#: The statuses of a run's attempt the session dropped: rows without a trial file.
ATTEMPT_STATUSES = ("no_start", "dropped")
_MEASURES = ("peak_speed_m_s", "movement_time_s", "max_perpendicular_error_m",
             "initial_direction_error_deg", "adaptation_index", "adaptation")  # fmt: skip
_MODELS = (("two-state", "fitted_two_state"), ("one-state", "fitted_one_state"))


def perturbation_size(metadata: Mapping[str, Any]) -> float:
    """``f`` of one trial from its metadata: the rendered perturbation in units of the exposure.

    A curl's B is projected on the exposure's (Frobenius inner product over its squared norm:
    1 the exposure, -1 the opposite field); a rotation is the ratio of the angles.  0 on trials
    that render nothing, a channel, a clamp or a null trial, and when there is no exposure.
    """
    rendered = metadata.get("rendered")
    pert = metadata.get("perturbation") or {}
    if rendered == "curl":
        ref = metadata.get("exposure_B_n_s_per_m")
        if ref is None or pert.get("B_n_s_per_m") is None:
            return 0.0
        ref = np.asarray(ref, dtype=float)
        return float(np.sum(np.asarray(pert["B_n_s_per_m"], dtype=float) * ref) / np.sum(ref**2))
    if rendered == "rotation":
        ref = metadata.get("exposure_angle_deg")
        if not ref or pert.get("angle_deg") is None:
            return 0.0
        return float(pert["angle_deg"]) / float(ref)
    return 0.0


def trial_row(
    samples: np.ndarray, metadata: Mapping[str, Any], *, onset_speed_m_s: float = 0.02
) -> dict[str, Any]:
    """One row of ``trials.csv`` (without ``file``) from a trial's samples and metadata.

    Parameters
    ----------
    samples : structured ndarray
        :data:`~motorlab.recording.REACH_SAMPLE_DTYPE` samples; the movement part is the
        samples of phase MOVEMENT (from the go cue).
    metadata : mapping
        The trial's metadata (``docs/reaching.md``, "Trial metadata").
    onset_speed_m_s : float, keyword-only
        Speed threshold of :func:`~motorlab.tasks.reaching.measures.reach_measures`.

    Returns
    -------
    dict
        The :data:`TRIALS_COLUMNS` but ``file``.  Measures are NaN where the trial gives none
        (and where the movement part has fewer than 3 samples).

    Raises
    ------
    AnalysisError
        Metadata that lack a key, or malformed samples.
    """
    from motorlab.tasks.reaching.layout import ReachPhase
    from motorlab.tasks.reaching.measures import adaptation_index, reach_measures

    missing = [
        k for k in ("participant", "run", "phase", "start_m", "target_m") if k not in metadata
    ]
    if missing:
        raise AnalysisError(f"metadata: missing {', '.join(missing)}")
    rendered = metadata.get("rendered")
    clamped = rendered in ("channel", "clamp")
    row: dict[str, Any] = {
        "participant": str(metadata["participant"]),
        "run": int(metadata["run"]),
        "phase": metadata["phase"],
        "phase_kind": metadata.get("phase_kind"),
        "index_in_phase": metadata.get("index_in_phase"),
        "direction_deg": metadata.get("direction_deg"),
        "rendered": rendered,
        "catch": metadata.get("catch"),
        "perturbation": 0.0 if clamped else perturbation_size(metadata),
        "clamped": clamped,
    }
    nan = math.nan
    measures = dict.fromkeys(
        ("peak_speed_m_s", "movement_time_s", "max_perpendicular_error_m",
         "initial_direction_error_deg", "adaptation_index", "adaptation"), nan
    )  # fmt: skip
    # The movement part's columns, taken field by field (not every field of the samples).
    sel = np.flatnonzero(samples["phase"] == int(ReachPhase.MOVEMENT))
    if sel.size >= 3:
        if sel[-1] - sel[0] + 1 == sel.size:  # one stretch, as a recorded trial has it
            sel = slice(int(sel[0]), int(sel[-1]) + 1)
        t = np.ascontiguousarray(samples["t_s"][sel], dtype=float)
        pos = _columns(samples, ("x_m", "y_m"), sel)
        vel = _columns(samples, ("vx_m_s", "vy_m_s"), sel)
        m = reach_measures(
            t, pos, vel, metadata["start_m"], metadata["target_m"], onset_speed_m_s=onset_speed_m_s
        )
        measures.update(
            peak_speed_m_s=m.peak_speed_m_s,
            movement_time_s=m.movement_time_s,
            max_perpendicular_error_m=m.max_perpendicular_error_m,
            initial_direction_error_deg=m.initial_direction_error_deg,
        )
        b = metadata.get("exposure_B_n_s_per_m")
        if rendered == "channel" and b is not None:
            force = _columns(samples, ("force_x_n", "force_y_n"), sel)
            window = None
            if math.isfinite(m.movement_onset_s) and math.isfinite(m.movement_end_s):
                window = (t >= m.movement_onset_s) & (t <= m.movement_end_s)
            ai = adaptation_index(force, vel, b, metadata["start_m"], metadata["target_m"],
                                  window=window)  # fmt: skip
            measures["adaptation_index"] = ai.slope
            measures["adaptation"] = ai.slope
        angle = metadata.get("exposure_angle_deg")
        if angle:
            measures["adaptation"] = -m.initial_direction_error_deg / float(angle)
    row.update(measures)
    return row


def _columns(samples: np.ndarray, names: tuple[str, str], sel) -> np.ndarray:
    """Two fields of ``samples`` at ``sel`` as the float columns of one (N, 2) array."""
    first = samples[names[0]][sel]
    out = np.empty((first.shape[0], 2))
    out[:, 0] = first
    out[:, 1] = samples[names[1]][sel]
    return out


def trials_table(rows: Sequence[Mapping[str, Any]]):
    """``trials.csv``: the rows (:func:`trial_row` plus ``file``) sorted by participant, run."""
    import pandas as pd

    df = pd.DataFrame(list(rows), columns=list(TRIALS_COLUMNS))
    if len(df):
        # rows built without a status (older callers) are valid trials
        for column, default in (("status", VALID), ("excluded", False), ("reason", "")):
            df[column] = [default if v is None or v != v else v for v in df[column]]
        df = df.astype({"clamped": bool, "excluded": bool})
    # a run's dropped attempts come before the run's recorded trial
    attempt = ~df["status"].isin(ATTEMPT_STATUSES)
    df = df.assign(_attempt=attempt).sort_values(["participant", "run", "_attempt"],
                                                 kind="mergesort")  # fmt: skip
    return df.drop(columns="_attempt").reset_index(drop=True)


def with_status(row: dict[str, Any], status, rule) -> dict[str, Any]:
    """``row`` with the :data:`~motorlab.analysis.validity.STATUS_COLUMNS` of ``status`` (a
    :class:`~motorlab.analysis.validity.TrialStatus`) under ``rule`` (a ``ValidityRule``)."""
    row.update(status=status.status, excluded=rule.excludes(status.status),
               reason=status.reason)  # fmt: skip
    return row


def dropped_rows(participant: str, events, entries, rule) -> list[dict[str, Any]]:
    """The rows of the trials a session dropped: one per manifest ``trial_dropped`` event.

    ``events``: the manifest's events; ``entries``: its trial entries (run, phase, ...), which
    give a dropped run's phase, direction and catch when its event lacks them.  Status
    ``no_start`` (the session's reason) or ``dropped``
    (:func:`~motorlab.tasks.reaching.validity.dropped_status`), no measures, no file.
    """
    from motorlab.protocol.validity import dropped_events
    from motorlab.tasks.reaching.validity import dropped_status

    planned = {int(e["run"]): e for e in entries or () if isinstance(e.get("run"), int)}
    rows = []
    for event in dropped_events(list(events or ())):
        run = event["run"]
        known = {**planned.get(run, {}), **event}
        row = dict.fromkeys(TRIALS_COLUMNS, math.nan)
        row.update(participant=str(participant), run=run, file="", clamped=False,
                   perturbation=math.nan)  # fmt: skip
        for key in ("phase", "phase_kind", "index_in_phase", "direction_deg", "catch"):
            row[key] = known.get(key)
        rows.append(with_status(row, dropped_status(event), rule))
    return rows


def for_fits(trials):
    """The rows of ``trials`` the fits, curves and blocks take: the recorded trials, with the
    measures of those the protocol's rule excludes set to NaN.

    A run's dropped attempts (status ``no_start`` or ``dropped``) are no trial of the schedule
    and are left out; an excluded recorded trial keeps its place in the schedule (its
    perturbation acted on the learner) with no measurement, as if its file were missing.
    """
    if "status" not in trials:
        return trials
    out = trials[~trials["status"].isin(ATTEMPT_STATUSES)].copy()
    excluded = out["excluded"].to_numpy(bool)
    if excluded.any():
        for column in _MEASURES:
            out.loc[excluded, column] = math.nan
    return out


def _schedule(trials, runs: Sequence[Mapping[str, Any]] | None):
    """One participant's (run, phase, perturbation, clamped, measured, error) over every run.

    ``error`` is the model's error measure (:func:`model_error`).  ``runs`` (manifest
    entries: run, phase, catch) fills runs whose file could not be read: their ``f`` and
    clamp come from a read trial of the same phase and catch (a phase has one perturbation;
    the catch decides what is rendered), their measures are NaN.
    """
    import pandas as pd

    have = trials[["run", "phase", "catch", "perturbation", "clamped", "adaptation"]].copy()
    have = have.rename(columns={"adaptation": "measured"})
    have["error"] = model_error(trials)
    if runs:
        known = {
            (r.phase, r.catch if isinstance(r.catch, str) else None): (r.perturbation, r.clamped)
            for r in have.itertuples()
        }
        extra = []
        done = set(have["run"])
        for entry in runs:
            if int(entry["run"]) in done:
                continue
            key = (entry.get("phase"), entry.get("catch"))
            if key not in known:
                continue  # nothing read in that phase and catch: the run is left out
            f, c = known[key]
            extra.append({"run": int(entry["run"]), "phase": key[0], "catch": key[1],
                          "perturbation": f, "clamped": c, "measured": math.nan,
                          "error": math.nan})  # fmt: skip
        if extra:
            have = pd.concat([have, pd.DataFrame(extra)], ignore_index=True)
    return have.sort_values("run", kind="mergesort").reset_index(drop=True)


def model_error(trials) -> np.ndarray:
    """The error measure the state-space fits take with the adaptation, per row of ``trials``.

    ``tan(initial_direction_error_deg)`` on trials that are not clamped, NaN elsewhere: the
    hand's lateral over its along-line displacement at peak speed, linear in the lateral
    force the hand failed to predict as long as the limb is (the angle itself bends by 4 %
    at 20 degrees).  Only when the adaptation is measured on clamped trials alone (channel
    trials of curl protocols): where it is measured on the trials with an error (rotation
    protocols: the hand direction), the direction error is the same measurement again, so
    the column is all NaN.
    """
    clamped = trials["clamped"].to_numpy(bool)
    measured = np.isfinite(trials["adaptation"].to_numpy(float))
    if measured[~clamped].any():
        return np.full(len(trials), math.nan)
    angle = np.radians(trials["initial_direction_error_deg"].to_numpy(float))
    return np.where(clamped, math.nan, np.tan(angle))


def _fit_row(participant: str, boot) -> dict[str, Any]:
    fit = boot.fit
    row = {"participant": participant, "model": fit.model}
    row.update(dict.fromkeys(FITS_COLUMNS[2:], math.nan))
    row["gain"] = fit.gain  # the gain used; its interval only when it was fitted
    for name, value in boot.estimates.items():
        row[name] = value
    for name, (lo, hi) in boot.ci.items():
        row[f"{name}_ci_low"], row[f"{name}_ci_high"] = lo, hi
    row.update(aic=fit.aic, bic=fit.bic, n=fit.n, residual_sd=fit.residual_sd,
               n_error=fit.n_error, error_residual_sd=fit.error_residual_sd)  # fmt: skip
    return row


def _rng(seed: int, label: str, model: str) -> np.random.Generator:
    from motorlab.protocol import stable_hash

    return np.random.default_rng(np.random.SeedSequence([int(seed), stable_hash(label),
                                                         stable_hash(model)]))  # fmt: skip


def participant_fits(
    trials,
    *,
    runs: Sequence[Mapping[str, Any]] | None = None,
    n_boot: int = 200,
    seed: int = 0,
    gain: str | None = None,
):
    """Fits and curve of one participant (``trials``: that participant's rows of ``trials.csv``).

    ``gain``: None fixes the models' output gain at 1 and fits the adaptation alone (as
    before the gain existed); ``"fit"`` fits both models to the adaptation and the error
    measure (:func:`model_error`) with the gain estimated
    (:func:`~motorlab.analysis.statespace.fit_state_space`).  A participant without an error
    measure (rotation protocols, whose hand direction is on the rotation's scale by
    construction) keeps the gain at 1.

    Returns ``(fit_rows, curve)``: a list of :data:`FITS_COLUMNS` dicts (one per model that
    could be fitted) and the :data:`CURVES_COLUMNS` DataFrame; a model that cannot be fitted
    (too few measured trials) gives no row and NaN in its curve column, and its reason in the
    third element, a list of problem strings.
    """
    from motorlab.analysis.statespace import bootstrap_state_space

    participant = str(trials["participant"].iloc[0])
    curve = _schedule(for_fits(trials), runs)
    curve.insert(0, "participant", participant)
    f = curve["perturbation"].to_numpy(float)
    c = curve["clamped"].to_numpy(bool)
    y = curve["measured"].to_numpy(float)
    error, gain = _error_and_gain(curve["error"].to_numpy(float), gain)
    rows, problems = _fit_models(
        curve, bootstrap_state_space, participant, f"fit of {participant}", f, y, c,
        n_boot=n_boot, seed=seed, gain=gain, error=error,
    )  # fmt: skip
    return rows, curve[list(CURVES_COLUMNS)], problems


def _error_and_gain(error: np.ndarray, gain: str | None):
    """The fits' ``error`` and ``gain``: the error measure only with a fitted gain, and no
    fitted gain without an error measure to pin it."""
    if gain is None or not np.isfinite(error).any():
        return None, None
    return error, gain


def _mode(values):
    vals, counts = np.unique(np.asarray(values), return_counts=True)
    return vals[np.argmax(counts)]


def _fit_model(item: tuple) -> tuple[Any, str | None]:
    """One model's fit with its bootstrap: ``(bootstrap, None)`` or ``(None, problem)`` (a
    module-level function, so that a pool's worker can run it)."""
    bootstrap, label, what, model, f, y, clamp, n_boot, seed, gain, error = item
    try:
        boot = bootstrap(
            f, y, clamp=clamp, n_boot=n_boot, seed=_rng(seed, label, model), model=model,
            gain=gain, error=error,
        )  # fmt: skip
    except AnalysisError as exc:
        return None, f"{model} {what} not made: {exc}"
    return boot, None


def _fit_models(curve, bootstrap, label, what, f, y, clamp, *, n_boot, seed, gain, error,
                mapper=None):  # fmt: skip
    """Both models fitted by ``bootstrap`` (a participant's or the group's), each one's
    fitted curve put into ``curve``: ``(fit_rows, problems)``.  ``mapper`` as in
    :func:`group_fits`."""
    items = [(bootstrap, label, what, model, f, y, clamp, n_boot, seed, gain, error)
             for model, _ in _MODELS]  # fmt: skip
    done = mapper(_fit_model, items) if mapper is not None else [_fit_model(i) for i in items]
    rows, problems = [], []
    for (_, column), (boot, problem) in zip(_MODELS, done, strict=True):
        curve[column] = math.nan
        if boot is None:
            problems.append(problem)
            continue
        curve[column] = boot.fit.curve
        rows.append(_fit_row(label, boot))
    return rows, problems


def group_fits(
    curves,
    *,
    n_boot: int = 200,
    seed: int = 0,
    gain: str | None = None,
    mapper: Callable[[Callable, list], list] | None = None,
):
    """The group's fits (participants resampled) and curve from the participants' curves.

    The measured curve is, per run, the mean over the participants who measured it; the model
    runs each participant's own schedule (their random catch trials differ):
    :func:`~motorlab.analysis.statespace.bootstrap_group_state_space` with per-participant
    ``perturbation`` and ``clamped``, whose mean-state recursion weights each trial's error by
    the fraction of participants who were not clamped on it.  Runs are aligned by number; runs
    some participant lacks are left out.  The group curve's ``phase``, ``perturbation`` and
    ``clamped`` columns show the most common value per run (for figures; the fit does not
    use them), ``error`` the mean error measure of the participants who have one.  ``gain``
    as in :func:`participant_fits`; the group's error measure is the participants' (per run,
    the mean over those not clamped, against the mean ``f`` they had).

    ``mapper(fn, items)``, a list of ``fn(item)`` in order, runs the two models' fits (a pool's
    map runs them at once; by default one after the other, here).

    Returns ``(fit_rows, curve, problems)`` as :func:`participant_fits`.
    """
    import pandas as pd

    from motorlab.analysis.statespace import bootstrap_group_state_space

    people = sorted(set(curves["participant"]))
    present = curves.groupby("run")["participant"].nunique()
    runs = present.index[present == len(people)]
    sub = curves[curves["run"].isin(runs)]
    sched = sub.groupby("run").agg(
        phase=("phase", _mode),
        perturbation=("perturbation", _mode),
        clamped=("clamped", lambda s: bool(s.mean() > 0.5)),
    )
    curve = sched.reset_index()
    curve.insert(0, "participant", GROUP)

    def wide(column, kind):
        table = sub.pivot_table(index="run", columns="participant", values=column,
                                aggfunc="first", dropna=False)  # fmt: skip
        return table.reindex(index=runs, columns=people).to_numpy(kind).T

    ys = wide("measured", float)
    fs = wide("perturbation", float)
    cs = wide("clamped", bool)
    errs = wide("error", float)
    error, gain = _error_and_gain(errs, gain)
    with np.errstate(all="ignore"):
        counts = np.isfinite(ys).sum(axis=0)
        curve["measured"] = np.where(counts > 0, np.nansum(ys, axis=0) / np.maximum(counts, 1),
                                     np.nan)  # fmt: skip
        # The group's error measure: the mean over those not clamped (NaN-valued elsewhere).
        n_err = np.isfinite(errs).sum(axis=0)
        curve["error"] = np.where(n_err > 0, np.nansum(errs, axis=0) / np.maximum(n_err, 1),
                                  np.nan)  # fmt: skip
    rows, problems = _fit_models(
        curve, bootstrap_group_state_space, GROUP, "group fit", fs, ys, cs,
        n_boot=n_boot, seed=seed, gain=gain, error=error, mapper=mapper,
    )  # fmt: skip
    return rows, pd.DataFrame(curve)[list(CURVES_COLUMNS)], problems


def fits_and_curves(
    trials,
    *,
    runs: Mapping[str, Sequence[Mapping[str, Any]]] | None = None,
    n_boot: int = 200,
    seed: int = 0,
    gain: str | None = None,
):
    """``fits.csv`` and ``curves.csv`` of a study from ``trials.csv``.

    Parameters
    ----------
    trials : pandas.DataFrame
        :data:`TRIALS_COLUMNS`.
    runs : mapping, optional
        Participant -> manifest entries (``run``, ``phase``, ``catch``), to keep runs whose
        file could not be read in the model's schedule.
    n_boot, seed : int, keyword-only
        Parametric bootstrap resamples per fit, and the seed (each participant and model has
        its own generator from it).
    gain : None or "fit", keyword-only
        The models' output gain (:func:`participant_fits`), for every fit.

    Returns
    -------
    (fits, curves, problems)
        Two DataFrames (:data:`FITS_COLUMNS`, :data:`CURVES_COLUMNS`; participants sorted, the
        group last) and a list of problem strings (fits not made).
    """
    import pandas as pd

    fit_rows, curves, problems = [], [], []
    for participant, sub in trials.groupby("participant", sort=True):
        r, c, p = participant_fits(
            sub, runs=(runs or {}).get(participant), n_boot=n_boot, seed=seed, gain=gain
        )
        fit_rows += r
        curves.append(c)
        problems += p
    curves_df = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(
        columns=list(CURVES_COLUMNS))  # fmt: skip
    if curves_df["participant"].nunique() >= 2:
        r, c, p = group_fits(curves_df, n_boot=n_boot, seed=seed, gain=gain)
        fit_rows += r
        curves_df = pd.concat([curves_df, c], ignore_index=True)
        problems += p
    else:
        problems.append("group fit not made: fewer than 2 participants")
    return pd.DataFrame(fit_rows, columns=list(FITS_COLUMNS)), curves_df, problems


def blocks_table(trials, *, block_trials: int):
    """``blocks.csv``: means over consecutive bins of ``block_trials`` trials within a phase.

    Bins count a participant's trials of the phase in run order (block 1 = the first
    ``block_trials``; the last may be shorter).  ``lateral_error_m`` is the mean
    ``|max_perpendicular_error_m|`` over non-catch trials, ``direction_error_deg`` the mean
    initial direction error (non-catch), ``adaptation`` the mean measured adaptation; NaN
    where a bin holds none; ``n`` the trials in the bin.  A run's dropped attempts are no
    trials here, and the trials the protocol's rule excludes keep their place in the bins but
    none of their measures enter a mean (:func:`for_fits`).
    """
    import pandas as pd

    if isinstance(block_trials, bool) or int(block_trials) < 1:
        raise AnalysisError(f"block_trials: expected a positive integer, found {block_trials!r}")
    trials = for_fits(trials)
    rows = []
    order = {p: i for i, p in enumerate(dict.fromkeys(trials.sort_values("run")["phase"]))}
    for (participant, phase), sub in trials.groupby(["participant", "phase"], sort=False):
        sub = sub.sort_values("run")
        block = np.arange(len(sub)) // int(block_trials) + 1
        plain = sub["catch"].isna().to_numpy() & ~sub["clamped"].to_numpy(bool)
        for b in np.unique(block):
            at = block == b
            ordinary = at & plain
            with np.errstate(all="ignore"):
                rows.append({
                    "participant": participant, "phase": phase, "block": int(b),
                    "n": int(at.sum()),
                    "lateral_error_m": _mean(np.abs(sub["max_perpendicular_error_m"].to_numpy(float)[ordinary])),
                    "direction_error_deg": _mean(sub["initial_direction_error_deg"].to_numpy(float)[ordinary]),
                    "adaptation": _mean(sub["adaptation"].to_numpy(float)[at]),
                    "_order": order[phase],
                })  # fmt: skip
    df = pd.DataFrame(rows, columns=[*BLOCKS_COLUMNS, "_order"])
    df = df.sort_values(["participant", "_order", "block"], kind="mergesort")
    return df.drop(columns="_order").reset_index(drop=True)


def _mean(values: np.ndarray) -> float:
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else math.nan


def phase_spans(curves, trials=None) -> list[tuple[str, str, int, int]]:
    """(name, kind, first run, last run) of each phase in session order.

    From the first participant of ``curves`` (else of ``trials``); the kind is the
    ``phase_kind`` of ``trials`` ("" without them).  Empty without rows.
    """
    source = curves if curves is not None else trials
    if source is None or not len(source):
        return []
    kinds = {}
    if trials is not None and len(trials):
        kinds = dict(zip(trials["phase"], trials["phase_kind"], strict=True))
    first = source[source["participant"] == source["participant"].iloc[0]]
    out: list[tuple[str, str, int, int]] = []
    for phase, g in first.sort_values("run").groupby("phase", sort=False):
        out.append((str(phase), str(kinds.get(phase, "")), int(g.run.min()), int(g.run.max())))
    return sorted(out, key=lambda p: p[2])


def recovery_table(trials, curves, fits, *, window: int = RECOVERY_WINDOW):
    """``recovery.csv``: the rebound of adaptation in the first error-clamp phase.

    One row per curve of ``curves`` (each participant, and the group) when the design has an
    error-clamp phase (``phase_kind`` "error_clamp", :func:`phase_spans`) and that curve
    measured at least ``2 window`` of its trials: ``start`` is the mean measured adaptation
    of its first ``window`` measured trials, ``peak`` the largest ``window``-trial running
    mean after them, ``margin`` twice the standard error of such a mean (the curve's
    two-state fit's residual sd over sqrt(window); 0 without that fit), ``predicted_rise``
    the two-state fit's largest value in the phase minus its first (NaN without it), and
    ``appears`` whether ``peak - start`` exceeds ``margin``.  ``trials`` is the phase's
    length.  No rows otherwise (the report says why).
    """
    import pandas as pd

    rows: list[dict[str, Any]] = []
    phases = phase_spans(curves, trials)
    kinds = [k for _, k, _, _ in phases]
    if curves is not None and "error_clamp" in kinds:
        name, _, first, last = phases[kinds.index("error_clamp")]
        for participant in dict.fromkeys(curves["participant"]):
            c = curves[curves["participant"] == participant].sort_values("run")
            c = c[(c["run"] >= first) & (c["run"] <= last)]
            y = c["measured"].to_numpy(float)
            y = y[np.isfinite(y)]
            if y.size < 2 * window:
                continue
            running = np.convolve(y, np.ones(window) / window, mode="valid")
            sd = math.nan
            if fits is not None:
                fit = fits[(fits["participant"] == participant) & (fits["model"] == "two-state")]
                sd = float(fit["residual_sd"].iloc[0]) if len(fit) else math.nan
            margin = 2 * sd / math.sqrt(window) if math.isfinite(sd) else 0.0
            two = c["fitted_two_state"].to_numpy(float)
            two = two[np.isfinite(two)]
            start, peak = float(running[0]), float(running[window:].max())
            rows.append({
                "participant": str(participant), "phase": name, "trials": int(last - first + 1),
                "start": start, "peak": peak, "margin": margin,
                "predicted_rise": float(two.max() - two[0]) if two.size else math.nan,
                "appears": bool(math.isfinite(peak - start) and peak - start > margin),
            })  # fmt: skip
    return pd.DataFrame(rows, columns=list(RECOVERY_COLUMNS))


def phase_statistics(trials):
    """``anova.csv`` and ``pairwise.csv``: does the mean adaptation differ between phases?

    dv: the mean measured adaptation per participant and phase; phases where nobody measured
    anything are skipped.  A one-way repeated-measures ANOVA
    (:func:`~motorlab.analysis.stats.rm_anova`) and Bonferroni paired t-tests
    (:func:`~motorlab.analysis.stats.pairwise_ttests`), in the columns of the resonance
    ``anova.csv`` / ``pairwise.csv`` (``seating`` empty, ``metric`` "adaptation", ``estimator``
    the study's adaptation measure).

    Returns ``(anova, pairwise, problems)``; with fewer than 2 participants or 2 phases, or a
    participant lacking a phase, the ANOVA is not run (empty tables, one problem string).
    """
    import pandas as pd

    from motorlab.analysis.stats import pairwise_ttests, rm_anova
    from motorlab.analysis.tables import ANOVA_COLUMNS, PAIRWISE_COLUMNS

    trials = for_fits(trials)  # the excluded trials' measures are left out
    order = list(dict.fromkeys(trials.sort_values("run")["phase"]))
    measured = trials[np.isfinite(trials["adaptation"].to_numpy(float))]
    data = measured.groupby(["participant", "phase"], as_index=False)["adaptation"].mean()
    levels = [p for p in order if p in set(data["phase"])]
    estimator = "hand_direction" if trials["rendered"].isin(["rotation", "clamp"]).any() else (
        "adaptation_index")  # fmt: skip
    base = {"seating": "", "metric": "adaptation", "estimator": estimator}
    anova = pd.DataFrame(columns=list(ANOVA_COLUMNS))
    pairwise = pd.DataFrame(columns=list(PAIRWISE_COLUMNS))
    n = data["participant"].nunique()
    if n < 2:
        return anova, pairwise, [f"RM-ANOVA over phases not run: {n} participant(s), needs 2"]
    data["phase"] = pd.Categorical(data["phase"], categories=levels)
    try:
        res = rm_anova(data, dv="adaptation", within="phase", subject="participant").iloc[0]
    except AnalysisError as exc:
        return anova, pairwise, [f"RM-ANOVA over phases not run: {exc}"]
    row = {**base, **res.to_dict(), "n_observations": len(data), "incomplete": "", "dropped": ""}
    anova = pd.DataFrame([{k: row.get(k, math.nan) for k in ANOVA_COLUMNS}])
    pw = pairwise_ttests(data, dv="adaptation", within="phase", subject="participant")
    pairwise = pd.DataFrame(
        [
            {k: {**base, **r}.get(k, math.nan) for k in PAIRWISE_COLUMNS}
            for r in pw.to_dict("records")
        ]
    )
    return anova, pairwise, []
