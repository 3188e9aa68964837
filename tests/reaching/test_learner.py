"""The simulated reaching participant (motorlab.tasks.reaching.learner).

Reference values and where they come from:

- the learner's adaptation per trial is checked against
  ``motorlab.analysis.statespace.simulate_state_space`` (itself checked against the equations
  of Smith, Ghazizadeh & Shadmehr 2006 in ``test_statespace.py``) over whole compiled shipped
  schedules;
- recorded forces are checked against the engine's formulas
  (``motorlab.tasks.reaching.engine.field_force`` / ``channel_force``, checked in ``test_fields.py``)
  on the recorded motion;
- the lateral limb's response to a curl field is checked against ``scipy.integrate.solve_ivp``
  of ``m y'' + b y' + k y = F(t)`` written out here, and the no-field path against the
  minimum-jerk polynomial of Flash & Hogan (1985) written out here;
- the paradigm's qualitative results (spontaneous recovery, errors shrinking over exposure,
  channel force growing, after-effects opposite to the field) are those of Smith et al. (2006)
  and Scheidt et al. (2000, J Neurophysiol 83: 3055).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from motorlab.analysis.statespace import simulate_state_space
from motorlab.devices.simbase import ModelParameterError
from motorlab.errors import DeviceError
from motorlab.tasks import load_protocol
from motorlab.tasks.reaching.engine import (
    channel_force,
    clamp_cursor,
    field_force,
    perpendicular_error,
    rotate_cursor,
)
from motorlab.tasks.reaching.learner import (
    TRUTH_COLUMNS,
    ReachingLearner,
    ReachingLearnerParams,
    error_clamped,
    exposure_perturbation,
    load_learner_params,
    perturbation_size,
    target_position_m,
)
from motorlab.tasks.reaching.schedule import compile_reaching_schedule

ROOT = Path(__file__).resolve().parents[2]
RECOVERY = ROOT / "protocols" / "reaching-spontaneous-recovery.yaml"
ROTATION = ROOT / "protocols" / "reaching-rotation.yaml"
CURL_CHANNEL = ROOT / "protocols" / "reaching-curl-channel.yaml"
QUIET = ReachingLearnerParams(force_noise_n=0.0, aim_noise_deg=0.0, channel_noise_n=0.0)
START = np.array([0.0, 0.0])


def _plan(path, participant="P01", seed=0):
    protocol = load_protocol(path, task="reaching")
    return protocol, compile_reaching_schedule(protocol, participant, seed=seed)


def _run(path, params=None, participant="P01", seed=0, n_trials=None, exposure=None):
    protocol, plan = _plan(path, participant, seed)
    learner = ReachingLearner(params, participant=participant, seed=seed, exposure=exposure)
    trials = plan.trials if n_trials is None else plan.trials[:n_trials]
    rate = plan.rates_hz["haptic"]
    results = [
        learner.reach(
            t,
            start_m=START,
            target_m=target_position_m(t.direction_deg, protocol.targets.distance_m, START),
            rate_hz=rate,
        )
        for t in trials
    ]
    return plan, results


@pytest.fixture(scope="module")
def recovery():
    """The spontaneous-recovery protocol run through with default (noisy) parameters."""
    return _run(RECOVERY)


@pytest.fixture(scope="module")
def rotation():
    return _run(ROTATION)


def _model_x(plan, params):
    exposure = exposure_perturbation(plan.trials)
    f = [perturbation_size(t, exposure) for t in plan.trials]
    clamp = [error_clamped(t) for t in plan.trials]
    return simulate_state_space(f, params.state_space, clamp=clamp), np.array(f), np.array(clamp)


# --- determinism -----------------------------------------------------------------------------


def test_same_participant_and_seed_give_the_same_trials():
    _, a = _run(CURL_CHANNEL, n_trials=30)
    _, b = _run(CURL_CHANNEL, n_trials=30)
    for ra, rb in zip(a, b, strict=True):
        for name in ("hand_m", "velocity_m_s", "cursor_m", "force_n", "push_n"):
            np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name))
        assert ra.truth_row() == rb.truth_row()


@pytest.mark.parametrize(("participant", "seed"), [("P02", 0), ("P01", 1)])
def test_other_participants_and_seeds_move_differently(participant, seed):
    _, a = _run(CURL_CHANNEL, n_trials=10)
    # The same trial list (P01, seed 0), so only the learner's identity differs.
    protocol, plan = _plan(CURL_CHANNEL)
    learner = ReachingLearner(None, participant=participant, seed=seed)
    for t, ra in zip(plan.trials[:10], a, strict=True):
        rb = learner.reach(
            t,
            start_m=START,
            target_m=target_position_m(t.direction_deg, protocol.targets.distance_m),
            rate_hz=plan.rates_hz["haptic"],
        )
        assert not np.allclose(ra.hand_m, rb.hand_m)


def test_a_given_exposure_and_an_adopted_one_give_the_same_trials():
    plan, adopted = _run(RECOVERY, n_trials=200)
    _, given = _run(RECOVERY, n_trials=200, exposure=exposure_perturbation(plan.trials))
    for ra, rb in zip(adopted, given, strict=True):
        np.testing.assert_array_equal(ra.hand_m, rb.hand_m)


# --- the learning rule is simulate_state_space's -----------------------------------------------


@pytest.mark.parametrize("path", [RECOVERY, ROTATION, CURL_CHANNEL], ids=lambda p: p.stem)
def test_truth_equals_simulate_state_space_over_a_shipped_schedule(path):
    plan, results = _run(path, QUIET)
    expected, f, clamp = _model_x(plan, QUIET)
    x = np.array([r.x for r in results])
    # Same operations in the same order: equal, not merely close.
    np.testing.assert_array_equal(x, expected)
    np.testing.assert_array_equal([r.x_fast + r.x_slow for r in results], x)
    np.testing.assert_array_equal([r.perturbation for r in results], f)
    np.testing.assert_array_equal([r.clamped for r in results], clamp)
    np.testing.assert_array_equal([r.error for r in results], np.where(clamp, 0.0, f - x))


def test_motor_noise_moves_the_hand_but_not_the_truth(recovery):
    plan, results = recovery
    expected, _, _ = _model_x(plan, ReachingLearnerParams())
    np.testing.assert_array_equal([r.x for r in results], expected)


def test_perturbation_signs_follow_the_phases():
    plan = _plan(RECOVERY)[1]
    exposure = exposure_perturbation(plan.trials)
    by_phase = {}
    for t in plan.trials:
        if not error_clamped(t):
            by_phase.setdefault(t.phase, set()).add(perturbation_size(t, exposure))
    assert by_phase == {"baseline": {0.0}, "adaptation": {1.0}, "de-adaptation": {-1.0}}


# --- the paradigm's results with default parameters -------------------------------------------


def test_spontaneous_recovery_in_the_error_clamp_block(recovery):
    _, results = recovery
    x = np.array([r.x for r in results])
    phases = np.array([r.phase for r in results])
    block = x[phases == "error-clamp"]
    end_of_exposure = x[phases == "adaptation"][-1]
    # The counter-exposure brings the adaptation to about zero (or below) ...
    assert block[0] < 0.1 * end_of_exposure
    # ... and in the clamp block it rebounds towards the exposure's sign, then decays.
    peak = int(np.argmax(block))
    assert block[peak] > block[0] + 0.15
    assert block[peak] > 0.15
    assert 0 < peak < block.size - 1 and block[-1] < block[peak]


def test_field_trials_err_less_late_in_exposure_than_early(recovery):
    _, results = recovery
    curl = [r for r in results if r.phase == "adaptation" and r.rendered == "curl"]
    early = np.mean([abs(r.peak_lateral_error_m) for r in curl[:10]])
    late = np.mean([abs(r.peak_lateral_error_m) for r in curl[-10:]])
    assert early > 1.4 * late
    # A cw field pushes a reach to the right of its line: negative perpendicular error.
    assert all(r.peak_lateral_error_m < 0 for r in curl[:10])
    assert 0.01 < early < 0.04  # about 2 cm on the first trials (limb stiffness 300 N/m)


def test_null_trials_show_an_after_effect_opposite_to_the_field():
    _, results = _run(CURL_CHANNEL, QUIET)
    null = [r for r in results if r.phase == "curl" and r.rendered == "none"]
    assert len(null) == 4
    assert all(r.peak_lateral_error_m > 0 for r in null)
    assert null[-1].x > 0.3


def _channel_index(r, b_exp):
    """Force against the channel over the force that cancels the exposure field: ~ x."""
    ideal = -field_force(b_exp, r.velocity_m_s)
    return float(np.sum(-r.force_n * ideal) / np.sum(ideal * ideal))


def test_channel_force_grows_over_exposure(recovery):
    plan, results = recovery
    b_exp = exposure_perturbation(plan.trials).B_n_s_per_m
    base = [_channel_index(r, b_exp) for r in results if r.phase == "baseline" and r.clamped]
    ch = [r for r in results if r.phase == "adaptation" and r.rendered == "channel"]
    index = np.array([_channel_index(r, b_exp) for r in ch])
    assert abs(np.mean(base)) < 0.05  # no expectation of a field before the exposure
    assert np.mean(index[-10:]) > np.mean(index[:10]) + 0.1
    assert np.mean(index[-10:]) > 0.4
    slope = np.polyfit([r.trial for r in ch], index, 1)[0]
    assert slope > 0


def test_channel_force_tracks_the_adaptation():
    plan, results = _run(RECOVERY, QUIET)
    b_exp = exposure_perturbation(plan.trials).B_n_s_per_m
    ch = [r for r in results if r.rendered == "channel" and abs(r.x) > 0.05]
    index = np.array([_channel_index(r, b_exp) for r in ch])
    x = np.array([r.x for r in ch])
    # The push is exactly x times the force that cancels the field on the planned movement.
    for r in ch[:5]:
        ideal = -field_force(
            b_exp, r.velocity_m_s - (r.velocity_m_s @ _normal(r))[:, None] * _normal(r)
        )
        np.testing.assert_allclose(r.push_n, r.x * ideal, atol=1e-12)
    # The limb's own impedance takes a little of the push, so the channel reads a little less
    # than x: (k_w + b_w s) / (m s^2 + (b + b_w) s + k + k_w) is 0.91 at rest (measured
    # 0.923 over a 0.45 s reach) for the shipped wall (3000 N/m, 50 N s/m).
    ratio = index / x
    assert np.all((ratio > 0.9) & (ratio < 1.0))
    assert np.ptp(ratio) < 0.02


def _normal(r):
    d = r.target_m - r.start_m
    return np.array([-d[1], d[0]]) / math.hypot(*d)


# --- recorded forces are the engine's formulas ----------------------------------------------


def test_recorded_forces_equal_the_engine_formulas(recovery):
    _, results = recovery
    plan = _plan(RECOVERY)[1]
    seen = set()
    for t, r in zip(plan.trials, results, strict=True):
        if r.rendered == "channel":
            expected = channel_force(
                r.hand_m,
                r.velocity_m_s,
                r.start_m,
                r.target_m,
                t.channel.stiffness_n_per_m,
                t.channel.damping_n_s_per_m,
            )
        elif r.rendered == "curl":
            expected = field_force(t.perturbation.B_n_s_per_m, r.velocity_m_s)
        else:
            expected = np.zeros_like(r.force_n)
        np.testing.assert_allclose(r.force_n, expected, rtol=0, atol=1e-9)
        seen.add(r.rendered)
    assert seen == {"channel", "curl", "none"}


def test_the_channel_holds_the_hand_near_its_line(recovery):
    _, results = recovery
    ch = [r for r in results if r.rendered == "channel"]
    worst = max(np.max(np.abs(perpendicular_error(r.hand_m, r.start_m, r.target_m))) for r in ch)
    assert worst < 0.003  # a 3000 N/m wall and pushes of a few N: a few mm at most


def test_velocity_is_the_derivative_of_position(recovery):
    _, results = recovery
    for r in results[160:170]:
        dt = r.t_s[1] - r.t_s[0]
        mid = 0.5 * (r.velocity_m_s[1:] + r.velocity_m_s[:-1])
        np.testing.assert_allclose(np.diff(r.hand_m, axis=0) / dt, mid, atol=2e-3)


# --- the limb model against independent references -------------------------------------------


def test_no_field_reach_is_the_minimum_jerk_line():
    _, plan = _plan(CURL_CHANNEL)
    trial = next(t for t in plan.trials if t.rendered == "none")
    learner = ReachingLearner(QUIET, participant="P01", seed=0)
    target = np.array([0.06, 0.08])
    r = learner.reach(trial, start_m=START, target_m=target, rate_hz=1000.0)
    tau = np.clip(r.t_s / QUIET.reach_duration_s, 0, 1)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # Flash & Hogan (1985)
    np.testing.assert_allclose(r.hand_m, s[:, None] * target, atol=1e-12)
    np.testing.assert_allclose(r.cursor_m, r.hand_m)
    assert r.t_s.size == round((QUIET.reach_duration_s + QUIET.end_hold_s) * 1000) + 1


@pytest.mark.parametrize("rate_hz", [500.0, 1000.0])
def test_first_curl_trial_matches_an_ode_solution(rate_hz):
    from scipy.integrate import solve_ivp

    _, plan = _plan(RECOVERY)
    trial = next(t for t in plan.trials if t.rendered == "curl")
    p = QUIET
    learner = ReachingLearner(p, participant="P01", seed=0)
    target = np.array([0.0, 0.1])  # forward: the lateral direction is -x
    r = learner.reach(trial, start_m=START, target_m=target, rate_hz=rate_hz)
    b = trial.perturbation.B_n_s_per_m[0][1]  # cw: F_x = b v_y

    def rhs(t, z):
        tau = min(max(t / p.reach_duration_s, 0.0), 1.0)
        v_y = 0.1 * 30 * tau**2 * (1 - tau) ** 2 / p.reach_duration_s
        force_x = b * v_y
        acc = force_x - p.limb_damping_n_s_per_m * z[1] - p.limb_stiffness_n_per_m * z[0]
        return [z[1], acc / p.limb_mass_kg]

    sol = solve_ivp(
        rhs, (0, r.t_s[-1]), [0, 0], t_eval=r.t_s, rtol=1e-10, atol=1e-12, max_step=1e-3
    )
    # The learner holds each sample's force over the next interval (as the device does):
    # agreement to a fraction of a millimetre on a deviation of about 2 cm.
    np.testing.assert_allclose(r.hand_m[:, 0], sol.y[0], atol=3e-4)
    np.testing.assert_allclose(r.velocity_m_s[:, 0], sol.y[1], atol=5e-3)
    assert 0.015 < r.hand_m[:, 0].max() < 0.03


# --- rotations ------------------------------------------------------------------------------


def test_rotation_trials_show_the_aim_turning_against_the_rotation(rotation):
    _, results = rotation
    rot = [r for r in results if r.phase == "rotation"]
    early = np.mean([r.aim_offset_deg for r in rot[:10]])
    late = np.mean([r.aim_offset_deg for r in rot[-10:]])
    # A +30 deg (ccw) cursor rotation is countered by aiming clockwise, by x times 30 deg.
    assert late < early - 5.0
    np.testing.assert_allclose(
        [r.aim_offset_deg for r in rot[-40:]],
        [-30.0 * r.x for r in rot[-40:]],
        atol=4 * ReachingLearnerParams().aim_noise_deg,
    )
    # Without the lateral force noise (which the hold does not quite settle) the hand ends
    # exactly where it aimed.
    steady = dataclasses.replace(ReachingLearnerParams(), force_noise_n=0.0)
    _, quiet = _run(ROTATION, steady)
    for r in [q for q in quiet if q.phase == "rotation"][-5:]:
        hand_dir = math.degrees(math.atan2(*(r.hand_m[-1] - r.start_m)[::-1]))
        target_dir = math.degrees(math.atan2(*(r.target_m - r.start_m)[::-1]))
        assert (hand_dir - target_dir + 180) % 360 - 180 == pytest.approx(
            r.aim_offset_deg, abs=1e-6
        )


def test_cursors_follow_the_trial_type(rotation):
    _, results = rotation
    angle = math.radians(30.0)
    kinds = set()
    for r in results:
        if r.rendered == "rotation":
            expected = rotate_cursor(r.hand_m, r.start_m, angle)
        elif r.rendered == "clamp":
            expected = clamp_cursor(r.hand_m, r.start_m, r.target_m)
            err = perpendicular_error(r.cursor_m, r.start_m, r.target_m)
            np.testing.assert_allclose(err, 0.0, atol=1e-12)
        else:
            expected = r.hand_m
        np.testing.assert_allclose(r.cursor_m, expected, atol=1e-12)
        np.testing.assert_array_equal(r.force_n, 0.0)
        kinds.add(r.rendered)
    assert kinds == {"none", "rotation", "clamp"}


def test_a_trial_of_another_perturbation_kind_is_refused():
    _, curl_plan = _plan(RECOVERY)
    _, rot_plan = _plan(ROTATION)
    learner = ReachingLearner(None, participant="P01", seed=0)
    curl_trial = next(t for t in curl_plan.trials if t.rendered == "curl")
    learner.reach(curl_trial, start_m=START, target_m=(0.0, 0.1), rate_hz=500.0)
    rot_trial = next(t for t in rot_plan.trials if t.rendered == "rotation")
    with pytest.raises(DeviceError, match="rotation trial for a learner with a curl exposure"):
        learner.reach(rot_trial, start_m=START, target_m=(0.0, 0.1), rate_hz=500.0)


# --- results, truth rows and parameters -------------------------------------------------------


def test_result_shapes_and_truth_row(recovery):
    _, results = recovery
    r = results[200]
    n = r.t_s.size
    for name in ("hand_m", "velocity_m_s", "cursor_m", "force_n", "push_n"):
        assert getattr(r, name).shape == (n, 2)
    row = r.truth_row()
    assert tuple(row) == TRUTH_COLUMNS
    assert row == {
        "participant": "P01",
        "trial": 201,
        "phase": r.phase,
        "x_fast": r.x_fast,
        "x_slow": r.x_slow,
        "x": r.x,
    }
    assert [q.trial for q in results] == list(range(1, len(results) + 1))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"a_fast": 0.999}, "a_fast < a_slow"),
        ({"b_slow": 0.5}, "b_slow < b_fast"),
        ({"b_fast": 1.5}, r"b_fast: expected a number in \(0, 1\)"),
        ({"limb_mass_kg": 0.0}, "limb_mass_kg"),
        ({"force_noise_n": -1.0}, "force_noise_n"),
    ],
)
def test_bad_parameters_are_refused(change, message):
    with pytest.raises(ModelParameterError, match=message):
        dataclasses.replace(ReachingLearnerParams(), **change)


def test_parameters_load_from_a_file(tmp_path):
    path = tmp_path / "reaching.yaml"
    path.write_text("b_fast: 0.1\nlimb_stiffness_n_per_m: 500\n")
    params = load_learner_params(path)
    assert params.b_fast == 0.1 and params.limb_stiffness_n_per_m == 500
    assert params.a_slow == 0.996  # untouched default
    path.write_text("b_fats: 0.1\n")
    with pytest.raises(DeviceError, match="did you mean 'b_fast'"):
        load_learner_params(path)


def test_bad_reach_arguments_are_refused():
    _, plan = _plan(RECOVERY)
    learner = ReachingLearner(None, participant="P01", seed=0)
    with pytest.raises(DeviceError, match="rate_hz"):
        learner.reach(plan.trials[0], start_m=START, target_m=(0, 0.1), rate_hz=0.0)
    with pytest.raises(DeviceError, match="target_m"):
        learner.reach(plan.trials[0], start_m=START, target_m=START, rate_hz=500.0)
    with pytest.raises(ModelParameterError, match="seed"):
        ReachingLearner(None, participant="P01", seed=-1)
