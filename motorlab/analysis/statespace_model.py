"""The state-space model of motor adaptation: its inputs, its recursion, a fit's record.

The two-state model of Smith, Ghazizadeh & Shadmehr (2006) (the overview is
:mod:`motorlab.analysis.statespace`): the checks of a schedule's perturbation and clamps, the
error inputs ``(u, w)`` of a schedule, the recursion with its exact sensitivities, the record of
a fit (:class:`StateSpaceFit`) and :func:`simulate_state_space`.  The fits are in
:mod:`.statespace_fit`, the bootstraps in :mod:`.statespace_bootstrap`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.analysis._compiled import compiled
from motorlab.errors import AnalysisError, did_you_mean

__all__ = [
    "MAX_TRIALS",
    "METHODS",
    "MODELS",
    "TIME_CONSTANTS",
    "Gain",
    "Method",
    "Model",
    "StateSpaceFit",
    "as_two_state",
    "check_clamp",
    "check_model",
    "check_perturbation",
    "error_inputs",
    "run_states",
    "run_states_batch",
    "simulate_state_space",
]

Model = Literal["two-state", "one-state"]
#: ``method=`` of the fits: least squares, or EM with state noise (:mod:`.statespace_em`).
Method = Literal["lsq", "em"]
METHODS = ("lsq", "em")
#: The longest schedule the fits take, so that a hostile input ends in an error, not an hour.
MAX_TRIALS = 50_000
#: ``gain=`` of the fits: None (fixed at 1), a positive number (fixed at it) or "fit".
Gain = float | Literal["fit"] | None

#: The models and their parameters, in the order the fit and the bootstrap report them.
MODELS: dict[str, tuple[str, ...]] = {
    "two-state": ("a_fast", "b_fast", "a_slow", "b_slow"),
    "one-state": ("a", "b"),
}
TIME_CONSTANTS = {
    "two-state": (("tau_fast_trials", "a_fast"), ("tau_slow_trials", "a_slow")),
    "one-state": (("tau_trials", "a"),),
}


def check_model(model: str) -> str:
    if model not in MODELS:
        raise AnalysisError(
            f"model: expected one of {tuple(MODELS)}, found {model!r}" + did_you_mean(model, MODELS)
        )
    return model


def check_perturbation(perturbation: ArrayLike) -> NDArray[np.float64]:
    f = np.asarray(perturbation, dtype=float)
    if f.ndim != 1 or f.size == 0:
        raise AnalysisError(
            f"perturbation: expected one value per trial (1-D), found shape {f.shape}"
        )
    bad = np.flatnonzero(~np.isfinite(f))
    if bad.size:
        raise AnalysisError(
            f"perturbation: trial {int(bad[0])} is {float(f[bad[0]])} ({bad.size} non-finite in all);"
            " expected finite values (1 full field, 0 none, -1 the opposite field)"
        )
    return f


def check_clamp(clamp: ArrayLike | None, n: int) -> NDArray[np.bool_]:
    if clamp is None:
        return np.zeros(n, dtype=bool)
    c = np.asarray(clamp)
    if c.shape != (n,):
        raise AnalysisError(
            f"clamp: expected {n} flags to match perturbation, found shape {c.shape}"
        )
    if c.dtype != bool:
        if not np.all(np.isin(c, (0, 1))):
            raise AnalysisError("clamp: expected a boolean mask (True on error-clamp trials)")
        c = c.astype(bool)
    return c


def error_inputs(
    f: NDArray[np.float64], clamp: NDArray[np.bool_]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(u, w)`` of one schedule: the error on trial n is ``u(n) - w(n) x(n)``.

    ``w`` is 1 where the trial shows an error and 0 on clamp trials, ``u = w f``: on a clamp
    trial the error is exactly zero, on any other ``f - 1.0 x``, the same float as ``f - x``.
    """
    w = (~clamp).astype(float)
    return f * w, w


def _example_states() -> tuple:
    u = np.array([0.0, 1.0, 1.0, 0.0])
    return (u, np.array([1.0, 1.0, 0.0, 1.0]), 0.9, 0.1, 0.99, 0.01, 0.0, 0.0, u.copy())


