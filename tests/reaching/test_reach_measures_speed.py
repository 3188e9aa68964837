"""``trial_row`` and ``reach_measures`` are the code before, to the bit.

The reference is the code these replaced, kept below (``_old_trial_row``,
``_old_reach_measures`` with its input checks; the helpers they share with the new code,
``_peak``, ``_crossing``, ``_angle_deg``, ``_line`` and ``_nonneg``, did not change), and the
line's perpendicular distance of :func:`motorlab.tasks.reaching.engine.perpendicular_error`.
The inputs are minimum-jerk reaches bent sideways, and hostile ones: a NaN or infinite
sample, times that stop increasing, movement parts of 0 to 3 samples, a hand that never
moves, one that never stops, a movement part split in two stretches, both speed rules and
both direction rules.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.errors import AnalysisError
from motorlab.tasks.reaching import measures
from motorlab.tasks.reaching.engine import perpendicular_error
from motorlab.tasks.reaching.layout import ReachPhase, empty_reach_samples
from motorlab.tasks.reaching.study import trial_row

# -- the code before ---------------------------------------------------------------------


def _old_all_finite(name, a):
    bad = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)) if a.ndim else []
    if len(bad):
        raise AnalysisError(
            f"{name}: sample {int(bad[0])} is not finite ({len(bad)} such samples);"
            " expected finite values (cut or interpolate dropped samples before measuring)"
        )


def _old_time(t_s):
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1:
        raise AnalysisError(f"t_s: expected one time per sample (1-D), found shape {t.shape}")
    if t.size < 3:
        raise AnalysisError(f"t_s: expected at least 3 samples, found {t.size}")
    _old_all_finite("t_s", t)
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0])
        raise AnalysisError(
            f"t_s: expected strictly increasing times, found t_s[{i}] = {t[i]:g} s"
            f" followed by t_s[{i + 1}] = {t[i + 1]:g} s"
        )
    return t


def _old_samples(name, value, n):
    a = np.asarray(value, dtype=float)
    if a.shape != (n, 2):
        raise AnalysisError(
            f"{name}: expected shape ({n}, 2) (one (x, y) row per sample, {n} samples to match"
            f" t_s), found {a.shape}"
        )
    _old_all_finite(name, a)
    return a


def _old_reach_measures(t_s, position_m, velocity_m_s, start_m, target_m, *,
                        onset_speed_m_s=0.02, onset_fraction=0.0, target_radius_m=None,
                        direction_at="position"):  # fmt: skip
    m = measures
    t = _old_time(t_s)
    n = t.size
    p = _old_samples("position_m", position_m, n)
    if velocity_m_s is None:
        v = np.gradient(p, t, axis=0)
    else:
        v = _old_samples("velocity_m_s", velocity_m_s, n)
    s, g, u, _ = m._line(start_m, target_m)
    v_abs = m._nonneg("onset_speed_m_s", onset_speed_m_s)
    frac = m._nonneg("onset_fraction", onset_fraction)
    radius = m._nonneg("target_radius_m", target_radius_m, allow_none=True)
    speed = np.hypot(v[:, 0], v[:, 1])
    k, t_peak, peak = m._peak(t, speed)
    threshold = max(v_abs, frac * peak)
    nan = math.nan
    if not peak > threshold or speed[k] <= threshold:
        return m.ReachMeasures(
            peak, nan, nan, nan, nan, nan, nan, None if radius is None else False
        )
    below_before = np.flatnonzero(speed[:k] <= threshold)
    onset = m._crossing(t, speed, int(below_before[-1]), threshold) if below_before.size else nan
    if radius is None:
        below_after = np.flatnonzero(speed[k + 1 :] <= threshold)
        end = m._crossing(t, speed, k + int(below_after[0]), threshold) if below_after.size else nan
        reached = None
    else:
        dist = np.hypot(p[:, 0] - g[0], p[:, 1] - g[1])
        outside = np.flatnonzero(dist > radius)
        if dist[-1] > radius or math.isnan(onset):
            end = nan
        elif outside.size == 0:
            end = nan
        else:
            end = m._crossing(t, dist, int(outside[-1]), radius)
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
            e = perpendicular_error(p[inside], s, g)
            max_perp = float(e[int(np.argmax(np.abs(e)))])
    if direction_at == "position":
        heading = np.array([np.interp(t_peak, t, p[:, 0]), np.interp(t_peak, t, p[:, 1])]) - s
    else:
        heading = np.array([np.interp(t_peak, t, v[:, 0]), np.interp(t_peak, t, v[:, 1])])
    return m.ReachMeasures(peak, t_peak, onset, end, end - onset, max_perp,
                           m._angle_deg(u, heading), reached)  # fmt: skip


def _old_trial_measures(samples, metadata, onset_speed_m_s=0.02):
    """The measures part of the code before's ``trial_row``."""
    nan = math.nan
    out = dict.fromkeys(("peak_speed_m_s", "movement_time_s", "max_perpendicular_error_m",
                         "initial_direction_error_deg", "adaptation_index", "adaptation"), nan)  # fmt: skip
    move = samples[samples["phase"] == int(ReachPhase.MOVEMENT)]
    if move.size < 3:
        return out
    t = np.ascontiguousarray(move["t_s"], dtype=float)
    pos = np.column_stack([move["x_m"], move["y_m"]]).astype(float)
    vel = np.column_stack([move["vx_m_s"], move["vy_m_s"]]).astype(float)
    m = _old_reach_measures(t, pos, vel, metadata["start_m"], metadata["target_m"],
                            onset_speed_m_s=onset_speed_m_s)  # fmt: skip
    out.update(peak_speed_m_s=m.peak_speed_m_s, movement_time_s=m.movement_time_s,
               max_perpendicular_error_m=m.max_perpendicular_error_m,
               initial_direction_error_deg=m.initial_direction_error_deg)  # fmt: skip
    b = metadata.get("exposure_B_n_s_per_m")
    if metadata.get("rendered") == "channel" and b is not None:
        force = np.column_stack([move["force_x_n"], move["force_y_n"]]).astype(float)
        window = None
        if math.isfinite(m.movement_onset_s) and math.isfinite(m.movement_end_s):
            window = (t >= m.movement_onset_s) & (t <= m.movement_end_s)
        ai = measures.adaptation_index(force, vel, b, metadata["start_m"], metadata["target_m"],
                                       window=window)  # fmt: skip
        out["adaptation_index"] = out["adaptation"] = ai.slope
    angle = metadata.get("exposure_angle_deg")
    if angle:
        out["adaptation"] = -m.initial_direction_error_deg / float(angle)
    return out


