"""Least-squares fits of the state-space model, to one participant or a group's mean.

The model, its inputs and the record of a fit are in :mod:`.statespace_model`; the module
docstring of :mod:`motorlab.analysis.statespace` states the constraints, their
reparametrisation, the output gain, the error measure and the group's mean.  A
:class:`Problem` is one fit's data; :func:`solve` fits it by least squares or hands it to EM
(:mod:`.statespace_em`).  A group's mean is made a :class:`Problem` in :mod:`.statespace_group`.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.analysis.statespace_model import (
    MAX_TRIALS,
    METHODS,
    MODELS,
    Gain,
    Method,
    Model,
    StateSpaceFit,
    as_two_state,
    check_clamp,
    check_model,
    check_perturbation,
    error_inputs,
    run_states,
)
from motorlab.errors import AnalysisError, did_you_mean

__all__ = [
    "Problem",
    "bounds",
    "fit_lsq",
    "fit_once",
    "fit_state_space",
    "from_q",
    "lsq_result",
    "lsq_starts",
    "make_problem",
    "measure_residuals",
    "prepare",
    "solve",
    "to_q",
]

# The box for the fit's parameters: strictly inside (0, 1), so the inequalities stay strict.
_EDGE = 1e-9
# Starting points (A_s, A_f / A_s, B_f, B_s / B_f) across the range Smith et al. (2006) and
# later fits report, so the best of them is not a local minimum near one guess.
_STARTS_TWO = (
    (0.99, 0.8, 0.1, 0.1),
    (0.995, 0.6, 0.3, 0.1),
    (0.98, 0.95, 0.05, 0.3),
    (0.999, 0.9, 0.2, 0.02),
)
_STARTS_ONE = ((0.95, 0.1), (0.99, 0.02), (0.8, 0.3))
_LSQ = {"method": "trf", "x_scale": "jac", "ftol": 1e-12, "xtol": 1e-12, "gtol": 1e-12}
# A fitted gain starts at 1 (the measure is meant to be in units of the perturbation) and is
# bounded only below: its scale is pinned by the data, not by a box.
_GAIN_START = 1.0
# Re-estimations of the two measures' residual sds in a fit with an error measure; the change
# after the second is far below the sds' own sampling error.
_REWEIGHT = 3


def solve(prob: Problem, method: str) -> StateSpaceFit:
    """The fit of a prepared problem by ``method``."""
    if method not in METHODS:
        raise AnalysisError(
            f"method: expected one of {METHODS}, found {method!r}" + did_you_mean(method, METHODS)
        )
    if prob.u.size > MAX_TRIALS:
        raise AnalysisError(
            f"perturbation: {prob.u.size} trials; the fits take at most {MAX_TRIALS}"
            " (a session has a few thousand at most; fit the phases of interest)"
        )
    if method == "em":
        from motorlab.analysis.statespace_em import fit_em

        return fit_em(prob)
    return lsq_result(prob, fit_lsq(prob, lsq_starts(prob))[0])


def _gain(gain: Gain) -> float | None:
    """The fixed gain, or None when it is to be fitted."""
    if gain is None:
        return 1.0
    if isinstance(gain, str):
        if gain != "fit":
            raise AnalysisError(
                f"gain: expected None (fixed at 1), a positive number or 'fit', found {gain!r}"
                + did_you_mean(gain, ("fit",))
            )
        return None
    if (
        isinstance(gain, bool)
        or not isinstance(gain, int | float)
        or not (math.isfinite(gain) and gain > 0)
    ):
        raise AnalysisError(
            f"gain: expected None (fixed at 1), a positive number or 'fit', found {gain!r}"
        )
    return float(gain)


def _measured(measured: ArrayLike, n: int, name: str = "measured") -> NDArray[np.float64]:
    y = np.asarray(measured, dtype=float)
    if y.shape != (n,):
        raise AnalysisError(
            f"{name}: expected {n} trials to match perturbation, found shape {y.shape}"
        )
    if np.any(np.isinf(y)):
        raise AnalysisError(f"{name}: infinite values; mark unmeasured trials with NaN")
    return y


@dataclass(frozen=True)
class Problem:
    """One fit's data.

    ``u, w``: the schedule (:func:`error_inputs`); ``y, mask``: the measured curve; ``gain``: fixed
    value, or None when fitted; ``z, zmask, fe``: the error measure (None without one), the
    trials it is fitted on and the perturbation those trials had (a group's mean ``f``).
    The optimiser's vector is the model's q, then the gain when fitted, then the error
    measure's scale and offset.
    """

    model: str
    u: NDArray[np.float64]
    w: NDArray[np.float64]
    y: NDArray[np.float64]
    mask: NDArray[np.bool_]
    gain: float | None
    z: NDArray[np.float64] | None = None
    zmask: NDArray[np.bool_] | None = None
    fe: NDArray[np.float64] | None = None

    @property
    def has_error(self) -> bool:
        return self.z is not None

    @property
    def k(self) -> int:
        return len(MODELS[self.model]) + int(self.gain is None) + 2 * int(self.has_error)

    @property
    def n_values(self) -> int:
        return int(self.mask.sum()) + (int(self.zmask.sum()) if self.has_error else 0)

    def split(self, q: NDArray[np.float64]) -> tuple[dict[str, float], float, float, float]:
        """Model parameters, gain, error scale and error offset from the optimiser's vector."""
        m = len(MODELS[self.model])
        values = from_q(self.model, q[:m])
        g = float(q[m]) if self.gain is None else self.gain
        if not self.has_error:
            return values, g, math.nan, math.nan
        return values, g, float(q[-2]), float(q[-1])

    def start(
        self, q_model: Sequence[float], gain: float = _GAIN_START, line=None
    ) -> NDArray[np.float64]:
        q = [float(v) for v in q_model]
        if self.gain is None:
            q.append(float(gain))
        if self.has_error:
            q.extend(self._line_start() if line is None else (float(line[0]), float(line[1])))
        return np.array(q)

    def _line_start(self) -> tuple[float, float]:
        """Error scale and offset of ``z = scale f + offset`` (the line with no adaptation)."""
        fe, z = self.fe[self.zmask], self.z[self.zmask]
        if np.ptp(fe) > 0:
            scale, offset = np.polyfit(fe, z, 1)
            return float(scale), float(offset)
        return 1.0, float(np.mean(z))


def from_q(model: str, q: NDArray[np.float64]) -> dict[str, float]:
    if model == "two-state":
        a_s, r_a, b_f, r_b = (float(v) for v in q)
        return {"a_fast": r_a * a_s, "b_fast": b_f, "a_slow": a_s, "b_slow": r_b * b_f}
    return {"a": float(q[0]), "b": float(q[1])}


def to_q(model: str, values: Mapping[str, float]) -> NDArray[np.float64]:
    if model == "two-state":
        q = (
            values["a_slow"],
            values["a_fast"] / values["a_slow"],
            values["b_fast"],
            values["b_slow"] / values["b_fast"],
        )
    else:
        q = (values["a"], values["b"])
    return np.clip(np.array(q, dtype=float), _EDGE, 1.0 - _EDGE)


def measure_residuals(prob: Problem, q) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Unweighted residuals of the measured trials and of the error measure (or None)."""
    values, g, scale, offset = prob.split(q)
    x, _ = run_states(prob.u, prob.w, as_two_state(prob.model, values), (0.0, 0.0), False)
    r = g * x[prob.mask] - prob.y[prob.mask]
    if not prob.has_error:
        return r, None
    zm = prob.zmask
    return r, scale * (prob.fe[zm] - x[zm]) + offset - prob.z[zm]


def bounds(prob: Problem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box of the optimiser's vector: the model's q inside (0, 1), a fitted gain above
    0, the error measure's line free."""
    m = len(MODELS[prob.model])
    low = np.full(prob.k, _EDGE)
    high = np.full(prob.k, 1.0 - _EDGE)
    if prob.gain is None:
        high[m] = np.inf
    if prob.has_error:
        low[-2:], high[-2:] = -np.inf, np.inf
    return low, high


def fit_once(prob: Problem, starts, sd: tuple[float, float] = (1.0, 1.0)):
    """Least squares from each start (full optimiser vectors), the measured trials' residuals
    over ``sd[0]`` and the error measure's over ``sd[1]``; the best solution (scipy's
    OptimizeResult)."""
    from scipy.optimize import least_squares

    model = prob.model
    m = len(MODELS[model])
    fit_gain = prob.gain is None
    two = model == "two-state"
    # What every call reads, taken once: the measured trials' indices and values (the same
    # floats as the masks select, in the same order), and where the columns go.
    mi = np.flatnonzero(prob.mask)
    y_m = prob.y[mi]
    n_m = mi.size
    if prob.has_error:
        zi = np.flatnonzero(prob.zmask)
        fe_z, z_z = prob.fe[zi], prob.z[zi]
        n_z = zi.size
    u, w, k = prob.u, prob.w, prob.k

    def params(q):
        """``as_two_state(model, prob.split(q)[0])`` and the gain, the same floats."""
        if two:
            a_s, r_a, b_f, r_b = float(q[0]), float(q[1]), float(q[2]), float(q[3])
            p = (r_a * a_s, b_f, a_s, r_b * b_f)
        else:
            p = (0.0, 0.0, float(q[0]), float(q[1]))
        return p, (float(q[m]) if fit_gain else prob.gain)

    def residuals(q):
        # measure_residuals(prob, q), each measure over its sd, in one array
        p, g = params(q)
        x, _ = run_states(u, w, p, (0.0, 0.0), False)
        if not prob.has_error:
            return (g * x[mi] - y_m) / sd[0]
        out = np.empty(n_m + n_z)
        out[:n_m] = (g * x[mi] - y_m) / sd[0]
        out[n_m:] = (float(q[-2]) * (fe_z - x[zi]) + float(q[-1]) - z_z) / sd[1]
        return out

    def jacobian(q):
        p, g = params(q)
        x, jp = run_states(u, w, p, (0.0, 0.0), True)
        if two:
            a_s, r_a, b_f, r_b = q[:m]
            # Rows d(A_f, B_f, A_s, B_s), columns d(A_s, A_f/A_s, B_f, B_s/B_f).
            dp_dq = np.array(
                [
                    [r_a, a_s, 0.0, 0.0],
                    [0.0, 0.0, 1.0, 0.0],
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, r_b, b_f],
                ]
            )
            dx = jp @ dp_dq
        else:
            dx = jp[:, 2:4]
        # The columns d/dq of the model, then the gain, then the error line's scale and
        # offset; each measure's rows over its sd.
        jac = np.zeros((n_m + (n_z if prob.has_error else 0), k))
        top = jac[:n_m]
        np.multiply(g, dx[mi], out=top[:, :m])
        if fit_gain:
            top[:, m] = x[mi]
        top /= sd[0]
        if prob.has_error:
            bottom = jac[n_m:]
            np.multiply(-float(q[-2]), dx[zi], out=bottom[:, :m])
            bottom[:, -2] = fe_z - x[zi]
            bottom[:, -1] = 1.0
            bottom /= sd[1]
        return jac

    low, high = bounds(prob)
    best = None
    for q0 in starts:
        res = least_squares(
            residuals, np.asarray(q0, dtype=float), jac=jacobian, bounds=(low, high), **_LSQ
        )
        if best is None or res.cost < best.cost:
            best = res
    return best


