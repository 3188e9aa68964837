"""The continuous-tracking protocol (``task: tracking``): its file model and its checks.

The target is a sum of sinusoids, one set of frequencies per axis.  Every frequency is a whole
multiple of the base frequency 1/T (T = ``target.period_s``, the analysed length), so every
component completes whole periods in the analysed part of a trial; no frequency may be a
harmonic of another (the multiples of both sets, pooled, divide none of each other), and in a
planar target the x and y sets interleave, so that each frequency identifies one column of the
2x2 gain matrix of its pair.  Amplitudes are given per frequency, or follow the rule that keeps
the target's speed bounded (amplitude inversely proportional to frequency, the sum of the
components' peak speeds equal to ``peak_speed_m_s``).  Phases are drawn from the seed, per
trial.  Each protocol phase (baseline, exposure, after-effect ...) has a plant from hand to
cursor: ``direct``, ``rotation``, ``mirror`` or ``system`` (the cursor is x2 of a
resonance-engine system on each axis, its force felt on a device with motors).

What a single field cannot say is checked by :func:`load_tracking_document`, which names the
line and the field path of the first problem in one line.
"""

from __future__ import annotations

import hashlib
import math
from typing import Annotated, Literal

from pydantic import Field

from motorlab.protocol.checks import check_rates_and_safety
from motorlab.protocol.document import ProtocolDocument
from motorlab.protocol.models import (
    Label,
    Pixels,
    PositiveFloat,
    Rates,
    Safety,
    TrialCount,
    TrialDuration,
    _Model,
)
from motorlab.tasks.tracking.validity import TrackingValidity

#: Most sinusoids on one axis (Yang et al. 2021 used 7 per axis; 64 is far past any study).
MAX_COMPONENTS = 64
#: Frames per cycle the display must show of the fastest component (a sinusoid drawn with
#: fewer than 8 frames a cycle is seen as jumps, not motion).
FRAMES_PER_CYCLE = 8
#: Most ticks in one trial (memory of one trial's samples: 2 million ticks is 200 MB).
MAX_TRIAL_TICKS = 2_000_000
#: Whole-multiple tolerance of a frequency times the period.
MULTIPLE_TOL = 1e-6

Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Frequency = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Amplitude = Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)]


class DirectPlant(_Model):
    kind: Literal["direct"]


class RotationPlant(_Model):
    kind: Literal["rotation"]
    angle_deg: Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)]


class MirrorPlant(_Model):
    kind: Literal["mirror"]
    #: Direction of the mirror's axis from the x axis (90: left and right swap).
    axis_deg: Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)] = 90.0


class SystemPlant(_Model):
    """The cursor is x2 of a resonance-engine system on each axis (``motorlab.engine``)."""

    kind: Literal["system"]
    m: PositiveFloat = Field(description="mass of block 2, kg")
    b: Annotated[float, Field(ge=0, allow_inf_nan=False)] = Field(description="damper, N s/m")
    k: PositiveFloat = Field(description="spring between hand and cursor, N/m")
    G: PositiveFloat = Field(default=1.0, description="input gain, dimensionless")


Plant = Annotated[DirectPlant | RotationPlant | MirrorPlant | SystemPlant, Field(discriminator="kind")]


class TrackingTarget(_Model):
    period_s: Annotated[float, Field(ge=1.0, le=120.0, allow_inf_nan=False)] = Field(
        description="T, the analysed length of one period; the base frequency is 1/T"
    )
    lead_in_s: Annotated[float, Field(ge=0.0, le=120.0, allow_inf_nan=False)] = Field(
        description="start of each trial that is not analysed (at least one period of the "
        "lowest frequency)"
    )
    x_frequencies_hz: tuple[Frequency, ...] = Field(min_length=1, max_length=MAX_COMPONENTS)
    y_frequencies_hz: tuple[Frequency, ...] = Field(default=(), max_length=MAX_COMPONENTS)
    x_amplitudes_m: tuple[Amplitude, ...] | None = Field(default=None, max_length=MAX_COMPONENTS)
    y_amplitudes_m: tuple[Amplitude, ...] | None = Field(default=None, max_length=MAX_COMPONENTS)
    peak_speed_m_s: Annotated[float, Field(gt=0, le=2.0, allow_inf_nan=False)] | None = Field(
        default=None,
        description="amplitudes inversely proportional to frequency, the components' peak "
        "speeds summing to this per axis (instead of x_amplitudes_m / y_amplitudes_m)",
    )