# -- inputs ------------------------------------------------------------------------------

START, TARGET = (0.0, -0.05), (0.07, 0.03)


def _reach(n=700, *, bend=0.012, rate=1000.0, hold=150, after=200, seed=0):
    """A trial's samples: hold, a minimum-jerk movement bent sideways, a return."""
    rng = np.random.default_rng(seed)
    total = hold + n + after
    s = empty_reach_samples(total)
    s["t_s"] = np.arange(total) / rate
    tau = np.clip((np.arange(n) + 1) / n, 0, 1)
    shape = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    side = bend * np.sin(np.pi * tau) ** 2
    d = np.subtract(TARGET, START)
    u = d / np.hypot(*d)
    normal = np.array([-u[1], u[0]])
    pos = np.asarray(START) + np.outer(shape, d) + np.outer(side, normal)
    pos += rng.normal(0, 2e-6, pos.shape)
    move = slice(hold, hold + n)
    s["x_m"][:hold], s["y_m"][:hold] = START
    s["x_m"][move], s["y_m"][move] = pos[:, 0], pos[:, 1]
    s["x_m"][hold + n :], s["y_m"][hold + n :] = TARGET
    vel = np.gradient(pos, 1 / rate, axis=0)
    s["vx_m_s"][move], s["vy_m_s"][move] = vel[:, 0], vel[:, 1]
    s["force_x_n"][move] = rng.normal(0, 0.3, n)
    s["force_y_n"][move] = 3.0 * vel[:, 0] + rng.normal(0, 0.3, n)
    s["phase"][:hold] = int(ReachPhase.HOLD)
    s["phase"][move] = int(ReachPhase.MOVEMENT)
    s["phase"][hold + n :] = int(ReachPhase.RETURN)
    return s


def _meta(**extra):
    base = {"participant": "P01", "run": 3, "phase": "exposure", "start_m": list(START),
            "target_m": list(TARGET), "rendered": "curl"}  # fmt: skip
    return {**base, **extra}


def _split(s):
    """The movement part in two stretches, a return between them."""
    s = s.copy()
    s["phase"][400:430] = int(ReachPhase.RETURN)
    return s


