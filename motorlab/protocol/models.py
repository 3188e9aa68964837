"""Frozen, validated models of an experiment protocol.

Two layers: the ``*File`` models describe the YAML file exactly as written (and generate
``data_schema/protocol.schema.json``); :class:`Protocol` and :class:`Seating` are the resolved
objects the rest of motorlab uses, with every seating's settings already merged from the
protocol's ``defaults`` and the seating's ``overrides``.  Every default value lives in the
field definitions below and nowhere else.
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator
from pydantic_core import PydanticCustomError

from motorlab import limits
from motorlab.engine import VirtualSystem
from motorlab.protocol.validity import ValiditySettings

FORMAT_VERSION = 1

# Identifiers end up in file names (sub-<id>/ses-<seating>), so they are restricted to letters,
# digits and dashes; system names are YAML keys referenced from levels.
Label = Annotated[str, Field(pattern=r"^[A-Za-z0-9-]{1,64}$")]
SystemName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$")]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
#: Display sizes in pixels (a 16k screen is 15360 pixels wide).
MAX_PIXELS = 16384
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveInt = Annotated[int, Field(gt=0)]
# Every count, duration and rate has a ceiling (motorlab.limits) that the session, the file
# names and the trial-file reader honour; the total trials of a session are checked on load.
TrialCount = Annotated[int, Field(gt=0, le=limits.MAX_TRIALS_PER_SESSION)]
TrialCountOrZero = Annotated[int, Field(ge=0, le=limits.MAX_TRIALS_PER_SESSION)]
TrialDuration = Annotated[float, Field(gt=0, le=limits.MAX_TRIAL_DURATION_S, allow_inf_nan=False)]
RateHz = Annotated[float, Field(gt=0, le=limits.MAX_HAPTIC_HZ, allow_inf_nan=False)]
Pixels = Annotated[int, Field(gt=0, le=MAX_PIXELS)]


class _Model(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)


#: Bounds of a virtual system's parameters (docs/task.md §2), inclusive: m kg, b N s/m, k N/m, G
#: dimensionless.  Decades beyond any haptic device (the source's systems have m 0.2-3.2 kg,
#: b 0.6-9.6 N s/m, k 16-256 N/m, G 0.08-1.28; desktop devices render walls of a few kN/m),
#: which keep every derived value of :class:`~motorlab.engine.VirtualSystem` from overflowing
#: (k m >= 1e-12, so zeta <= 5e11 and fn <= 1.6e5 Hz), as 1e300 would; b = 0 (undamped) stays
#: allowed, its gains at fn are infinite.
SYSTEM_BOUNDS = {"m": (1e-6, 1e6), "b": (0.0, 1e6), "k": (1e-6, 1e6), "G": (1e-6, 1e6)}


class SystemSpec(_Model):
    """One virtual mass-spring-damper: m x2'' + b x2' + k x2 = G (b x1' + k x1)."""

    # strict: a number, not true/false or a numeric string (`m: true` must not pass as 1 kg)
    m: PositiveFloat = Field(strict=True, description="mass of block 2, kg")
    b: NonNegativeFloat = Field(strict=True, description="damping between the blocks, N s/m")
    k: PositiveFloat = Field(strict=True, description="spring between the blocks, N/m")
    G: PositiveFloat = Field(strict=True, description="input gain, dimensionless")
    label: str | None = Field(default=None, description="human-readable name for tables and plots")

    @field_validator("m", "b", "k", "G")
    @classmethod
    def _within_bounds(cls, value: float, info) -> float:
        # A validator, not Field(ge=, le=): the file format's JSON schema stays as it is, and the
        # error types are Field bounds' so the message reads "expected a number <= 1e+06".
        low, high = SYSTEM_BOUNDS[info.field_name]
        if value > high:
            raise PydanticCustomError(
                "less_than_equal", "Input should be less than or equal to {le}", {"le": high}
            )
        if value < low:
            raise PydanticCustomError(
                "greater_than_equal",
                "Input should be greater than or equal to {ge}",
                {"ge": low},
            )
        return value

    def to_engine(self, name: str) -> VirtualSystem:
        """The engine's :class:`~motorlab.engine.VirtualSystem` for this spec."""
        return VirtualSystem(m=self.m, b=self.b, k=self.k, G=self.G, label=self.label or name)


class Criterion(_Model):
    """Learning criterion: at least ``required`` of the last ``window`` trials within tolerance."""

    window: TrialCount = 10
    required: TrialCount = 8
    tolerance: Annotated[float, Field(gt=0, lt=1)] = Field(
        default=0.05, description="relative tolerance around the target frequency (0.05 = 5 %)"
    )
    target: Literal["fn", "fd", "position_peak"] = Field(
        default="fn", description="which resonance the verdict compares the excitation with"
    )