def _rms(r: NDArray[np.float64]) -> float:
    value = float(np.sqrt(np.mean(r**2))) if r.size else 0.0
    return value if value > 0 else 1.0


# The last few least-squares fits by their problem and starts: a participant's curve is
# fitted by least squares and then by EM, whose starts are that same fit (and the bootstrap
# starts from it too).  A hit returns the very result the fit would compute again.
_LSQ_MEMO: OrderedDict[tuple, tuple] = OrderedDict()
_LSQ_MEMO_SIZE = 8
_LSQ_MEMO_LOCK = threading.Lock()  # the analysis' thread executor fits curves side by side


def _memo_key(prob: Problem, starts) -> tuple:
    arrays = [prob.u, prob.w, prob.y, prob.mask, prob.z, prob.zmask, prob.fe]
    data = tuple(None if a is None else (a.dtype.str, a.shape, a.tobytes()) for a in arrays)
    points = tuple(np.asarray(x, dtype=float).tobytes() for x in starts)
    return (prob.model, prob.gain, data, points)


def fit_lsq(prob: Problem, starts, sd: tuple[float, float] | None = None):
    """The fit, with the two measures' weights re-estimated from their residuals when there is
    an error measure (``sd`` given: those weights, no re-estimation).  Returns the solution
    and the weights used; the same problem and starts again (``sd`` None) return the same
    objects, the result read-only by convention."""
    if sd is not None:
        return _fit_lsq(prob, starts, sd)
    key = _memo_key(prob, starts)
    with _LSQ_MEMO_LOCK:
        hit = _LSQ_MEMO.get(key)
        if hit is not None:
            _LSQ_MEMO.move_to_end(key)
            return hit
    out = _fit_lsq(prob, starts, None)
    for name in ("x", "fun", "jac"):  # shared with every later hit: written, it would change them
        value = getattr(out[0], name, None)
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    with _LSQ_MEMO_LOCK:
        _LSQ_MEMO[key] = out
        while len(_LSQ_MEMO) > _LSQ_MEMO_SIZE:
            _LSQ_MEMO.popitem(last=False)
    return out


