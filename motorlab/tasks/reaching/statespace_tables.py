"""The reaching analysis's state-space fits with state noise, and one state against two.

Beside the least-squares fits of ``fits.csv`` (:mod:`motorlab.tasks.reaching.study`), the
analysis fits both models by expectation-maximisation with state noise
(:func:`motorlab.analysis.statespace.fit_state_space` ``method="em"``; docs/analysis.md,
"State-space fits: least squares and EM with state noise") to the same curves: each
participant on their own schedule (in the participant's worker, :func:`participant_statespace`)
and the group's mean curve on every participant's own schedule (:func:`study_statespace`, in
the analysis's process).  Three tables:

- ``fits_em.csv`` (:data:`FITS_EM_COLUMNS`): one row per participant (and the group) and
  model: rates, time constants, gain, the noise variances ``q`` (state, per process and
  trial), ``r`` (the measured adaptation) and ``r_error`` (the error measure), the
  log-likelihood, AIC, BIC (full Gaussian likelihood, noise variances counted: comparable
  between the EM fits of one curve, not with ``fits.csv``'s), the measured values, EM's steps;
- ``states_em.csv`` (:data:`STATES_EM_COLUMNS`): per participant (and the group), model and
  run, the smoothed hidden states ``E[x | all measurements]`` with their sds (``fast``,
  ``slow``: two-state rows; both NaN on one-state rows) in units of the perturbation, and the
  smoothed curve ``g E[s]`` with its sd in the measured adaptation's units;
- ``model_selection.csv`` (:data:`SELECTION_COLUMNS`): the tidy table of
  :func:`motorlab.analysis.statespace_checks.compare_group_state_space_models`, for both
  methods (``lsq``, ``em``): BIC with the full Gaussian likelihood (least squares: its residual
  variances, no state noise), and, when asked, the cross-validated predictive log-likelihood
  over ``cv_blocks`` contiguous blocks and EM's parametric-bootstrap likelihood-ratio test with
  ``lrt_boot`` simulated data sets.

Nothing here raises on bad data: a fit or comparison that cannot be made (no measured trial,
one measured trial, no error to learn from) is a problem string and its rows are absent.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from motorlab.analysis.statespace_checks import COMPARISON_COLUMNS
from motorlab.errors import AnalysisError

__all__ = [
    "FITS_EM_COLUMNS",
    "SELECTION_COLUMNS",
    "STATESPACE_TABLES",
    "STATES_EM_COLUMNS",
    "EMSettings",
    "StateSpaceTables",
    "check_statespace_options",
    "participant_statespace",
    "study_statespace",
    "wide_curves",
]

#: The tables this module (and :mod:`~motorlab.tasks.reaching.statespace_pinned`, ``pinned``)
#: adds to a reaching results folder (``<name>.csv``).
STATESPACE_TABLES = ("fits_em", "states_em", "model_selection", "pinned")
_RATES = ("a_fast", "b_fast", "a_slow", "b_slow", "a", "b")
_TAUS = ("tau_fast_trials", "tau_slow_trials", "tau_trials")
FITS_EM_COLUMNS = (
    "participant",
    "model",
    *_RATES,
    "gain",
    *_TAUS,
    "q",
    "r",
    "r_error",
    "log_likelihood",
    "aic",
    "bic",
    "n",
    "n_error",
    "iterations",
    "success",
)
STATES_EM_COLUMNS = (
    "participant",
    "model",
    "run",
    "measured",
    "fast",
    "fast_sd",
    "slow",
    "slow_sd",
    "smoothed",
    "smoothed_sd",
)
#: The columns of :func:`~motorlab.analysis.statespace_checks.compare_group_state_space_models`.
SELECTION_COLUMNS = COMPARISON_COLUMNS
GROUP = "group"
_METHODS = ("lsq", "em")


def check_statespace_options(cv_blocks: Any, lrt_boot: Any, diagnose: Any = 0) -> None:
    """Refuse, in one line naming the option, a ``cv_blocks``, ``lrt_boot`` or ``diagnose``
    out of range.

    ``cv_blocks``: 0 (no cross-validation) or at least 2 blocks; ``lrt_boot``: 0 (no
    likelihood-ratio test) or a positive number of simulated data sets; ``diagnose``: 0 (the
    design rule alone) or at least 2 simulated refits
    (:func:`~motorlab.tasks.reaching.statespace_pinned.check_diagnose`).
    """
    from motorlab.tasks.reaching.statespace_pinned import check_diagnose

    check_diagnose(diagnose)
    if (
        isinstance(cv_blocks, bool)
        or not isinstance(cv_blocks, int)
        or cv_blocks == 1
        or (cv_blocks < 0)
    ):
        raise AnalysisError(
            f"cv_blocks: expected 0 (no cross-validation) or at least 2 blocks, found {cv_blocks!r}"
        )
    if isinstance(lrt_boot, bool) or not isinstance(lrt_boot, int) or lrt_boot < 0:
        raise AnalysisError(
            f"lrt_boot: expected 0 (no likelihood-ratio test) or a positive number of simulated"
            f" data sets, found {lrt_boot!r}"
        )


@dataclass(frozen=True)
class EMSettings:
    """What the state-noise fits and the model comparison take from the analysis's options.

    ``gain``: None (fixed at 1) or ``"fit"``, as the least-squares fits; ``cv_blocks``: blocks
    of the cross-validation (0: none); ``lrt_boot``: data sets of EM's likelihood-ratio test
    (0: none); ``seed``: of the test's simulations (each participant has its own generator);
    ``diagnose``: simulated refits per fit of :mod:`~motorlab.tasks.reaching.statespace_pinned`
    (0: the design rule alone).
    """

    gain: str | None = "fit"
    cv_blocks: int = 0
    lrt_boot: int = 0
    seed: int = 0
    diagnose: int = 0

    @classmethod
    def of(cls, options) -> EMSettings:
        """The settings of a :class:`~motorlab.tasks.reaching.batch.ReachingOptions`."""
        return cls(options.gain, int(options.cv_blocks), int(options.lrt_boot), int(options.seed),
                   int(getattr(options, "diagnose", 0)))  # fmt: skip


@dataclass
class StateSpaceTables:
    """Rows of :data:`STATESPACE_TABLES` and the problems met (strings)."""

    fits_em: list[dict] = field(default_factory=list)
    states_em: list = field(default_factory=list)  # DataFrames
    model_selection: list = field(default_factory=list)  # DataFrames
    problems: list[str] = field(default_factory=list)
    diagnosed: list[dict] = field(default_factory=list)  # rows of pinned.csv, simulated refits

    def frames(self) -> dict[str, Any]:
        """The three tables as DataFrames (empty ones with their columns)."""
        import pandas as pd

        def cat(parts, columns):
            parts = [p for p in parts if len(p)]
            return (
                pd.concat(parts, ignore_index=True)[list(columns)]
                if parts
                else (pd.DataFrame(columns=list(columns)))
            )

        return {
            "fits_em": pd.DataFrame(self.fits_em, columns=list(FITS_EM_COLUMNS)),
            "states_em": cat(self.states_em, STATES_EM_COLUMNS),
            "model_selection": cat(self.model_selection, SELECTION_COLUMNS),
        }


def _fit_row(participant: str, fit) -> dict[str, Any]:
    row = dict.fromkeys(FITS_EM_COLUMNS, math.nan)
    row.update(participant=participant, model=fit.model, **fit.params, **fit.time_constants)
    row.update(
        gain=fit.gain,
        q=fit.q,
        r=fit.r,
        r_error=fit.r_error,
        log_likelihood=fit.log_likelihood,
        aic=fit.aic,
        bic=fit.bic,
        n=fit.n,
        n_error=fit.n_error,
        iterations=fit.iterations,
        success=bool(fit.success),
    )
    return row


def _states(participant: str, fit, runs, measured):
    import pandas as pd

    nan = np.full(len(runs), math.nan)
    two = fit.states.shape[1] == 2
    sd = np.sqrt(np.maximum(fit.state_var, 0.0))
    return pd.DataFrame(
        {
            "participant": participant,
            "model": fit.model,
            "run": np.asarray(runs, int),
            "measured": measured,
            "fast": fit.states[:, 0] if two else nan,
            "fast_sd": sd[:, 0] if two else nan,
            "slow": fit.states[:, 1] if two else nan,
            "slow_sd": sd[:, 1] if two else nan,
            "smoothed": fit.smoothed_curve,
            "smoothed_sd": fit.smoothed_curve_sd,
        }
    )


def _rng(settings: EMSettings, label: str) -> np.random.Generator:
    from motorlab.tasks.reaching.study import _rng as study_rng

    return study_rng(settings.seed, label, "likelihood-ratio test")


def _try(out: StateSpaceTables, who: str, method: str, run, what: str):
    """``run()`` (a model comparison), its failure a problem line; its table or None."""
    try:
        return run()
    except (AnalysisError, ArithmeticError, ValueError) as exc:  # one fit never ends the batch
        out.problems.append(f"{what} ({method}) of {who} not made: {str(exc).splitlines()[0]}")
        return None


def participant_statespace(curve, settings: EMSettings) -> StateSpaceTables:
    """EM fits, smoothed states and model comparison of one participant's curve.

    ``curve``: the participant's rows of ``curves.csv`` (every run of their schedule: the
    ``perturbation``, ``clamped``, ``measured`` and ``error`` columns), as
    :func:`~motorlab.tasks.reaching.study.participant_fits` returns it.  Both models are
    fitted by EM (the fits come from the comparison's own,
    :func:`~motorlab.analysis.statespace_checks.compare_state_space_models` ``method="em"``:
    no model is fitted twice), and compared by least squares too.  The gain and error measure
    are those of the least-squares fits (:func:`~motorlab.tasks.reaching.study._error_and_gain`).
    """
    from motorlab.analysis.statespace_checks import compare_state_space_models
    from motorlab.tasks.reaching.statespace_pinned import participant_diagnosis
    from motorlab.tasks.reaching.study import _error_and_gain

    out = StateSpaceTables()
    if not len(curve):
        return out
    out.diagnosed = participant_diagnosis(curve, settings, out.problems)
    who = str(curve["participant"].iloc[0])
    f = curve["perturbation"].to_numpy(float)
    c = curve["clamped"].to_numpy(bool)
    y = curve["measured"].to_numpy(float)
    error, gain = _error_and_gain(curve["error"].to_numpy(float), settings.gain)
    for method in _METHODS:
        lrt = settings.lrt_boot if method == "em" else 0
        res = _try(
            out,
            who,
            method,
            lambda m=method, b=lrt: compare_state_space_models(
                f,
                y,
                clamp=c,
                gain=gain,
                error=error,
                method=m,
                n_blocks=settings.cv_blocks,
                n_boot=b,
                seed=_rng(settings, who),
            ),
            "model comparison",
        )
        if res is None:
            continue
        table = res.table.copy()
        table["participant"] = who
        out.model_selection.append(table)
        if method == "em":
            for fit in res.fits.values():
                out.fits_em.append(_fit_row(who, fit))
                out.states_em.append(_states(who, fit, curve["run"], y))
    return out


def wide_curves(curves):
    """The participants' curves on the runs every one of them has, as (participants, runs)
    arrays: ``(people, runs, perturbation, measured, clamped, error)`` (as the least-squares
    group fit aligns them, :func:`~motorlab.tasks.reaching.study.group_fits`)."""
    people = sorted(set(curves["participant"]))
    present = curves.groupby("run")["participant"].nunique()
    runs = present.index[present == len(people)]
    sub = curves[curves["run"].isin(runs)]

    def wide(column, kind):
        table = sub.pivot_table(
            index="run", columns="participant", values=column, aggfunc="first", dropna=False
        )
        return table.reindex(index=runs, columns=people).to_numpy(kind).T

    return (
        people,
        np.asarray(runs, int),
        wide("perturbation", float),
        wide("measured", float),
        wide("clamped", bool),
        wide("error", float),
    )


def _group(curves, settings: EMSettings, out: StateSpaceTables) -> None:
    """The group's EM fits, states and comparison rows (participants on their own schedules).

    The EM comparison fits both models to the very problem :func:`fit_group_state_space`
    makes, so its fits are the group's EM fits (the same floats, fitted once); only when it
    cannot be made are the models fitted one by one, each failure its own problem line.
    """
    from motorlab.analysis.statespace import fit_group_state_space
    from motorlab.analysis.statespace_checks import _compare as compare_problem
    from motorlab.analysis.statespace_group import group_inputs, group_problem
    from motorlab.tasks.reaching.study import _error_and_gain

    _, runs, fs, ys, cs, errs = wide_curves(curves)
    error, gain = _error_and_gain(errs, settings.gain)
    with np.errstate(all="ignore"):
        counts = np.isfinite(ys).sum(axis=0)
        mean = np.where(counts > 0, np.nansum(ys, axis=0) / np.maximum(counts, 1), np.nan)
    # The comparisons first, their problem lines kept to follow the fits' as before.
    compared = StateSpaceTables()
    tables, em_fits = [], None
    for method in _METHODS:

        def run(method=method):
            # The group's rows of compare_group_state_space_models, without refitting every
            # participant (their rows come from their own workers).
            m, f, c, y, z = group_inputs(fs, ys, cs, error, "two-state", 1)
            prob = group_problem(m, f, c, y, z, np.arange(y.shape[0]), gain)
            lrt = settings.lrt_boot if method == "em" else 0
            return compare_problem(
                prob, method, settings.cv_blocks, lrt, _rng(settings, GROUP), GROUP
            )

        res = _try(compared, "the group", method, run, "model comparison")
        if res is not None:
            tables.append(res.table)
            if method == "em":
                em_fits = res.fits
    for model in ("two-state", "one-state"):
        if em_fits is not None:
            fit = em_fits[model]
        else:
            try:
                fit = fit_group_state_space(
                    fs, ys, clamp=cs, gain=gain, error=error, model=model, method="em"
                )
            except (AnalysisError, ArithmeticError, ValueError) as exc:
                out.problems.append(f"EM {model} group fit not made: {str(exc).splitlines()[0]}")
                continue
        out.fits_em.append(_fit_row(GROUP, fit))
        out.states_em.append(_states(GROUP, fit, runs, mean))
    out.problems += compared.problems
    out.model_selection += tables


def study_statespace(parts: Sequence[StateSpaceTables], curves, settings: EMSettings, fits=None):
    """The study's :data:`STATESPACE_TABLES`: the participants' ``parts`` (from their workers),
    then the group's (from the participants' ``curves``, group rows left out; only with at
    least 2 participants, as the least-squares group fit); ``pinned`` for the least-squares
    ``fits`` (``fits.csv``'s rows) and the EM fits
    (:func:`~motorlab.tasks.reaching.statespace_pinned.pinned_table`).

    Returns ``(tables, problems)``: name -> DataFrame, and the problem strings.
    """
    import pandas as pd

    from motorlab.tasks.reaching.statespace_pinned import pinned_table

    out = StateSpaceTables()
    for p in parts:
        out.fits_em += p.fits_em
        out.states_em += p.states_em
        out.model_selection += p.model_selection
        out.problems += p.problems
        out.diagnosed += p.diagnosed
    if curves is not None and len(curves):
        people = curves[curves["participant"] != GROUP]
        if people["participant"].nunique() >= 2:
            _group(people, settings, out)
    frames = out.frames()
    frames["pinned"] = pinned_table(
        fits, frames["fits_em"], curves if curves is not None else pd.DataFrame(),
        settings, out.diagnosed, out.problems,
    )  # fmt: skip
    return frames, out.problems
