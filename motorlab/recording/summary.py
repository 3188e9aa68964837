"""One-screen summary of a trial file, for ``motorlab inspect``.

The summary is built from the file alone (its layout, read from the file's own schema); what a
task adds (the systems of a resonance trial, the states and spans of a reach) comes from the
task through :class:`TrialDescriber`, which the command line resolves from the file's schema
name.  A file of a task that is not installed is summarised generically.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from motorlab.recording import schemas
from motorlab.recording.model import TrialRecord
from motorlab.recording.reader import read_trial_bytes, trial_from_bytes


class TrialDescriber(Protocol):
    """What a task tells ``motorlab inspect`` about one of its trials."""

    #: The task's name, and what one ``ses-`` folder of it is called ("seating", "session").
    name: str
    session_word: str

    def describe_trial(self, record: TrialRecord) -> list[str]:
        """Lines (``"label:       text"``) printed after the ticks line."""
        ...


@dataclass(frozen=True)
class TrialSummary:
    """What :func:`summarize_trial` reports about one file.

    Times in seconds.  ``participant``, ``seating``, ``run`` and ``kind`` come from the trial
    metadata (None when absent; a reaching trial's ``session`` stands for its seating).
    ``duration_s`` is the span of the sample times, ``rate_hz`` the inverse of the median tick
    interval (None below two ticks).  The period statistics skip the first tick (it has no
    previous one) and are None without timing rows.  ``schema`` is the sample message's schema
    name; ``phases`` counts the ticks per ``phase`` code and ``codes`` the ticks per code of the
    layout's other coded fields (names from the schema's constants); ``ranges`` maps each float
    field but ``t_s`` to (min, max).  ``task`` and ``task_lines`` are the describing task's
    name and lines (None and empty without one).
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
    #: The systems felt, by name, in order (the catch system last in a catch trial), and the
    #: time of the switch (None outside catch trials); from the trial metadata.
    systems: list[str] = field(default_factory=list)
    switch_time_s: float | None = None
    schema: str = schemas.SAMPLE_SCHEMA_NAME
    codes: dict[str, dict[str, int]] = field(default_factory=dict)
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    task: str | None = None
    session_word: str = "seating"
    task_lines: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (JSON-able) of every field."""
        return asdict(self)

    def to_text(self) -> str:
        """Human-readable lines, as ``motorlab inspect`` prints them."""

        def ms(value: float | None) -> str:
            return "n/a" if value is None else f"{value * 1e3:.3f} ms"

        def counts(by_name: dict[str, int]) -> str:
            return ", ".join(f"{k} {v}" for k, v in by_name.items()) or "none"

        rate = "n/a" if self.rate_hz is None else f"{self.rate_hz:.1f} Hz"
        lines = [
            f"file:        {self.path}",
            f"size:        {self.file_size_bytes} bytes",
            f"sha256:      {self.sha256}",
            f"participant: {self.participant}   {self.session_word}: {self.seating}   "
            f"run: {self.run}   kind: {self.kind}",
            f"ticks:       {self.ticks} over {self.duration_s:.3f} s at {rate}",
        ]
        if self.task is not None:
            lines += self.task_lines
        else:
            lines.append(f"samples:     {self.schema} (no installed task records it)")
            lines += [f"{name + ':':<13}{counts(by)}" for name, by in self.codes.items()]
        lines += [
            "phases:      " + counts(self.phases),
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


def system_names(value: Any) -> list[str]:
    """Names of the ``systems`` metadata entries (their ``name``, else their ``label``)."""
    if not isinstance(value, list):
        return []
    names = []
    for item in value:
        name = (item.get("name") or item.get("label")) if isinstance(item, dict) else item
        if isinstance(name, str) and name:
            names.append(name)
    return names


def _optional_int(value: Any) -> int | None:
    try:
        return None if value is None else int(value)
    except (TypeError, ValueError):
        return None


def optional_float(value: Any) -> float | None:
    """``value`` as a finite float, None when it is missing or not one."""
    try:
        number = None if value is None else float(value)
    except (TypeError, ValueError):
        return None
    return number if number is not None and np.isfinite(number) else None


def _code_counts(values: np.ndarray, names: Any) -> dict[str, int]:
    codes, counts = np.unique(values, return_counts=True)
    return {names.get(int(c), f"code {int(c)}"): int(n) for c, n in zip(codes, counts, strict=True)}


def summarize_trial(
    path: str | Path,
    *,
    salvage: bool = False,
    find_task: Callable[[str], TrialDescriber | None] | None = None,
) -> TrialSummary:
    """Read a trial file and summarise it (see :class:`TrialSummary` for the fields).

    Parameters
    ----------
    path : path-like
        The ``.mcap`` trial file.
    salvage : bool, keyword-only
        Summarise the intact part of a damaged file instead of raising.
    find_task : callable, keyword-only
        Schema name -> the task that records it, or None (the command line's look-up in the
        task registry).  Without it, or without a task, the summary comes from the file's
        layout alone.

    Raises
    ------
    CorruptFileError
        The file is damaged and ``salvage`` is False (see :func:`read_trial`).
    """
    path = Path(path)
    raw = read_trial_bytes(path)
    record = trial_from_bytes(raw, path, salvage=salvage)  # the bytes checksummed below
    samples = record.samples
    layout = record.layout
    task = None if find_task is None else find_task(layout.schema_name)
    t_s = samples["t_s"]
    steps = np.diff(t_s)
    period = record.timing["period_s"][1:]
    period = period[np.isfinite(period)]
    meta = record.metadata
    phases = _code_counts(samples["phase"], layout.phases) if "phase" in samples.dtype.names else {}
    codes = {
        name: _code_counts(samples[name], names)
        for name, names in layout.codes.items()
        if name != "phase"
    }
    ranges: dict[str, tuple[float, float]] = {}
    if samples.size:
        for name in samples.dtype.names:
            if name != "t_s" and samples.dtype[name].kind == "f":
                ranges[name] = (float(samples[name].min()), float(samples[name].max()))
    seating = meta.get("seating", meta.get("session"))
    return TrialSummary(
        path=str(path),
        file_size_bytes=len(raw),
        sha256=hashlib.sha256(raw).hexdigest(),
        participant=None if meta.get("participant") is None else str(meta["participant"]),
        seating=None if seating is None else str(seating),
        run=_optional_int(meta.get("run")),
        kind=None if meta.get("kind") is None else str(meta["kind"]),
        ticks=record.n_ticks,
        duration_s=float(t_s[-1] - t_s[0]) if t_s.size else 0.0,
        rate_hz=float(1.0 / np.median(steps)) if steps.size and np.median(steps) > 0 else None,
        channels={
            layout.topic: record.n_ticks,
            schemas.TIMING_TOPIC: int(record.timing.shape[0]),
            schemas.EVENT_TOPIC: len(record.events),
        },
        events=[{"t_s": float(e["t_s"]), "type": str(e["type"])} for e in record.events],
        phases=phases,
        period_median_s=float(np.median(period)) if period.size else None,
        period_p99_s=float(np.percentile(period, 99)) if period.size else None,
        period_max_s=float(period.max()) if period.size else None,
        busy_max_s=float(record.timing["busy_s"].max()) if record.timing.size else None,
        overruns=int(np.count_nonzero(record.timing["overrun"])),
        attachments=sorted(record.attachments),
        salvaged=record.salvaged,
        systems=system_names(meta.get("systems")),
        switch_time_s=optional_float(meta.get("switch_time_s")),
        schema=layout.schema_name,
        codes=codes,
        ranges=ranges,
        task=None if task is None else task.name,
        session_word="seating" if task is None else task.session_word,
        task_lines=[] if task is None else list(task.describe_trial(record)),
    )