def _fit_lsq(prob: Problem, starts, sd: tuple[float, float] | None):
    if not prob.has_error:
        return fit_once(prob, starts), (1.0, 1.0)
    if sd is not None:
        return fit_once(prob, starts, sd), sd
    sd = (_rms(prob.y[prob.mask] - np.mean(prob.y[prob.mask])), _rms(prob.z[prob.zmask]))
    res = fit_once(prob, starts, sd)
    for _ in range(_REWEIGHT):
        r, rz = measure_residuals(prob, res.x)
        sd = (_rms(r), _rms(rz))
        res = fit_once(prob, [res.x], sd)
    return res, sd


def lsq_starts(prob: Problem) -> list[NDArray[np.float64]]:
    return [prob.start(q) for q in (_STARTS_TWO if prob.model == "two-state" else _STARTS_ONE)]


def lsq_result(prob: Problem, res) -> StateSpaceFit:
    model, mask, y = prob.model, prob.mask, prob.y
    values, g, scale, offset = prob.split(res.x)
    x, _ = run_states(prob.u, prob.w, as_two_state(model, values), (0.0, 0.0), False)
    curve = g * x
    n = int(mask.sum())
    k = prob.k
    total = prob.n_values
    rss = float(np.sum((curve[mask] - y[mask]) ** 2))
    nan = math.nan
    dof = math.sqrt(total / (total - k)) if total > k else nan
    extra: dict[str, Any] = {}
    with np.errstate(divide="ignore"):
        log_term = n * float(np.log(rss / n)) if rss > 0 else -math.inf
        if prob.has_error:
            zm = prob.zmask
            error_curve = scale * (prob.fe - x) + offset
            n_e = int(zm.sum())
            rss_e = float(np.sum((error_curve[zm] - prob.z[zm]) ** 2))
            log_term += n_e * float(np.log(rss_e / n_e)) if rss_e > 0 else -math.inf
            extra = {
                "error_scale": scale,
                "error_offset": offset,
                "error_curve": error_curve,
                "n_error": n_e,
                "rss_error": rss_e,
                "error_residual_sd": math.sqrt(rss_e / n_e) * dof,
            }
    two = model == "two-state"
    return StateSpaceFit(
        model=model,
        a_fast=values["a_fast"] if two else nan,
        b_fast=values["b_fast"] if two else nan,
        a_slow=values["a_slow"] if two else nan,
        b_slow=values["b_slow"] if two else nan,
        a=nan if two else values["a"],
        b=nan if two else values["b"],
        curve=curve,
        residual_sd=math.sqrt(rss / n) * dof,
        n=n,
        rss=rss,
        aic=log_term + 2 * k,
        bic=log_term + k * math.log(total),
        success=bool(res.success),
        gain=g,
        gain_fitted=prob.gain is None,
        **extra,
    )


