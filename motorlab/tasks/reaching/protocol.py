"""Frozen, validated models of a planar reaching protocol (``task: reaching``).

Centre-out reaches to ``targets``, with the ``timing`` of one trial, run through an ordered
list of ``phases`` (baseline, exposure, counter-exposure, error clamp, washout), each with a
perturbation (none, a velocity-dependent curl field, a visuomotor rotation) and catch trials
(force channels, null trials, visual error clamps) at a probability or at fixed positions.

As in :mod:`motorlab.protocol.models`, types carry the bounds and the defaults, once.  What a
single field cannot say (a ``clamp`` catch trial in a curl phase, positions beyond a phase's
trials, ...) is checked by the loader, which names the line and the field path.  The rates and
safety sections are the resonance protocol's own models.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import Field

from motorlab import limits
from motorlab.protocol.models import (
    MAX_PIXELS,
    Label,
    PositiveFloat,
    Rates,
    Safety,
    TrialCount,
    _Model,
)
from motorlab.tasks.reaching.validity import ReachingValidity

#: Curl-field viscosities above this (N s/m) are refused; studies use 10-20 N s/m.
MAX_VISCOSITY_N_S_PER_M = 100.0
#: Channel walls stiffer than this (N/m) are refused; desktop devices render a few kN/m.
MAX_CHANNEL_STIFFNESS_N_PER_M = 20_000.0
#: Channel damping above this (N s/m) is refused.
MAX_CHANNEL_DAMPING_N_S_PER_M = 500.0
#: Distances and radii of a planar workspace, m.
MAX_REACH_M = 1.0

AngleDeg = Annotated[float, Field(ge=-360, le=360, allow_inf_nan=False)]
RotationDeg = Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)]
DirectionCount = Annotated[int, Field(ge=1, le=360, strict=True)]
Metres = Annotated[float, Field(gt=0, le=MAX_REACH_M, allow_inf_nan=False)]
Seconds = Annotated[float, Field(gt=0, le=limits.MAX_TRIAL_DURATION_S, allow_inf_nan=False)]
SecondsOrZero = Annotated[float, Field(ge=0, le=limits.MAX_TRIAL_DURATION_S, allow_inf_nan=False)]
Probability = Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)]
TrialPosition = Annotated[int, Field(ge=1, le=limits.MAX_TRIALS_PER_SESSION, strict=True)]
CurlViscosity = Annotated[float, Field(gt=0, le=MAX_VISCOSITY_N_S_PER_M, allow_inf_nan=False)]
MatrixEntry = Annotated[
    float, Field(ge=-MAX_VISCOSITY_N_S_PER_M, le=MAX_VISCOSITY_N_S_PER_M, allow_inf_nan=False)
]
Stiffness = Annotated[float, Field(gt=0, le=MAX_CHANNEL_STIFFNESS_N_PER_M, allow_inf_nan=False)]
Damping = Annotated[float, Field(ge=0, le=MAX_CHANNEL_DAMPING_N_S_PER_M, allow_inf_nan=False)]
Pixels = Annotated[int, Field(gt=0, le=MAX_PIXELS)]

PHASE_KINDS = ("baseline", "exposure", "counter_exposure", "error_clamp", "washout")
PERTURBATION_KINDS = ("none", "curl", "rotation")
CATCH_TYPES = ("channel", "null", "clamp")

#: Units of every number a reaching protocol holds, for tables (``protocol show``).
UNITS = {
    "directions_deg": "deg",
    "distance_m": "m",
    "start_radius_m": "m",
    "target_radius_m": "m",
    "hold_s": "s",
    "go_delay_s": "s",
    "max_movement_s": "s",
    "too_slow_s": "s",
    "too_fast_s": "s",
    "peak_speed_m_s": "m/s",
    "b_n_s_per_m": "N s/m",
    "B": "N s/m",
    "angle_deg": "deg",
    "stiffness_n_per_m": "N/m",
    "damping_n_s_per_m": "N s/m",
}


class Targets(_Model):
    """Centre-out targets: a start circle at the workspace centre, targets on a circle."""

    layout: Literal["centre_out"] = "centre_out"
    directions: (
        DirectionCount | Annotated[tuple[AngleDeg, ...], Field(min_length=1, max_length=360)]
    ) = Field(
        description="number of evenly spaced directions, or a list of angles in degrees "
        "(0 = +x, counter-clockwise positive)"
    )
    first_direction_deg: AngleDeg | None = Field(
        default=None, description="angle of the first of N evenly spaced directions (default 0)"
    )
    distance_m: Metres = Field(description="start-to-target distance, m")
    start_radius_m: Metres = Field(description="radius of the start circle, m")
    target_radius_m: Metres = Field(description="radius of a target circle, m")

    @property
    def angles_deg(self) -> tuple[float, ...]:
        """The target directions in degrees, in declared order (evenly spaced ones from 0)."""
        if isinstance(self.directions, int):
            first = self.first_direction_deg or 0.0
            n = self.directions
            return tuple(math.fmod(first + 360.0 * i / n, 360.0) for i in range(n))
        return tuple(float(a) for a in self.directions)


class Timing(_Model):
    """One trial: hold in the start circle, wait for the go cue, move, get speed feedback."""

    hold_s: SecondsOrZero = Field(default=0.5, description="hold in the start circle, s")
    go_delay_s: SecondsOrZero = Field(
        default=0.0, description="fixed delay from target onset to the go cue, s"
    )
    go_delay_range_s: tuple[SecondsOrZero, SecondsOrZero] | None = Field(
        default=None,
        description="[low, high]: a delay drawn uniformly per trial instead of go_delay_s, s",
    )
    max_movement_s: Seconds = Field(
        default=1.5, description="a movement longer than this ends the trial, s"
    )
    too_slow_s: Seconds | None = Field(
        default=None, description="movement time above which 'too slow' is shown, s"
    )
    too_fast_s: Seconds | None = Field(
        default=None, description="movement time below which 'too fast' is shown, s"
    )
    peak_speed_m_s: tuple[PositiveFloat, PositiveFloat] | None = Field(
        default=None,
        description="[low, high] peak-speed window instead of movement-time feedback, m/s",
    )

    @property
    def go_delay_bounds_s(self) -> tuple[float, float]:
        """(low, high) of the go-cue delay; equal for a fixed delay."""
        if self.go_delay_range_s is not None:
            return (self.go_delay_range_s[0], self.go_delay_range_s[1])
        return (self.go_delay_s, self.go_delay_s)


class Perturbation(_Model):
    """What a phase does to the hand or to the cursor.

    ``curl``: a velocity-dependent force F = B v, given as ``b_n_s_per_m`` with ``direction``
    (cw: B = b [[0, 1], [-1, 0]], the force turned 90 degrees clockwise from the velocity;
    ccw: its negative) or as a full 2x2 matrix ``B``.  ``rotation``: the cursor is the hand
    position rotated by ``angle_deg`` about the start (counter-clockwise positive).
    """

    kind: Literal["none", "curl", "rotation"] = "none"
    b_n_s_per_m: CurlViscosity | None = Field(default=None, description="curl viscosity, N s/m")
    direction: Literal["cw", "ccw"] | None = Field(default=None, description="curl direction")
    B: tuple[tuple[MatrixEntry, MatrixEntry], tuple[MatrixEntry, MatrixEntry]] | None = Field(
        default=None, description="full viscous matrix [[Bxx, Bxy], [Byx, Byy]], N s/m (F = B v)"
    )
    angle_deg: RotationDeg | None = Field(default=None, description="visuomotor rotation, deg")

    @property
    def matrix_n_s_per_m(self) -> tuple[tuple[float, float], tuple[float, float]] | None:
        """The curl field's B (N s/m), from ``B`` or from ``b_n_s_per_m`` and ``direction``."""
        if self.kind != "curl":
            return None
        if self.B is not None:
            return (tuple(self.B[0]), tuple(self.B[1]))  # type: ignore[return-value]
        b = float(self.b_n_s_per_m or 0.0)
        sign = 1.0 if self.direction == "cw" else -1.0
        return ((0.0, sign * b), (-sign * b, 0.0))

    @property
    def sense(self) -> int:
        """+1 clockwise, -1 counter-clockwise, 0 none: what a counter-exposure must reverse.

        A curl's sense is the sign of B's antisymmetric part (B_xy - B_yx); a rotation's the
        sign of -angle_deg (a positive angle turns the cursor counter-clockwise).
        """
        if self.kind == "curl":
            bxy_minus_byx = self.matrix_n_s_per_m[0][1] - self.matrix_n_s_per_m[1][0]  # type: ignore[index]
            return (bxy_minus_byx > 0) - (bxy_minus_byx < 0)
        if self.kind == "rotation":
            a = self.angle_deg or 0.0
            return (a < 0) - (a > 0)
        return 0


