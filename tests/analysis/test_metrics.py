"""Steady-state error, the JND check and mechanical power."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motorlab.analysis.metrics import mechanical_power, steady_state_error, within_jnd
from motorlab.errors import AnalysisError

FD_HIGH_NOMINAL_HZ = 1.4034  # docs/task.md §2: fd of the high nominal system


def test_steady_state_error_sign_and_nan():
    assert steady_state_error(1.5634, FD_HIGH_NOMINAL_HZ) == pytest.approx(0.16)
    assert steady_state_error(1.3, FD_HIGH_NOMINAL_HZ) < 0
    assert math.isnan(steady_state_error(math.nan, FD_HIGH_NOMINAL_HZ))
    with pytest.raises(AnalysisError):
        steady_state_error(1.4, 0.0)


def test_within_jnd_boundary_and_nan():
    ref = 1.4
    assert within_jnd(ref * 1.04, ref, jnd=0.04) and within_jnd(ref * 0.96, ref, jnd=0.04)
    assert not within_jnd(ref * 1.041, ref, jnd=0.04)
    assert within_jnd(ref * 1.06, ref, jnd=0.1)
    assert not within_jnd(math.nan, ref, jnd=0.04)


def test_mechanical_power_of_a_known_product():
    # F = F0 sin(w t), v = V0 sin(w t): mean |F v| over whole periods is F0 V0 / 2.
    t = np.arange(0, 20, 0.002)
    w = 2 * np.pi * 1.4
    force = 3.0 * np.sin(w * t)
    vel = 0.2 * np.sin(w * t)
    p = mechanical_power(force, vel, t, window_s=(10.0, 10.0 + 5 / 1.4))
    assert p == pytest.approx(0.3, rel=1e-3)  # the window ends between samples
    # Before the window the signals do not count.
    force2 = np.where(t < 10, 100.0, force)
    assert mechanical_power(force2, vel, t) == pytest.approx(mechanical_power(force, vel, t))


def test_mechanical_power_missing_data():
    t = np.arange(0, 20, 0.002)
    f = np.ones_like(t)
    v = -np.ones_like(t)
    v[6000:6100] = np.nan
    assert mechanical_power(f, v, t) == pytest.approx(1.0)
    assert math.isnan(mechanical_power(f, v, t, window_s=(30.0, 40.0)))
    with pytest.raises(AnalysisError, match="equal length"):
        mechanical_power(f[:-1], v, t)
    with pytest.raises(AnalysisError, match="window_s"):
        mechanical_power(f, v, t, window_s=(20.0, 10.0))