class LearningSettings(_Model):
    """The learning session that opens every seating."""

    system: SystemName | None = Field(
        default=None, description="system of the learning trials (required somewhere)"
    )
    trials_first_day: TrialCount = 40
    trials_later_days: TrialCount = 20
    trial_duration_s: TrialDuration = 10.0
    criterion: Criterion = Criterion()
    extension_trials: TrialCount = Field(
        default=10, description="trials added each time the criterion is not met"
    )
    max_extensions: TrialCountOrZero = Field(
        default=5, description="cap on the number of extensions (0: never extend)"
    )
    feedback: bool = True


class WashoutSettings(_Model):
    """Learning-like trials between catch blocks."""

    trials: TrialCountOrZero = 1
    system: SystemName | None = Field(default=None, description="default: the learning system")
    duration_s: TrialDuration = 10.0
    feedback: bool = True


class CatchSettings(_Model):
    """The catch session: blocks of one trial per level, switching mid-trial."""

    blocks: TrialCount = 10
    trial_duration_s: TrialDuration = 20.0
    switch_time_s: TrialDuration = 10.0
    start_system: SystemName | None = Field(
        default=None, description="default: the learning system"
    )
    washout: WashoutSettings = WashoutSettings()


class Rates(_Model):
    haptic_hz: RateHz = 500.0
    display_hz: RateHz = 50.0


# The force ramps' bounds live in motorlab.limits: the loop process' guard reads them there
# without importing the protocol models (pydantic).
MAX_RAMP_UP_S = limits.MAX_RAMP_UP_S
MAX_RAMP_DOWN_S = limits.MAX_RAMP_DOWN_S
DEFAULT_MAX_FORCE_RATE_N_PER_S = limits.DEFAULT_MAX_FORCE_RATE_N_PER_S


class Safety(_Model):
    """Limits enforced inside the real-time loop."""

    force_limit_n: PositiveFloat = Field(
        default=10.0,
        description=f"force limit, N; above {limits.HIGH_FORCE_N:g} N only with "
        "high_force_acknowledged: true",
    )
    workspace_limit_m: PositiveFloat = 0.15
    velocity_limit_m_s: PositiveFloat = 2.0
    ramp_down_s: Annotated[float, Field(gt=0, le=MAX_RAMP_DOWN_S)] = Field(
        default=0.05,
        description="time to ramp the force to zero after a trip, and to fade the task's force "
        "out at a trial's normal end (at most 100 ms)",
    )
    # strict: a number, not true/false or a numeric string (a typo must not pass as 1 s)
    ramp_up_s: Annotated[float, Field(gt=0, le=MAX_RAMP_UP_S, allow_inf_nan=False, strict=True)] = (
        Field(
            default=0.1,
            description="time to fade the task's force in from its onset (a trial's start, a "
            f"reach's go cue), s (at most {MAX_RAMP_UP_S:g} s)",
        )
    )
    max_force_rate_n_per_s: Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)] = Field(
        default=DEFAULT_MAX_FORCE_RATE_N_PER_S,
        description="largest change of the commanded force, N/s (per tick: this over the "
        "haptic rate); larger steps are slewed and logged, except the catch switch; at least "
        "10 times force_limit_n, so the ramp after a trip reaches zero within 100 ms (default: "
        f"the larger of {DEFAULT_MAX_FORCE_RATE_N_PER_S:g} N/s and 10 times force_limit_n)",
    )
    watchdog_period_s: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = Field(
        default=0.02, description="a tick period longer than this trips the watchdog (at most 1 s)"
    )
    high_force_acknowledged: bool = Field(
        default=False,
        description=f"true to allow a force limit above {limits.HIGH_FORCE_N:g} N, more than "
        "desktop haptic devices render continuously",
    )

    @model_validator(mode="before")
    @classmethod
    def _rate_follows_the_limit(cls, data: object) -> object:
        # An acknowledged high force limit needs a faster bound for its ramp to end within
        # 100 ms; a protocol that does not set the bound gets that one (a bound it sets is
        # checked by the loader, never raised).
        if isinstance(data, dict) and "max_force_rate_n_per_s" not in data:
            limit = data.get("force_limit_n")
            if isinstance(limit, int | float) and not isinstance(limit, bool) and math.isfinite(
                limit
            ):
                needed = float(limit) / MAX_RAMP_DOWN_S
                if needed > DEFAULT_MAX_FORCE_RATE_N_PER_S:
                    data = {**data, "max_force_rate_n_per_s": needed}
        return data


