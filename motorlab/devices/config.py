"""Device configuration files: how a haptic device's frame maps onto the task's x and y.

A configuration is a small YAML file (``devices/omega3.yaml``, ``devices/touch.yaml`` are
shipped), validated like a protocol: every error is one line naming ``FILE:LINE: field``.

.. code-block:: yaml

    format_version: 1
    kind: forcedimension          # or openhaptics, haply
    axes: {x: "+y", y: "+z"}      # the device axis (and its sign) that is the task's x, y
    centre_m: [0.0, 0.0, 0.0]     # the workspace centre in the device's frame, m
    force_sign: 1                 # -1 if the device pushes against its own position axes
    max_continuous_force_n: 12.0  # the device's own continuous limit, N
    high_force_acknowledged: false  # true to allow a limit above 20 N
    gravity_compensation: true    # the SDK's, where it has one (Force Dimension)
    position_scale: 1.0           # must be 1 (see below)
    damping_n_s_per_m: 2.5        # optional: the device's own physical damping, N s/m

The physical damping is what a stiff virtual wall's discrete-time passivity rests on (a
reaching protocol's force channels are checked against it when a session starts, see
:func:`motorlab.tasks.reaching.engine.channel_passivity`); it is measured on the device, not taken
from a data sheet, so no shipped file states one.

Every number is typed strictly (``true`` is not a force limit, ``"12"`` is not a number),
finite and within a plausible range (:data:`MAX_FORCE_N`, :data:`MAX_CENTRE_M`,
:data:`MAX_DAMPING_N_S_PER_M`), and a continuous-force limit above
:data:`motorlab.limits.HIGH_FORCE_N` needs ``high_force_acknowledged: true``, as a protocol's
``safety.force_limit_n`` does.  The file is read through the project's bounded reader: a
regular file of at most :data:`motorlab.limits.MAX_DEVICE_FILE_BYTES` bytes.

Positions are in metres here whatever the SDK reports (the adapter converts: HDAPI reports
mm).  A position scale other than 1 is refused: scaling the hand's motion changes the
impedance the hand feels (F/X1 scales with it), which is exactly what seatings S5 and S6
manipulate, so a scale would silently change the experiment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    StrictBool,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

from motorlab import limits
from motorlab.errors import DeviceConfigError

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
AxisRef = Literal["+x", "-x", "+y", "-y", "+z", "-z"]

#: The largest continuous-force limit a configuration may state even when acknowledged, N.
#: The devices configured here (Force Dimension, OpenHaptics) render at most about 20 N.
MAX_FORCE_N = 100.0
#: The workspace centre lies within this distance of the device's origin on every axis, m
#: (desktop devices reach a few tens of cm).
MAX_CENTRE_M = 1.0
#: The largest physical damping of a device's handle, N s/m.  Far above any desktop device (at
#: 0.5 m/s it would resist with 10 N); a larger value would make the channel passivity check
#: of a reaching protocol pass for any channel.
MAX_DAMPING_N_S_PER_M = 20.0


def _number(**bounds) -> object:
    """A strictly typed finite float (an int is accepted, a bool or a text is not)."""
    return Annotated[float, Field(strict=True, allow_inf_nan=False, **bounds)]


Centre = _number(ge=-MAX_CENTRE_M, le=MAX_CENTRE_M)


class AxisMap(BaseModel):
    """Which signed device axis is the task's x (the shaking axis) and y (across it)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    x: AxisRef
    y: AxisRef

    @model_validator(mode="after")
    def _distinct(self) -> AxisMap:
        if self.x[1] == self.y[1]:
            raise ValueError(f"x and y must be different device axes, found both on {self.x[1]}")
        return self


