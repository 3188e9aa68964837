"""One-screen summary of a trial file, for ``motorlab inspect``."""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.recording import schemas
from motorlab.recording.model import PHASES
from motorlab.recording.reader import read_trial, read_trial_bytes


@dataclass(frozen=True)
class TrialSummary:
    """What :func:`summarize_trial` reports about one file.

    Times in seconds.  ``participant``, ``seating``, ``run`` and ``kind`` come from the trial
    metadata (None when absent).  ``duration_s`` is the span of the sample times,
    ``rate_hz`` the inverse of the median tick interval (None below two ticks).  The period
    statistics skip the first tick (it has no previous one) and are None without timing rows.
    """

    path: str
    file_size_bytes: int
    sha256: str
    participant: str | None
    seating: str | None
    run: int | None
    kind: str | None
    ticks: int
    duration_s: float
    rate_hz: float | None
    channels: dict[str, int]
    events: list[dict[str, Any]]
    phases: dict[str, int]
    period_median_s: float | None
    period_p99_s: float | None
    period_max_s: float | None
    busy_max_s: float | None
    overruns: int
    attachments: list[str] = field(default_factory=list)
    salvaged: bool = False

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-able) of every field."""
        return asdict(self)

    def to_text(self) -> str:
        """Human-readable lines, as ``motorlab inspect`` prints them."""

        def ms(value: float | None) -> str:
            return "n/a" if value is None else f"{value * 1e3:.3f} ms"

        rate = "n/a" if self.rate_hz is None else f"{self.rate_hz:.1f} Hz"
        lines = [
            f"file:        {self.path}",
            f"size:        {self.file_size_bytes} bytes",
            f"sha256:      {self.sha256}",
            f"participant: {self.participant}   seating: {self.seating}   "
            f"run: {self.run}   kind: {self.kind}",
            f"ticks:       {self.ticks} over {self.duration_s:.3f} s at {rate}",
            "phases:      " + (", ".join(f"{k} {v}" for k, v in self.phases.items()) or "none"),
            "channels:    " + ", ".join(f"{t} {n}" for t, n in self.channels.items()),
            "events:      "
            + (", ".join(f"{e['type']}@{e['t_s']:.3f}s" for e in self.events) or "none"),
            f"loop:        period median {ms(self.period_median_s)}, p99 "
            f"{ms(self.period_p99_s)}, max {ms(self.period_max_s)}; busy max "
            f"{ms(self.busy_max_s)}; {self.overruns} overruns",
            "attachments: " + (", ".join(self.attachments) or "none"),
        ]
        if self.salvaged:
            lines.append("SALVAGED:    the file is damaged; this is the part before the damage")
        return "\n".join(lines)


def _optional_int(value: Any) -> int | None:
    try:
        return None if value is None else int(value)
    except (TypeError, ValueError):
        return None


def summarize_trial(path: str | Path, *, salvage: bool = False) -> TrialSummary:
    """Read a trial file and summarise it (see :class:`TrialSummary` for the fields).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` trial file.
    salvage : bool, keyword-only
        Summarise the intact part of a damaged file instead of raising.

    Raises
    ------
    CorruptFileError
        The file is damaged and ``salvage`` is False (see :func:`read_trial`).
    """
    path = Path(path)
    raw = read_trial_bytes(path)
    record = read_trial(path, salvage=salvage)
    t_s = record.samples["t_s"]
    steps = np.diff(t_s)
    period = record.timing["period_s"][1:]
    period = period[np.isfinite(period)]
    meta = record.metadata
    codes, counts = np.unique(record.samples["phase"], return_counts=True)
    return TrialSummary(
        path=str(path),
        file_size_bytes=len(raw),
        sha256=hashlib.sha256(raw).hexdigest(),
        participant=None if meta.get("participant") is None else str(meta["participant"]),
        seating=None if meta.get("seating") is None else str(meta["seating"]),
        run=_optional_int(meta.get("run")),
        kind=None if meta.get("kind") is None else str(meta["kind"]),
        ticks=record.n_ticks,
        duration_s=float(t_s[-1] - t_s[0]) if t_s.size else 0.0,
        rate_hz=float(1.0 / np.median(steps)) if steps.size and np.median(steps) > 0 else None,
        channels={
            schemas.SAMPLE_TOPIC: record.n_ticks,
            schemas.TIMING_TOPIC: int(record.timing.shape[0]),
            schemas.EVENT_TOPIC: len(record.events),
        },
        events=[{"t_s": float(e["t_s"]), "type": str(e["type"])} for e in record.events],
        phases={
            PHASES.get(int(c), f"code {int(c)}"): int(n) for c, n in zip(codes, counts, strict=True)
        },
        period_median_s=float(np.median(period)) if period.size else None,
        period_p99_s=float(np.percentile(period, 99)) if period.size else None,
        period_max_s=float(period.max()) if period.size else None,
        busy_max_s=float(record.timing["busy_s"].max()) if record.timing.size else None,
        overruns=int(np.count_nonzero(record.timing["overrun"])),
        attachments=sorted(record.attachments),
        salvaged=record.salvaged,
    )