class YConstraint(_Model):
    """Damped cubic-stiffness field holding the handle on the x axis (the source gives no values)."""

    linear_n_per_m: NonNegativeFloat = 200.0
    cubic_n_per_m3: NonNegativeFloat = 2.0e5
    damping_n_s_per_m: NonNegativeFloat = 5.0


class DisplaySettings(_Model):
    """What the participant sees; ``pixels_per_m`` is the visual scaling of x."""

    width_px: Pixels = 1280
    height_px: Pixels = 720
    pixels_per_m: PositiveFloat = 2500.0
    block_width_px: Pixels = 70
    block_height_px: Pixels = 70
    spring_rest_px: Pixels = 260
    fullscreen: bool = False


class SessionSettings(_Model):
    """Everything about running a seating; ``defaults`` and per-seating ``overrides`` use it."""

    learning: LearningSettings = LearningSettings()
    catch: CatchSettings = CatchSettings()
    rates: Rates = Rates()
    safety: Safety = Safety()
    y_constraint: YConstraint = YConstraint()
    display: DisplaySettings = DisplaySettings()

    @property
    def learning_system(self) -> str:
        return self.learning.system or ""

    @property
    def washout_system(self) -> str:
        return self.catch.washout.system or self.learning_system

    @property
    def catch_start_system(self) -> str:
        return self.catch.start_system or self.learning_system


class EquivalenceGroup(_Model):
    """Systems declared to share one transfer function over a band."""

    kind: Literal["position", "impedance"]
    systems: tuple[SystemName, ...] = Field(min_length=2)
    band_hz: tuple[PositiveFloat, PositiveFloat] = (0.1, 10.0)
    rtol: PositiveFloat = 1e-9


class SeatingOrder(_Model):
    """How the seatings are ordered over days for each participant."""

    mode: Literal["fixed", "latin_square"] = "fixed"
    order: tuple[Label, ...] | None = Field(
        default=None, description="fixed mode: seating ids in order (default: as listed)"
    )


class SeatingFile(_Model):
    """A seating as written in the file."""

    id: Label
    title: str = ""
    nominal: SystemName
    levels: tuple[SystemName, ...] = Field(min_length=2)
    equivalence: tuple[EquivalenceGroup, ...] = ()
    overrides: SessionSettings | None = Field(
        default=None, description="settings that differ from the protocol's defaults"
    )


#: Resonance trial statuses a protocol's ``validity.exclude`` may name (besides ``valid``), each
#: with what it means.  A trial that cannot be measured at all (``dropped``, ``unreadable``,
#: ``inconsistent``, ``not_analysable``, see :data:`UNMEASURABLE_STATUSES`) is always excluded.
RESONANCE_STATUSES: dict[str, str] = {
    "no_movement": "the hand barely moved in the analysed window (RMS excursion below "
    "validity.no_movement_rms_m)",
    "force_saturated": "the safety guard held the commanded force below the task's for at "
    "least validity.saturated_s in total",
    "catch_not_applied": "a catch trial whose recorded switch is missing, or not at the "
    "protocol's switch time",
}
ResonanceStatus = Literal["no_movement", "force_saturated", "catch_not_applied"]
#: Statuses of trials nothing can be measured on: excluded whatever ``validity.exclude`` says.
UNMEASURABLE_STATUSES: dict[str, str] = {
    "dropped": "the session dropped the trial (its file is missing, or the trial was aborted)",
    "unreadable": "the trial file cannot be read, or was changed after recording",
    "inconsistent": "the file belongs to another protocol version or its metadata does not "
    "match its name",
    "not_analysable": "the hand position cannot be tracked (no frequency, NaN samples)",
}

#: A no-movement threshold: a hand excursion, m (at most 1 m, beyond any workspace).
ExcursionM = Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)]
#: A total time within one trial, s (at most the longest trial).
TrialSpanS = Annotated[float, Field(gt=0, le=limits.MAX_TRIAL_DURATION_S, allow_inf_nan=False)]