class TrackingDisplay(_Model):
    """What the participant sees: the target (a ring) and the cursor (a dot), at
    ``pixels_per_m``; the window's centre is the workspace's."""

    width_px: Pixels = 1280
    height_px: Pixels = 720
    pixels_per_m: PositiveFloat = 2500.0
    cursor_radius_m: Annotated[float, Field(gt=0, le=0.05, allow_inf_nan=False)] = 0.003
    target_radius_m: Annotated[float, Field(gt=0, le=0.05, allow_inf_nan=False)] = 0.008
    fullscreen: bool = False


class TrackingPhase(_Model):
    name: Label
    trials: TrialCount
    plant: Plant


class TrackingProtocolFile(_Model):
    """A continuous-tracking protocol file (format version 1, ``task: tracking``)."""

    format_version: Literal[1]
    task: Literal["tracking"]
    name: Label
    title: str = Field(default="", max_length=200)
    description: str = Field(default="", max_length=4000)
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    trial_s: TrialDuration = Field(
        description="length of one trial, s: the lead-in and whole periods of the target"
    )
    target: TrackingTarget
    phases: tuple[TrackingPhase, ...] = Field(min_length=1, max_length=20)
    rates: Rates = Rates()
    safety: Safety = Safety()
    display: TrackingDisplay = TrackingDisplay()
    validity: TrackingValidity = Field(
        default=TrackingValidity(),
        description="which trial statuses the analysis excludes, and their thresholds",
    )


class TrackingProtocol(TrackingProtocolFile):
    """A loaded tracking protocol."""

    sha256: str
    source_text: str = Field(default="", repr=False)

    @property
    def n_trials(self) -> int:
        return sum(p.trials for p in self.phases)

    @property
    def planar(self) -> bool:
        """Whether the target moves on both axes (a 2x2 gain matrix per frequency pair)."""
        return bool(self.target.y_frequencies_hz)

    @property
    def periods(self) -> int:
        """Whole periods of the target analysed in each trial."""
        return round((self.trial_s - self.target.lead_in_s) / self.target.period_s)

    @property
    def uses_force(self) -> bool:
        """Whether a phase renders a force (a ``system`` plant)."""
        return any(p.plant.kind == "system" for p in self.phases)


def _check_set(document, file, axis: str, display_limit_hz: float) -> list[int]:
    """The whole multiples of 1/T of one axis's frequencies (checked)."""
    key = f"{axis}_frequencies_hz"
    T = file.target.period_s
    multiples = []
    for i, f in enumerate(getattr(file.target, key)):
        where = ("target", key, i)
        if f > display_limit_hz:
            document.fail(
                where,
                f"expected at most {display_limit_hz:g} Hz (the display shows "
                f"{file.rates.display_hz:g} frames/s, {FRAMES_PER_CYCLE} a cycle at least), "
                f"found {f:g} Hz",
            )
        m = f * T
        if abs(m - round(m)) > MULTIPLE_TOL * max(1.0, m):
            document.fail(
                where,
                f"expected a whole multiple of the base frequency 1/period_s "
                f"({1 / T:g} Hz), found {f:g} Hz ({m:.4g} x {1 / T:g} Hz)",
            )
        if multiples and round(m) <= multiples[-1]:
            document.fail(where, f"expected the frequencies in increasing order, found {f:g} Hz "
                                 f"after {multiples[-1] / T:g} Hz")  # fmt: skip
        multiples.append(round(m))
    return multiples


def _check_collisions(document, sets: dict[str, list[int]], T: float) -> None:
    """No component equal to, or a harmonic of, another (either axis)."""
    pooled = sorted((m, axis, i) for axis, ms in sets.items() for i, m in enumerate(ms))
    for j, (m, axis, i) in enumerate(pooled):
        for lower, axis_l, i_l in pooled[:j]:
            if m % lower == 0:
                what = "the same frequency as" if m == lower else "a harmonic of"
                document.fail(
                    ("target", f"{axis}_frequencies_hz", i),
                    f"{m / T:g} Hz collides with target.{axis_l}_frequencies_hz[{i_l}] "
                    f"({lower / T:g} Hz): it is {what} it (choose multiples of 1/period_s "
                    "that divide none of the others, for example primes)",
                )


def _check_interleaved(document, xs: list[int], ys: list[int], T: float) -> None:
    if len(xs) != len(ys):
        document.fail(
            ("target", "y_frequencies_hz"),
            f"expected as many frequencies as target.x_frequencies_hz ({len(xs)}: each x "
            f"frequency pairs with a y one in a gain matrix), found {len(ys)}",
        )
    order = sorted([(m, "x") for m in xs] + [(m, "y") for m in ys])
    for j in range(1, len(order)):
        if order[j][1] == order[j - 1][1]:
            axis = order[j][1]
            i = (xs if axis == "x" else ys).index(order[j][0])
            document.fail(
                ("target", f"{axis}_frequencies_hz", i),
                f"expected the x and y frequencies to interleave (each x frequency next to a "
                f"y one), found {order[j - 1][0] / T:g} Hz and {order[j][0] / T:g} Hz both "
                f"on {axis}",
            )


