"""Per-trial reach measures and the channel-trial adaptation index.

Reference values come from closed forms written out here, not from the code under test:

- the minimum-jerk reach of Flash & Hogan (1985, J Neurosci 5: 1688-1703),
  ``x(t) = d (10 tau^3 - 15 tau^4 + 6 tau^5)``, ``tau = (t - t0) / T``, whose speed
  ``(d / T) 30 tau^2 (1 - tau)^2`` peaks at ``tau = 1/2`` with ``1.875 d / T``; the speed
  equals a threshold ``v`` where ``tau (1 - tau) = sqrt(v T / (30 d))``, so onset is at
  ``tau_on = (1 - sqrt(1 - 4 q)) / 2`` with ``q = sqrt(v T / (30 d))`` and the movement time
  is ``T sqrt(1 - 4 q)``;
- a lateral bump ``a sin^2(pi tau)`` along the left normal, largest (``a``) at ``tau = 1/2``,
  where its velocity ``a (pi / T) sin(2 pi tau)`` is zero, so the speed still peaks there and
  the hand's direction from the start is ``atan2(a, d / 2)``;
- the lateral force of a clockwise curl ``b [[0, 1], [-1, 0]]`` on a hand moving at speed s
  along the line is ``-b s`` along the left normal (the velocity turned clockwise), so full
  compensation pushes ``+b s`` and the channel pushes back ``-b s``; least squares through
  the origin has standard error ``sigma / sqrt(sum x^2)`` (any regression text).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.errors import AnalysisError
from motorlab.tasks.reaching.engine import curl_matrix
from motorlab.tasks.reaching.measures import (
    AdaptationIndex,
    ReachMeasures,
    adaptation_index,
    measures_table,
    reach_measures,
)

RNG_SEED = 2008
D_M = 0.1  # reach distance
T_S = 0.5  # movement duration
T0_S = 0.2  # movement starts after a 200 ms hold
END_S = 1.0  # recording length (300 ms hold after the movement)
DIRECTIONS_DEG = [0, 45, 90, 135, 180, 225, 270, 315]
STARTS = [(0.0, 0.0), (0.03, -0.02)]


def _unit(angle_deg):
    a = math.radians(angle_deg)
    return np.array([math.cos(a), math.sin(a)])


def _left(u):
    return np.array([-u[1], u[0]])


def reach(
    angle_deg,
    *,
    start=(0.0, 0.0),
    rate_hz=1000.0,
    rotation_deg=0.0,
    bump_m=0.0,
    distance_m=D_M,
    t0_s=T0_S,
    duration_s=T_S,
    end_s=END_S,
):
    """(t, position, velocity, start, target) of a minimum-jerk reach, closed form.

    The hand moves ``distance_m`` along the target direction turned by ``rotation_deg``
    (counter-clockwise), plus ``bump_m sin^2(pi tau)`` along that path's left normal.
    """
    t = np.arange(round(end_s * rate_hz) + 1) / rate_hz
    tau = np.clip((t - t0_s) / duration_s, 0.0, 1.0)
    s = distance_m * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
    s_dot = distance_m / duration_s * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
    lat = bump_m * np.sin(math.pi * tau) ** 2
    lat_dot = bump_m * math.pi / duration_s * np.sin(2 * math.pi * tau)
    lat_dot[(tau <= 0) | (tau >= 1)] = 0.0
    u = _unit(angle_deg)
    w = _unit(angle_deg + rotation_deg)
    n = _left(w)
    start = np.asarray(start, dtype=float)
    position = start + s[:, None] * w + lat[:, None] * n
    velocity = s_dot[:, None] * w + lat_dot[:, None] * n
    return t, position, velocity, start, start + D_M * u


def _onset_tau(threshold_m_s, distance_m=D_M, duration_s=T_S):
    q = math.sqrt(threshold_m_s * duration_s / (30 * distance_m))
    return (1 - math.sqrt(1 - 4 * q)) / 2


# -- straight reaches ---------------------------------------------------------------------


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("angle_deg", DIRECTIONS_DEG)
def test_straight_minimum_jerk_reach(angle_deg, start):
    m = reach_measures(*reach(angle_deg, start=start))
    assert isinstance(m, ReachMeasures)
    assert m.max_perpendicular_error_m == pytest.approx(0.0, abs=1e-9)
    assert m.initial_direction_error_deg == pytest.approx(0.0, abs=1e-9)
    # The peak falls on a sample (t = 0.45 s at 1 kHz): closed form to rounding.
    assert m.peak_speed_m_s == pytest.approx(1.875 * D_M / T_S, rel=1e-9)
    assert m.t_peak_s == pytest.approx(T0_S + T_S / 2, abs=1e-9)
    # Onset and end where the closed-form speed crosses 0.02 m/s; linear interpolation
    # between 1 ms samples of a speed that curves there is off by a few microseconds
    # (2.4 us when this test was written); the tolerance is 20 us.
    tau_on = _onset_tau(0.02)
    assert m.movement_onset_s == pytest.approx(T0_S + T_S * tau_on, abs=2e-5)
    assert m.movement_end_s == pytest.approx(T0_S + T_S * (1 - tau_on), abs=2e-5)
    expected_mt = T_S * math.sqrt(1 - 4 * math.sqrt(0.02 * T_S / (30 * D_M)))
    assert m.movement_time_s == pytest.approx(expected_mt, abs=4e-5)
    assert m.movement_time_s < T_S  # the threshold trims both ends, by about 60 ms here
    assert m.reached is None


def test_onset_as_a_fraction_of_peak_speed():
    m = reach_measures(*reach(30), onset_speed_m_s=0.0, onset_fraction=0.1)
    tau_on = _onset_tau(0.1 * 1.875 * D_M / T_S)
    assert m.movement_onset_s == pytest.approx(T0_S + T_S * tau_on, abs=1e-4)
    assert m.movement_time_s == pytest.approx(T_S * (1 - 2 * tau_on), abs=2e-4)
    # Both given: the larger threshold wins (here the absolute 0.1 m/s over 10 % of 0.375).
    both = reach_measures(*reach(30), onset_speed_m_s=0.1, onset_fraction=0.1)
    assert both.movement_onset_s == pytest.approx(T0_S + T_S * _onset_tau(0.1), abs=1e-4)


@pytest.mark.parametrize("angle_deg", [0, 135, 270])
def test_target_radius_ends_the_movement_on_entry(angle_deg):
    radius = 0.01
    t, p, v, s, g = reach(angle_deg)
    m = reach_measures(t, p, v, s, g, target_radius_m=radius)
    # The hand enters the circle where s(tau) = d - r: solve the quintic by bisection here.
    lo, hi = 0.0, 1.0
    for _ in range(80):
        mid = (lo + hi) / 2
        if D_M * (10 * mid**3 - 15 * mid**4 + 6 * mid**5) < D_M - radius:
            lo = mid
        else:
            hi = mid
    assert m.reached is True
    assert m.movement_end_s == pytest.approx(T0_S + T_S * lo, abs=1e-5)
    assert m.movement_onset_s == pytest.approx(T0_S + T_S * _onset_tau(0.02), abs=1e-4)


def test_a_reach_that_stops_short_is_not_reached():
    t, p, v, s, g = reach(60, distance_m=0.8 * D_M)
    m = reach_measures(t, p, v, s, g, target_radius_m=0.01)
    assert m.reached is False
    assert math.isnan(m.movement_end_s)
    assert math.isnan(m.movement_time_s)
    assert m.peak_speed_m_s == pytest.approx(1.875 * 0.8 * D_M / T_S, rel=1e-9)


def test_a_false_start_before_the_reach_does_not_set_onset():
    t, p, v, s, g = reach(90, t0_s=0.3, end_s=1.1)
    # A 5 mm twitch out and back in the hold (each half peaks at 0.075 m/s, above the
    # 0.02 m/s threshold), over by 0.25 s; the reach starts at 0.3 s.
    for t0, dist in ((0.0, 0.005), (0.125, -0.005)):
        _, tp, tv, _, _ = reach(90, distance_m=dist, t0_s=t0, duration_s=0.125, end_s=1.1)
        p = p + (tp - s)
        v = v + tv
    m = reach_measures(t, p, v, s, g)
    assert m.movement_onset_s == pytest.approx(0.3 + T_S * _onset_tau(0.02), abs=1e-4)
    assert m.max_perpendicular_error_m == pytest.approx(0.0, abs=1e-9)


# -- rotated and curved reaches -----------------------------------------------------------


@pytest.mark.parametrize("direction_at", ["position", "velocity"])
@pytest.mark.parametrize("rotation_deg", [-45.0, -10.0, 7.5, 30.0])
@pytest.mark.parametrize("angle_deg", [0, 90, 225])
def test_rotated_reach_gives_its_angle(angle_deg, rotation_deg, direction_at):
    m = reach_measures(*reach(angle_deg, rotation_deg=rotation_deg), direction_at=direction_at)
    assert m.initial_direction_error_deg == pytest.approx(rotation_deg, abs=1e-9)


@pytest.mark.parametrize("bump_m", [0.01, -0.01, 0.025])
@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("angle_deg", [0, 45, 160, 270])
def test_lateral_bump_gives_its_amplitude_and_sign(angle_deg, start, bump_m):
    m = reach_measures(*reach(angle_deg, start=start, bump_m=bump_m))
    # The bump's top is at t = 0.45 s, a sample at 1 kHz.
    assert m.max_perpendicular_error_m == pytest.approx(bump_m, abs=1e-9)
    # At peak speed (tau = 1/2) the hand is d/2 along the line and the bump's height off it.
    expected = math.degrees(math.atan2(bump_m, D_M / 2))
    assert m.initial_direction_error_deg == pytest.approx(expected, abs=1e-7)
    # The heading there is along the line: the bump's lateral velocity is zero at its top.
    by_velocity = reach_measures(
        *reach(angle_deg, start=start, bump_m=bump_m), direction_at="velocity"
    )
    assert by_velocity.initial_direction_error_deg == pytest.approx(0.0, abs=1e-7)


# -- sampling, missing movement, malformed input -------------------------------------------


def test_measures_do_not_depend_on_the_sampling_rate():
    # Off-grid timing, so neither the peak nor the crossings fall on samples at either rate.
    kw = dict(rotation_deg=12.0, bump_m=0.008, t0_s=0.2013, duration_s=0.537, start=(0.01, 0.02))
    fast = reach_measures(*reach(110, rate_hz=1000.0, **kw))
    slow = reach_measures(*reach(110, rate_hz=500.0, **kw))
    # Differences seen when written: peak 6e-11 relative, times up to 18 us, 6e-5 degrees.
    assert slow.peak_speed_m_s == pytest.approx(fast.peak_speed_m_s, rel=1e-6)
    for name in ("t_peak_s", "movement_onset_s", "movement_end_s", "movement_time_s"):
        assert getattr(slow, name) == pytest.approx(getattr(fast, name), abs=1e-4), name
    # Sample maxima: the bump's top is flat, a 2 ms grid misses it by at most a(pi dt/T)^2.
    assert slow.max_perpendicular_error_m == pytest.approx(
        fast.max_perpendicular_error_m, abs=0.008 * (math.pi * 0.002 / 0.537) ** 2
    )
    assert slow.initial_direction_error_deg == pytest.approx(
        fast.initial_direction_error_deg, abs=1e-3
    )


def test_velocity_from_positions_when_none_is_given():
    t, p, v, s, g = reach(200, bump_m=0.01)
    given = reach_measures(t, p, v, s, g)
    derived = reach_measures(t, p, None, s, g)
    assert derived.peak_speed_m_s == pytest.approx(given.peak_speed_m_s, rel=1e-4)
    assert derived.movement_time_s == pytest.approx(given.movement_time_s, abs=1e-3)
    assert derived.max_perpendicular_error_m == pytest.approx(given.max_perpendicular_error_m)


@pytest.mark.parametrize("jitter_m_s", [0.0, 0.005])
@pytest.mark.parametrize("target_radius_m", [None, 0.01])
def test_a_hand_that_never_moves_gives_nan_not_an_error(jitter_m_s, target_radius_m):
    t = np.arange(1001) / 1000.0
    rng = np.random.default_rng(RNG_SEED)
    v = rng.uniform(-jitter_m_s, jitter_m_s, size=(t.size, 2)) / math.sqrt(2)
    p = np.tile([0.01, 0.02], (t.size, 1))
    m = reach_measures(t, p, v, (0.01, 0.02), (0.01, 0.12), target_radius_m=target_radius_m)
    # The peak is still measured (never NaN): the largest sample, refined by a parabola.
    sample_max = float(np.max(np.hypot(v[:, 0], v[:, 1])))
    assert sample_max <= m.peak_speed_m_s <= 1.01 * sample_max + 1e-12
    assert m.peak_speed_m_s < 0.02
    for name in (
        "t_peak_s",
        "movement_onset_s",
        "movement_end_s",
        "movement_time_s",
        "max_perpendicular_error_m",
        "initial_direction_error_deg",
    ):
        assert math.isnan(getattr(m, name)), name
    assert m.reached is (None if target_radius_m is None else False)


def test_a_recording_that_stops_mid_movement_gives_nan_end():
    t, p, v, s, g = reach(0)
    cut = t <= T0_S + 0.7 * T_S
    m = reach_measures(t[cut], p[cut], v[cut], s, g)
    assert math.isfinite(m.movement_onset_s)
    assert math.isnan(m.movement_end_s)
    assert math.isnan(m.max_perpendicular_error_m)
    assert m.initial_direction_error_deg == pytest.approx(0.0, abs=1e-9)


def _good():
    t, p, v, s, g = reach(45)
    return dict(t_s=t, position_m=p, velocity_m_s=v, start_m=s, target_m=g)


def _nan_at(a, i):
    a = np.array(a, dtype=float)
    a[i] = np.nan
    return a


MALFORMED = [
    ("t_s", lambda k: {**k, "t_s": k["t_s"][::-1]}),  # decreasing
    ("t_s", lambda k: {**k, "t_s": np.r_[k["t_s"][:10], k["t_s"][9], k["t_s"][11:]]}),  # repeat
    ("t_s", lambda k: {**k, "t_s": k["t_s"][:, None]}),
    (
        "t_s",
        lambda k: {
            n: a[:2] if n in ("t_s", "position_m", "velocity_m_s") else a for n, a in k.items()
        },
    ),
    ("t_s", lambda k: {**k, "t_s": _nan_at(k["t_s"], 5)}),
    ("position_m", lambda k: {**k, "position_m": k["position_m"][:-1]}),
    ("position_m", lambda k: {**k, "position_m": k["position_m"].T}),
    ("position_m", lambda k: {**k, "position_m": _nan_at(k["position_m"], 7)}),
    ("velocity_m_s", lambda k: {**k, "velocity_m_s": k["velocity_m_s"][:, :1]}),
    ("velocity_m_s", lambda k: {**k, "velocity_m_s": _nan_at(k["velocity_m_s"], 3)}),
    ("start_m", lambda k: {**k, "start_m": (0.0, 0.0, 0.0)}),
    ("target_m", lambda k: {**k, "target_m": k["start_m"]}),
    ("target_m", lambda k: {**k, "target_m": (np.inf, 0.1)}),
]


@pytest.mark.parametrize(("name", "change"), MALFORMED)
def test_malformed_input_names_the_argument(name, change):
    with pytest.raises(AnalysisError, match=rf"^{name}: "):
        reach_measures(**change(_good()))


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("onset_speed_m_s", -0.01),
        ("onset_speed_m_s", math.nan),
        ("onset_fraction", 1.0),
        ("onset_fraction", "ten percent"),
        ("target_radius_m", 0.0),
        ("direction_at", "positon"),
    ],
)
def test_bad_options_name_the_option(option, value):
    with pytest.raises(AnalysisError, match=rf"^{option}: expected") as info:
        reach_measures(**_good(), **{option: value})
    assert isinstance(info.value, ValueError)
    if option == "direction_at":
        assert "did you mean 'position'?" in str(info.value)


def test_measures_table_rows_match_reach_measures():
    trials = []
    for i, angle in enumerate(DIRECTIONS_DEG):
        t, p, v, s, g = reach(angle, bump_m=0.002 * i)
        trials.append(dict(trial=i, t_s=t, position_m=p, velocity_m_s=v, start_m=s, target_m=g))
    table = measures_table(trials, target_radius_m=0.01)
    assert list(table.columns) == [
        "trial",
        "peak_speed_m_s",
        "t_peak_s",
        "movement_onset_s",
        "movement_end_s",
        "movement_time_s",
        "max_perpendicular_error_m",
        "initial_direction_error_deg",
        "reached",
    ]
    assert len(table) == len(trials)
    one = reach_measures(
        *(trials[3][k] for k in ("t_s", "position_m", "velocity_m_s", "start_m", "target_m")),
        target_radius_m=0.01,
    )
    row = table.iloc[3]
    assert row["trial"] == 3
    assert row["max_perpendicular_error_m"] == one.max_perpendicular_error_m
    assert row["movement_end_s"] == one.movement_end_s
    assert bool(row["reached"]) is True


def test_measures_table_errors_name_the_trial():
    bad = _good()
    bad["position_m"] = bad["position_m"][:-2]
    with pytest.raises(AnalysisError, match=r"^trials\[1\]\.position_m: expected"):
        measures_table([_good(), bad])
    missing = _good()
    del missing["velocity_m_s"]
    with pytest.raises(AnalysisError, match=r"^trials\[0\]: missing velocity_m_s"):
        measures_table([missing])
    assert len(measures_table([])) == 0


# -- adaptation index ---------------------------------------------------------------------

B_GAIN = 15.0


def channel_trial(angle_deg, k, *, start=(0.0, 0.0), noise_n=0.0, rng=None):
    """(t, force on hand, velocity, start, target) of a channel trial compensating k of a cw curl."""
    t, _, v, s, g = reach(angle_deg, start=start)
    speed = np.hypot(v[:, 0], v[:, 1])
    n = _left(_unit(angle_deg))
    hand_lateral = k * B_GAIN * speed  # full compensation pushes +b s along n (module doc)
    if noise_n:
        hand_lateral = hand_lateral + rng.normal(scale=noise_n, size=speed.size)
    force_on_hand = -hand_lateral[:, None] * n
    if noise_n:  # noise along the channel too: it must not matter
        along = rng.normal(scale=noise_n, size=speed.size)
        force_on_hand = force_on_hand + along[:, None] * _unit(angle_deg)
    return t, force_on_hand, v, s, g


@pytest.mark.parametrize("angle_deg", [0, 90, 200, 315])
@pytest.mark.parametrize("k", [0.0, 0.3, 1.0])
def test_exact_compensation_gives_its_fraction(angle_deg, k):
    t, f, v, s, g = channel_trial(angle_deg, k, start=(0.02, -0.01))
    idx = adaptation_index(f, v, curl_matrix(B_GAIN, "cw"), s, g)
    assert isinstance(idx, AdaptationIndex)
    assert idx.slope == pytest.approx(k, abs=1e-12)
    assert idx.n == t.size
    if k == 0:
        assert math.isnan(idx.r_squared)  # no lateral force at all: r^2 has nothing to explain
    else:
        assert idx.r_squared == pytest.approx(1.0, abs=1e-12)
    # The same forces against the opposite field are pushing with it: index -k.
    assert adaptation_index(f, v, curl_matrix(B_GAIN, "ccw"), s, g).slope == pytest.approx(
        -k, abs=1e-12
    )


@pytest.mark.parametrize("k", [0.0, 0.3, 1.0])
def test_noisy_compensation_is_unbiased(k):
    rng = np.random.default_rng(RNG_SEED)
    sigma = 1.0  # N, against a peak ideal force of 15 x 0.375 = 5.6 N
    slopes = []
    for trial in range(200):
        angle = DIRECTIONS_DEG[trial % 8]
        _, f, v, s, g = channel_trial(angle, k, noise_n=sigma, rng=rng)
        slopes.append(adaptation_index(f, v, curl_matrix(B_GAIN, "cw"), s, g).slope)
    # Standard error of one slope, from the ideal force alone (the same on every trial).
    speed = np.hypot(v[:, 0], v[:, 1])
    se = sigma / math.sqrt(float(np.sum((B_GAIN * speed) ** 2)))
    slopes = np.array(slopes)
    assert np.all(np.abs(slopes - k) < 5 * se)
    assert abs(slopes.mean() - k) < 4 * se / math.sqrt(slopes.size)  # unbiased
    assert np.std(slopes, ddof=1) == pytest.approx(se, rel=0.2)


def test_window_selects_samples():
    t, f, v, s, g = channel_trial(45, 0.6)
    moving = (t > T0_S) & (t < T0_S + T_S)
    f = f.copy()
    f[~moving] = (3.0, -2.0)  # the hand leans on the walls at rest: outside the window
    idx = adaptation_index(f, v, curl_matrix(B_GAIN, "cw"), s, g, window=moving)
    assert idx.slope == pytest.approx(0.6, abs=1e-12)
    assert idx.n == int(moving.sum())


def test_no_movement_gives_nan_index():
    _, f, v, s, g = channel_trial(0, 0.5)
    idx = adaptation_index(f, np.zeros_like(v), curl_matrix(B_GAIN, "cw"), s, g)
    assert math.isnan(idx.slope) and math.isnan(idx.r_squared)


@pytest.mark.parametrize(
    ("name", "change"),
    [
        ("force_n", lambda a: {**a, "force_n": a["force_n"][:, 0]}),
        ("force_n", lambda a: {**a, "force_n": _nan_at(a["force_n"], 4)}),
        ("velocity_m_s", lambda a: {**a, "velocity_m_s": a["velocity_m_s"][1:]}),
        ("B_n_s_per_m", lambda a: {**a, "B_n_s_per_m": 15.0}),
        ("target_m", lambda a: {**a, "target_m": a["start_m"]}),
        ("window", lambda a: {**a, "window": np.ones(5, dtype=bool)}),
        ("window", lambda a: {**a, "window": np.ones(a["force_n"].shape[0])}),
    ],
)
def test_adaptation_index_malformed_input_names_the_argument(name, change):
    _, f, v, s, g = channel_trial(0, 0.5)
    args = dict(
        force_n=f, velocity_m_s=v, B_n_s_per_m=curl_matrix(B_GAIN, "cw"), start_m=s, target_m=g
    )
    with pytest.raises(AnalysisError, match=rf"^{name}: "):
        adaptation_index(**change(args))
