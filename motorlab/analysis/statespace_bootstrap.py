"""Bootstraps of the state-space fits: model-based for one participant, participants for a
group (:mod:`.statespace_fit` makes the fits)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.analysis.statespace_batch import fit_many
from motorlab.analysis.statespace_fit import (
    Problem,
    fit_lsq,
    lsq_result,
    lsq_starts,
    prepare,
    to_q,
)
from motorlab.analysis.statespace_group import group_inputs, group_problem, mean_rows
from motorlab.analysis.statespace_model import MODELS, TIME_CONSTANTS, Gain, Model, StateSpaceFit
from motorlab.analysis.statespace_solver import solve_stack
from motorlab.errors import AnalysisError, did_you_mean

__all__ = [
    "SOLVERS",
    "StateSpaceBootstrap",
    "as_rng",
    "bootstrap_group_state_space",
    "bootstrap_state_space",
]


#: The refits' least squares: one for the stack of resamples, or scipy's for each.
SOLVERS = ("stack", "scipy")
Solver = Literal["stack", "scipy"]


@dataclass(frozen=True, eq=False)
class StateSpaceBootstrap:
    """Result of :func:`bootstrap_state_space` and :func:`bootstrap_group_state_space`.

    Attributes
    ----------
    fit : StateSpaceFit
        The fit of the data itself (for the group bootstrap, of the mean curve).
    names : tuple of str
        The columns of ``samples``: the model's parameters, ``gain`` when it was fitted, then
        the time constants in trials (``tau_fast_trials``, ``tau_slow_trials``, or
        ``tau_trials``).
    samples : ndarray, shape (n_boot, len(names))
        One row per resample.
    level : float
        Coverage of the percentile intervals.
    kind : str
        ``"parametric"``, ``"residual"`` or ``"participants"``.
    """

    fit: StateSpaceFit
    names: tuple[str, ...]
    samples: NDArray[np.float64] = field(repr=False)
    level: float
    kind: str

    @property
    def ci(self) -> dict[str, tuple[float, float]]:
        """Percentile interval of each column, ``{name: (low, high)}``."""
        tail = 50.0 * (1.0 - self.level)
        lo, hi = np.percentile(self.samples, [tail, 100.0 - tail], axis=0)
        return {k: (float(a), float(b)) for k, a, b in zip(self.names, lo, hi, strict=True)}

    @property
    def estimates(self) -> dict[str, float]:
        """The point estimates (from :attr:`fit`) of each column."""
        return dict(zip(self.names, _row(self.fit), strict=True))

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON: kind, level, n_boot, and per column estimate, low, high."""
        est, ci = self.estimates, self.ci
        return {
            "kind": self.kind,
            "level": self.level,
            "n_boot": int(self.samples.shape[0]),
            "model": self.fit.model,
            "columns": {
                k: {"estimate": est[k], "low": ci[k][0], "high": ci[k][1]} for k in self.names
            },
        }


def _row(fit: StateSpaceFit) -> list[float]:
    gain = [fit.gain] if fit.gain_fitted else []
    return [*fit.params.values(), *gain, *fit.time_constants.values()]


def _names(model: str, gain_fitted: bool) -> tuple[str, ...]:
    gain = ("gain",) if gain_fitted else ()
    return (*MODELS[model], *gain, *(name for name, _ in TIME_CONSTANTS[model]))


def _refit_start(prob: Problem, fit: StateSpaceFit) -> tuple[NDArray[np.float64], ...]:
    line = (fit.error_scale, fit.error_offset) if prob.has_error else None
    return (prob.start(to_q(prob.model, fit.params), fit.gain, line),)


def _row_at(prob: Problem, q: NDArray[np.float64]) -> list[float]:
    """:func:`_row` of the fit whose optimiser vector is ``q`` (the same floats as
    ``_row(lsq_result(prob, ...))``, without the recursion the full record needs)."""
    values, g, _, _ = prob.split(q)
    gain = [g] if prob.gain is None else []
    taus = [1.0 / (1.0 - values[a]) for _, a in TIME_CONSTANTS[prob.model]]
    return [*values.values(), *gain, *taus]