class DeviceConfig(BaseModel):
    """A validated device configuration (see the module docstring for the fields)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    format_version: Literal[1]
    kind: Literal["forcedimension", "openhaptics", "haply"]
    description: Annotated[str, Field(max_length=200)] = ""
    axes: AxisMap
    centre_m: tuple[Centre, Centre, Centre] = (0.0, 0.0, 0.0)
    force_sign: Literal[1, -1] = 1
    # Before the limit, so that the limit's check sees it.
    high_force_acknowledged: StrictBool = False
    max_continuous_force_n: _number(gt=0, le=MAX_FORCE_N)
    gravity_compensation: StrictBool = False
    position_scale: _number() = 1.0
    damping_n_s_per_m: _number(ge=0, le=MAX_DAMPING_N_S_PER_M) | None = None
    _sha256: str = PrivateAttr(default="")

    @field_validator("format_version", "force_sign", mode="before")
    @classmethod
    def _whole_number(cls, value: object, info: ValidationInfo) -> object:
        # A Literal[1] takes true and 1.0 as 1; these are written as whole numbers.
        if isinstance(value, bool) or not isinstance(value, int):
            expected = "1 or -1" if info.field_name == "force_sign" else "1"
            raise PydanticCustomError("whole_number", f"expected {expected} (a whole number)")
        return value

    @field_validator("max_continuous_force_n")
    @classmethod
    def _acknowledged(cls, value: float, info: ValidationInfo) -> float:
        if value > limits.HIGH_FORCE_N and not info.data.get("high_force_acknowledged", False):
            raise PydanticCustomError(
                "high_force",
                f"expected at most {limits.HIGH_FORCE_N:g} N (more than desktop haptic devices "
                "render continuously) unless high_force_acknowledged: true",
            )
        return value

    @field_validator("position_scale")
    @classmethod
    def _unit_scale(cls, value: float) -> float:
        if value != 1.0:
            raise PydanticCustomError(
                "unit_scale",
                "expected 1 (a scaled position changes the impedance the hand feels, which "
                "the seatings manipulate on purpose)",
            )
        return value

    @property
    def sha256(self) -> str:
        """SHA-256 of the file the configuration was read from ("" if built in code)."""
        return self._sha256


def load_device_config(path: str | Path, *, kind: str | None = None) -> DeviceConfig:
    """Load and validate a device configuration file.

    Parameters
    ----------
    path
        The YAML file.
    kind
        The device kind it is used with (``forcedimension``, ``openhaptics``); a file written
        for another kind is refused.

    Raises
    ------
    DeviceConfigError
        One line, ``FILE:LINE: field: what was expected, what was found``; or ``FILE: ...``
        for a file that is not a regular file, is larger than
        :data:`motorlab.limits.MAX_DEVICE_FILE_BYTES` or cannot be read.
    """
    import hashlib

    from motorlab.protocol.loader import loads_located, read_small_file

    what = "device configuration"
    data = read_small_file(path, what=what, error=DeviceConfigError,
                           max_bytes=limits.MAX_DEVICE_FILE_BYTES)  # fmt: skip
    config, ctx = loads_located(data, DeviceConfig, filename=str(path), what=what,
                                error=DeviceConfigError)  # fmt: skip
    config._sha256 = hashlib.sha256(data).hexdigest()
    if kind is not None and config.kind != kind:
        ctx.fail(("kind",), f"expected {kind!r} for this device, found {config.kind!r}")
    if config.gravity_compensation and config.kind == "openhaptics":
        ctx.fail(
            ("gravity_compensation",),
            "expected false: OpenHaptics (HDAPI) has no gravity compensation, found true",
        )
    return config


@dataclass(frozen=True)
class AxisMapping:
    """The configuration's mapping, as the adapters use it per tick (floats only).

    ``hand(p, v)`` turns a device position and velocity (3 floats each, m and m/s, the
    device's frame) into the task's ``(x, vx, y, vy)``; ``force(fx, fy)`` turns the task's force
    into the 3 device forces, N.  The two are exact inverses on the mapped axes: a sign flip
    is exact in floating point, so the force a library receives equals the recorded commanded
    force bit for bit (times ``force_sign``).
    """

    ix: int
    sx: float
    iy: int
    sy: float
    centre: tuple[float, float, float]
    force_sign: float

    @classmethod
    def from_config(cls, config: DeviceConfig) -> AxisMapping:
        return cls(
            ix=AXIS_INDEX[config.axes.x[1]],
            sx=-1.0 if config.axes.x[0] == "-" else 1.0,
            iy=AXIS_INDEX[config.axes.y[1]],
            sy=-1.0 if config.axes.y[0] == "-" else 1.0,
            centre=tuple(float(c) for c in config.centre_m),
            force_sign=float(config.force_sign),
        )

    def hand(self, p, v) -> tuple[float, float, float, float]:
        ix, iy = self.ix, self.iy
        return (
            self.sx * (p[ix] - self.centre[ix]),
            self.sx * v[ix],
            self.sy * (p[iy] - self.centre[iy]),
            self.sy * v[iy],
        )

    def force(self, fx_n: float, fy_n: float) -> list[float]:
        out = [0.0, 0.0, 0.0]
        out[self.ix] = self.force_sign * self.sx * fx_n
        out[self.iy] = self.force_sign * self.sy * fy_n
        return out


def effective_force_limit_n(protocol_limit_n: float, device_limit_n: float) -> float:
    """The lower of the protocol's and the device's force limits (the one the guard applies)."""
    limit = min(float(protocol_limit_n), float(device_limit_n))
    if not (math.isfinite(limit) and limit > 0):
        raise DeviceConfigError(f"force limit: expected a positive number, found {limit}")
    return limit