class CatchTrials(_Model):
    """Catch trials inside a phase, at a ``probability`` per trial or at fixed ``positions``.

    ``channel``: a stiff, damped wall holds the hand on the straight line to the target and
    measures the force the participant pushes with; ``null``: the phase's perturbation is off;
    ``clamp``: (rotation protocols) the cursor moves straight to the target whatever the hand
    does, so the visual error is zero.
    """

    type: Literal["channel", "null", "clamp"]
    probability: Probability | None = Field(
        default=None, description="chance that a trial of the phase is this catch trial"
    )
    positions: tuple[TrialPosition, ...] | None = Field(
        default=None, description="1-based trial numbers within the phase"
    )
    stiffness_n_per_m: Stiffness | None = Field(default=None, description="channel wall, N/m")
    damping_n_s_per_m: Damping | None = Field(default=None, description="channel wall, N s/m")


class Clamp(_Model):
    """What every trial of an ``error_clamp`` phase is: a force channel or a visual clamp."""

    type: Literal["channel", "clamp"]
    stiffness_n_per_m: Stiffness | None = Field(default=None, description="channel wall, N/m")
    damping_n_s_per_m: Damping | None = Field(default=None, description="channel wall, N s/m")


class Phase(_Model):
    """A run of consecutive trials with one perturbation and its catch trials."""

    name: Label
    kind: Literal["baseline", "exposure", "counter_exposure", "error_clamp", "washout"]
    trials: TrialCount
    perturbation: Perturbation = Perturbation()
    catch: tuple[CatchTrials, ...] = Field(default=(), max_length=8)
    clamp: Clamp | None = Field(
        default=None, description="error_clamp phases only: what every trial is"
    )