def _refits(resamples: list[Problem], q0, sd, solver: str) -> NDArray[np.float64]:
    """One row per resample: its fit from ``q0`` with the weights ``sd`` (:func:`fit_lsq` of
    the resample with both given), all fitted at once.

    ``"stack"``: one least squares for the whole stack (:func:`.statespace_solver.solve_stack`),
    with scipy for any resample it gave up on; ``"scipy"``: each resample's own
    ``scipy.optimize.least_squares`` (:func:`.statespace_batch.fit_many`: the same fits, to
    the last bit, as one after the other)."""
    if solver == "scipy" or not resamples:
        return np.array([_row(f) for f in fit_many(resamples, [q0] * len(resamples), sd)])
    q, _, stopped = solve_stack(resamples, np.tile(q0[0], (len(resamples), 1)), sd)
    rows = [_row_at(p, x) for p, x in zip(resamples, q, strict=True)]
    left = np.flatnonzero(~stopped)
    fits = fit_many([resamples[i] for i in left], [q0] * left.size, sd)
    for i, fit in zip(left, fits, strict=True):
        rows[i] = _row(fit)
    return np.array(rows)


def as_rng(seed: int | np.random.Generator) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _check_boot(n_boot: int, level: float, solver: str) -> None:
    if not isinstance(solver, str) or solver not in SOLVERS:
        near = did_you_mean(solver, SOLVERS) if isinstance(solver, str) else ""
        raise AnalysisError(f"solver: expected one of {SOLVERS}, found {solver!r}" + near)
    if isinstance(n_boot, bool) or not isinstance(n_boot, int) or n_boot < 1:
        raise AnalysisError(f"n_boot: expected a positive integer, found {n_boot!r}")
    if not 0.0 < float(level) < 1.0:
        raise AnalysisError(f"level: expected a coverage in (0, 1), found {level!r}")


def _resample_noise(rng, kind, residuals, sd, k_share):
    """Noise for one measure of a model-based resample (see :func:`bootstrap_state_space`)."""
    if kind == "parametric":
        return rng.normal(0.0, sd, size=residuals.size)
    centred = (residuals - residuals.mean()) * k_share
    return rng.choice(centred, size=residuals.size, replace=True)


def bootstrap_state_space(
    perturbation: ArrayLike,
    measured: ArrayLike,
    *,
    clamp: ArrayLike | None = None,
    n_boot: int = 200,
    seed: int | np.random.Generator = 0,
    model: Model = "two-state",
    kind: Literal["parametric", "residual"] = "parametric",
    level: float = 0.95,
    gain: Gain = None,
    error: ArrayLike | None = None,
    solver: Solver = "stack",
) -> StateSpaceBootstrap:
    """Percentile intervals for one participant's state-space fit, by a model-based bootstrap.

    Trials are never resampled: each trial's adaptation depends on every earlier trial
    through the state, so a resample of trials would break the very dynamics being fitted.
    Instead new curves are made from the fitted one, at the same measured trials:

    - ``"parametric"``: the fitted curve plus Gaussian noise of sd ``residual_sd``;
    - ``"residual"``: the fitted curve plus the fit's residuals drawn with replacement,
      centred and scaled by ``sqrt(N / (N - k))`` so their variance is ``residual_sd**2``
      (keeps the residuals' distribution, assumes they are exchangeable).

    An error measure is resampled the same way about its fitted line, with its own sd.  Each
    resample is refitted starting from the fit of the data (and with its weights).

    Parameters
    ----------
    perturbation, measured, clamp, model, gain, error
        As in :func:`fit_state_space`.
    n_boot : int
        Number of resamples.
    seed : int or numpy.random.Generator
        Seed of the resampling (or the generator itself).
    kind : {"parametric", "residual"}
    level : float
        Coverage of the intervals (0.95: the 2.5 and 97.5 percentiles).
    solver : {"stack", "scipy"}
        How the resamples are refitted: ``"stack"``, one Levenberg-Marquardt least squares
        for all of them at once (:func:`.statespace_solver.solve_stack`; the same minima as
        scipy's, to 1e-9 of the cost, not the same floats), or ``"scipy"``, each resample's
        own ``scipy.optimize.least_squares``.  The fit of the data is scipy's either way.

    Returns
    -------
    StateSpaceBootstrap
        Intervals for every parameter (the gain among them when fitted) and the time
        constants ``1 / (1 - A)`` in trials.
    """
    kinds = ("parametric", "residual")
    if kind not in kinds:
        raise AnalysisError(
            f"kind: expected one of {kinds}, found {kind!r}" + did_you_mean(kind, kinds)
        )
    _check_boot(n_boot, level, solver)
    prob = prepare(perturbation, measured, clamp, model, gain, error)
    k, mask = prob.k, prob.mask
    if prob.n_values <= k:
        raise AnalysisError(
            f"measured: {int(mask.sum())} measured trials leave no residual to resample;"
            f" the {prob.model} model needs more than {k}"
        )
    res, sd = fit_lsq(prob, lsq_starts(prob))
    fit = lsq_result(prob, res)
    rng = as_rng(seed)
    q0 = _refit_start(prob, fit)
    share = math.sqrt(prob.n_values / (prob.n_values - k))
    base = fit.curve[mask]
    resid = prob.y[mask] - base
    if prob.has_error:
        zm = prob.zmask
        z_base = fit.error_curve[zm]
        z_resid = prob.z[zm] - z_base
    resamples = []
    for _ in range(n_boot):
        y_b = np.full(prob.y.size, np.nan)
        y_b[mask] = base + _resample_noise(rng, kind, resid, fit.residual_sd, share)
        changes: dict[str, Any] = {"y": y_b}
        if prob.has_error:
            z_b = np.full(prob.z.size, np.nan)
            z_b[zm] = z_base + _resample_noise(rng, kind, z_resid, fit.error_residual_sd, share)
            changes["z"] = z_b
        resamples.append(dataclasses.replace(prob, **changes))
    samples = _refits(resamples, q0, sd, solver)
    return StateSpaceBootstrap(
        fit, _names(prob.model, fit.gain_fitted), samples, float(level), kind
    )


