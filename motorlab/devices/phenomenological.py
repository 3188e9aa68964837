"""``sim:phenomenological``: a participant whose excitation frequency follows a known path.

Before the catch the hand oscillates at L0; from the switch time t_c on the frequency approaches
Linf exponentially at the rate tau,

    f(t) = Linf - (Linf - L0) exp(-tau (t - t_c)),        t >= t_c

(docs/task.md §5, with the source's swapped L0 / Linf put right).  The hand position is
x1(t) = A(t) sin(2 pi integral f), with Ornstein-Uhlenbeck frequency jitter and slow amplitude
variation on top and a smooth ramp-in from rest.  Because the path is known, analysis accuracy
can be measured against it: every trial exposes its truth (l0_hz, linf_hz, tau_per_s).

One implementation, two faces:

- the vectorised generator (``draw_participant_effects``, ``draw_system_effects``,
  ``draw_catch_trials``, ``draw_learning_trials``, ``draw_noise``, ``synthesise``, ``generate``)
  builds whole batches of trials as 2-D arrays (n_trials x n_samples) with no per-trial Python
  loop, for the power analysis;
- the Device face, :class:`PhenomenologicalParticipant`, draws one trial through those same
  functions at ``start_trial`` (open loop: the force it is sent does not change its motion) and
  plays it back tick by tick.

The noise processes live on a fixed grid of knots (``noise_knot_s``) and are interpolated in
closed form (frequency linearly, so the phase integral is exact; amplitude with a C1 smoothstep),
so a trial is one continuous signal: sampled at 50 Hz it equals the 500 Hz signal taken every
tenth sample, and v1 is the exact time derivative of x1.

Memory.  ``synthesise`` holds about a dozen float64 arrays of n_trials x n_samples while it works
(8 bytes each).  One simulated seating of 7 participants x 5 systems x 10 repetitions of a 20 s
trial at 50 Hz is 350 x 1001 samples, about 3 MB per array; 1,000 such seatings at once would be
about 3 GB per array, so pass ``chunk_trials`` to ``generate`` (or call ``synthesise`` per chunk)
to keep the working set to a few hundred MB; ``trials_per_chunk`` computes a safe chunk size.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy.signal import lfilter

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.simbase import (
    HIGH_NOMINAL_MBKG,
    ModelParameterError,
    check_positive,
    check_target,
    impedance_gain_at_fn,
    ramp_envelope,
    stream_rng,
    system_label,
    target_hz,
)
from motorlab.errors import DeviceError

#: |F/X1| at fn of the source's high nominal catch system (about 64.4 N/m): the tau law's
#: reference, so tau_ref_per_s is the rate on the high nominal.
HIGH_NOMINAL_IMPEDANCE_GAIN_N_M = impedance_gain_at_fn(*HIGH_NOMINAL_MBKG)

#: Columns of a study's truth.csv, in order (what ``TrialTruth.as_row`` returns).
TRUTH_COLUMNS = ("participant", "seating", "run", "system", "l0_hz", "linf_hz", "tau_per_s")

#: Bytes one synthesis holds per trial-sample (about twelve float64 temporaries).
_BYTES_PER_TRIAL_SAMPLE = 12 * 8


def _as_pairs(name: str, value: Any) -> tuple[tuple[str, float], ...]:
    if value is None:
        return ()
    items = value.items() if isinstance(value, Mapping) else value
    pairs = []
    for item in items:
        try:
            label, number = item
            number = float(number)
        except (TypeError, ValueError):
            raise ModelParameterError(
                f"{name}: expected a mapping of system label -> number, found {value!r}"
            ) from None
        check_positive(f"{name}[{label!r}]", number)
        pairs.append((str(label), number))
    return tuple(sorted(pairs))


@dataclass(frozen=True)
class PhenomenologicalParams:
    """Parameters of the phenomenological participant (population means and spreads).

    Relative quantities are fractions of the frequency they bias (0.02 = 2 %); ``*_sd_*`` on tau
    and on the amplitude are on the natural-log scale.  Where the defaults come from is in
    docs/participants.md; in short: L0 within the 4 % JND of the trained system's fn (the source
    reports every L0 within it); Linf near the catch system's fd (the source's reference for the
    steady-state error), mostly within the JND; tau of a few per second (the range where docs/task.md §5
    notes the spectrogram's bias, 4/s read as about 2.7/s), falling with the impedance gain at fn
    (the source's seatings 1 and 5; flat for seating 6, whose impedance is equal by design);
    jitter of half the 4 % JND; a hand amplitude of a few cm.

    Attributes
    ----------
    amplitude_m : float
        Median hand amplitude (0.04 m).
    amplitude_sd_between : float
        Between-participant spread of the amplitude, log scale (0.25).
    amplitude_noise_cv : float
        Stationary relative sd of the slow within-trial amplitude variation (0.08).
    amplitude_noise_corr_s : float
        Its correlation time (2.0 s).
    ramp_s : float
        Duration of the amplitude ramp-in from rest (0.75 s).
    frequency_jitter_cv : float
        Stationary relative sd of the Ornstein-Uhlenbeck jitter on the instantaneous frequency
        (0.02, half the 4 % JND).
    frequency_jitter_corr_s : float
        Its correlation time (0.5 s, about half a cycle).
    noise_knot_s : float
        Spacing of the knots the noise processes live on (0.1 s); must resolve both correlation
        times.  The realised signal does not depend on the sampling rate.
    l0_target, linf_target : str
        The frequency of the start and of the catch system that L0 and Linf centre on: ``fn``,
        ``fd``, ``position_peak`` or ``impedance_peak`` (defaults ``fn`` and ``fd``).  Learning
        and wash-out trials centre on ``l0_target`` of their system.
    l0_bias_mean, l0_bias_sd_between, l0_sd_trial : float
        Relative bias of L0: population mean (0), between-participant sd (0.015), trial sd
        (0.01).
    linf_bias_mean, linf_bias_sd_between, linf_bias_sd_system, linf_sd_trial : float
        Relative bias of Linf: population mean (0), between-participant sd (0.02),
        participant x system sd (0.01), trial sd (0.015).
    linf_hz_by_label : mapping of str to float
        Explicit population mean of Linf (Hz) for catch systems by label; overrides
        ``linf_target`` for those labels (an effect on Linf, e.g. a high-damping overshoot).
    tau_ref_per_s : float
        Median tau on a system whose impedance gain at fn is ``tau_ref_gain_n_m`` (2.0 /s).
    tau_ref_gain_n_m : float
        Reference |F/X1| at fn (default: the high nominal's, about 64.4 N/m).
    tau_alpha : float
        Exponent of the tau law, tau = tau_ref (gain / ref_gain) ** -alpha (0.5; 0 gives no
        effect of the system on tau).
    tau_by_label : mapping of str to float
        Explicit median tau (1/s) for catch systems by label; overrides the law for those labels.
    tau_sd_between, tau_sd_system, tau_sd_trial : float
        Spread of log tau: between participants (0.3), participant x system (0.15), trial (0.3).
    learning_sd_initial, learning_sd_final : float
        Relative sd of a learning trial's frequency error on the first learning trial (0.12)
        and after long practice (0.025); wash-out trials use the final value.
    learning_trials_scale : float
        Learning trials over which the excess error falls by a factor e (8).
    """

    amplitude_m: float = 0.04
    amplitude_sd_between: float = 0.25
    amplitude_noise_cv: float = 0.08
    amplitude_noise_corr_s: float = 2.0
    ramp_s: float = 0.75
    frequency_jitter_cv: float = 0.02
    frequency_jitter_corr_s: float = 0.5
    noise_knot_s: float = 0.1
    l0_target: str = "fn"
    l0_bias_mean: float = 0.0
    l0_bias_sd_between: float = 0.015
    l0_sd_trial: float = 0.01
    linf_target: str = "fd"
    linf_bias_mean: float = 0.0
    linf_bias_sd_between: float = 0.02
    linf_bias_sd_system: float = 0.01
    linf_sd_trial: float = 0.015
    linf_hz_by_label: tuple[tuple[str, float], ...] = field(default=())
    tau_ref_per_s: float = 2.0
    tau_ref_gain_n_m: float = HIGH_NOMINAL_IMPEDANCE_GAIN_N_M
    tau_alpha: float = 0.5
    tau_by_label: tuple[tuple[str, float], ...] = field(default=())
    tau_sd_between: float = 0.3
    tau_sd_system: float = 0.15
    tau_sd_trial: float = 0.3
    learning_sd_initial: float = 0.12
    learning_sd_final: float = 0.025
    learning_trials_scale: float = 8.0

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "linf_hz_by_label", _as_pairs("linf_hz_by_label", self.linf_hz_by_label)
        )
        object.__setattr__(self, "tau_by_label", _as_pairs("tau_by_label", self.tau_by_label))
        check_target("l0_target", self.l0_target)
        check_target("linf_target", self.linf_target)
        for name in (
            "amplitude_m",
            "amplitude_noise_corr_s",
            "frequency_jitter_corr_s",
            "noise_knot_s",
            "tau_ref_per_s",
            "tau_ref_gain_n_m",
            "learning_trials_scale",
        ):
            check_positive(name, getattr(self, name))
        for item in fields(self):
            if (
                item.name.endswith(
                    ("_sd_between", "_sd_system", "_sd_trial", "_cv", "_sd_initial", "_sd_final")
                )
                or item.name == "ramp_s"
            ):
                check_positive(item.name, getattr(self, item.name), allow_zero=True)
        for name in ("l0_bias_mean", "linf_bias_mean", "tau_alpha"):
            if not math.isfinite(getattr(self, name)):
                raise ModelParameterError(
                    f"{name}: expected a finite number, found {getattr(self, name)!r}"
                )
        # Knots must resolve the faster noise process, or the OU recursion degenerates.
        fastest = min(self.frequency_jitter_corr_s, self.amplitude_noise_corr_s)
        if self.noise_knot_s > fastest:
            raise ModelParameterError(
                f"noise_knot_s: expected at most the shortest correlation time ({fastest:g} s), "
                f"found {self.noise_knot_s:g} s"
            )

    def without_noise(self) -> PhenomenologicalParams:
        """The same means with every random spread set to zero (the path itself, exactly)."""
        zero = {
            item.name: 0.0
            for item in fields(self)
            if item.name.endswith(
                ("_sd_between", "_sd_system", "_sd_trial", "_cv", "_sd_initial", "_sd_final")
            )
        }
        return replace(self, **zero)

    def tau_median_per_s(self, system: Any) -> float:
        """Population median of tau (1/s) on catch system ``system`` (label override, else law)."""
        label = system_label(system)
        explicit = dict(self.tau_by_label)
        if label in explicit:
            return explicit[label]
        gain = float(system.impedance_gain_at_fn)
        return self.tau_ref_per_s * (gain / self.tau_ref_gain_n_m) ** (-self.tau_alpha)

    def linf_mean_hz(self, system: Any) -> float:
        """Population centre of Linf (Hz) on ``system`` before the bias (label override, else target)."""
        explicit = dict(self.linf_hz_by_label)
        label = system_label(system)
        if label in explicit:
            return explicit[label]
        return target_hz(system, self.linf_target)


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
    t = np.arange(n_samples) / float(rate_hz)
    pos = t / dk
    i = np.minimum(pos.astype(np.int64), n_knots - 2)
    u = pos - i
    # Everything that depends on time alone is a 1-D vector over the samples, computed once; the
    # per-trial work is then a few gathers from the small knot arrays (np.take: a plain indexed
    # copy, much cheaper than fancy indexing) and fused multiply-adds into preallocated rows.
    i_hi = i + 1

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
    _add_weighted(cycles, jit_k, i, dk * (u - 0.5 * u * u), work)
    _add_weighted(cycles, jit_k, i_hi, (0.5 * dk) * u * u, work)
    phase = np.multiply(cycles, 2.0 * np.pi, out=cycles)
    sin_p = np.sin(phase, out=work)

    # Amplitude: amp x ramp x (1 + noise), the noise a C1 smoothstep between knots.
    smooth = u * u * (3.0 - 2.0 * u)
    env, denv = ramp_envelope(t, ramp_s)
    amp = flat.amplitude_m[:, None]
    amp_k = amp * noise.amplitude
    x1 = np.multiply.outer(flat.amplitude_m, env)
    scratch = np.empty_like(x1) if velocity else phase  # the phase is needed again only for v1
    _add_weighted(x1, amp_k, i, env * (1.0 - smooth), scratch)
    _add_weighted(x1, amp_k, i_hi, env * smooth, scratch)
    if not velocity:
        x1 *= sin_p
        return t, x1, None
    # v1 = d/dt [A env rel sin(phase)], rel = 1 + a_i (1 - S(u)) + a_(i+1) S(u).
    a_lo = np.take(noise.amplitude, i, axis=1)
    a_step = np.take(noise.amplitude, i_hi, axis=1) - a_lo
    rel = 1.0 + a_lo + a_step * smooth
    d_rel = a_step * (6.0 * u * (1.0 - u) / dk)
    j_lo = np.take(jit_k, i, axis=1)
    freq = (
        frequency_path_hz(t, l0, linf, tau, tc) + j_lo + (np.take(jit_k, i_hi, axis=1) - j_lo) * u
    )
    v1 = amp * (
        (denv * rel + env * d_rel) * sin_p + env * rel * (2.0 * np.pi) * freq * np.cos(phase)
    )
    x1 *= sin_p
    return t, x1, v1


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


# --------------------------------------------------------------------------------------------
# Device face


@dataclass(frozen=True)
class TrialTruth:
    """The true parameters of one simulated trial (a row of a study's truth.csv).

    For learning and wash-out trials ``l0_hz == linf_hz`` is the trial's frequency and
    ``tau_per_s`` is NaN; ``system`` is the catch system's label for catch trials.
    """

    participant: str
    seating: str
    run: int
    kind: str
    system: str
    l0_hz: float
    linf_hz: float
    tau_per_s: float

    def as_row(self) -> dict[str, Any]:
        """The truth.csv columns (``TRUTH_COLUMNS``) of this trial."""
        return {name: getattr(self, name) for name in TRUTH_COLUMNS}


class PhenomenologicalParticipant:
    """The phenomenological participant as a :class:`~motorlab.devices.base.Device` (open loop).

    Parameters
    ----------
    params : PhenomenologicalParams, optional
        Defaults to ``PhenomenologicalParams()``.
    participant : str
        The participant id; with ``seed`` it fixes the participant's random effects.
    seed : int
        The user's seed.

    Notes
    -----
    Random streams are keyed by (seed, participant, ...): the participant's effects by
    ("participant",), a participant x system effect by ("system", label), a trial by
    ("trial", seating, run, kind).  A trial is therefore the same whatever ran before it.  The
    learning curve counts the learning trials this object has started (over all seatings), so
    one object per participant carried across seatings models accumulating practice.
    """

    name = "sim:phenomenological"
    capabilities = Capabilities(
        realtime=False, simulated=True, has_truth=True, open_loop=True, has_practice=True
    )

    def __init__(
        self, params: PhenomenologicalParams | None = None, *, participant: str, seed: int = 0
    ) -> None:
        self.params = params if params is not None else PhenomenologicalParams()
        if not isinstance(self.params, PhenomenologicalParams):
            raise ModelParameterError(
                f"params: expected PhenomenologicalParams, found {type(self.params).__name__}"
            )
        self.participant = str(participant)
        self.seed = seed
        rng = stream_rng(seed, self.participant, "participant")
        self.effects = draw_participant_effects(self.params, rng, 1)
        self.learning_trials_done = 0
        self._system_effects: dict[str, SystemEffects] = {}
        self._info: TrialInfo | None = None
        self._truth: TrialTruth | None = None
        self._draws: tuple[TrialBatch, TrialNoise] | None = None
        self._x1: np.ndarray | None = None
        self._v1: np.ndarray | None = None
        self.last_force_n = (0.0, 0.0)
        self._closed = False

    # -- properties --------------------------------------------------------------------------

    @property
    def truth(self) -> TrialTruth | None:
        """Truth of the current (or last) trial; None before the first trial."""
        return self._truth

    @property
    def trial_draws(self) -> tuple[TrialBatch, TrialNoise] | None:
        """The current trial's draws (one-trial batch and its noise), for ``synthesise``."""
        return self._draws

    @property
    def trial_signal(self) -> tuple[np.ndarray, np.ndarray]:
        """The current trial's (x1_m, v1_m_s) arrays, one entry per tick."""
        if self._x1 is None:
            raise DeviceError("sim:phenomenological: no trial started; call start_trial first")
        return self._x1, self._v1

    def system_effects(self, system: Any) -> SystemEffects:
        """This participant's random effects on ``system`` (drawn once, keyed by its label)."""
        label = system_label(system)
        if label not in self._system_effects:
            rng = stream_rng(self.seed, self.participant, "system", label)
            self._system_effects[label] = draw_system_effects(self.params, rng, 1, 1)
        return self._system_effects[label]

    # -- Device ------------------------------------------------------------------------------

    def start_trial(self, info: TrialInfo) -> None:
        """Draw the trial and synthesise its whole hand trajectory at ``info.rate_hz``."""
        if self._closed:
            raise DeviceError("sim:phenomenological: start_trial after close")
        if str(info.participant) != self.participant:
            raise DeviceError(
                f"sim:phenomenological: built for participant {self.participant!r}, "
                f"asked to run {info.participant!r}"
            )
        if not info.systems:
            raise DeviceError(f"trial {info.run}: expected at least one system, found none")
        rng = stream_rng(self.seed, self.participant, "trial", info.seating, info.run, info.kind)
        catch = len(info.systems) >= 2 and info.switch_time_s is not None
        if catch:
            start, catch_system = info.systems[0], info.systems[1]
            batch = draw_catch_trials(
                self.params,
                self.effects,
                self.system_effects(catch_system),
                start,
                [catch_system],
                1,
                rng,
                switch_time_s=info.switch_time_s,
            )
            label = system_label(catch_system)
        else:
            system = info.systems[0]
            if info.kind == "learning":
                self.learning_trials_done += 1
                index = self.learning_trials_done
            else:
                index = np.inf  # wash-out: a practised trial
            batch = draw_learning_trials(self.params, self.effects, system, [index], rng)
            label = system_label(system)
        batch = batch.ravel()
        noise = draw_noise(self.params, rng, 1, info.duration_s)
        _, x1, v1 = synthesise(
            batch,
            noise,
            duration_s=info.duration_s,
            rate_hz=info.rate_hz,
            ramp_s=self.params.ramp_s,
        )
        self._info = info
        self._draws = (batch, noise)
        self._x1, self._v1 = x1[0], v1[0]
        self._truth = TrialTruth(
            participant=self.participant,
            seating=str(info.seating),
            run=int(info.run),
            kind=str(info.kind),
            system=label,
            l0_hz=float(batch.l0_hz[0]),
            linf_hz=float(batch.linf_hz[0]),
            tau_per_s=float(batch.tau_per_s[0]),
        )

    def read(self, t_s: float) -> HandState:
        """Hand state at the tick nearest ``t_s`` (the last tick past the trial's end)."""
        if self._x1 is None or self._info is None:
            raise DeviceError("sim:phenomenological: read before start_trial")
        n = min(max(round(float(t_s * self._info.rate_hz)), 0), self._x1.shape[0] - 1)
        return HandState(x_m=float(self._x1[n]), v_m_s=float(self._v1[n]))

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Take the commanded force; this model is open loop and does not react to it."""
        self.last_force_n = (float(force_x_n), float(force_y_n))

    def end_trial(self) -> None:
        """Finish the trial; its truth stays available until the next one starts."""
        self._x1 = self._v1 = None
        self._info = None

    def close(self) -> None:
        """Release the trial arrays; safe to call twice."""
        self.end_trial()
        self._closed = True
