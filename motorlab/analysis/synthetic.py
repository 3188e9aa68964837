"""Synthetic catch trials whose true frequency path is known, to measure the estimators.

The hand position is a sinusoid whose frequency follows the adaptation model of
:func:`motorlab.analysis.adaptation.adaptation_curve` (constant ``l0_hz`` before the catch, an
exponential approach to ``linf_hz`` after it), with slowly varying amplitude and frequency
jitter drawn from an explicit :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from motorlab.analysis.adaptation import adaptation_curve
from motorlab.errors import AnalysisError

__all__ = ["SyntheticTrial", "catch_trial", "estimator_accuracy"]


@dataclass(frozen=True)
class SyntheticTrial:
    """One synthetic trial sampled at ``rate_hz``.

    Attributes
    ----------
    t_s : ndarray
        Sample times in s (``n / rate_hz``).
    x1_m, v1_m_s : ndarray
        Hand position (m, with sensor noise if asked) and velocity (m/s, the central
        difference of the noise-free position).
    f_model_hz : ndarray
        The model frequency path (no jitter): what an estimator should recover.
    f_true_hz : ndarray
        The instantaneous frequency actually used (model + jitter).
    rate_hz : float
        Sampling rate in Hz.
    """

    t_s: NDArray[np.float64]
    x1_m: NDArray[np.float64]
    v1_m_s: NDArray[np.float64]
    f_model_hz: NDArray[np.float64]
    f_true_hz: NDArray[np.float64]
    rate_hz: float


def _ou(rng: np.random.Generator, n: int, rate_hz: float, sd: float, corr_s: float) -> NDArray:
    """Stationary Ornstein-Uhlenbeck noise (AR(1) at the sample rate) with the given sd."""
    from scipy.signal import lfilter

    if sd == 0 or n == 0:
        return np.zeros(n)
    a = math.exp(-1.0 / (rate_hz * corr_s)) if corr_s > 0 else 0.0
    w = rng.standard_normal(n) * sd * math.sqrt(1.0 - a * a)
    w[0] = rng.standard_normal() * sd  # start in the stationary distribution
    return lfilter([1.0], [1.0, -a], w)


def catch_trial(
    *,
    rng: np.random.Generator,
    l0_hz: float = 1.0,
    linf_hz: float = 1.42,
    tau_per_s: float = 1.0,
    t_catch_s: float,
    duration_s: float,
    rate_hz: float = 500.0,
    amplitude_m: float = 0.05,
    amplitude_noise: float = 0.1,
    amplitude_corr_s: float = 1.0,
    jitter_hz: float = 0.02,
    jitter_corr_s: float = 0.5,
    sensor_noise_m: float = 0.0,
) -> SyntheticTrial:
    """Draw one synthetic catch trial ``x1(t) = A(t) sin(2 pi integral f)``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The only source of randomness (random start phase, amplitude and frequency noise).
    l0_hz, linf_hz, tau_per_s, t_catch_s : float
        The frequency model: ``l0_hz`` before ``t_catch_s`` (s), then
        ``linf_hz - (linf_hz - l0_hz) exp(-tau_per_s (t - t_catch_s))``.
    duration_s, rate_hz : float
        Trial length in s and sampling rate in Hz (the trial has ``round(duration_s * rate_hz)``
        samples).
    amplitude_m : float
        Mean amplitude in m.
    amplitude_noise : float
        Relative sd of the amplitude (Ornstein-Uhlenbeck, correlation time
        ``amplitude_corr_s`` s); the amplitude is kept above 10 % of its mean.
    jitter_hz, jitter_corr_s : float
        sd in Hz and correlation time in s of the frequency jitter added to the model path.
    sensor_noise_m : float
        sd in m of white noise added to the position only.

    Returns
    -------
    SyntheticTrial
    """
    if rate_hz <= 0 or duration_s <= 0:
        raise AnalysisError(
            f"catch_trial: expected positive rate_hz and duration_s, found {rate_hz}, {duration_s}"
        )
    n = round(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    f_model = adaptation_curve(
        t, l0_hz=l0_hz, linf_hz=linf_hz, tau_per_s=tau_per_s, t_catch_s=t_catch_s
    )
    f_true = f_model + _ou(rng, n, rate_hz, jitter_hz, jitter_corr_s)
    phase0 = rng.uniform(0.0, 2.0 * np.pi)
    # Trapezoidal integral of the frequency: the phase is exact for piecewise-linear f.
    phase = phase0 + 2.0 * np.pi * np.concatenate(
        [[0.0], np.cumsum(0.5 * (f_true[1:] + f_true[:-1]) / rate_hz)]
    )
    amp = amplitude_m * np.maximum(
        1.0 + _ou(rng, n, rate_hz, amplitude_noise, amplitude_corr_s), 0.1
    )
    x1 = amp * np.sin(phase)
    # The velocity a device would report: the derivative of the (noise-free) position.
    v1 = np.gradient(x1, 1.0 / rate_hz)
    if sensor_noise_m > 0:
        x1 = x1 + rng.standard_normal(n) * sensor_noise_m
    return SyntheticTrial(
        t_s=t, x1_m=x1, v1_m_s=v1, f_model_hz=f_model, f_true_hz=f_true, rate_hz=float(rate_hz)
    )


def estimator_accuracy(
    *,
    rng: np.random.Generator,
    taus_per_s: tuple[float, ...] = (0.3, 0.5, 1.0, 2.0, 3.0, 4.0),
    n_sets: int = 5,
    n_rep: int = 10,
    l0_hz: float = 1.0,
    linf_hz: float = 1.42,
    methods: tuple[str, ...] = ("spectrogram", "hilbert"),
    t_catch_s: float,
    duration_s: float,
    rate_hz: float = 500.0,
    target_hz: float = 50.0,
    **trial_kwargs: float,
):
    """Run the per-trial pipeline on synthetic catch trials and compare with the truth.

    For every ``tau`` and each of ``n_sets`` sets, ``n_rep`` trials are drawn with
    :func:`catch_trial`; every method tracks the same trials (decimate -> track), the ridges
    are averaged (:func:`~motorlab.analysis.repetitions.average_repetitions`) and fitted
    (:func:`~motorlab.analysis.adaptation.fit_adaptation`, catch at ``t_catch_s``, L0 over the
    :data:`~motorlab.analysis.settings.L0_SPAN_S` before it), as ``motorlab analyze`` does.

    Returns
    -------
    pandas.DataFrame
        One row per method x tau x set: ``method``, ``tau_true_per_s``, ``set``,
        ``tau_per_s``, ``linf_hz``, ``l0_hz`` (fitted), ``tau_rel_err`` (fitted / true - 1),
        ``linf_err_hz`` and ``l0_err_hz`` (fitted - true), ``converged``.
    """
    import pandas as pd

    from motorlab.analysis.adaptation import fit_adaptation
    from motorlab.analysis.frequency import decimate, track_frequency
    from motorlab.analysis.repetitions import average_repetitions
    from motorlab.analysis.settings import L0_SPAN_S

    rows = []
    for tau in taus_per_s:
        for s in range(n_sets):
            ridges: dict[str, list] = {m: [] for m in methods}
            for _ in range(n_rep):
                trial = catch_trial(
                    rng=rng,
                    l0_hz=l0_hz,
                    linf_hz=linf_hz,
                    tau_per_s=tau,
                    t_catch_s=t_catch_s,
                    duration_s=duration_s,
                    rate_hz=rate_hz,
                    **trial_kwargs,
                )
                y, rate = decimate(trial.x1_m, rate_hz, target_hz=target_hz)
                for m in methods:
                    ridges[m].append(track_frequency(y, rate, method=m))
            for m in methods:
                t, f = average_repetitions(ridges[m])
                fit = fit_adaptation(
                    t,
                    f,
                    t_catch_s=t_catch_s,
                    l0_window_s=(max(0.0, t_catch_s - L0_SPAN_S), t_catch_s),
                )
                rows.append(
                    {
                        "method": m,
                        "tau_true_per_s": tau,
                        "set": s,
                        "tau_per_s": fit.tau_per_s,
                        "linf_hz": fit.linf_hz,
                        "l0_hz": fit.l0_hz,
                        "tau_rel_err": fit.tau_per_s / tau - 1.0,
                        "linf_err_hz": fit.linf_hz - linf_hz,
                        "l0_err_hz": fit.l0_hz - l0_hz,
                        "converged": fit.converged,
                    }
                )
    return pd.DataFrame(rows)
