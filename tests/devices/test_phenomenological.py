"""sim:phenomenological: the known frequency path, seeding, the two faces, the effect law.

System parameters are the source's Table 5.1 (docs/task.md §2) (the source's Table 5.1); reference frequencies and gains
come from the engine's VirtualSystem, itself checked against python-control in tests/engine.
"""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.signal import hilbert

from motorlab.devices.base import Device, TrialInfo
from motorlab.devices.phenomenological import (
    HIGH_NOMINAL_IMPEDANCE_GAIN_N_M,
    TRUTH_COLUMNS,
    PhenomenologicalParams,
    PhenomenologicalParticipant,
    TrialBatch,
    draw_catch_trials,
    draw_learning_trials,
    draw_noise,
    draw_participant_effects,
    draw_system_effects,
    frequency_path_hz,
    generate,
    learning_error_sd,
    synthesise,
)
from motorlab.devices.simbase import ModelParameterError, impedance_gain_at_fn
from motorlab.engine import VirtualSystem
from motorlab.errors import DeviceError

# the source's Table 5.1 (docs/task.md §2).
LOW = VirtualSystem(m=1.0, b=2.4, k=40.0, G=0.272, label="low_nominal")
HIGH = VirtualSystem(m=0.8, b=2.4, k=64.0, G=0.32, label="high_nominal")
S5 = [
    VirtualSystem(m=m, b=b, k=k, G=0.32, label=label)
    for m, b, k, label in [
        (0.2, 0.6, 16.0, "lowest"),
        (0.4, 1.2, 32.0, "lower"),
        (0.6, 1.8, 48.0, "low"),
        (1.0, 3.0, 80.0, "higher"),
    ]
]
S6 = [
    VirtualSystem(m=m, b=b, k=k, G=G, label=label)
    for m, b, k, G, label in [
        (3.2, 9.6, 256.0, 0.08, "lowest"),
        (1.6, 4.8, 128.0, 0.16, "lower"),
        (0.4, 1.2, 32.0, 0.64, "higher"),
        (0.2, 0.6, 16.0, 1.28, "highest"),
    ]
]


def catch_info(participant="P01", run=1, rate_hz=500.0, catch=HIGH, seating="1"):
    return TrialInfo(participant, seating, run, "catch", 20.0, rate_hz, (LOW, catch), 10.0)


def one_trial(l0=1.0, linf=1.4, tau=2.0, switch=10.0, params=None, seed=0, rate_hz=500.0):
    params = params or PhenomenologicalParams()
    batch = TrialBatch(np.array([l0]), np.array([linf]), np.array([tau]), np.array([0.04]), switch)
    noise = draw_noise(params, np.random.default_rng(seed), 1, 20.0)
    return synthesise(batch, noise, duration_s=20.0, rate_hz=rate_hz, ramp_s=params.ramp_s)


def test_reference_gain_matches_python_control():
    # |F/X1| at fn of the high nominal, evaluated with python-control's own transfer function.
    m, b, k, G = 0.8, 2.4, 64.0, 0.32
    s = control.tf("s")
    imp = G * m * s**2 * (b * s + k) / (m * s**2 + b * s + k)
    wn = math.sqrt(k / m)
    expected = abs(complex(imp(1j * wn)))
    assert impedance_gain_at_fn(m, b, k, G) == pytest.approx(expected, rel=1e-12)
    assert HIGH_NOMINAL_IMPEDANCE_GAIN_N_M == pytest.approx(HIGH.impedance_gain_at_fn, rel=1e-12)


