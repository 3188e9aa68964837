"""Accuracy of the whole per-trial path on synthetic catch trials with a known frequency path.

decimate -> track -> average ten repetitions -> fit, for tau from 0.3 to 4 /s, L0 = 1.0 Hz,
Linf = 1.42 Hz, with amplitude noise (10 %), frequency jitter (0.02 Hz) and sensor noise.
The targets for the better estimator (Hilbert) are the project's accuracy requirements: median relative
tau error <= 10 %, median |Linf error| <= 0.01 Hz. The spectrogram is checked to show the
smearing the source's method is known for (tau underestimated more the faster the
adaptation, L0 biased upward); docs/estimators.md has the full table.
"""

from __future__ import annotations

import numpy as np
import pytest

from motorlab.analysis.synthetic import catch_trial, estimator_accuracy

# The source's catch at 10 s of a 20 s trial, and two other protocols' timings: the catch at
# 5 s of a 12 s trial and at 15 s of a 25 s trial (L0 is always the 2 s before the catch).
TIMINGS = [(10.0, 20.0), (5.0, 12.0), (15.0, 25.0)]


@pytest.fixture(scope="module", params=TIMINGS, ids=lambda p: f"catch{p[0]:g}of{p[1]:g}")
def accuracy(request):
    t_catch, duration = request.param
    return estimator_accuracy(
        rng=np.random.default_rng(2024),
        taus_per_s=(0.3, 1.0, 2.0, 4.0),
        n_sets=3,
        sensor_noise_m=2e-4,
        t_catch_s=t_catch,
        duration_s=duration,
    )


def test_hilbert_meets_the_targets(accuracy):
    h = accuracy[accuracy.method == "hilbert"]
    assert h.converged.all()
    assert h.tau_rel_err.abs().median() <= 0.10
    assert h.linf_err_hz.abs().median() <= 0.01
    assert h.l0_err_hz.abs().median() <= 0.01


def test_spectrogram_shows_the_known_smearing(accuracy):
    s = accuracy[accuracy.method == "spectrogram"]
    fast = s[s.tau_true_per_s == 4.0]
    # Roughly 4 /s comes out near 2.5-2.7 /s, and L0 is pulled towards the catch frequency.
    assert 2.0 < fast.tau_per_s.median() < 3.2
    assert fast.l0_err_hz.median() > 0.005
    slow = s[s.tau_true_per_s == 0.3]
    assert abs(slow.tau_rel_err.median()) < abs(fast.tau_rel_err.median())


def test_synthetic_trial_is_reproducible_and_follows_its_model():
    a = catch_trial(rng=np.random.default_rng(1), tau_per_s=2.0, t_catch_s=10.0, duration_s=20.0)
    b = catch_trial(rng=np.random.default_rng(1), tau_per_s=2.0, t_catch_s=10.0, duration_s=20.0)
    assert np.array_equal(a.x1_m, b.x1_m)
    assert a.t_s.size == 10000 and a.rate_hz == 500.0
    assert a.f_model_hz[a.t_s < 10].tolist() == pytest.approx([1.0] * 5000)
    assert a.f_model_hz[-1] == pytest.approx(1.42, abs=1e-6)
    assert np.std(a.f_true_hz - a.f_model_hz) == pytest.approx(0.02, rel=0.5)
    # v1 is the derivative of x1: its rms is about 2 pi f times that of x1.
    ratio = np.std(a.v1_m_s[:5000]) / np.std(a.x1_m[:5000])
    assert ratio == pytest.approx(2 * np.pi * 1.0, rel=0.1)
