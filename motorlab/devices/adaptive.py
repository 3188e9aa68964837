"""``sim:adaptive``: a simulated participant that finds the resonance from the force it feels.

The hand is a phase oscillator, x1 = A(t) sin(phi), phi' = 2 pi f.  What the hand feels tells
it whether it is below or above resonance: on a mass-spring-damper driven by position the felt
force lags the hand by little well below resonance and by more and more above it (the phase of
F/X1, which equals the phase of X2/X1, falls monotonically from 0 towards -90 degrees).  The
model measures that lag with a lock-in (the force demodulated by its own sin phi and cos phi,
low-passed twice) and moves its frequency at a rate proportional to sin(lag - target):

    I = LP[F sin phi],   Q = LP[F cos phi],   theta = atan2(Q, I),   e = sin(theta - target)
    f_est' = Ki e,       f = (f_est + Kp e) (1 + motor noise)

This is the frequency-adaptation rule of adaptive frequency oscillators (Righetti, Buchli &
Ijspeert 2006, Physica D 216, "Dynamic Hebbian learning in adaptive frequency oscillators"):
averaged over a cycle, the Hebbian term is the sine of the phase difference between the input
and the oscillator, so the frequency settles where that phase difference equals the target.
In closed loop the input is the system's own response, so the oscillator settles where the
system responds with the target lag, i.e. at a resonance, as in Buchli, Iida & Ijspeert's
resonance tuning of legged robots (IROS 2006).  The sign is chosen for stability (the lag grows
with frequency).  The proportional term Kp e is a phase-lead added for loop damping: the
system's own response takes about 1 / (zeta wn) to reach its new phase (1.3 s for the least
damped catch system), and an integral rule alone rings there.  The lock-in makes the rule independent of the force's magnitude, as a person
who identifies a natural frequency whatever the gain (the source's seating 1) would be.

Which resonance.  The target lag defaults to the lag of the felt force at the natural frequency
of the trained low nominal system, atan(2 zeta) - 90 deg = -69.2 deg: the relation a person who
has learned to excite that system at fn experiences.  The model therefore settles at fn of the
trained system exactly (up to its noise and its participant offset), and on another system at
the frequency where the force has that same lag: within about 1 % of fn for systems damped like
the nominal, above fn (and further above fd) for heavily damped ones.

Between trials the model keeps what it learned, as a person would: each trial starts near its
remembered frequency; learning and wash-out trials update the memory to where the trial ended;
a catch trial updates it to where the trial stood at the switch (the nominal part) plus
``catch_retention`` of what it adapted after the switch.  ``reset_memory`` forgets.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from motorlab.devices.base import Capabilities, HandState, TrialInfo
from motorlab.devices.simbase import (
    LOW_NOMINAL_MBKG,
    ModelParameterError,
    check_positive,
    force_phase_at_fn_rad,
    ramp_envelope,
    stream_rng,
)
from motorlab.errors import DeviceError

#: Lag of the felt force behind the hand at fn of the low nominal (deg): about -69.2.
LOW_NOMINAL_FORCE_PHASE_DEG = math.degrees(force_phase_at_fn_rad(*LOW_NOMINAL_MBKG[:3]))

#: The frequency estimate is kept inside this band (Hz): well beyond any task system, and it
#: stops a pathological input (no force at all, a broken link) from running it off.
FREQUENCY_BAND_HZ = (0.2, 5.0)


@dataclass(frozen=True)
class AdaptiveParams:
    """Parameters of the adaptive-frequency-oscillator participant.

    Attributes
    ----------
    amplitude_m : float
        Median hand amplitude (0.04 m, a few cm as in the phenomenological model).
    ramp_s : float
        Amplitude ramp-in from rest at the start of every trial (1.0 s).
    settle_s : float
        After the ramp the frequency rule fades in over this time (1.0 s), while the lock-in
        fills: a person first gets the block moving, then judges it.
    initial_frequency_hz : float
        The naive participant's first guess (0.8 Hz, about 20 % below the low nominal's fn).
    learning_gain_hz_per_s : float
        Ki, the integral gain of the frequency rule: the largest rate of change of the frequency
        estimate (0.15 Hz/s).
    proportional_gain_hz : float
        Kp, the immediate frequency correction per unit of sin(lag - target) (0.15 Hz).  With
        the lock-in's time constant, Ki and Kp were chosen from the linearised loop (integrator,
        the system's phase lag 1 / (zeta wn), two lock-in stages; python-control margins) for a
        phase margin of about 45 deg or more over the source's systems (zeta 0.084 - 0.363).
    phase_target_deg : float or None
        Target lag of the felt force behind the hand (deg); None: the low nominal's lag at fn
        (``LOW_NOMINAL_FORCE_PHASE_DEG``, -69.2 deg).
    lockin_corr_s : float
        Time constant of each of the lock-in's two low-pass stages (0.25 s; together they leave
        about 9 % ripple at twice 1 Hz, about 1 % in frequency).
    frequency_noise_cv : float
        Relative sd of the Ornstein-Uhlenbeck motor noise on the excitation frequency (0.01).
    frequency_noise_corr_s : float
        Its correlation time (0.5 s).
    amplitude_noise_cv : float
        Relative sd of the slow amplitude variation (0.05); correlation ``amplitude_noise_corr_s``
        (2.0 s).
    trial_start_sd : float
        Relative sd of where a trial starts around the remembered frequency (0.01).
    amplitude_sd_between, gain_sd_between : float
        Between-participant spread of the amplitude and of both gains (one common factor), log
        scale (0.2, 0.3).
    initial_frequency_sd_between : float
        Relative between-participant spread of the first guess (0.1).
    phase_target_sd_between_deg : float
        Between-participant spread of the target lag (3 deg, about 1 % in frequency on the
        nominal).
    carry_over : bool
        Keep the learned frequency across trials (True); False starts every trial from the
        participant's first guess.
    catch_retention : float
        Fraction of the after-switch adaptation of a catch trial kept in memory (0: an
        over-trained participant returns to the nominal).
    """

    amplitude_m: float = 0.04
    ramp_s: float = 1.0
    settle_s: float = 1.0
    initial_frequency_hz: float = 0.8
    learning_gain_hz_per_s: float = 0.15
    proportional_gain_hz: float = 0.15
    phase_target_deg: float | None = None
    lockin_corr_s: float = 0.25
    frequency_noise_cv: float = 0.01
    frequency_noise_corr_s: float = 0.5
    amplitude_noise_cv: float = 0.05
    amplitude_noise_corr_s: float = 2.0
    trial_start_sd: float = 0.01
    amplitude_sd_between: float = 0.2
    gain_sd_between: float = 0.3
    initial_frequency_sd_between: float = 0.1
    phase_target_sd_between_deg: float = 3.0
    carry_over: bool = True
    catch_retention: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "amplitude_m",
            "initial_frequency_hz",
            "learning_gain_hz_per_s",
            "lockin_corr_s",
            "frequency_noise_corr_s",
            "amplitude_noise_corr_s",
        ):
            check_positive(name, getattr(self, name))
        for name in (
            "ramp_s",
            "settle_s",
            "proportional_gain_hz",
            "frequency_noise_cv",
            "amplitude_noise_cv",
            "trial_start_sd",
            "amplitude_sd_between",
            "gain_sd_between",
            "initial_frequency_sd_between",
            "phase_target_sd_between_deg",
        ):
            check_positive(name, getattr(self, name), allow_zero=True)
        lo, hi = FREQUENCY_BAND_HZ
        if not lo < self.initial_frequency_hz < hi:
            raise ModelParameterError(
                f"initial_frequency_hz: expected a value in ({lo}, {hi}) Hz, "
                f"found {self.initial_frequency_hz!r}"
            )
        target = self.target_deg
        if not (math.isfinite(target) and -180.0 < target < 0.0):
            raise ModelParameterError(
                f"phase_target_deg: expected a lag in (-180, 0) deg, found {target!r}"
            )
        if not 0.0 <= self.catch_retention <= 1.0:
            raise ModelParameterError(
                f"catch_retention: expected a fraction in [0, 1], found {self.catch_retention!r}"
            )

    @property
    def target_deg(self) -> float:
        """The population target lag (deg)."""
        if self.phase_target_deg is None:
            return LOW_NOMINAL_FORCE_PHASE_DEG
        return float(self.phase_target_deg)


@dataclass(frozen=True)
class AdaptiveTraits:
    """One simulated participant's own values, drawn once from the population."""

    amplitude_m: float
    gain_scale: float
    initial_frequency_hz: float
    phase_target_rad: float


