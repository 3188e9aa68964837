"""What a simulated seating is: the effect between its levels and its design.

:func:`seating_design` builds a :class:`SeatingDesign` from a protocol's seating, with the
participant parameters carrying the :class:`Effect`; :mod:`.power_simulation` simulates
it and :mod:`.power` tabulates the power.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from itertools import combinations
from typing import Any

import numpy as np

from motorlab.analysis.settings import SeatingSettings, seating_settings
from motorlab.devices.phenomenological import PhenomenologicalParams
from motorlab.errors import UsageError, did_you_mean
from motorlab.limits import MAX_PARTICIPANTS

__all__ = [
    "ANALYSIS_RATE_HZ",
    "CORRECTIONS",
    "ESTIMATORS",
    "METRICS",
    "Effect",
    "SeatingDesign",
    "apply_effect",
    "check_choice",
    "parse_effect",
    "parse_participants",
    "seating_design",
]

METRICS = ("tau", "linf")
ESTIMATORS = ("hilbert", "spectrogram")
CORRECTIONS = ("none", "gg")

#: The analysis rate (docs/task.md §5: every catch trial is decimated to 50 Hz).
ANALYSIS_RATE_HZ = 50.0


@dataclass(frozen=True)
class Effect:
    """What differs between the levels of a seating.

    ``kind`` is ``"model"`` (the participant model's defaults: tau falling with the impedance
    gain at fn with exponent 0.5, Linf at each catch system's fd), ``"none"`` (every level has
    the same tau and the same Linf), ``"law"`` (tau proportional to impedance_gain_at_fn **
    -``alpha``) or ``"means"`` (population means of the metric per level, by system name; levels
    not named keep the model's value).
    """

    kind: str = "model"
    alpha: float | None = None
    means: tuple[tuple[str, float], ...] = ()

    def __str__(self) -> str:
        if self.kind == "law":
            return f"law:{self.alpha:g}"
        if self.kind == "means":
            return "means:" + ",".join(f"{k}={v:g}" for k, v in self.means)
        return self.kind


def parse_effect(text: str | None) -> Effect:
    """Parse an effect: ``none``, ``model``, ``law:ALPHA`` or ``means:NAME=V,NAME=V,...``.

    Raises
    ------
    UsageError
        Anything else, with what was expected.
    """
    if text is None or text.strip() in ("", "model"):
        return Effect()
    raw = text.strip()
    if raw == "none":
        return Effect("none")
    kind, sep, rest = raw.partition(":")
    if kind == "law" and sep:
        try:
            alpha = float(rest)
        except ValueError:
            alpha = math.nan
        if not math.isfinite(alpha):
            raise UsageError(f"effect law:ALPHA: expected a finite number, found {rest!r}")
        return Effect("law", alpha=alpha)
    if kind == "means" and sep:
        pairs = []
        for item in rest.split(","):
            name, eq, value = item.partition("=")
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if not eq or not name.strip() or not (math.isfinite(number) and number > 0):
                raise UsageError(
                    f"effect means: expected NAME=VALUE pairs with positive values, found {item!r}"
                )
            pairs.append((name.strip(), number))
        return Effect("means", means=tuple(pairs))
    raise UsageError(
        f"effect: expected 'none', 'model', 'law:ALPHA' or 'means:NAME=V,...', found {text!r}"
        + did_you_mean(kind, ("none", "model", "law", "means"))
    )


def parse_participants(text: str) -> list[int]:
    """Parse participant counts: ``N``, ``A:B`` (inclusive), ``A:B:STEP`` or ``N,M,...``.

    Every count is at most :data:`motorlab.limits.MAX_PARTICIPANTS`, checked before a range
    is built (``1:1000000000000`` is refused, not expanded).
    """
    raw = str(text).strip()
    try:
        if re.fullmatch(r"[0-9]+(,[0-9]+)*", raw):
            values = {int(v) for v in raw.split(",")}
            first, last, step = min(values), max(values), None
        elif re.fullmatch(r"[0-9]+:[0-9]+(:[0-9]+)?", raw):
            parts = [int(v) for v in raw.split(":")]
            (first, last), step = parts[:2], parts[2] if len(parts) == 3 else 1
            if step < 1 or last < first:
                raise ValueError
        else:
            raise ValueError
    except ValueError:
        raise UsageError(
            f"participants: expected a count, A:B, A:B:STEP or a comma list, found "
            f"{_shortened(str(text))!r}"
        ) from None
    if last > MAX_PARTICIPANTS:
        raise UsageError(
            f"participants: at most {MAX_PARTICIPANTS} participants in a study "
            f"(motorlab.limits.MAX_PARTICIPANTS), found {_shortened(str(last))}"
        )
    if first < 2:
        raise UsageError(f"participants: the ANOVA needs at least 2 participants, found {first}")
    return sorted(values) if step is None else list(range(first, last + 1, step))


def _shortened(text: str, keep: int = 40) -> str:
    return text if len(text) <= keep else f"{text[:keep]}... ({len(text)} characters)"


# --------------------------------------------------------------------------------------------
# The design


@dataclass(frozen=True)
class SeatingDesign:
    """Everything one simulated seating needs (picklable, so it travels to workers).

    ``levels`` are the catch systems' names; ``systems`` the engine systems, relabelled with
    their names (so per-level model parameters are keyed by name); ``params`` already carry the
    effect; ``settings`` the protocol's numbers for the seating (catch time, L0 window, trial
    duration); ``n_repetitions`` the catch blocks (the protocol's unless changed on purpose).
    """

    seating: str
    levels: tuple[str, ...]
    systems: tuple[Any, ...]
    start_system: Any
    n_repetitions: int
    settings: SeatingSettings
    params: PhenomenologicalParams
    metric: str = "tau"
    estimator: str = "hilbert"
    alpha: float = 0.05
    correction: str = "none"
    effect: Effect = field(default_factory=Effect)
    rate_hz: float = ANALYSIS_RATE_HZ

    @property
    def duration_s(self) -> float:
        """Length of a catch trial, s (the protocol's)."""
        return self.settings.catch_duration_s

    @property
    def switch_time_s(self) -> float:
        """Time of the catch, s (the protocol's)."""
        return self.settings.switch_time_s

    @property
    def pairs(self) -> list[tuple[str, str]]:
        """Level pairs (a, b), a before b, as ``pairwise_ttests`` orders them."""
        return list(combinations(self.levels, 2))

    @property
    def pair_names(self) -> list[str]:
        """Column names of the pairwise comparisons, ``"a vs b"``."""
        return [f"{a} vs {b}" for a, b in self.pairs]

    @property
    def trials_per_participant(self) -> int:
        return len(self.levels) * self.n_repetitions


def check_choice(name: str, value: str, choices: Sequence[str]) -> None:
    if value not in choices:
        raise UsageError(
            f"{name}: expected one of {', '.join(choices)}, found {value!r}"
            + did_you_mean(value, choices)
        )


def apply_effect(
    params: PhenomenologicalParams,
    effect: Effect,
    levels: Sequence[str],
    systems: Sequence[Any],
    metric: str,
) -> PhenomenologicalParams:
    """The participant parameters with ``effect`` on the levels (systems labelled by name)."""
    if effect.kind == "model":
        return params
    if effect.kind == "none":
        # One common Linf (the mean of the model's per-level centres) and one common tau.
        common_linf = float(np.mean([params.linf_mean_hz(s) for s in systems]))
        return replace(
            params,
            tau_alpha=0.0,
            tau_by_label=(),
            linf_hz_by_label=tuple((name, common_linf) for name in levels),
        )
    if effect.kind == "law":
        if metric != "tau":
            raise UsageError(
                "effect law:ALPHA is a law for tau; for metric 'linf' give per-level means "
                "(means:NAME=HZ,...) or none"
            )
        return replace(params, tau_alpha=float(effect.alpha), tau_by_label=())
    if effect.kind == "means":
        unknown = [name for name, _ in effect.means if name not in levels]
        if unknown:
            raise UsageError(
                f"effect means: {unknown[0]!r} is not a level of this seating (levels: "
                f"{', '.join(levels)})" + did_you_mean(unknown[0], levels)
            )
        if metric == "tau":
            return replace(params, tau_by_label=effect.means)
        return replace(params, linf_hz_by_label=effect.means)
    raise UsageError(f"effect: unknown kind {effect.kind!r}")


def seating_design(
    protocol: Any,
    seating_id: str,
    *,
    metric: str = "tau",
    effect: Effect | str | None = None,
    params: PhenomenologicalParams | None = None,
    estimator: str = "hilbert",
    alpha: float = 0.05,
    correction: str = "none",
) -> SeatingDesign:
    """The simulation design of one seating of a protocol.

    Parameters
    ----------
    protocol : motorlab.protocol.Protocol
    seating_id : str
        The seating (its levels, repetitions ``catch.blocks``, trial duration and catch time).
    metric : {"tau", "linf"}
        The dependent variable of the tests: tau_per_s (1/s) or linf_hz (Hz).
    effect : Effect or str, optional
        See :func:`parse_effect`; default the model's own effect.
    params : PhenomenologicalParams, optional
        Noise and population means (default ``PhenomenologicalParams()``; see docs/power.md).
    estimator : {"hilbert", "spectrogram"}
        The frequency tracker.
    alpha : float
        Significance level of every test (the pairwise ones after Bonferroni correction).
    correction : {"none", "gg"}
        Omnibus p uncorrected (the source's F(4, 24)) or Greenhouse-Geisser corrected.
    """
    check_choice("metric", metric, METRICS)
    check_choice("estimator", estimator, ESTIMATORS)
    check_choice("correction", correction, CORRECTIONS)
    if not (0.0 < float(alpha) < 1.0):
        raise UsageError(f"alpha: expected a level between 0 and 1, found {alpha!r}")
    if not isinstance(effect, Effect):
        effect = parse_effect(effect)
    settings = seating_settings(protocol, seating_id)
    levels = settings.levels
    systems = tuple(replace(protocol.system(name), label=name) for name in levels)
    start_name = settings.start_system
    start = replace(protocol.system(start_name), label=start_name)
    base = params if params is not None else PhenomenologicalParams()
    return SeatingDesign(
        seating=str(seating_id),
        levels=levels,
        systems=systems,
        start_system=start,
        n_repetitions=settings.catch_blocks,
        settings=settings,
        params=apply_effect(base, effect, levels, systems, metric),
        metric=metric,
        estimator=estimator,
        alpha=float(alpha),
        correction=correction,
        effect=effect,
    )