class ResonanceValidity(ValiditySettings):
    """The resonance protocol's ``validity`` section: which trial statuses are excluded, when a
    participant's excluded share warns, and the two thresholds resonance's statuses need.

    :func:`motorlab.analysis.trial_status.validity_rule` adds the statuses no protocol can keep
    (a trial nothing can be measured on) to its rule.
    """

    #: The statuses ``exclude`` may name -> what each means.
    STATUSES: ClassVar[dict[str, str]] = RESONANCE_STATUSES
    #: Excluded when ``exclude`` is not given: all of them.
    DEFAULT_EXCLUDE: ClassVar[tuple[str, ...]] = tuple(RESONANCE_STATUSES)

    exclude: tuple[ResonanceStatus, ...] | None = Field(
        default=None,
        description="statuses left out of fits and learning curves, from no_movement, "
        "force_saturated, catch_not_applied (default: all three); a trial that cannot be "
        "measured is always left out",
    )
    warn_excluded_fraction: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = Field(
        default=0.2,
        description="a participant whose excluded share (overall or in a seating's phase) is "
        "above this gets a warning on the report's first page",
    )
    no_movement_rms_m: ExcursionM = Field(
        default=0.002,
        description="a trial whose hand position has an RMS excursion about its mean below this "
        "(m) over the analysed window (catch: from the L0 window to the end; others: the whole "
        "trial) is no_movement",
    )
    saturated_s: TrialSpanS = Field(
        default=0.25,
        description="a trial whose commanded force the guard held below the task's (the force "
        "limit, or the step bound) for at least this long in total (s) is force_saturated",
    )


class ProtocolFile(_Model):
    """The protocol file format (version 1)."""

    format_version: Literal[1] = Field(description="protocol format version")
    task: Literal["resonance"] = Field(
        default="resonance",
        description="resonance (this format, the default) or reaching (see ReachingProtocolFile)",
    )
    name: Label
    title: str = ""
    description: str = ""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    systems: dict[SystemName, SystemSpec] = Field(min_length=1)
    defaults: SessionSettings = SessionSettings()
    seating_order: SeatingOrder = SeatingOrder()
    seatings: tuple[SeatingFile, ...] = Field(min_length=1)
    validity: ResonanceValidity = Field(
        default=ResonanceValidity(),
        description="which trial statuses the analysis excludes, and their thresholds",
    )

    @field_validator("systems")
    @classmethod
    def _finite(cls, value: dict[str, SystemSpec]) -> dict[str, SystemSpec]:
        for spec in value.values():
            if not all(math.isfinite(v) for v in (spec.m, spec.b, spec.k, spec.G)):
                raise ValueError("system parameters must be finite numbers")
        return value


class Seating(_Model):
    """A resolved seating: its levels and its full settings."""

    id: Label
    title: str
    nominal: SystemName
    levels: tuple[SystemName, ...]
    equivalence: tuple[EquivalenceGroup, ...]
    settings: SessionSettings


class Protocol(_Model):
    """A loaded, validated protocol; build it with :func:`motorlab.protocol.load_protocol`."""

    format_version: int
    name: str
    title: str
    description: str
    seed: int
    systems: dict[str, SystemSpec]
    defaults: SessionSettings
    seating_order: SeatingOrder
    seatings: tuple[Seating, ...]
    validity: ResonanceValidity = ResonanceValidity()
    sha256: str = Field(description="SHA-256 of the protocol file's bytes")
    source_text: str = Field(default="", repr=False, description="the protocol file as read")

    #: Which task the protocol describes (a class constant, so the model's data is as before).
    task: ClassVar[str] = "resonance"

    _systems_cache: dict = PrivateAttr(default_factory=dict)

    @property
    def seating_ids(self) -> tuple[str, ...]:
        return tuple(s.id for s in self.seatings)

    def seating(self, seating_id: str) -> Seating:
        """The seating with this id (a :class:`~motorlab.errors.ProtocolError` if none)."""
        from motorlab.errors import ProtocolError, did_you_mean

        for seating in self.seatings:
            if seating.id == seating_id:
                return seating
        raise ProtocolError(
            f"no seating '{seating_id}' in protocol '{self.name}' "
            f"(it has {', '.join(self.seating_ids)}){did_you_mean(seating_id, self.seating_ids)}"
        )

    def system(self, name: str) -> VirtualSystem:
        """The engine system of this name."""
        if name not in self._systems_cache:
            from motorlab.errors import ProtocolError, did_you_mean

            if name not in self.systems:
                raise ProtocolError(
                    f"no system '{name}' in protocol '{self.name}'"
                    f"{did_you_mean(name, self.systems)}"
                )
            self._systems_cache[name] = self.systems[name].to_engine(name)
        return self._systems_cache[name]

    def distinct_systems(self) -> list[str]:
        """Names of every system the seatings, learning and wash-out use, in first-use order."""
        names: list[str] = []
        for seating in self.seatings:
            s = seating.settings
            for name in (
                s.learning_system,
                s.catch_start_system,
                *seating.levels,
                s.washout_system,
            ):
                if name not in names:
                    names.append(name)
        return names