def test_noise_free_trial_follows_the_path():
    params = PhenomenologicalParams().without_noise()
    t, x1, _ = one_trial(params=params)
    x = x1[0]
    # Zero-crossing half periods, crossing times interpolated linearly between samples.
    z = np.flatnonzero(np.sign(x[:-1]) != np.sign(x[1:]))
    t_zero = t[z] - x[z] * (t[z + 1] - t[z]) / (x[z + 1] - x[z])
    mid = 0.5 * (t_zero[1:] + t_zero[:-1])
    f_zero = 0.5 / np.diff(t_zero)
    after_ramp = mid > 1.0
    path_mid = frequency_path_hz(mid, 1.0, 1.4, 2.0, 10.0)
    # A half period that straddles the catch averages the path's fastest change: < 0.012 Hz.
    assert np.max(np.abs(f_zero - path_mid)[after_ramp]) < 0.012
    # The analytic phase agrees away from the record's edges and the kink at t_c.
    phase = np.unwrap(np.angle(hilbert(x)))
    f_inst = np.gradient(phase, t) / (2 * np.pi)
    path = frequency_path_hz(t, 1.0, 1.4, 2.0, 10.0)
    for lo, hi in ((4.0, 9.0), (11.0, 16.0)):
        inside = (t > lo) & (t < hi)
        assert np.median(np.abs(f_inst - path)[inside]) < 0.003


def test_starts_at_rest_and_velocity_is_the_derivative():
    t, x1, v1 = one_trial()
    assert x1[0, 0] == 0.0 and v1[0, 0] == 0.0
    # Integrating v1 gives x1 back (trapezoid error at 500 Hz is far below 0.1 mm).
    x_back = cumulative_trapezoid(v1[0], t, initial=0.0)
    assert np.max(np.abs(x_back - x1[0])) < 1e-4
    central = (x1[0, 2:] - x1[0, :-2]) * (500.0 / 2)
    assert np.median(np.abs(central - v1[0, 1:-1])) < 1e-4