def draw_traits(params: AdaptiveParams, rng: np.random.Generator) -> AdaptiveTraits:
    """Draw a participant's amplitude, gain, first guess and target lag."""
    z = rng.standard_normal(4)
    lo, hi = FREQUENCY_BAND_HZ
    first = params.initial_frequency_hz * (1.0 + params.initial_frequency_sd_between * z[2])
    target = params.target_deg + params.phase_target_sd_between_deg * z[3]
    return AdaptiveTraits(
        amplitude_m=params.amplitude_m * math.exp(params.amplitude_sd_between * z[0]),
        gain_scale=math.exp(params.gain_sd_between * z[1]),
        initial_frequency_hz=min(max(first, lo), hi),
        phase_target_rad=math.radians(min(max(target, -179.0), -1.0)),
    )


class _OU:
    """Exact per-tick Ornstein-Uhlenbeck process (stationary start) on a fixed tick."""

    def __init__(self, rng: np.random.Generator, sd: float, corr_s: float, dt_s: float) -> None:
        self._rng = rng
        self._a = math.exp(-dt_s / corr_s)
        self._kick = sd * math.sqrt(1.0 - self._a * self._a)
        self.value = sd * float(rng.standard_normal())

    def step(self) -> float:
        self.value = self._a * self.value + self._kick * float(self._rng.standard_normal())
        return self.value