def _nan(field, at=300, value=math.nan):
    def spoil(s):
        s = s.copy()
        s[field][at] = value
        return s

    return spoil


def _short(k):
    def spoil(s):
        s = s.copy()
        s["phase"][s["phase"] == int(ReachPhase.MOVEMENT)] = int(ReachPhase.RETURN)
        s["phase"][200 : 200 + k] = int(ReachPhase.MOVEMENT)
        return s

    return spoil


def _still(s):
    s = s.copy()
    s["vx_m_s"], s["vy_m_s"] = 0.0, 0.0
    s["x_m"], s["y_m"] = START
    return s


def _never_stops(s):
    s = s.copy()
    moving = s["phase"] == int(ReachPhase.MOVEMENT)
    s["vx_m_s"][moving] += 0.05
    return s


def _time_stops(s):
    s = s.copy()
    s["t_s"][400] = s["t_s"][399]
    return s


CHANNEL = {"rendered": "channel", "catch": "channel",
           "exposure_B_n_s_per_m": [[0.0, 15.0], [-15.0, 0.0]]}  # fmt: skip
ROTATION = {"rendered": "rotation", "exposure_angle_deg": 30.0,
            "perturbation": {"angle_deg": 30.0}}  # fmt: skip
CASES = {
    "curl reach": (lambda s: s, {}),
    "channel reach": (lambda s: s, CHANNEL),
    "rotation reach": (lambda s: s, ROTATION),
    "split movement": (_split, CHANNEL),
    "NaN position": (_nan("x_m"), {}),
    "infinite velocity": (_nan("vy_m_s", value=math.inf), {}),
    "NaN force on a channel": (_nan("force_x_n"), CHANNEL),
    "NaN time": (_nan("t_s", at=500), {}),
    "time stops": (_time_stops, {}),
    "no movement part": (_short(0), {}),
    "2 movement samples": (_short(2), {}),
    "3 movement samples": (_short(3), CHANNEL),
    "hand never moves": (_still, CHANNEL),
    "hand never stops": (_never_stops, CHANNEL),
}


def _outcome(fn):
    try:
        return fn()
    except AnalysisError as exc:
        return ("AnalysisError", str(exc))


def _same(a, b):
    """Equal to the bit, NaN equal to NaN, and of the same type."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("case", list(CASES), ids=list(CASES))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trial_row_measures_are_the_code_before_to_the_bit(case, seed):
    spoil, extra = CASES[case]
    samples = spoil(_reach(n=500 + 97 * seed, bend=0.004 * (seed + 1) * (-1) ** seed, seed=seed))
    meta = _meta(**extra)
    old = _outcome(lambda: _old_trial_measures(samples, meta))
    new = _outcome(lambda: trial_row(samples, meta))
    if isinstance(old, tuple):
        assert new == old
        return
    assert isinstance(new, dict)
    mine = {k: new[k] for k in old}
    assert _same(mine, old), {k: (mine[k], old[k]) for k in old if not _same(mine[k], old[k])}


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"onset_speed_m_s": 0.0, "onset_fraction": 0.1},
        {"target_radius_m": 0.005},
        {"target_radius_m": 0.2},  # inside the target throughout
        {"direction_at": "velocity", "onset_fraction": 0.05},
    ],
    ids=["speed rule", "fraction", "target rule", "never outside", "velocity heading"],
)
@pytest.mark.parametrize("velocity", [True, False], ids=["velocity", "differentiated"])
@pytest.mark.parametrize("case", ["curl reach", "hand never moves", "hand never stops",
                                  "NaN position", "time stops", "3 movement samples"])  # fmt: skip
def test_reach_measures_are_the_code_before_to_the_bit(options, velocity, case):
    samples = CASES[case][0](_reach(seed=4))
    move = samples[samples["phase"] == int(ReachPhase.MOVEMENT)]
    t = move["t_s"].copy()
    pos = np.column_stack([move["x_m"], move["y_m"]])
    vel = np.column_stack([move["vx_m_s"], move["vy_m_s"]]) if velocity else None
    args = (t, pos, vel, START, TARGET)
    old = _outcome(lambda: _old_reach_measures(*args, **options))
    new = _outcome(lambda: measures.reach_measures(*args, **options))
    if isinstance(old, tuple):
        assert new == old
    else:
        from dataclasses import asdict

        assert _same(asdict(new), asdict(old))
