"""Load a resonance results folder (``motorlab analyze --out RESULTS``) for the report.

The report relies only on the columns the analysis promises (``REQUIRED_COLUMNS``) and on
``analysis.json`` as :class:`~motorlab.analysis.results.AnalysisRecord` reads and checks it
(its ``format``, options, per-seating settings and input checksums): nothing is guessed.
Study-side material the results do not hold (one example catch trial per seating, loop timing
and safety events per session) arrives as :class:`StudyExtras`, filled from the study folder by
:func:`motorlab.tasks.resonance.report_study.study_extras`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.analysis.results import AnalysisRecord, read_record
from motorlab.analysis.settings import SeatingSettings
from motorlab.analysis.tables import REQUIRED_COLUMNS
from motorlab.errors import AnalysisError, ProtocolError


@dataclass(frozen=True)
class ExampleTrial:
    """One catch trial's hand position, for the time-frequency picture.

    Attributes
    ----------
    participant, seating, system : str
        Who, which seating, and the catch system's name.
    run : int
        Run number within the session.
    t_s : ndarray
        Sample times in s from the trial start.
    x1_m : ndarray
        Hand position in m at those times.
    rate_hz : float
        Haptic sampling rate in Hz.
    switch_time_s : float
        Time of the catch in s, as the trial file records it.
    """

    participant: str
    seating: str
    system: str
    run: int
    t_s: np.ndarray
    x1_m: np.ndarray
    rate_hz: float
    switch_time_s: float


@dataclass(frozen=True)
class SessionQuality:
    """Data quality of one session, as recorded.

    Times in s; ``None`` where the session recorded no loop timing (unpaced simulations).
    """

    participant: str
    seating: str
    status: str
    trials: int
    day: int | None = None
    device: str = ""
    period_median_s: float | None = None
    period_p99_s: float | None = None
    period_max_s: float | None = None
    overruns: int = 0
    safety_events: int = 0
    aborts: int = 0
    excluded: int = 0
    criterion: str = ""


@dataclass(frozen=True)
class StudyExtras:
    """What the report shows from the study folder itself (all optional)."""

    study: str = ""
    examples: dict[str, ExampleTrial] = field(default_factory=dict)
    sessions: tuple[SessionQuality, ...] = ()
    seating_orders: dict[str, list[str]] = field(default_factory=dict)
    order_mode: str = ""
    note: str = ""


@dataclass(frozen=True, eq=False)
class ResultsData:
    """The tables and metadata of one results folder.

    Attributes
    ----------
    folder : Path
        The results folder.
    trials, fits, anova, pairwise, learning, problems : pandas.DataFrame
        The CSV tables (``REQUIRED_COLUMNS`` checked; ``excluded`` and ``within_jnd`` as bool).
    record : AnalysisRecord
        ``analysis.json``, read and checked.
    protocol : motorlab.protocol.Protocol or None
        The protocol the study ran (None when it could not be found; systems tables and Bode
        plots are then left out).
    """

    folder: Path
    trials: Any
    fits: Any
    anova: Any
    pairwise: Any
    learning: Any
    problems: Any
    record: AnalysisRecord
    protocol: Any = None

    @property
    def estimators(self) -> list[str]:
        """Estimator names in the order the analysis used them."""
        seen: list[str] = []
        for value in self.fits["estimator"].tolist():
            if isinstance(value, str) and value and value not in seen:
                seen.append(value)
        return seen

    @property
    def seatings(self) -> list[str]:
        """Seating ids present in the results, in protocol order where known."""
        present = {str(s) for s in self.fits["seating"].tolist()} | {
            str(s) for s in self.trials["seating"].tolist()
        }
        if self.protocol is not None:
            ordered = [s for s in self.protocol.seating_ids if s in present]
            return ordered + sorted(present - set(ordered))
        return sorted(present)

    @property
    def participants(self) -> list[str]:
        """Participant ids, sorted."""
        return sorted(
            {str(p) for p in self.trials["participant"].tolist()}
            | {str(p) for p in self.fits["participant"].tolist()}
        )

    def levels(self, seating: str) -> list[str]:
        """The seating's system names in protocol order (else in order of appearance)."""
        if self.protocol is not None and seating in self.protocol.seating_ids:
            return list(self.protocol.seating(seating).levels)
        rows = self.fits[self.fits["seating"].astype(str) == seating]
        return list(dict.fromkeys(str(s) for s in rows["system"].tolist()))

    def label(self, system: str) -> str:
        """The system's human-readable label (its name when the protocol has none)."""
        if self.protocol is not None and system in self.protocol.systems:
            return self.protocol.systems[system].label or system
        return system

    def settings(self, seating: str) -> SeatingSettings | None:
        """The protocol's numbers for a seating as the analysis used them (None if unknown)."""
        return self.record.settings.get(seating)

    @property
    def options(self) -> dict:
        """The analysis options (estimators, reference, bootstrap, jnd...)."""
        return self.record.options

    @property
    def protocol_name(self) -> str:
        return self.record.protocol_name

    @property
    def protocol_sha256(self) -> str:
        return self.record.protocol_sha256

    def input_checksums(self) -> dict[str, str]:
        """file -> sha256 of the analysed inputs."""
        return dict(self.record.files_sha256)

    def checksum_digest(self) -> str:
        """SHA-256 over the sorted ``sha256  file`` lines of the inputs, as the analysis made it.

        A single number that changes when any input file, or the set of files, changes.
        """
        return self.record.digest_sha256