class _SmoothNoise:
    """An OU process passed through a first-order low pass of the same time constant.

    Unlike the OU process itself it is differentiable, with the exact derivative
    (drive - value) / corr_s, so the hand velocity can include the amplitude's change.  The
    drive's sd is scaled by sqrt(2) so that the output has stationary sd ``sd``.
    """

    def __init__(self, rng: np.random.Generator, sd: float, corr_s: float, dt_s: float) -> None:
        self._drive = _OU(rng, sd * math.sqrt(2.0), corr_s, dt_s)
        self._corr_s = corr_s
        self._b = -math.expm1(-dt_s / corr_s)
        self.value = sd * float(rng.standard_normal())

    @property
    def rate(self) -> float:
        return (self._drive.value - self.value) / self._corr_s

    def step(self) -> float:
        self.value += self._b * (self._drive.value - self.value)
        self._drive.step()
        return self.value


class AdaptiveParticipant:
    """The adaptive-frequency-oscillator participant as a :class:`~motorlab.devices.base.Device`.

    Parameters
    ----------
    params : AdaptiveParams, optional
        Defaults to ``AdaptiveParams()``.
    participant : str
        The participant id; with ``seed`` it fixes the participant's traits and noise.
    seed : int
        The user's seed.

    Notes
    -----
    The loop is per tick: ``read(t_n)`` advances the oscillator to t_n with the frequency it
    holds and returns (x1, x1'); ``write(F_n)`` feeds the force of that tick to the lock-in and
    updates the frequency.  Without ``write`` calls the model keeps its frequency (open loop).
    Noise streams are keyed by (seed, participant, "trial", seating, run, kind).
    """

    name = "sim:adaptive"
    capabilities = Capabilities(
        realtime=False, simulated=True, has_motors=True, reports_frequency=True
    )

    def __init__(
        self, params: AdaptiveParams | None = None, *, participant: str, seed: int = 0
    ) -> None:
        self.params = params if params is not None else AdaptiveParams()
        if not isinstance(self.params, AdaptiveParams):
            raise ModelParameterError(
                f"params: expected AdaptiveParams, found {type(self.params).__name__}"
            )
        self.participant = str(participant)
        self.seed = seed
        self.traits = draw_traits(self.params, stream_rng(seed, self.participant, "participant"))
        self.memory_hz = self.traits.initial_frequency_hz
        self._info: TrialInfo | None = None
        self._closed = False
        self._estimate_hz = self.memory_hz
        self._correction_hz = 0.0
        self._freq_hz = self.memory_hz
        self._switch_estimate_hz: float | None = None

    # -- what the operator display and tests may look at -------------------------------------

    @property
    def frequency_hz(self) -> float:
        """The current excitation frequency (Hz): the estimate with the motor noise on it."""
        return self._freq_hz

    @property
    def estimate_hz(self) -> float:
        """The current frequency estimate (Hz), before motor noise."""
        return self._estimate_hz

    @property
    def phase_lag_deg(self) -> float:
        """The lock-in's current estimate of the felt force's lag behind the hand (deg)."""
        return math.degrees(math.atan2(self._q2, self._i2)) if self._info else float("nan")

    def reset_memory(self) -> None:
        """Forget what was learned: the next trial starts from the participant's first guess."""
        self.memory_hz = self.traits.initial_frequency_hz

    # -- Device ------------------------------------------------------------------------------

    def start_trial(self, info: TrialInfo) -> None:
        """Start at rest at the centre, with the frequency remembered from earlier trials."""
        if self._closed:
            raise DeviceError("sim:adaptive: start_trial after close")
        if str(info.participant) != self.participant:
            raise DeviceError(
                f"sim:adaptive: built for participant {self.participant!r}, "
                f"asked to run {info.participant!r}"
            )
        check_positive("rate_hz", float(info.rate_hz))
        p = self.params
        rng = stream_rng(self.seed, self.participant, "trial", info.seating, info.run, info.kind)
        dt = 1.0 / float(info.rate_hz)
        self._dt = dt
        self._freq_noise = _OU(rng, p.frequency_noise_cv, p.frequency_noise_corr_s, dt)
        self._amp_noise = _SmoothNoise(rng, p.amplitude_noise_cv, p.amplitude_noise_corr_s, dt)
        start = self.memory_hz if p.carry_over else self.traits.initial_frequency_hz
        start *= 1.0 + p.trial_start_sd * float(rng.standard_normal())
        lo, hi = FREQUENCY_BAND_HZ
        self._estimate_hz = min(max(start, lo), hi)
        self._correction_hz = 0.0
        self._freq_hz = self._estimate_hz * (1.0 + self._freq_noise.value)
        self._phase = 0.0
        self._n = 0
        self._i1 = self._q1 = self._i2 = self._q2 = 0.0
        self._alpha = dt / (p.lockin_corr_s + dt)  # backward-Euler low pass: stable at any rate
        self._switch_n = (
            None
            if info.switch_time_s is None or len(info.systems) < 2
            else round(float(info.switch_time_s * info.rate_hz))
        )
        self._switch_estimate_hz = None
        self._info = info

    def _amplitude(self, n: int) -> tuple[float, float]:
        env, denv = ramp_envelope(n * self._dt, self.params.ramp_s)
        rel = 1.0 + self._amp_noise.value
        d_rel = self._amp_noise.rate
        amp = self.traits.amplitude_m
        return amp * rel * float(env), amp * (rel * float(denv) + d_rel * float(env))

    def read(self, t_s: float) -> HandState:
        """Advance the oscillator to the tick of ``t_s`` and return the hand state there."""
        if self._info is None:
            raise DeviceError("sim:adaptive: read before start_trial")
        target = max(round(float(t_s / self._dt)), 0)
        while self._n < target:
            # Trapezoidal phase with the frequency held before and after the tick, so that
            # x1' below is the derivative of the piecewise-quadratic phase at the tick.
            before = self._freq_hz
            excitation = self._estimate_hz + self._correction_hz
            self._freq_hz = excitation * (1.0 + self._freq_noise.step())
            self._amp_noise.step()
            self._phase += math.pi * self._dt * (before + self._freq_hz)
            self._n += 1
            if self._n == self._switch_n:
                self._switch_estimate_hz = self._estimate_hz
        amp, damp = self._amplitude(self._n)
        s, c = math.sin(self._phase), math.cos(self._phase)
        return HandState(x_m=amp * s, v_m_s=damp * s + amp * 2.0 * math.pi * self._freq_hz * c)

    def write(self, force_x_n: float, force_y_n: float = 0.0) -> None:
        """Feel the force of the current tick: update the lock-in and the frequency estimate."""
        if self._info is None:
            return
        p, a = self.params, self._alpha
        force = float(force_x_n)
        if not math.isfinite(force):
            return
        s, c = math.sin(self._phase), math.cos(self._phase)
        self._i1 += a * (force * s - self._i1)
        self._q1 += a * (force * c - self._q1)
        self._i2 += a * (self._i1 - self._i2)
        self._q2 += a * (self._q1 - self._q2)
        if self._i2 == 0.0 and self._q2 == 0.0:
            return
        t = self._n * self._dt
        gate, _ = ramp_envelope(t - p.ramp_s, p.settle_s) if p.settle_s > 0 else (1.0, 0.0)
        lag = math.atan2(self._q2, self._i2)
        error = float(gate) * self.traits.gain_scale * math.sin(lag - self.traits.phase_target_rad)
        lo, hi = FREQUENCY_BAND_HZ
        estimate = self._estimate_hz + p.learning_gain_hz_per_s * error * self._dt
        self._estimate_hz = min(max(estimate, lo), hi)
        self._correction_hz = p.proportional_gain_hz * error

    def end_trial(self) -> None:
        """Remember what the trial taught (see the module notes)."""
        info = self._info
        if info is None:
            return
        if info.switch_time_s is not None and len(info.systems) >= 2:
            at_switch = self._switch_estimate_hz
            if at_switch is None:  # trial ended before the switch
                at_switch = self._estimate_hz
            adapted = self._estimate_hz - at_switch
            self.memory_hz = at_switch + self.params.catch_retention * adapted
        else:
            self.memory_hz = self._estimate_hz
        self._info = None

    def close(self) -> None:
        """Nothing to release; safe to call twice."""
        self._info = None
        self._closed = True