def bootstrap_group_state_space(
    perturbation: ArrayLike,
    measured_by_participant: ArrayLike,
    *,
    clamp: ArrayLike | None = None,
    n_boot: int = 200,
    seed: int | np.random.Generator = 0,
    model: Model = "two-state",
    level: float = 0.95,
    gain: Gain = None,
    error: ArrayLike | None = None,
    solver: Solver = "stack",
) -> StateSpaceBootstrap:
    """Percentile intervals for the fit of a group's mean curve, resampling participants.

    Participants are independent, so they (not trials) are drawn with replacement; each
    resample's mean curve (NaN-ignoring mean per trial; a trial no drawn participant measured
    is left out) is fitted as :func:`fit_group_state_space` does, on the drawn participants'
    own schedules, starting from the fit of all participants (and with its weights).

    Parameters
    ----------
    perturbation, clamp, model, gain, error
        As in :func:`fit_group_state_space`: one schedule shared by all participants, or one
        per participant (rows as in ``measured_by_participant``).
    measured_by_participant : array_like, shape (participants, trials)
        Each participant's measured adaptation, NaN where not measured.
    n_boot, seed, level, solver
        As in :func:`bootstrap_state_space`.

    Returns
    -------
    StateSpaceBootstrap
        ``kind == "participants"``; ``fit`` is the fit of the mean of all participants.
    """
    _check_boot(n_boot, level, solver)
    model, f, c, ys, zs = group_inputs(
        perturbation, measured_by_participant, clamp, error, model, 2
    )
    prob = group_problem(model, f, c, ys, zs, np.arange(ys.shape[0]), gain)
    res, sd = fit_lsq(prob, lsq_starts(prob))
    fit = lsq_result(prob, res)
    rng = as_rng(seed)
    q0 = _refit_start(prob, fit)
    resamples = []
    for _ in range(n_boot):
        drawn = rng.integers(0, ys.shape[0], size=ys.shape[0])
        try:
            resamples.append(group_problem(model, f, c, ys, zs, drawn, gain))
        except AnalysisError:
            measured = int(np.isfinite(mean_rows(ys[drawn])).sum())
            raise AnalysisError(
                f"measured_by_participant: a resample has {measured} measured trials,"
                f" fewer than the {prob.k} parameters; too few participants measured enough"
                " trials"
            ) from None
    return StateSpaceBootstrap(
        fit, _names(model, fit.gain_fitted), _refits(resamples, q0, sd, solver), float(level),
        "participants",
    )  # fmt: skip
