"""The hold task's protocol: phases of trials, each with a constant bias force."""

from __future__ import annotations

import hashlib
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

from motorlab import limits
from motorlab.protocol.checks import check_rates_and_safety
from motorlab.protocol.document import ProtocolDocument
from motorlab.protocol.models import Rates, Safety

Force = Annotated[float, Field(ge=-limits.HIGH_FORCE_N, le=limits.HIGH_FORCE_N, strict=True)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Target(_Model):
    x_m: Annotated[float, Field(ge=-0.1, le=0.1)] = 0.0
    radius_m: Annotated[float, Field(gt=0, le=0.05)] = 0.01


class Phase(_Model):
    name: Name
    trials: Annotated[int, Field(ge=1, le=500)]
    bias_force_n: Force = 0.0


class HoldProtocolFile(_Model):
    """The hold protocol file (format version 1, ``task: hold``)."""

    format_version: Literal[1]
    task: Literal["hold"]
    name: Name
    title: str = ""
    description: str = ""
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    target: Target = Target()
    trial_duration_s: Annotated[float, Field(ge=0.5, le=60.0)] = 3.0
    phases: tuple[Phase, ...] = Field(min_length=1, max_length=20)
    rates: Rates = Rates()
    safety: Safety = Safety()


class HoldProtocol(HoldProtocolFile):
    """A loaded hold protocol."""

    sha256: str
    source_text: str = Field(default="", repr=False)

    @property
    def n_trials(self) -> int:
        return sum(p.trials for p in self.phases)


def load_hold_document(document: ProtocolDocument) -> HoldProtocol:
    """The hold protocol of a parsed document, with the checks every task shares."""
    file = document.validate(HoldProtocolFile)
    seen: dict[str, int] = {}
    for i, phase in enumerate(file.phases):
        if phase.name in seen:
            document.fail(("phases", i, "name"), f"duplicate phase name '{phase.name}'")
        seen[phase.name] = i
        if abs(phase.bias_force_n) > file.safety.force_limit_n:
            document.fail(
                ("phases", i, "bias_force_n"),
                f"expected at most the force limit ({file.safety.force_limit_n:g} N), found "
                f"{phase.bias_force_n:g} N",
            )
    check_rates_and_safety(file.rates, file.safety, lambda *p: p, document.context)
    return HoldProtocol(
        **file.model_dump(),
        sha256=hashlib.sha256(document.raw_bytes).hexdigest(),
        source_text=document.text,
    )
