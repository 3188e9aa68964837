"""The vectorised generator of ``sim:phenomenological``: random effects, trials, noise, signals.

The model is described in :mod:`.phenomenological`.  Whole batches of trials are drawn
(``draw_participant_effects``, ``draw_system_effects``, ``draw_catch_trials``,
``draw_learning_trials``, ``draw_noise``) and synthesised (``synthesise``, ``generate``) as 2-D
arrays (n_trials x n_samples) with no per-trial Python loop, for the power analysis; the Device
face draws its one trial through the same functions.

Memory.  ``synthesise`` holds about a dozen float64 arrays of n_trials x n_samples while it works
(8 bytes each).  One simulated seating of 7 participants x 5 systems x 10 repetitions of a 20 s
trial at 50 Hz is 350 x 1001 samples, about 3 MB per array; 1,000 such seatings at once would be
about 3 GB per array, so pass ``chunk_trials`` to ``generate`` (or call ``synthesise`` per chunk)
to keep the working set to a few hundred MB; ``trials_per_chunk`` computes a safe chunk size.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from motorlab.devices.phenomenological_params import PhenomenologicalParams
from motorlab.devices.simbase import (
    ModelParameterError,
    check_positive,
    ramp_envelope,
    target_hz,
)

__all__ = [
    "ParticipantEffects",
    "SystemEffects",
    "TrialBatch",
    "TrialNoise",
    "draw_catch_trials",
    "draw_learning_trials",
    "draw_noise",
    "draw_participant_effects",
    "draw_system_effects",
    "frequency_path_hz",
    "generate",
    "learning_error_sd",
    "n_knots_for",
    "synthesise",
    "trials_per_chunk",
]

#: Bytes one synthesis holds per trial-sample (about twelve float64 temporaries).
_BYTES_PER_TRIAL_SAMPLE = 12 * 8


# --------------------------------------------------------------------------------------------
# Draws: participants, participant x system, trials, noise


@dataclass(frozen=True)
class ParticipantEffects:
    """Between-participant random effects, one entry per participant.

    ``amplitude_scale`` multiplies ``amplitude_m``; ``l0_bias`` and ``linf_bias`` are relative
    frequency biases (mean included); ``log_tau`` is added to log tau.
    """

    amplitude_scale: np.ndarray
    l0_bias: np.ndarray
    linf_bias: np.ndarray
    log_tau: np.ndarray

    def __len__(self) -> int:
        return int(self.l0_bias.shape[0])


@dataclass(frozen=True)
class SystemEffects:
    """Participant x system random effects, arrays of shape (participants, systems)."""

    linf_bias: np.ndarray
    log_tau: np.ndarray


def draw_participant_effects(
    params: PhenomenologicalParams, rng: np.random.Generator, n_participants: int
) -> ParticipantEffects:
    """Draw the between-participant random effects of ``n_participants`` participants.

    Parameters
    ----------
    params : PhenomenologicalParams
    rng : numpy.random.Generator
        The only source of randomness.
    n_participants : int

    Returns
    -------
    ParticipantEffects
        Arrays of shape (n_participants,).
    """
    z = rng.standard_normal((4, int(n_participants)))
    return ParticipantEffects(
        amplitude_scale=np.exp(params.amplitude_sd_between * z[0]),
        l0_bias=params.l0_bias_mean + params.l0_bias_sd_between * z[1],
        linf_bias=params.linf_bias_mean + params.linf_bias_sd_between * z[2],
        log_tau=params.tau_sd_between * z[3],
    )


def draw_system_effects(
    params: PhenomenologicalParams, rng: np.random.Generator, n_participants: int, n_systems: int
) -> SystemEffects:
    """Draw participant x system random effects (Linf bias and log tau), shape (P, S)."""
    z = rng.standard_normal((2, int(n_participants), int(n_systems)))
    return SystemEffects(
        linf_bias=params.linf_bias_sd_system * z[0], log_tau=params.tau_sd_system * z[1]
    )


@dataclass(frozen=True)
class TrialBatch:
    """True parameters of a batch of trials (arrays of one shape, any number of dimensions).

    ``l0_hz``, ``linf_hz`` (Hz), ``tau_per_s`` (1/s; NaN for single-system trials, where
    ``l0_hz == linf_hz`` is the trial's frequency) and ``amplitude_m`` (m).  All trials of a batch
    share ``switch_time_s`` (None for learning and wash-out trials).
    """

    l0_hz: np.ndarray
    linf_hz: np.ndarray
    tau_per_s: np.ndarray
    amplitude_m: np.ndarray
    switch_time_s: float | None = None

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.l0_hz.shape)

    @property
    def size(self) -> int:
        return int(self.l0_hz.size)

    def ravel(self) -> TrialBatch:
        """The same trials as 1-D arrays in C order (the row order of ``synthesise``)."""
        return TrialBatch(
            l0_hz=np.ravel(self.l0_hz),
            linf_hz=np.ravel(self.linf_hz),
            tau_per_s=np.ravel(self.tau_per_s),
            amplitude_m=np.ravel(self.amplitude_m),
            switch_time_s=self.switch_time_s,
        )

    def take(self, rows: slice | np.ndarray) -> TrialBatch:
        """Rows of the raveled batch (for chunking)."""
        flat = self.ravel()
        return TrialBatch(
            l0_hz=flat.l0_hz[rows],
            linf_hz=flat.linf_hz[rows],
            tau_per_s=flat.tau_per_s[rows],
            amplitude_m=flat.amplitude_m[rows],
            switch_time_s=self.switch_time_s,
        )


def draw_catch_trials(
    params: PhenomenologicalParams,
    participants: ParticipantEffects,
    system_effects: SystemEffects,
    start_system: Any,
    catch_systems: Sequence[Any],
    n_repetitions: int,
    rng: np.random.Generator,
    *,
    switch_time_s: float = 10.0,
) -> TrialBatch:
    """Draw the true L0, Linf and tau of catch trials for participants x systems x repetitions.

    Parameters
    ----------
    params : PhenomenologicalParams
    participants : ParticipantEffects
        P participants.
    system_effects : SystemEffects
        Arrays of shape (P, S), S = ``len(catch_systems)``.
    start_system : VirtualSystem
        The system of the first part of the trial (the low nominal).
    catch_systems : sequence of VirtualSystem
        The S systems switched to at ``switch_time_s``.
    n_repetitions : int
        R trials per participant and system.
    rng : numpy.random.Generator
    switch_time_s : float
        The catch time t_c (s).

    Returns
    -------
    TrialBatch
        Arrays of shape (P, S, R).
    """
    n_p, n_s, n_r = len(participants), len(catch_systems), int(n_repetitions)
    if system_effects.log_tau.shape != (n_p, n_s):
        raise ModelParameterError(
            f"system_effects: expected shape ({n_p}, {n_s}), found {system_effects.log_tau.shape}"
        )
    check_positive("switch_time_s", switch_time_s)
    l0_centre = target_hz(start_system, params.l0_target)
    linf_centre = np.array([params.linf_mean_hz(s) for s in catch_systems])[None, :, None]
    log_tau_med = np.log([params.tau_median_per_s(s) for s in catch_systems])[None, :, None]
    z = rng.standard_normal((3, n_p, n_s, n_r))
    l0 = l0_centre * (1.0 + participants.l0_bias[:, None, None] + params.l0_sd_trial * z[0])
    linf_rel = participants.linf_bias[:, None, None] + system_effects.linf_bias[:, :, None]
    linf = linf_centre * (1.0 + linf_rel + params.linf_sd_trial * z[1])
    log_tau = (
        log_tau_med
        + participants.log_tau[:, None, None]
        + system_effects.log_tau[:, :, None]
        + params.tau_sd_trial * z[2]
    )
    amplitude = params.amplitude_m * participants.amplitude_scale[:, None, None]
    return TrialBatch(
        l0_hz=l0,
        linf_hz=linf,
        tau_per_s=np.exp(log_tau),
        amplitude_m=np.broadcast_to(amplitude, l0.shape).copy(),
        switch_time_s=float(switch_time_s),
    )


def learning_error_sd(params: PhenomenologicalParams, learning_index: Any) -> np.ndarray:
    """Relative sd of a learning trial's frequency error; ``learning_index`` counts from 1.

    sd = final + (initial - final) exp(-(index - 1) / scale): the learning curve.
    """
    n = np.asarray(learning_index, dtype=float)
    excess = params.learning_sd_initial - params.learning_sd_final
    return params.learning_sd_final + excess * np.exp(-(n - 1.0) / params.learning_trials_scale)


def draw_learning_trials(
    params: PhenomenologicalParams,
    participants: ParticipantEffects,
    system: Any,
    learning_index: Any,
    rng: np.random.Generator,
) -> TrialBatch:
    """Draw the frequency of single-system trials (learning, wash-out) for P participants.

    Parameters
    ----------
    params : PhenomenologicalParams
    participants : ParticipantEffects
        P participants.
    system : VirtualSystem
        The trial's system; the frequency centres on its ``l0_target``.
    learning_index : array_like
        Learning-trial numbers from 1, shape (T,) or (P, T); ``numpy.inf`` for a well-practised
        trial (wash-out).
    rng : numpy.random.Generator

    Returns
    -------
    TrialBatch
        Arrays of shape (P, T); ``l0_hz == linf_hz`` (the trial's frequency), tau NaN.
    """
    sd = np.atleast_1d(learning_error_sd(params, learning_index))
    sd = np.broadcast_to(sd, (len(participants), sd.shape[-1]))
    z = rng.standard_normal(sd.shape)
    freq = target_hz(system, params.l0_target) * (1.0 + participants.l0_bias[:, None] + sd * z)
    amplitude = params.amplitude_m * participants.amplitude_scale[:, None]
    return TrialBatch(
        l0_hz=freq,
        linf_hz=freq.copy(),
        tau_per_s=np.full(freq.shape, np.nan),
        amplitude_m=np.broadcast_to(amplitude, freq.shape).copy(),
        switch_time_s=None,
    )


@dataclass(frozen=True)
class TrialNoise:
    """Noise of a batch of trials on knots ``knot_s`` apart from t = 0 (arrays n x knots).

    ``frequency`` is the relative frequency jitter, ``amplitude`` the relative amplitude
    deviation, both dimensionless.
    """

    knot_s: float
    frequency: np.ndarray
    amplitude: np.ndarray

    def take(self, rows: slice | np.ndarray) -> TrialNoise:
        return TrialNoise(self.knot_s, self.frequency[rows], self.amplitude[rows])


def _ou_knots(
    rng: np.random.Generator, n: int, n_knots: int, sd: float, corr_s: float, knot_s: float
) -> np.ndarray:
    # Exact AR(1) discretisation of a stationary OU process, started in its stationary law.
    a = math.exp(-knot_s / corr_s)
    w = rng.standard_normal((n, n_knots))
    if sd == 0.0:
        return np.zeros((n, n_knots))
    out = np.empty((n, n_knots))
    out[:, 0] = sd * w[:, 0]
    if n_knots > 1:
        from scipy.signal import lfilter  # here: scipy.signal costs a command a second to import

        gain = sd * math.sqrt(1.0 - a * a)
        out[:, 1:], _ = lfilter([gain], [1.0, -a], w[:, 1:], axis=1, zi=a * out[:, :1])
    return out


def n_knots_for(duration_s: float, knot_s: float) -> int:
    """Knots covering [0, duration_s] with one to spare on the right."""
    return math.ceil(duration_s / knot_s + 1e-9) + 2


def draw_noise(
    params: PhenomenologicalParams, rng: np.random.Generator, n_trials: int, duration_s: float
) -> TrialNoise:
    """Draw the frequency jitter and amplitude variation of ``n_trials`` trials.

    Both are stationary Ornstein-Uhlenbeck processes sampled exactly on knots ``noise_knot_s``
    apart (frequency: sd ``frequency_jitter_cv``, correlation ``frequency_jitter_corr_s``;
    amplitude: ``amplitude_noise_cv``, ``amplitude_noise_corr_s``).  The frequency jitter draws
    come first, so changing the amplitude noise leaves the frequency path unchanged.
    """
    check_positive("duration_s", duration_s)
    k = n_knots_for(duration_s, params.noise_knot_s)
    n = int(n_trials)
    freq = _ou_knots(
        rng, n, k, params.frequency_jitter_cv, params.frequency_jitter_corr_s, params.noise_knot_s
    )
    amp = _ou_knots(
        rng, n, k, params.amplitude_noise_cv, params.amplitude_noise_corr_s, params.noise_knot_s
    )
    return TrialNoise(params.noise_knot_s, freq, amp)


# --------------------------------------------------------------------------------------------
# Synthesis


def frequency_path_hz(
    t_s: Any, l0_hz: Any, linf_hz: Any, tau_per_s: Any, switch_time_s: float | None
) -> np.ndarray:
    """The noise-free frequency path (Hz): L0 before t_c, then Linf - (Linf - L0) e^(-tau (t - t_c)).

    Arguments broadcast; ``switch_time_s=None`` gives the constant L0.
    """
    t = np.asarray(t_s, dtype=float)
    l0 = np.asarray(l0_hz, dtype=float)
    if switch_time_s is None:
        return np.broadcast_to(l0, np.broadcast_shapes(t.shape, l0.shape)).astype(float)
    s = np.maximum(t - switch_time_s, 0.0)
    return linf_hz - (linf_hz - l0) * np.exp(-np.asarray(tau_per_s) * s)


def synthesise(
    batch: TrialBatch,
    noise: TrialNoise,
    *,
    duration_s: float,
    rate_hz: float,
    ramp_s: float,
    velocity: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Hand position (and velocity) of a batch of trials, fully vectorised.

    Sample n is at t_n = n / rate_hz, n = 0 .. round(duration_s * rate_hz) (both ends included).
    x1 = A(t) sin(2 pi (integral of f)), f = path + jitter (jitter linear between knots, so the
    phase is exact); A = amplitude x ramp x (1 + amplitude noise, C1 between knots); v1 is the
    exact derivative of x1.  Deterministic: all randomness is in ``batch`` and ``noise``.

    Parameters
    ----------
    batch : TrialBatch
        n trials (raveled in C order).
    noise : TrialNoise
        Noise of the same n trials, with knots covering ``duration_s``.
    duration_s, rate_hz : float
        Trial duration (s) and sampling rate (Hz).
    ramp_s : float
        Amplitude ramp-in (s).
    velocity : bool
        Also compute v1 (skip it to save time and memory when only x1 is analysed).

    Returns
    -------
    t_s : ndarray, shape (n_samples,)
    x1_m : ndarray, shape (n, n_samples)
    v1_m_s : ndarray, shape (n, n_samples), or None when ``velocity`` is False
    """
    check_positive("duration_s", duration_s)
    check_positive("rate_hz", rate_hz)
    flat = batch.ravel()
    n = flat.size
    if noise.frequency.shape[0] != n or noise.amplitude.shape[0] != n:
        raise ModelParameterError(
            f"noise: expected {n} rows (one per trial), found {noise.frequency.shape[0]}"
        )
    n_knots = noise.frequency.shape[1]
    dk = noise.knot_s
    if (n_knots - 1) * dk < duration_s:
        raise ModelParameterError(
            f"noise: knots cover {(n_knots - 1) * dk:g} s, expected at least {duration_s:g} s"
        )
    tc = flat.switch_time_s
    if tc is not None and not np.all(flat.tau_per_s > 0):
        raise ModelParameterError("batch.tau_per_s: expected values > 0 for catch trials")

    n_samples = round(float(duration_s * rate_hz)) + 1
    # Everything that depends on time alone is a 1-D vector over the samples, computed once per
    # grid (a session's trials share a few); the per-trial work is then a few gathers from the
    # small knot arrays (np.take: a plain indexed copy, much cheaper than fancy indexing) and
    # fused multiply-adds into preallocated rows.
    g = _time_grid(n_samples, float(rate_hz), float(dk), int(n_knots), float(ramp_s))
    t, i, i_hi, u, smooth, env, denv = g.t, g.i, g.i_hi, g.u, g.smooth, g.env, g.denv

    l0, linf, tau = flat.l0_hz[:, None], flat.linf_hz[:, None], flat.tau_per_s[:, None]
    # Jitter in Hz at the knots: relative jitter times the path there.
    t_knots = np.arange(n_knots) * dk
    jit_k = frequency_path_hz(t_knots, l0, linf, tau, tc) * noise.frequency
    cum_k = np.zeros_like(jit_k)
    np.cumsum(0.5 * (jit_k[:, 1:] + jit_k[:, :-1]) * dk, axis=1, out=cum_k[:, 1:])
    # Phase in cycles.  The jitter is linear between knots i and i + 1, so its integral from
    # knot i to t is dk (u - u^2 / 2) j_i + dk (u^2 / 2) j_(i+1).
    cycles = _path_integral_rows(t, flat, tc)
    work = np.empty_like(cycles)
    cycles += np.take(cum_k, i, axis=1, out=work)
    _add_weighted(cycles, jit_k, i, g.jitter_lo, work)
    _add_weighted(cycles, jit_k, i_hi, g.jitter_hi, work)
    phase = np.multiply(cycles, 2.0 * np.pi, out=cycles)
    sin_p = np.sin(phase, out=work)

    # Amplitude: amp x ramp x (1 + noise), the noise a C1 smoothstep between knots.
    amp = flat.amplitude_m[:, None]
    amp_k = amp * noise.amplitude
    x1 = np.multiply.outer(flat.amplitude_m, env)
    scratch = np.empty_like(x1) if velocity else phase  # the phase is needed again only for v1
    _add_weighted(x1, amp_k, i, g.env_lo, scratch)
    _add_weighted(x1, amp_k, i_hi, g.env_hi, scratch)
    if not velocity:
        x1 *= sin_p
        return t.copy(), x1, None
    # v1 = d/dt [A env rel sin(phase)], rel = 1 + a_i (1 - S(u)) + a_(i+1) S(u).
    a_lo = np.take(noise.amplitude, i, axis=1)
    a_step = np.take(noise.amplitude, i_hi, axis=1) - a_lo
    rel = 1.0 + a_lo + a_step * smooth
    d_rel = a_step * g.d_smooth
    j_lo = np.take(jit_k, i, axis=1)
    freq = (
        frequency_path_hz(t, l0, linf, tau, tc) + j_lo + (np.take(jit_k, i_hi, axis=1) - j_lo) * u
    )
    v1 = amp * (
        (denv * rel + env * d_rel) * sin_p + env * rel * (2.0 * np.pi) * freq * np.cos(phase)
    )
    x1 *= sin_p
    return t.copy(), x1, v1


@dataclass(frozen=True)
class _TimeGrid:
    """The vectors of :func:`synthesise` that depend on the sample times alone (read-only)."""

    t: np.ndarray  # sample times, s
    i: np.ndarray  # the knot at or before each sample
    i_hi: np.ndarray  # the knot after it
    u: np.ndarray  # where the sample lies between the two, 0 to 1
    smooth: np.ndarray  # the C1 smoothstep S(u) of the amplitude noise
    env: np.ndarray  # the ramp-in envelope and its derivative, 1/s
    denv: np.ndarray
    jitter_lo: np.ndarray  # weights of the jitter's integral on knots i and i + 1, s
    jitter_hi: np.ndarray
    env_lo: np.ndarray  # env (1 - S) and env S, the amplitude noise's weights
    env_hi: np.ndarray
    d_smooth: np.ndarray  # dS/dt, 1/s


@lru_cache(maxsize=8)
def _time_grid(n_samples: int, rate_hz: float, dk: float, n_knots: int, ramp_s: float) -> _TimeGrid:
    """The time-only vectors of ``n_samples`` samples at ``rate_hz``, knots ``dk`` s apart."""
    t = np.arange(n_samples) / rate_hz
    pos = t / dk
    i = np.minimum(pos.astype(np.int64), n_knots - 2)
    u = pos - i
    smooth = u * u * (3.0 - 2.0 * u)
    env, denv = ramp_envelope(t, ramp_s)
    grid = _TimeGrid(
        t=t,
        i=i,
        i_hi=i + 1,
        u=u,
        smooth=smooth,
        env=env,
        denv=denv,
        jitter_lo=dk * (u - 0.5 * u * u),
        jitter_hi=(0.5 * dk) * u * u,
        env_lo=env * (1.0 - smooth),
        env_hi=env * smooth,
        d_smooth=6.0 * u * (1.0 - u) / dk,
    )
    for vector in vars(grid).values():
        vector.flags.writeable = False  # shared by every trial of the grid
    return grid


def _add_weighted(
    out: np.ndarray, knots: np.ndarray, index: np.ndarray, weight: np.ndarray, work: np.ndarray
) -> None:
    # out += knots[:, index] * weight, through a preallocated buffer (no temporaries).
    np.take(knots, index, axis=1, out=work)
    work *= weight
    out += work


def _path_integral_rows(t: np.ndarray, flat: TrialBatch, switch_time_s: float | None) -> np.ndarray:
    """Closed-form integral of ``frequency_path_hz`` from 0 to ``t`` (cycles), every trial.

    L0 t for all samples; after the catch, plus (Linf - L0) s + ((Linf - L0) / tau)
    expm1(-tau s), s = t - t_c, on the post-catch columns only (the expm1 is the costly part).
    """
    out = np.multiply.outer(flat.l0_hz, t)
    if switch_time_s is None:
        return out
    first = int(np.searchsorted(t, switch_time_s, side="right"))
    if first >= t.size:
        return out
    s = t[first:] - switch_time_s
    gap = flat.linf_hz - flat.l0_hz
    post = np.multiply.outer(-flat.tau_per_s, s)
    np.expm1(post, out=post)
    post *= (gap / flat.tau_per_s)[:, None]
    post += np.multiply.outer(gap, s)
    out[:, first:] += post
    return out


def trials_per_chunk(duration_s: float, rate_hz: float, *, budget_bytes: float = 256e6) -> int:
    """How many trials ``synthesise`` can take at once within ``budget_bytes`` of working memory."""
    n_samples = round(float(duration_s * rate_hz)) + 1
    return max(1, int(budget_bytes // (n_samples * _BYTES_PER_TRIAL_SAMPLE)))


def generate(
    batch: TrialBatch,
    params: PhenomenologicalParams,
    rng: np.random.Generator,
    *,
    duration_s: float,
    rate_hz: float,
    velocity: bool = False,
    chunk_trials: int | None = None,
) -> Iterable[tuple[slice, np.ndarray, np.ndarray | None]]:
    """Draw the noise of ``batch`` and synthesise it chunk by chunk.

    The noise of all trials is drawn first (it is small: knots, not samples), so the result does
    not depend on ``chunk_trials``.

    Yields
    ------
    rows : slice
        The rows of the raveled batch this chunk holds.
    x1_m : ndarray, shape (rows, n_samples)
    v1_m_s : ndarray or None
    """
    flat = batch.ravel()
    noise = draw_noise(params, rng, flat.size, duration_s)
    step = chunk_trials or trials_per_chunk(duration_s, rate_hz)
    for start in range(0, flat.size, step):
        rows = slice(start, min(start + step, flat.size))
        _, x1, v1 = synthesise(
            flat.take(rows),
            noise.take(rows),
            duration_s=duration_s,
            rate_hz=rate_hz,
            ramp_s=params.ramp_s,
            velocity=velocity,
        )
        yield rows, x1, v1