class ReachDisplay(_Model):
    """What the participant sees; targets and cursor are drawn at ``pixels_per_m``."""

    width_px: Pixels = 1280
    height_px: Pixels = 720
    pixels_per_m: PositiveFloat = 2500.0
    cursor_radius_m: Metres = Field(default=0.003, description="radius of the cursor, m")
    fullscreen: bool = False


class ReachingProtocolFile(_Model):
    """The reaching protocol file format (version 1, ``task: reaching``)."""

    format_version: Literal[1] = Field(description="protocol format version")
    task: Literal["reaching"] = Field(description="planar centre-out reaching")
    name: Label
    title: str = ""
    description: str = ""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    targets: Targets
    timing: Timing = Timing()
    rates: Rates = Rates()
    safety: Safety = Safety()
    display: ReachDisplay = ReachDisplay()
    phases: tuple[Phase, ...] = Field(min_length=1, max_length=100)
    validity: ReachingValidity = Field(
        default=ReachingValidity(),
        description="which trial statuses are left out of fits and learning curves, and the "
        "excluded share of a participant's trials that warns (docs/reaching.md, 'Trial validity')",
    )


class ReachingProtocol(ReachingProtocolFile):
    """A loaded, validated reaching protocol; build it with ``load_protocol(path, task=None)``."""

    sha256: str = Field(description="SHA-256 of the protocol file's bytes")
    source_text: str = Field(default="", repr=False, description="the protocol file as read")

    @property
    def n_trials(self) -> int:
        return sum(p.trials for p in self.phases)

    @property
    def needs_motors(self) -> bool:
        """True when a trial renders a force (a curl field or a channel): not a mouse."""
        for phase in self.phases:
            if phase.perturbation.kind == "curl":
                return True
            if phase.clamp is not None and phase.clamp.type == "channel":
                return True
            if any(c.type == "channel" for c in phase.catch):
                return True
        return False

    def phase(self, name: str) -> Phase:
        from motorlab.errors import ProtocolError, did_you_mean

        names = [p.name for p in self.phases]
        for p in self.phases:
            if p.name == name:
                return p
        raise ProtocolError(
            f"no phase '{name}' in protocol '{self.name}' (it has {', '.join(names)})"
            f"{did_you_mean(name, names)}"
        )