def _read_csv(folder: Path, name: str):
    import pandas as pd

    path = folder / f"{name}.csv"
    if not path.is_file():
        raise AnalysisError(
            f"{folder}: expected an analysis results folder with {name}.csv "
            "(made by 'motorlab analyze STUDY --out RESULTS'); it is missing"
        )
    try:
        frame = pd.read_csv(path, keep_default_na=True)
    except pd.errors.EmptyDataError:
        frame = pd.DataFrame(columns=list(REQUIRED_COLUMNS[name]))
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{path}: not a readable CSV table ({exc})") from None
    missing = [c for c in REQUIRED_COLUMNS[name] if c not in frame.columns]
    if missing:
        raise AnalysisError(
            f"{path}: expected columns {', '.join(REQUIRED_COLUMNS[name])}; "
            f"missing {', '.join(missing)}"
        )
    for col in ("participant", "seating", "system", "a", "b", "estimator", "metric", "kind"):
        if col in frame.columns:
            frame[col] = frame[col].map(lambda v: "" if _is_missing(v) else str(v))
    for col in ("excluded", "within_jnd"):
        if col in frame.columns:
            frame[col] = frame[col].map(_as_bool)
    return frame


def _is_missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _as_bool(value: Any) -> bool:
    if isinstance(value, str):
        return value.strip().lower() in {"true", "1", "yes", "y", "t"}
    if _is_missing(value):
        return False
    return bool(value)


def load_results(folder: str | Path, *, protocol=None) -> ResultsData:
    """Read a results folder written by ``motorlab analyze``.

    Parameters
    ----------
    folder : path-like
        The folder with ``trials.csv``, ``fits.csv``, ``anova.csv``, ``pairwise.csv``,
        ``learning.csv``, ``problems.csv`` and ``analysis.json``.
    protocol : Protocol, keyword-only, optional
        The study's protocol. Default: ``protocol.yaml`` in the folder when present. Its
        SHA-256 must match the one ``analysis.json`` records.

    Returns
    -------
    ResultsData

    Raises
    ------
    AnalysisError
        The folder is not a results folder, ``analysis.json`` is missing or not this
        version's (its ``format``), or a table lacks a required column.
    ProtocolError
        The protocol given does not match the one the analysis used.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise AnalysisError(f"{folder}: expected an analysis results folder, found no such folder")
    record = read_record(folder / "analysis.json")
    tables = {name: _read_csv(folder, name) for name in REQUIRED_COLUMNS}
    if protocol is None and (folder / "protocol.yaml").is_file():
        from motorlab.protocol import load_protocol

        protocol = load_protocol(folder / "protocol.yaml")
    if protocol is not None:
        recorded = record.protocol_sha256
        if protocol.sha256 != recorded:
            raise ProtocolError(
                f"protocol '{protocol.name}' has SHA-256 {protocol.sha256[:12]}..., but the "
                f"analysis in {folder} used {recorded[:12]}...; pass the protocol the study ran"
            )
    return ResultsData(folder=folder, record=record, protocol=protocol, **tables)