def make_problem(model, u, w, y, gain, z=None, fe=None) -> Problem:
    """A checked problem; ``z`` and ``fe`` (error measure and its trials' f), when given, are
    kept on the trials where both are finite and the trial is not wholly clamped."""
    mask = np.isfinite(y)
    zmask = None
    if z is not None:
        zmask = np.isfinite(z) & np.isfinite(fe) & (w > 0)
        if not zmask.any():
            z = fe = zmask = None
    prob = Problem(model, u, w, y, mask, _gain(gain), z, zmask, fe)
    if prob.has_error and prob.zmask.sum() < 2:
        raise AnalysisError(
            f"error: {int(prob.zmask.sum())} error value(s) on trials with an error; its scale"
            " and offset need at least 2"
        )
    if mask.sum() < prob.k - 2 * int(prob.has_error):
        what = f"the {model} model" + (" with a fitted gain" if prob.gain is None else "")
        need = prob.k - 2 * int(prob.has_error)
        raise AnalysisError(
            f"measured: {int(mask.sum())} measured (finite) trials, fewer than the {need}"
            f" parameters of {what}"
        )
    return prob


def _error(error: ArrayLike | None, n: int) -> NDArray[np.float64] | None:
    if error is None:
        return None
    return _measured(error, n, name="error")


