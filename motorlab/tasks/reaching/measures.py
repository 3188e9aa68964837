"""Per-trial measures of a planar centre-out reach, and the adaptation index of a channel trial.

Conventions are those of :mod:`motorlab.tasks.reaching.engine`: x to the right, y forward, points
and vectors as arrays of shape (2,) or (N, 2) (one row a sample), positions in m, velocities
in m/s, forces in N, viscous gains in N s/m.  A line ``start -> target`` has the unit
direction ``u`` and the left normal ``n`` (``u`` turned 90 degrees counter-clockwise), so a
signed lateral quantity is positive to the LEFT of the line seen from the start.  Angles are
counter-clockwise positive, seen from above.

Malformed input (wrong shapes, non-finite samples, time that does not increase, fewer than 3
samples) raises :class:`~motorlab.errors.AnalysisError` naming the argument; a well-formed
trial that cannot give a measure (the hand never moved, the recording stops mid-movement)
gives NaN for that measure instead, so a table of many trials keeps its rows.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from motorlab.errors import AnalysisError, did_you_mean
from motorlab.tasks.reaching.engine import distance_from_line

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "AdaptationIndex",
    "ReachMeasures",
    "adaptation_index",
    "measures_table",
    "reach_measures",
]

_DIRECTION_AT = ("position", "velocity")
_TRIAL_KEYS = ("t_s", "position_m", "velocity_m_s", "start_m", "target_m")


# -- input checks ------------------------------------------------------------------------


def _time(t_s: ArrayLike) -> NDArray[np.float64]:
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise AnalysisError(f"t_s: expected one time per sample (1-D), found shape {t.shape}")
    if t.size < 3:
        raise AnalysisError(f"t_s: expected at least 3 samples, found {t.size}")
    _all_finite("t_s", t)
    steps = np.diff(t)
    if (steps > 0).all():  # the common case, in one pass
        return t
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0])
        raise AnalysisError(
            f"t_s: expected strictly increasing times, found t_s[{i}] = {t[i]:g} s"
            f" followed by t_s[{i + 1}] = {t[i + 1]:g} s"
        )
    return t


def _all_finite(name: str, a: NDArray[np.float64]) -> None:
    if np.isfinite(a).all():  # the common case, in one pass
        return
    bad = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)) if a.ndim else []
    if len(bad):
        raise AnalysisError(
            f"{name}: sample {int(bad[0])} is not finite ({len(bad)} such samples);"
            " expected finite values (cut or interpolate dropped samples before measuring)"
        )


def _samples(name: str, value: ArrayLike, n: int) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != (n, 2):
        raise AnalysisError(
            f"{name}: expected shape ({n}, 2) (one (x, y) row per sample, {n} samples to match"
            f" t_s), found {a.shape}"
        )
    _all_finite(name, a)
    return a


def _point(name: str, value: ArrayLike) -> NDArray[np.float64]:
    a = np.asarray(value, dtype=float)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise AnalysisError(f"{name}: expected a finite (x, y) point in m, found {a.tolist()!r}")
    return a


def _line(start_m: ArrayLike, target_m: ArrayLike) -> tuple[NDArray, NDArray, NDArray, float]:
    """(start, target, unit direction u, distance); an AnalysisError when they coincide."""
    s = _point("start_m", start_m)
    g = _point("target_m", target_m)
    d = g - s
    dist = math.hypot(d[0], d[1])
    if dist <= 0:
        raise AnalysisError(
            f"target_m: must differ from start_m (both {s.tolist()!r}); the line start -> target"
            " has no direction"
        )
    return s, g, d / dist, dist


def _nonneg(name: str, value: float | None, *, allow_none: bool = False) -> float | None:
    if value is None and allow_none:
        return None
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise AnalysisError(f"{name}: expected a number, found {value!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise AnalysisError(f"{name}: expected a finite number >= 0, found {value!r}")
    return v


# -- per-trial measures ------------------------------------------------------------------


@dataclass(frozen=True)
class ReachMeasures:
    """Result of :func:`reach_measures`: one reach's measures.  NaN where the trial gives none.

    Attributes
    ----------
    peak_speed_m_s : float
        Largest hand speed, m/s (refined between samples by a parabola through the largest
        sample and its neighbours).  0 for a hand that never moved; never NaN.
    t_peak_s : float
        Time of the peak speed, s.  NaN when the speed never exceeds the onset threshold.
    movement_onset_s : float
        Last upward crossing of the onset threshold before the peak, s (linear interpolation
        between samples).  NaN when the hand never moved or was already moving on the first
        sample.
    movement_end_s : float
        Without a target radius, the first downward crossing of the threshold after the peak,
        s; with one, the time the hand enters the target circle for the last time (it stays
        inside to the end of the recording).  NaN when that does not happen in the recording.
    movement_time_s : float
        ``movement_end_s - movement_onset_s``, s.
    max_perpendicular_error_m : float
        The signed perpendicular distance from the line start -> target (positive to the left)
        of the sample with the largest magnitude between onset and end, m.  NaN when onset or
        end is NaN.
    initial_direction_error_deg : float
        Angle from the target direction to the hand's direction at peak speed, degrees in
        (-180, 180], counter-clockwise positive (:func:`reach_measures`, ``direction_at``).
    reached : bool or None
        With a target radius: the hand entered the target circle after movement onset and
        stayed inside to the end of the recording.  None when no target radius was given.
    """

    peak_speed_m_s: float
    t_peak_s: float
    movement_onset_s: float
    movement_end_s: float
    movement_time_s: float
    max_perpendicular_error_m: float
    initial_direction_error_deg: float
    reached: bool | None


def _peak(t: NDArray, speed: NDArray) -> tuple[int, float, float]:
    """Index of the largest sample, and the vertex of the parabola through it and its neighbours.

    Speed near a smooth peak is quadratic in time, so the vertex moves the peak off the
    sampling grid: the same reach sampled at 500 Hz and 1 kHz gives the same peak.
    """
    k = int(np.argmax(speed))
    if k == 0 or k == speed.size - 1:
        return k, float(t[k]), float(speed[k])
    coef = np.polyfit(t[k - 1 : k + 2] - t[k], speed[k - 1 : k + 2], 2)
    if coef[0] >= 0:  # flat or not a maximum: keep the sample
        return k, float(t[k]), float(speed[k])
    dt = -coef[1] / (2.0 * coef[0])
    dt = min(max(dt, t[k - 1] - t[k]), t[k + 1] - t[k])
    return k, float(t[k] + dt), float(np.polyval(coef, dt))


def _crossing(t: NDArray, y: NDArray, i: int, level: float) -> float:
    """Time at which ``y`` passes ``level`` between samples ``i`` and ``i + 1`` (linear)."""
    y0, y1 = y[i], y[i + 1]
    if y1 == y0:
        return float(t[i])
    frac = (level - y0) / (y1 - y0)
    return float(t[i] + frac * (t[i + 1] - t[i]))


def _angle_deg(u: NDArray, d: NDArray) -> float:
    """Signed angle from unit vector ``u`` to vector ``d``, degrees, counter-clockwise positive."""
    if math.hypot(d[0], d[1]) == 0:
        return math.nan
    cross = u[0] * d[1] - u[1] * d[0]
    dot = u[0] * d[0] + u[1] * d[1]
    return math.degrees(math.atan2(cross, dot))


def reach_measures(
    t_s: ArrayLike,
    position_m: ArrayLike,
    velocity_m_s: ArrayLike | None,
    start_m: ArrayLike,
    target_m: ArrayLike,
    *,
    onset_speed_m_s: float = 0.02,
    onset_fraction: float = 0.0,
    target_radius_m: float | None = None,
    direction_at: Literal["position", "velocity"] = "position",
) -> ReachMeasures:
    """Peak speed, onset, end, movement time, lateral and direction errors of one reach.

    The speed threshold for onset and end is ``max(onset_speed_m_s, onset_fraction *
    peak_speed)``.  The defaults give an absolute 2 cm/s; ``onset_speed_m_s=0,
    onset_fraction=0.1`` gives the other common convention, a fraction (often 5-10 %) of each
    trial's peak speed, which follows slow and fast movers alike but makes onset depend on
    the peak.  Both are in wide use in the reaching literature and neither is standard; the
    absolute default is the project's choice because it does not move with the peak, so
    movement times of fast and slow trials compare directly.  Giving both makes the
    fraction's threshold never fall below the absolute one (useful for slow trials).

    Onset is the last time before the peak the speed rises through the threshold, so a
    false start followed by a rest does not count.  Movement end is, without
    ``target_radius_m``, the first time after the peak the speed falls through the threshold;
    with it, the time the hand enters the target circle for the last time, from which it
    stays inside to the end of the recording (entries that leave again are corrections, not
    the end).  Crossings are interpolated linearly between samples, and the peak by a
    parabola, so the measures do not depend on the sampling rate beyond interpolation error.

    Parameters
    ----------
    t_s : array_like, shape (N,)
        Sample times in s, strictly increasing, N >= 3 (uneven steps are fine).
    position_m : array_like, shape (N, 2)
        Hand positions in m.
    velocity_m_s : array_like, shape (N, 2), or None
        Hand velocities in m/s, as the device reports them; None to differentiate
        ``position_m`` (``numpy.gradient``, second order inside, first at the ends).
    start_m, target_m : array_like, shape (2,)
        Start and target positions in m; they must differ.
    onset_speed_m_s : float
        Absolute speed threshold in m/s (>= 0; default 0.02).
    onset_fraction : float
        Threshold as a fraction of the trial's peak speed (>= 0, < 1; default 0, off).
    target_radius_m : float or None
        Radius of the target circle in m (> 0): switches movement end to the target rule and
        gives ``reached``.  None (default): the speed rule, and ``reached`` is None.
    direction_at : {"position", "velocity"}
        ``"position"`` (default): the initial direction is that of the hand's displacement
        from ``start_m`` at the time of peak speed, which integrates the early movement and
        is less sensitive to velocity noise.  ``"velocity"``: the direction of the velocity
        at peak speed, the instantaneous heading.

    Returns
    -------
    ReachMeasures
        Every field NaN (``peak_speed_m_s`` the measured peak, ``reached`` False or None) when the
        speed never exceeds the threshold; see :class:`ReachMeasures` for the others.

    Raises
    ------
    AnalysisError
        Malformed input, named by argument: shapes that disagree, non-finite samples, times
        not strictly increasing, fewer than 3 samples, start equal to target, a bad option.
    """
    t = _time(t_s)
    n = t.size
    p = _samples("position_m", position_m, n)
    if velocity_m_s is None:
        v = np.gradient(p, t, axis=0)
    else:
        v = _samples("velocity_m_s", velocity_m_s, n)
    s, g, u, _ = _line(start_m, target_m)
    v_abs = _nonneg("onset_speed_m_s", onset_speed_m_s)
    frac = _nonneg("onset_fraction", onset_fraction)
    if frac >= 1:  # type: ignore[operator]
        raise AnalysisError(
            f"onset_fraction: expected a fraction of peak speed below 1, found {onset_fraction!r}"
        )
    radius = _nonneg("target_radius_m", target_radius_m, allow_none=True)
    if radius is not None and radius <= 0:
        raise AnalysisError(
            f"target_radius_m: expected a radius > 0 in m, found {target_radius_m!r}"
        )
    if direction_at not in _DIRECTION_AT:
        raise AnalysisError(
            f"direction_at: expected one of {_DIRECTION_AT}, found {direction_at!r}"
            + did_you_mean(str(direction_at), _DIRECTION_AT)
        )

    speed = np.hypot(v[:, 0], v[:, 1])
    k, t_peak, peak = _peak(t, speed)
    threshold = max(v_abs, frac * peak)  # type: ignore[operator]
    nan = math.nan
    if not peak > threshold or speed[k] <= threshold:
        return ReachMeasures(peak, nan, nan, nan, nan, nan, nan, None if radius is None else False)

    below_before = np.flatnonzero(speed[:k] <= threshold)
    onset = _crossing(t, speed, int(below_before[-1]), threshold) if below_before.size else nan

    if radius is None:
        below_after = np.flatnonzero(speed[k + 1 :] <= threshold)
        end = _crossing(t, speed, k + int(below_after[0]), threshold) if below_after.size else nan
        reached: bool | None = None
    else:
        dist = np.hypot(p[:, 0] - g[0], p[:, 1] - g[1])
        outside = np.flatnonzero(dist > radius)
        if dist[-1] > radius or math.isnan(onset):
            end = nan
        elif outside.size == 0:
            end = nan  # inside the target throughout: it started there, nothing was reached
        else:
            last_out = int(outside[-1])
            end = _crossing(t, dist, last_out, radius)
            if end < onset:
                end = nan
        reached = not math.isnan(end)

    if math.isnan(onset) or math.isnan(end):
        max_perp = nan
    else:
        inside = (t >= onset) & (t <= end)
        if not inside.any():
            max_perp = nan
        else:
            e = distance_from_line(p[inside], s, g)
            max_perp = float(e[int(np.argmax(np.abs(e)))])

    if direction_at == "position":
        here = np.array([np.interp(t_peak, t, p[:, 0]), np.interp(t_peak, t, p[:, 1])])
        heading = here - s
    else:
        heading = np.array([np.interp(t_peak, t, v[:, 0]), np.interp(t_peak, t, v[:, 1])])
    direction = _angle_deg(u, heading)

    return ReachMeasures(
        peak_speed_m_s=peak,
        t_peak_s=t_peak,
        movement_onset_s=onset,
        movement_end_s=end,
        movement_time_s=end - onset,
        max_perpendicular_error_m=max_perp,
        initial_direction_error_deg=direction,
        reached=reached,
    )


def measures_table(trials: Iterable[Mapping[str, Any]], **options: Any) -> pd.DataFrame:
    """:func:`reach_measures` of many trials, one row each.

    Parameters
    ----------
    trials : iterable of mappings
        Each with the keys ``t_s``, ``position_m``, ``velocity_m_s`` (may be None),
        ``start_m`` and ``target_m`` (the arguments of :func:`reach_measures`).  Any other
        key (a trial number, a condition) is copied into its own column, before the measures.
    **options
        Keyword options of :func:`reach_measures`, the same for every trial.

    Returns
    -------
    pandas.DataFrame
        One row per trial, in order: the extra keys, then the fields of
        :class:`ReachMeasures` (``peak_speed_m_s``, ``t_peak_s``, ``movement_onset_s``,
        ``movement_end_s``, ``movement_time_s``, ``max_perpendicular_error_m``,
        ``initial_direction_error_deg``, ``reached``).  NaN where a trial gives no measure.

    Raises
    ------
    AnalysisError
        A trial lacks a key or is malformed; the message starts with ``trials[i]``.
    """
    import pandas as pd

    rows = []
    for i, trial in enumerate(trials):
        if not isinstance(trial, Mapping):
            raise AnalysisError(
                f"trials[{i}]: expected a mapping of arrays, found {type(trial).__name__}"
            )
        missing = [key for key in _TRIAL_KEYS if key not in trial]
        if missing:
            raise AnalysisError(
                f"trials[{i}]: missing {', '.join(missing)}; expected keys {', '.join(_TRIAL_KEYS)}"
                + (did_you_mean(missing[0], trial.keys()) if len(missing) == 1 else "")
            )
        try:
            m = reach_measures(*(trial[key] for key in _TRIAL_KEYS), **options)
        except AnalysisError as exc:
            raise AnalysisError(f"trials[{i}].{exc}") from None
        extra = {key: value for key, value in trial.items() if key not in _TRIAL_KEYS}
        rows.append({**extra, **asdict(m)})
    columns = [f.name for f in fields(ReachMeasures)]
    if not rows:
        return pd.DataFrame(columns=columns)
    return pd.DataFrame(rows)


# -- channel trials ----------------------------------------------------------------------


@dataclass(frozen=True)
class AdaptationIndex:
    """Result of :func:`adaptation_index`.

    Attributes
    ----------
    slope : float
        Least-squares slope, through the origin, of the hand's lateral force on the ideal
        compensatory lateral force: 1 full compensation, 0 none.  NaN when the ideal force is
        zero on every sample used (the hand did not move).
    r_squared : float
        ``1 - SS_res / sum(y**2)``, the uncentred r² that goes with a line through the
        origin.  NaN when the hand's lateral force is zero on every sample.
    n : int
        Number of samples used.
    """

    slope: float
    r_squared: float
    n: int


def adaptation_index(
    force_n: ArrayLike,
    velocity_m_s: ArrayLike,
    B_n_s_per_m: ArrayLike,
    start_m: ArrayLike,
    target_m: ArrayLike,
    *,
    window: ArrayLike | None = None,
) -> AdaptationIndex:
    """How much of a viscous field a participant compensates on an error-clamp (channel) trial.

    On a channel trial the walls hold the hand on the line start -> target, so any lateral
    force the participant has learned to produce shows as a force against the walls
    (Scheidt et al. 2000, J Neurophysiol 83: 3230-3240).  With ``n`` the left normal of the
    line:

    - measured: ``y = -force_n . n``, the lateral force the hand pushes into the walls;
      ``force_n`` is the force the channel applies to the hand (what the device renders and
      records, :func:`motorlab.tasks.reaching.engine.channel_force`), so the hand pushes its
      opposite (the hand is held still across the channel, so the two balance).
    - ideal: ``x = (-B v) . n``, the lateral force that would exactly cancel the field
      ``F = B v`` at the hand's velocity on this trial.

    The index is the least-squares slope of y on x through the origin, ``sum(x y) /
    sum(x x)``: a participant who fully predicts the field pushes ``-B v`` and gives 1, a
    naive one pushes nothing laterally and gives 0, and pushing with the field gives a
    negative index.  This regression of the channel force profile on the ideal one follows
    Smith, Ghazizadeh & Shadmehr (2006, PLoS Biol 4: e179) and Joiner & Smith (2008,
    J Neurophysiol 100: 2948-2955); the exact form here (through the origin, lateral
    components only, sign as above) is the project's convention, written from those papers
    as remembered, not re-read.

    Parameters
    ----------
    force_n : array_like, shape (N, 2)
        Force of the channel on the hand, N, one row per sample.
    velocity_m_s : array_like, shape (N, 2)
        Hand velocity, m/s.
    B_n_s_per_m : array_like, shape (2, 2)
        Viscous gain of the field being learned, N s/m (e.g.
        :func:`motorlab.tasks.reaching.engine.curl_matrix`), not of the channel.
    start_m, target_m : array_like, shape (2,)
        Ends of the channel's line, m; they must differ.
    window : array_like of bool, shape (N,), optional
        Samples to use (e.g. ``(t >= onset) & (t <= end)`` from :func:`reach_measures`);
        None uses all of them.

    Returns
    -------
    AdaptationIndex
        ``slope``, ``r_squared`` and ``n``; NaN values when the samples cannot give them
        (see :class:`AdaptationIndex`).

    Raises
    ------
    AnalysisError
        Malformed input, named by argument (shapes that disagree, non-finite values, a
        window that is not a boolean mask, start equal to target).
    """
    f = np.asarray(force_n, dtype=float)
    if f.ndim != 2 or f.shape[1] != 2:
        raise AnalysisError(
            f"force_n: expected shape (N, 2), one (x, y) row per sample, found {f.shape}"
        )
    n = f.shape[0]
    _all_finite("force_n", f)
    v = np.asarray(velocity_m_s, dtype=float)
    if v.shape != (n, 2):
        raise AnalysisError(
            f"velocity_m_s: expected shape ({n}, 2) to match force_n, found {v.shape}"
        )
    _all_finite("velocity_m_s", v)
    b = np.asarray(B_n_s_per_m, dtype=float)
    if b.shape != (2, 2) or not np.all(np.isfinite(b)):
        raise AnalysisError(
            f"B_n_s_per_m: expected a finite 2x2 matrix in N s/m, found shape {b.shape}"
        )
    _, _, u, _ = _line(start_m, target_m)
    normal = np.array([-u[1], u[0]])
    if window is None:
        use = np.ones(n, dtype=bool)
    else:
        use = np.asarray(window)
        if use.shape != (n,) or use.dtype != bool:
            raise AnalysisError(
                f"window: expected a boolean mask of shape ({n},) to match force_n, found"
                f" {use.dtype} of shape {use.shape}"
            )
    y = -(f[use] @ normal)
    x = -(v[use] @ b.T) @ normal
    sxx = float(x @ x)
    syy = float(y @ y)
    count = int(use.sum())
    if sxx == 0:
        return AdaptationIndex(math.nan, math.nan, count)
    slope = float(x @ y) / sxx
    resid = y - slope * x
    r2 = 1.0 - float(resid @ resid) / syy if syy > 0 else math.nan
    return AdaptationIndex(slope, r2, count)