@compiled(_example_states)
def _states_kernel(u, w, af, bf, as_, bs, xf, xs, out):
    """The recursion without sensitivities into ``out`` (:func:`run_states`)."""
    for i in range(u.shape[0]):
        x = xf + xs
        out[i] = x
        e = u[i] - w[i] * x
        xf = af * xf + bf * e
        xs = as_ * xs + bs * e


def _example_sensitivities() -> tuple:
    *args, out = _example_states()
    return (*args, out, np.empty((out.size, 4)))


@compiled(_example_sensitivities)
def _sensitivities_kernel(u, w, af, bf, as_, bs, xf, xs, out, jac):
    """The recursion and ``dx/d(A_f, B_f, A_s, B_s)`` into ``out`` and ``jac`` (N, 4)."""
    # d(x_f)/d(af, bf, as, bs) and d(x_s)/d(...); x0 does not depend on the parameters.
    f1 = f2 = f3 = f4 = 0.0
    s1 = s2 = s3 = s4 = 0.0
    for i in range(u.shape[0]):
        x = xf + xs
        out[i] = x
        d1, d2, d3, d4 = f1 + s1, f2 + s2, f3 + s3, f4 + s4
        jac[i, 0] = d1
        jac[i, 1] = d2
        jac[i, 2] = d3
        jac[i, 3] = d4
        wi = w[i]
        e = u[i] - wi * x
        e1, e2, e3, e4 = -wi * d1, -wi * d2, -wi * d3, -wi * d4
        f1, f2, f3, f4 = (
            af * f1 + bf * e1 + xf,
            af * f2 + bf * e2 + e,
            af * f3 + bf * e3,
            af * f4 + bf * e4,
        )
        s1, s2, s3, s4 = (
            as_ * s1 + bs * e1,
            as_ * s2 + bs * e2,
            as_ * s3 + bs * e3 + xs,
            as_ * s4 + bs * e4 + e,
        )
        xf = af * xf + bf * e
        xs = as_ * xs + bs * e