def prepare(perturbation, measured, clamp, model, gain, error=None) -> Problem:
    model = check_model(model)
    f = check_perturbation(perturbation)
    c = check_clamp(clamp, f.size)
    y = _measured(measured, f.size)
    z = _error(error, f.size)
    return make_problem(model, *error_inputs(f, c), y, gain, z, None if z is None else f)


def fit_state_space(
    perturbation: ArrayLike,
    measured: ArrayLike,
    *,
    model: Model = "two-state",
    clamp: ArrayLike | None = None,
    gain: Gain = None,
    error: ArrayLike | None = None,
    method: Method = "lsq",
) -> StateSpaceFit:
    """Fit of the two-state (or one-state) model to one adaptation curve.

    ``method="lsq"`` (the default) is the least-squares fit described here; ``method="em"``
    fits the model with state noise by expectation-maximisation and a Kalman smoother
    (:mod:`motorlab.analysis.statespace_em`: same model, errors, clamps, constraints, gain
    and error measure, plus the noise variances, the smoothed states and the likelihood).

    The model starts from zero adaptation and ``gain`` times its adaptation is compared with
    ``measured`` on the trials where that is finite (``scipy.optimize.least_squares``, exact
    Jacobian).  The constraints ``0 < A_f < A_s < 1``, ``0 < B_s < B_f < 1`` (or
    ``0 < A, B < 1``) hold by the reparametrisation described in
    :mod:`motorlab.analysis.statespace`; the best of several starts is kept.

    Parameters
    ----------
    perturbation : array_like, shape (trials,)
        ``f(n)`` on every trial, finite (1 full field, 0 none, -1 opposite).
    measured : array_like, shape (trials,)
        Adaptation measured per trial, NaN where not measured (e.g. on field trials, when
        adaptation is read on channel trials only).
    model : {"two-state", "one-state"}
    clamp : array_like of bool, shape (trials,), optional
        True on error-clamp trials.
    gain : None, float or "fit"
        Output gain ``g`` of ``measured = g x``, where the error the learner corrects is
        ``f - x``: None fixes it at 1 (the measure is in units of the perturbation), a
        positive number fixes it there, ``"fit"`` estimates it (``g > 0``) with the other
        parameters.  Without ``error`` a fitted gain is pinned only by the approach to the
        asymptote (:mod:`motorlab.analysis.statespace`): check its interval.
    error : array_like, shape (trials,), optional
        A kinematic error per trial in any unit (e.g. the tangent of the initial direction
        error), NaN where not measured; used on trials that are not clamped, modelled as
        ``error_scale (f - x) + error_offset`` and fitted with ``measured``, each weighted by
        its residual sd.  It sets ``x`` on the perturbation's scale, so it identifies the gain.
    method : {"lsq", "em"}
        Least squares (deterministic learner, noise in the measurement only) or EM with
        state noise.

    Returns
    -------
    StateSpaceFit
        A :class:`~motorlab.analysis.statespace_em.StateSpaceEMFit` for ``method="em"``.

    Raises
    ------
    motorlab.errors.AnalysisError
        On a length mismatch, a non-finite perturbation, an unknown model or gain, fewer
        measured trials than the model has parameters, an error measure with fewer than
        2 values, or an unknown method.
    """
    prob = prepare(perturbation, measured, clamp, model, gain, error)
    return solve(prob, method)