def test_signal_is_rate_independent():
    _, x500, v500 = one_trial(seed=3, rate_hz=500.0)
    _, x50, v50 = one_trial(seed=3, rate_hz=50.0)
    np.testing.assert_allclose(x50[0], x500[0, ::10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v50[0], v500[0, ::10], rtol=0, atol=1e-12)


def test_noisy_trials_track_the_path_on_average():
    params = PhenomenologicalParams()
    n = 40
    batch = TrialBatch(np.full(n, 1.0), np.full(n, 1.4), np.full(n, 2.0), np.full(n, 0.04), 10.0)
    noise = draw_noise(params, np.random.default_rng(5), n, 20.0)
    t, x1, _ = synthesise(batch, noise, duration_s=20.0, rate_hz=50.0, ramp_s=0.75, velocity=False)
    phase = np.unwrap(np.angle(hilbert(x1, axis=1)), axis=1)
    f_inst = np.gradient(phase, t, axis=1).mean(axis=0) / (2 * np.pi)
    path = frequency_path_hz(t, 1.0, 1.4, 2.0, 10.0)
    inside = (t > 3.0) & (t < 17.0)
    # 40 trials of 2 % jitter: the mean is within about 1 % of the path.
    assert np.median(np.abs(f_inst - path)[inside]) < 0.015


def test_device_face_reproduces_and_participants_differ():
    a = PhenomenologicalParticipant(participant="P01", seed=7)
    b = PhenomenologicalParticipant(participant="P01", seed=7)
    c = PhenomenologicalParticipant(participant="P02", seed=7)
    d = PhenomenologicalParticipant(participant="P01", seed=8)
    assert isinstance(a, Device) and a.capabilities.simulated and not a.capabilities.realtime and a.name == "sim:phenomenological"
    signals = []
    for dev, pid in ((a, "P01"), (b, "P01"), (c, "P02"), (d, "P01")):
        dev.start_trial(catch_info(pid))
        signals.append(dev.trial_signal[0].copy())
    np.testing.assert_array_equal(signals[0], signals[1])
    assert a.truth == b.truth
    assert not np.allclose(signals[0], signals[2])
    assert not np.allclose(signals[0], signals[3])
    assert a.effects.l0_bias[0] != c.effects.l0_bias[0]


def test_trial_does_not_depend_on_history():
    # Keyed streams: run 5 is the same whether or not runs 1-4 ran first (resume).
    fresh = PhenomenologicalParticipant(participant="P01", seed=1)
    fresh.start_trial(catch_info(run=5))
    used = PhenomenologicalParticipant(participant="P01", seed=1)
    for run in range(1, 5):
        used.start_trial(catch_info(run=run))
        used.end_trial()
    used.start_trial(catch_info(run=5))
    np.testing.assert_array_equal(fresh.trial_signal[0], used.trial_signal[0])


def test_batch_and_device_give_the_same_signal():
    dev = PhenomenologicalParticipant(participant="P03", seed=2)
    dev.start_trial(catch_info("P03"))
    batch, noise = dev.trial_draws
    _, x1, v1 = synthesise(batch, noise, duration_s=20.0, rate_hz=500.0, ramp_s=dev.params.ramp_s)
    np.testing.assert_array_equal(x1[0], dev.trial_signal[0])
    np.testing.assert_array_equal(v1[0], dev.trial_signal[1])
    hand = dev.read(12.345)
    assert hand.x_m == dev.trial_signal[0][round(12.345 * 500)]
    assert dev.read(99.0).x_m == dev.trial_signal[0][-1]  # past the end: the last tick
    # The same participant effects and trial draws, in a batch of several, give the same row.
    _, x50, _ = synthesise(batch, noise, duration_s=20.0, rate_hz=50.0, ramp_s=0.75)
    np.testing.assert_allclose(x50[0], dev.trial_signal[0][::10], atol=1e-12)


def test_batch_generator_seeding_shapes_and_chunking():
    params = PhenomenologicalParams()

    def run(seed, chunk):
        rng = np.random.default_rng(seed)
        eff = draw_participant_effects(params, rng, 3)
        sys_eff = draw_system_effects(params, rng, 3, len(S5))
        batch = draw_catch_trials(params, eff, sys_eff, LOW, S5, 4, rng)
        assert batch.shape == (3, 4, 4)
        rows = [x for _, x, _ in generate(batch, params, rng, duration_s=20.0, rate_hz=50.0,
                                          chunk_trials=chunk)]  # fmt: skip
        return batch, np.vstack(rows)

    b1, x1 = run(11, 5)
    b2, x2 = run(11, None)
    _, x3 = run(12, None)
    assert x1.shape == (48, 1001)
    np.testing.assert_array_equal(x1, x2)  # chunking changes nothing
    np.testing.assert_array_equal(b1.tau_per_s, b2.tau_per_s)
    assert not np.allclose(x1, x3)


def test_tau_law_and_overrides():
    params = PhenomenologicalParams(tau_ref_per_s=2.0, tau_alpha=0.5)
    gains = np.array([s.impedance_gain_at_fn for s in S5])
    taus = np.array([params.tau_median_per_s(s) for s in S5])
    np.testing.assert_allclose(taus, 2.0 * (gains / HIGH.impedance_gain_at_fn) ** -0.5, rtol=1e-12)
    assert np.all(np.diff(taus) < 0)  # S5: impedance rises with m, tau falls (the source's result)
    assert params.tau_median_per_s(HIGH) == pytest.approx(2.0)
    # S6 shares one impedance TF by design: the law gives no effect there.
    s6 = [params.tau_median_per_s(s) for s in S6]
    assert np.ptp(s6) == pytest.approx(0.0, abs=1e-9)
    flat = replace(params, tau_alpha=0.0)
    assert {round(flat.tau_median_per_s(s), 12) for s in S5} == {2.0}
    by_label = replace(params, tau_by_label={"lowest": 4.0}, linf_hz_by_label={"lower": 1.5})
    assert by_label.tau_median_per_s(S5[0]) == 4.0
    assert by_label.tau_median_per_s(S5[1]) == pytest.approx(taus[1])  # not listed: the law
    assert by_label.linf_mean_hz(S5[1]) == 1.5
    assert by_label.linf_mean_hz(S5[0]) == pytest.approx(S5[0].fd_hz)
    hash(by_label)  # still a frozen, hashable value


def test_drawn_parameters_carry_the_effect():
    params = PhenomenologicalParams(tau_alpha=0.5)
    rng = np.random.default_rng(4)
    n_p = 400
    eff = draw_participant_effects(params, rng, n_p)
    batch = draw_catch_trials(params, eff, draw_system_effects(params, rng, n_p, 4), LOW, S5, 5,
                              rng)  # fmt: skip
    log_tau = np.log(batch.tau_per_s).mean(axis=(0, 2))
    expected = np.log([params.tau_median_per_s(s) for s in S5])
    # sd of a level mean: participant 0.3 / sqrt(400) plus smaller terms, about 0.017.
    np.testing.assert_allclose(log_tau, expected, atol=0.07)
    l0_rel = batch.l0_hz / LOW.fn_hz - 1
    assert np.mean(np.abs(l0_rel) < 0.04) > 0.9  # L0 mostly within the 4 % JND (the source)
    linf_rel = batch.linf_hz / np.array([s.fd_hz for s in S5])[None, :, None] - 1
    assert abs(np.mean(linf_rel)) < 0.005


def test_truth_rows():
    dev = PhenomenologicalParticipant(participant="P01", seed=0)
    dev.start_trial(catch_info())
    truth = dev.truth
    assert tuple(truth.as_row()) == TRUTH_COLUMNS
    assert truth.system == "high_nominal" and truth.kind == "catch"
    batch, _ = dev.trial_draws
    assert truth.tau_per_s == batch.tau_per_s[0] > 0
    dev.end_trial()
    dev.start_trial(TrialInfo("P01", "1", 2, "learning", 10.0, 500.0, (LOW,)))
    learn = dev.truth
    assert learn.l0_hz == learn.linf_hz and math.isnan(learn.tau_per_s)
    assert learn.system == "low_nominal"
    assert dev.trial_signal[0].shape == (5001,)


def test_learning_curve_usually_meets_the_criterion():
    params = PhenomenologicalParams()
    sd = learning_error_sd(params, [1, 10, 40, np.inf])
    assert np.all(np.diff(sd) < 0) and sd[-1] == params.learning_sd_final
    rng = np.random.default_rng(9)
    eff = draw_participant_effects(params, rng, 2000)
    trials = draw_learning_trials(params, eff, LOW, np.arange(1, 41), rng)
    within = np.abs(trials.l0_hz / LOW.fn_hz - 1) < 0.05
    met = within[:, -10:].sum(axis=1) >= 8  # docs/task.md §3: 8 of the last 10 within 5 %
    assert 0.8 < met.mean() < 0.98  # usually, not always
    assert within[:, :5].mean() < within[:, -5:].mean()


def test_device_counts_learning_trials():
    dev = PhenomenologicalParticipant(participant="P01", seed=0)
    for run in range(1, 4):
        dev.start_trial(TrialInfo("P01", "1", run, "learning", 10.0, 500.0, (LOW,)))
        dev.end_trial()
    dev.start_trial(TrialInfo("P01", "1", 4, "washout", 10.0, 500.0, (LOW,)))
    assert dev.learning_trials_done == 3


def test_errors_name_what_was_expected():
    with pytest.raises(ModelParameterError, match="did you mean 'fd'"):
        PhenomenologicalParams(linf_target="fdd")
    with pytest.raises(ModelParameterError, match="amplitude_m"):
        PhenomenologicalParams(amplitude_m=-0.01)
    with pytest.raises(ValueError):
        PhenomenologicalParams(noise_knot_s=1.0)
    dev = PhenomenologicalParticipant(participant="P01")
    with pytest.raises(DeviceError, match="start_trial"):
        dev.read(0.0)
    with pytest.raises(DeviceError, match="P01"):
        dev.start_trial(catch_info("P02"))
    dev.close()
    dev.close()
