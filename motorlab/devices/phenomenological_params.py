"""The parameters of ``sim:phenomenological`` (population means and spreads) and their checks.

The participant model they parametrise is described in :mod:`.phenomenological`; where the
defaults come from is in docs/participants.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from motorlab.devices.simbase import (
    HIGH_NOMINAL_MBKG,
    ModelParameterError,
    check_positive,
    check_target,
    impedance_gain_at_fn,
    system_label,
    target_hz,
)

__all__ = ["HIGH_NOMINAL_IMPEDANCE_GAIN_N_M", "PhenomenologicalParams"]

#: |F/X1| at fn of the source's high nominal catch system (about 64.4 N/m): the tau law's
#: reference, so tau_ref_per_s is the rate on the high nominal.
HIGH_NOMINAL_IMPEDANCE_GAIN_N_M = impedance_gain_at_fn(*HIGH_NOMINAL_MBKG)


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
    still_catch_share : float
        Share of catch trials in which the hand barely moves (0: none): drawn per trial from
        its own stream, such a trial's hand moves :data:`STILL_SCALE` of its usual path (a
        fraction of a millimetre), the other trials are those of a study without them.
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
    still_catch_share: float = 0.0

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
        if not 0.0 <= self.still_catch_share <= 1.0:  # False for NaN too
            raise ModelParameterError(
                f"still_catch_share: expected a share from 0 to 1, found {self.still_catch_share!r}"
            )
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