def run_states(
    u: NDArray[np.float64],
    w: NDArray[np.float64],
    p: tuple[float, float, float, float],
    x0: tuple[float, float],
    sensitivities: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """The two-state recursion; the one-state model is it with the fast process off.

    The error on trial n is ``u(n) - w(n) x(n)`` (:func:`error_inputs`; a group's mean has ``w``
    between 0 and 1).  Returns ``x`` per trial and, when asked, ``dx/d(A_f, B_f, A_s, B_s)``
    per trial (N, 4), carried forward by differentiating the recursion (exact, no finite
    differences).  A loop over trials on scalars, compiled (:mod:`._compiled`): the fit calls
    it for every step.
    """
    af, bf, as_, bs = (float(v) for v in p)
    u = np.ascontiguousarray(u, dtype=float)
    w = np.ascontiguousarray(w, dtype=float)
    out = np.empty(u.shape[0])
    if not sensitivities:
        _states_kernel(u, w, af, bf, as_, bs, float(x0[0]), float(x0[1]), out)
        return out, None
    jac = np.empty((u.shape[0], 4))
    _sensitivities_kernel(u, w, af, bf, as_, bs, float(x0[0]), float(x0[1]), out, jac)
    return out, jac


def run_states_batch(
    u: NDArray[np.float64],
    w: NDArray[np.float64],
    p: NDArray[np.float64],
    x0: NDArray[np.float64],
    sensitivities: bool,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """:func:`run_states` of R parameter sets (and schedules) at once: row r is
    ``run_states(u[r], w[r], p[r], x0[r], ...)``, the same kernel on the same floats.

    ``u, w`` shape (R, N), ``p`` (R, 4), ``x0`` (R, 2).  Returns ``x`` (R, N) and, when asked,
    the sensitivities (R, N, 4).
    """
    u = np.ascontiguousarray(u, dtype=float)
    w = np.ascontiguousarray(w, dtype=float)
    p = np.asarray(p, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    r, n = u.shape
    out = np.empty((r, n))
    jac = np.empty((r, n, 4)) if sensitivities else None
    for i in range(r):
        af, bf, as_, bs = (float(v) for v in p[i])
        xf, xs = float(x0[i, 0]), float(x0[i, 1])
        if jac is None:
            _states_kernel(u[i], w[i], af, bf, as_, bs, xf, xs, out[i])
        else:
            _sensitivities_kernel(u[i], w[i], af, bf, as_, bs, xf, xs, out[i], jac[i])
    return out, jac


def as_two_state(model: str, values: Mapping[str, float]) -> tuple[float, float, float, float]:
    if model == "two-state":
        return tuple(float(values[k]) for k in MODELS["two-state"])  # type: ignore[return-value]
    return (0.0, 0.0, float(values["a"]), float(values["b"]))


@dataclass(frozen=True, eq=False)
class StateSpaceFit:
    """Result of :func:`fit_state_space` (and :func:`fit_group_state_space`).

    Attributes
    ----------
    model : {"two-state", "one-state"}
    a_fast, b_fast, a_slow, b_slow : float
        Retention and learning rate of the fast and slow processes, per trial (two-state;
        NaN for the one-state model).
    a, b : float
        Retention and learning rate of the single process (one-state; NaN for two-state).
    curve : ndarray, shape (trials,)
        The fitted model's measurement on every trial, measured or not: ``gain`` times the
        adaptation :func:`simulate_state_space` gives for the fitted parameters.
    residual_sd : float
        Residual sd of the measured trials: ``sqrt(RSS / (n - k))`` (k parameters, the gain
        among them when fitted); with an error measure ``sqrt(RSS / n)`` scaled by
        ``sqrt(N / (N - k))``, N the values of both measures.  NaN when nothing is left over.
    n : int
        Number of measured (finite) trials fitted.
    rss : float
        Residual sum of squares of the measured trials.
    aic, bic : float
        ``-2 ln L + 2 k`` and ``-2 ln L + k ln N`` with the Gaussian ``-2 ln L`` up to
        constants, ``n ln(RSS / n)`` (plus ``n_error ln(rss_error / n_error)`` with an error
        measure): compare them only between fits of the same data.  -inf for a perfect fit.
    success : bool
        Whether the optimiser reported convergence.
    gain : float
        The output gain ``g`` of ``measured = g x``: 1.0 unless fixed otherwise or fitted.
    gain_fitted : bool
        Whether ``gain`` was estimated (``gain="fit"``) rather than fixed.
    error_scale, error_offset : float
        The error measure's ``error_scale (f - x) + error_offset`` (NaN without one).
    error_curve : ndarray or None
        That line on every trial (None without an error measure).
    n_error : int
        Number of error values fitted (0 without an error measure).
    rss_error, error_residual_sd : float
        Residual sum of squares and sd (``sqrt(rss_error / n_error)`` scaled as
        ``residual_sd``) of the error measure; NaN without one.
    """

    model: str
    a_fast: float
    b_fast: float
    a_slow: float
    b_slow: float
    a: float
    b: float
    curve: NDArray[np.float64] = field(repr=False)
    residual_sd: float
    n: int
    rss: float
    aic: float
    bic: float
    success: bool
    gain: float = 1.0
    gain_fitted: bool = False
    error_scale: float = math.nan
    error_offset: float = math.nan
    error_curve: NDArray[np.float64] | None = field(default=None, repr=False)
    n_error: int = 0
    rss_error: float = math.nan
    error_residual_sd: float = math.nan

    #: How the fit was made (``"em"`` for :class:`~.statespace_em.StateSpaceEMFit`).
    method = "lsq"

    @property
    def params(self) -> dict[str, float]:
        """The model's own parameters, by name (``MODELS[model]``; not the gain)."""
        return {k: getattr(self, k) for k in MODELS[self.model]}

    @property
    def time_constants(self) -> dict[str, float]:
        """``1 / (1 - A)`` of each process, in trials."""
        return {name: 1.0 / (1.0 - getattr(self, a)) for name, a in TIME_CONSTANTS[self.model]}

    @property
    def k(self) -> int:
        """Number of fitted parameters: the model's, the gain when fitted, and the error
        measure's scale and offset when there is one."""
        return len(MODELS[self.model]) + int(self.gain_fitted) + 2 * int(self.n_error > 0)

    def to_dict(self) -> dict[str, Any]:
        """Plain values for JSON: the model, its parameters, the gain, time constants, fit
        statistics, the error measure's line and the curves as lists."""
        return {
            "model": self.model,
            **self.params,
            "gain": self.gain,
            "gain_fitted": self.gain_fitted,
            **self.time_constants,
            "residual_sd": self.residual_sd,
            "n": self.n,
            "rss": self.rss,
            "aic": self.aic,
            "bic": self.bic,
            "success": self.success,
            "error_scale": self.error_scale,
            "error_offset": self.error_offset,
            "n_error": self.n_error,
            "rss_error": self.rss_error,
            "error_residual_sd": self.error_residual_sd,
            "curve": self.curve.tolist(),
            "error_curve": None if self.error_curve is None else self.error_curve.tolist(),
        }


def simulate_state_space(
    perturbation: ArrayLike,
    params: Mapping[str, float] | StateSpaceFit,
    *,
    model: Model = "two-state",
    clamp: ArrayLike | None = None,
    x0: float | tuple[float, float] = 0.0,
) -> NDArray[np.float64]:
    """Adaptation per trial of the two-state (or one-state) model driven by a perturbation.

    Parameters
    ----------
    perturbation : array_like, shape (trials,)
        ``f(n)``, finite: 1 the full field, 0 none, -1 the opposite field (any value scales).
        Its value on clamp trials is ignored.
    params : mapping or StateSpaceFit
        ``a_fast, b_fast, a_slow, b_slow`` (two-state) or ``a, b`` (one-state); a fit of
        the same model gives its own.  Values are not checked against the fit's
        constraints, so unstable or swapped processes can be simulated on purpose.
    model : {"two-state", "one-state"}
    clamp : array_like of bool, shape (trials,), optional
        True on error-clamp trials (``e = 0``: the state only decays).
    x0 : float or (float, float)
        Adaptation before the first trial.  For two states a pair is ``(x_fast, x_slow)``;
        a single number goes to the slow state (what remains after a long break, when the
        fast state has decayed).

    Returns
    -------
    ndarray, shape (trials,)
        ``x(n)``, the adaptation the participant brings to each trial (a fit's output gain
        is not applied: its curve is ``gain`` times this).
    """
    model = check_model(model)
    f = check_perturbation(perturbation)
    c = check_clamp(clamp, f.size)
    if isinstance(params, StateSpaceFit):
        if params.model != model:
            raise AnalysisError(f"params: a {params.model} fit, but model={model!r}")
        params = params.params
    names = MODELS[model]
    missing = [k for k in names if k not in params]
    extra = [k for k in params if k not in names]
    if missing or extra:
        hint = did_you_mean(extra[0], names) if extra else ""
        raise AnalysisError(
            f"params: the {model} model takes {', '.join(names)};"
            f" missing {missing or 'none'}, unexpected {extra or 'none'}{hint}"
        )
    values = {k: float(params[k]) for k in names}
    bad = [k for k, v in values.items() if not math.isfinite(v)]
    if bad:
        raise AnalysisError(f"params: {bad[0]} must be finite, found {values[bad[0]]!r}")
    if isinstance(x0, tuple | list | np.ndarray):
        if model == "one-state" or len(x0) != 2:
            raise AnalysisError(
                f"x0: expected a number (or a (fast, slow) pair for two states), found {x0!r}"
            )
        start = (float(x0[0]), float(x0[1]))
    else:
        start = (0.0, float(x0))
    x, _ = run_states(*error_inputs(f, c), as_two_state(model, values), start, sensitivities=False)
    return x