def closed_loop(
    device: AdaptiveParticipant, info: TrialInfo, simulator: Any
) -> dict[str, np.ndarray]:
    """Run one trial of ``device`` against an engine ``Simulator`` (test and demo helper).

    The simulator is reset to rest and set to ``info.systems[0]``; at the switch sample it is
    set to ``info.systems[1]``.  The loop is the session's: read, step, write.

    Returns
    -------
    dict
        Arrays per tick: ``t_s``, ``x1_m``, ``v1_m_s``, ``force_n``, ``frequency_hz`` (the
        model's excitation frequency), ``estimate_hz``.
    """
    rate = float(info.rate_hz)
    n_samples = round(float(info.duration_s * rate)) + 1
    switch_n = None if info.switch_time_s is None else round(float(info.switch_time_s * rate))
    out = {
        k: np.empty(n_samples)
        for k in ("t_s", "x1_m", "v1_m_s", "force_n", "frequency_hz", "estimate_hz")
    }
    simulator.set_system(info.systems[0])
    simulator.reset()
    device.start_trial(info)
    for n in range(n_samples):
        t = n / rate
        if switch_n is not None and n == switch_n and len(info.systems) > 1:
            simulator.set_system(info.systems[1])
        hand = device.read(t)
        if n == 0:
            force = 0.0  # sample 0 is the rest state
        else:
            _, _, _, force = simulator.step(hand.x_m, hand.v_m_s)
        device.write(force)
        out["t_s"][n] = t
        out["x1_m"][n] = hand.x_m
        out["v1_m_s"][n] = hand.v_m_s
        out["force_n"][n] = force
        out["frequency_hz"][n] = device.frequency_hz
        out["estimate_hz"][n] = device.estimate_hz
    device.end_trial()
    return out