def _check_amplitudes(document, file) -> None:
    target = file.target
    given = [a for a in ("x_amplitudes_m", "y_amplitudes_m") if getattr(target, a) is not None]
    if target.peak_speed_m_s is not None and given:
        document.fail(("target", given[0]), "give amplitudes or peak_speed_m_s, not both")
    if target.peak_speed_m_s is None and not given:
        document.fail(("target",), "expected x_amplitudes_m (and y_amplitudes_m) or "
                                   "peak_speed_m_s")  # fmt: skip
    for axis in ("x", "y"):
        amps = getattr(target, f"{axis}_amplitudes_m")
        freqs = getattr(target, f"{axis}_frequencies_hz")
        if target.peak_speed_m_s is None and len(amps or ()) != len(freqs):
            document.fail(
                ("target", f"{axis}_amplitudes_m"),
                f"expected one amplitude per frequency ({len(freqs)}), found {len(amps or ())}",
            )


def target_amplitudes(file) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The amplitudes (m) of the x and y components, from the protocol or the speed rule."""
    target = file.target
    out = []
    for axis in ("x", "y"):
        freqs = getattr(target, f"{axis}_frequencies_hz")
        if target.peak_speed_m_s is None:
            out.append(tuple(getattr(target, f"{axis}_amplitudes_m") or ()))
        else:
            c = target.peak_speed_m_s / (2 * math.pi * max(len(freqs), 1))
            out.append(tuple(c / f for f in freqs))
    return out[0], out[1]


def load_tracking_document(document: ProtocolDocument) -> TrackingProtocol:
    """The tracking protocol of a parsed document: located one-line errors on any problem."""
    file = document.validate(TrackingProtocolFile)
    rates, target = file.rates, file.target
    check_rates_and_safety(rates, file.safety, lambda *p: p, document.context)
    display_limit = min(rates.display_hz / FRAMES_PER_CYCLE, rates.haptic_hz / 2)
    xs = _check_set(document, file, "x", display_limit)
    ys = _check_set(document, file, "y", display_limit)
    _check_collisions(document, {"x": xs, "y": ys}, target.period_s)
    if ys:
        _check_interleaved(document, xs, ys, target.period_s)
    lowest = min(xs + ys) / target.period_s
    if target.lead_in_s < 1 / lowest - 1e-9:
        document.fail(
            ("target", "lead_in_s"),
            f"expected at least one period of the lowest frequency ({lowest:g} Hz: "
            f"{1 / lowest:g} s), found {target.lead_in_s:g} s",
        )
    periods = (file.trial_s - target.lead_in_s) / target.period_s
    if periods < 1 - 1e-9 or abs(periods - round(periods)) > 1e-9:
        document.fail(
            ("trial_s",),
            f"expected lead_in_s plus a whole number (at least 1) of period_s "
            f"({target.lead_in_s:g} + n x {target.period_s:g} s), found {file.trial_s:g} s",
        )
    ticks = file.trial_s * rates.haptic_hz
    if ticks > MAX_TRIAL_TICKS:
        document.fail(("trial_s",), f"expected at most {MAX_TRIAL_TICKS} ticks a trial, found "
                                    f"{ticks:.0f} ({file.trial_s:g} s at {rates.haptic_hz:g} Hz)")  # fmt: skip
    tick_period = target.period_s * rates.haptic_hz
    if abs(tick_period - round(tick_period)) > 1e-6:
        document.fail(("target", "period_s"), f"expected a whole number of ticks at "
                                              f"{rates.haptic_hz:g} Hz, found {tick_period:g}")  # fmt: skip
    _check_amplitudes(document, file)
    x_amp, y_amp = target_amplitudes(file)
    reach = max(sum(x_amp), sum(y_amp))
    if reach > file.safety.workspace_limit_m:
        document.fail(
            ("target",),
            f"the target reaches {reach:g} m from the centre, beyond "
            f"safety.workspace_limit_m ({file.safety.workspace_limit_m:g} m)",
        )
    seen: dict[str, int] = {}
    for i, phase in enumerate(file.phases):
        if phase.name in seen:
            document.fail(("phases", i, "name"), f"duplicate phase name '{phase.name}'")
        seen[phase.name] = i
        if phase.plant.kind in ("rotation", "mirror") and not ys:
            document.fail(("phases", i, "plant", "kind"),
                          f"a {phase.plant.kind} needs a planar target (y_frequencies_hz)")  # fmt: skip
    return TrackingProtocol(
        **file.model_dump(),
        sha256=hashlib.sha256(document.raw_bytes).hexdigest(),
        source_text=document.text,
    )
