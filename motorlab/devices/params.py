"""Simulated-participant parameters from a YAML file (``motorlab simulate --params FILE``).

The file is a mapping of the model's parameter names to values, e.g. for the phenomenological
participant::

    tau_ref_per_s: 1.5        # median adaptation rate at the reference impedance gain
    tau_alpha: 0.0            # no effect of the impedance gain on tau
    tau_by_label: {"G lowest": 3.0}

Names not given keep the model's defaults (``docs/participants.md``).

The file is read like a device configuration: a regular file of at most
:data:`motorlab.limits.MAX_DEVICE_FILE_BYTES` bytes, the protocol's bounded YAML, and every
error one line naming ``FILE:LINE: name``.  Values are typed strictly after the model's own
fields (``true`` is not a number, ``"2"`` is not a number, ``1`` is not ``true``), finite, and
within a plausible magnitude read from the unit the name ends with (:data:`MAGNITUDE_BY_UNIT`:
a hand amplitude of at most 1 m, a time of at most the longest trial, ...), so that no value
overflows the models' arithmetic; the models then check signs and relations themselves.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, StrictBool, create_model

from motorlab import limits
from motorlab.errors import DeviceError, MotorlabError, did_you_mean

#: The largest magnitude of a parameter whose name ends with the unit, in that unit.  Longest
#: suffix first; a name without one of these units is dimensionless (:data:`MAGNITUDE_OTHER`).
MAGNITUDE_BY_UNIT: tuple[tuple[str, float], ...] = (
    ("_n_s_per_m", 1e4),
    ("_hz_per_s", 100.0),
    ("_n_per_m", 1e5),
    ("_per_s", 1000.0),
    ("_deg", 360.0),
    ("_n_m", 1e5),  # an impedance gain |F/X1|, N/m
    ("_kg", 100.0),
    ("_hz", 100.0),
    ("_m", 1.0),
    ("_s", limits.MAX_TRIAL_DURATION_S),
    ("_n", 100.0),
)
#: Dimensionless parameters (fractions, log-scale spreads, exponents, retention factors).
MAGNITUDE_OTHER = 100.0
#: Parameters whose name does not end with their unit.
MAGNITUDE_BY_NAME = {
    "tau_by_label": 1000.0,  # a rate, 1/s
    "learning_trials_scale": float(limits.MAX_TRIALS_PER_SESSION),  # trials
}
#: Longest text value (a target name) and system label.
MAX_TEXT = 64


def model_params_class(model: str) -> type:
    """The parameter dataclass of this room's simulated participant ``model``."""
    if model == "phenomenological":
        from motorlab.devices.phenomenological import PhenomenologicalParams

        return PhenomenologicalParams
    if model == "adaptive":
        from motorlab.devices.adaptive import AdaptiveParams

        return AdaptiveParams
    raise DeviceError(f"model: expected phenomenological or adaptive, found {model!r}")


def magnitude_bound(name: str) -> float:
    """The largest magnitude the parameter ``name`` may take, in its unit."""
    if name in MAGNITUDE_BY_NAME:
        return MAGNITUDE_BY_NAME[name]
    stem = name.removesuffix("_by_label")
    return next((b for unit, b in MAGNITUDE_BY_UNIT if stem.endswith(unit)), MAGNITUDE_OTHER)


def _strict(annotation: Any, name: str) -> Any:
    """The strict pydantic type of one dataclass field's annotation."""
    bound = magnitude_bound(name)
    number = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-bound, le=bound)]
    text = Annotated[str, Field(strict=True, max_length=MAX_TEXT)]
    if annotation is float:
        return number
    if annotation == float | None:
        return number | None
    if annotation is bool:
        return StrictBool
    if annotation is str:
        return text
    if annotation == tuple[tuple[str, float], ...]:
        return dict[text, number]  # a mapping of system label -> number
    raise TypeError(f"{name}: no strict type for the annotation {annotation!r}")


def file_model(cls) -> type[BaseModel]:
    """A pydantic model of the file for the parameter dataclass ``cls``: every field optional,
    strictly typed and bounded (unknown names are kept, to be refused with a near match)."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: (_strict(hints[f.name], f.name), None) for f in dataclasses.fields(cls)}
    config = ConfigDict(extra="allow", frozen=True)
    return create_model(f"{cls.__name__}File", __config__=config, **fields)


def load_model_params(path: str | Path, model: str, *, cls: type | None = None):
    """The parameters of ``model`` with the values of the YAML file at ``path`` applied.

    ``cls`` is the model's parameter dataclass when it is not one of this room's simulated
    participants (``phenomenological``, ``adaptive``): a task's own model passes its class.

    Raises
    ------
    DeviceError
        One line: not a regular file or larger than
        :data:`motorlab.limits.MAX_DEVICE_FILE_BYTES` (``FILE: ...``), not valid YAML, not a
        mapping, an unknown name (with a near match), a value of the wrong type, not finite or
        out of its plausible range, or a value the model refuses (``FILE:LINE: name: ...``).
    """
    from motorlab.protocol.loader import loads_located, read_small_file

    cls = model_params_class(model) if cls is None else cls
    what = f"{model} parameter"
    data = read_small_file(path, what=what, error=DeviceError,
                           max_bytes=limits.MAX_DEVICE_FILE_BYTES)  # fmt: skip
    if _only_comments(data):  # a template with every line commented out: the defaults
        return cls()
    values, ctx = loads_located(data, file_model(cls), filename=str(path), what=what,
                                error=DeviceError)  # fmt: skip
    names = [f.name for f in dataclasses.fields(cls)]
    for key in values.model_extra or {}:
        ctx.fail((key,), f"unknown {model} parameter '{key}'{did_you_mean(str(key), names)}")
    given = values.model_dump(exclude_unset=True, exclude=set(values.model_extra or {}))
    try:
        return dataclasses.replace(cls(), **given)
    except (MotorlabError, TypeError, ValueError) as exc:
        # The models' messages start with the parameter's name: point at its line.
        message = " ".join(str(exc).split())
        name = message.split(":", 1)[0].split("[", 1)[0]
        line = ctx.line((name,)) if name in given else None
        where = f"{ctx.filename}:{line}" if line else ctx.filename
        raise DeviceError(f"{where}: {message}") from None


def _only_comments(data: bytes) -> bool:
    lines = (line.strip() for line in data.splitlines())
    return all(not line or line.startswith(b"#") or line in (b"---", b"...") for line in lines)
