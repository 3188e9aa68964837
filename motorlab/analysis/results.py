"""The record of one analysis run: the tables, and ``analysis.json`` with one typed class.

:class:`AnalysisRecord` owns both directions of ``analysis.json``: :meth:`AnalysisRecord.to_dict`
stamps the file's ``format``, :meth:`AnalysisRecord.from_dict` checks it and every key it
reads, so the report never guesses what a results folder holds. :func:`write_results` writes
the CSV tables and the record; :func:`read_record` reads the record back.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.analysis.settings import SeatingSettings
from motorlab.errors import AnalysisError

__all__ = ["ANALYSIS_FORMAT", "AnalysisRecord", "StudyResults", "read_record", "write_results"]

#: The ``format`` stamp of analysis.json; a reader refuses any other.
ANALYSIS_FORMAT = "motorlab-analysis/2"


@dataclass(frozen=True)
class AnalysisRecord:
    """What ``analysis.json`` holds.

    Attributes
    ----------
    software_version, created_utc, study : str
        Which motorlab, when (UTC), and the study folder analysed.
    options : dict
        The :class:`~motorlab.analysis.batch.AnalysisOptions` used, plus ``jobs``,
        ``workers`` and ``executor``.
    protocol_name, protocol_sha256 : str
        The protocol the study ran.
    settings : dict of str to SeatingSettings
        The protocol's numbers per seating as the analysis used them (catch time, L0 window,
        durations, rates, learning criterion).
    files_sha256 : dict of str to str
        SHA-256 of every input file that could be read, by path in the study.
    digest_sha256 : str
        SHA-256 over the sorted ``sha256  file`` lines: one number for all inputs.
    counts : dict of str to int
        participants, sessions, trials, catch_trials, catch_trials_analysed,
        learning_trials, washout_trials, fits, problems.
    timings_s : dict of str to float
        Stage timings in s (``total_s`` the whole run).
    """

    software_version: str
    created_utc: str
    study: str
    options: dict
    protocol_name: str
    protocol_sha256: str
    settings: dict[str, SeatingSettings]
    files_sha256: dict[str, str]
    digest_sha256: str
    counts: dict[str, int] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The JSON object written to ``analysis.json`` (NaN written as null)."""
        return _json_clean(
            {
                "format": ANALYSIS_FORMAT,
                "software_version": self.software_version,
                "created_utc": self.created_utc,
                "study": self.study,
                "options": self.options,
                "protocol": {"name": self.protocol_name, "sha256": self.protocol_sha256},
                "settings": {k: v.to_dict() for k, v in self.settings.items()},
                "inputs": {
                    "files_sha256": dict(sorted(self.files_sha256.items())),
                    "digest_sha256": self.digest_sha256,
                },
                "counts": self.counts,
                "timings_s": self.timings_s,
            }
        )

    @classmethod
    def from_dict(cls, d: Any, *, where: str = "analysis.json") -> AnalysisRecord:
        """Read the object :meth:`to_dict` wrote.

        Raises
        ------
        AnalysisError
            Not an object, another ``format`` (an older motorlab wrote it: analyse the study
            again), or a key missing or of the wrong type; the message names the key.
        """
        if not isinstance(d, dict):
            raise AnalysisError(f"{where}: expected a JSON object, found {type(d).__name__}")
        found = d.get("format")
        if found != ANALYSIS_FORMAT:
            raise AnalysisError(
                f"{where}: expected format {ANALYSIS_FORMAT!r}, found {found!r}; run "
                "'motorlab analyze' on the study again to write this version's results"
            )

        def get(path: str, kind: type | tuple[type, ...]):
            value: Any = d
            for key in path.split("."):
                if not isinstance(value, dict) or key not in value:
                    raise AnalysisError(f"{where}: expected key {path!r}; it is missing")
                value = value[key]
            if not isinstance(value, kind):
                raise AnalysisError(
                    f"{where}: {path!r} should be {getattr(kind, '__name__', kind)}, found "
                    f"{type(value).__name__}"
                )
            return value

        settings = {}
        for sid, raw in get("settings", dict).items():
            try:
                values = dict(raw)
                values["l0_window_s"] = tuple(values["l0_window_s"])
                values["levels"] = tuple(values["levels"])
                settings[sid] = SeatingSettings(**values)
            except (TypeError, KeyError, ValueError) as exc:
                raise AnalysisError(f"{where}: settings.{sid} is malformed ({exc})") from None
        return cls(
            software_version=get("software_version", str),
            created_utc=get("created_utc", str),
            study=get("study", str),
            options=get("options", dict),
            protocol_name=get("protocol.name", str),
            protocol_sha256=get("protocol.sha256", str),
            settings=settings,
            files_sha256={str(k): str(v) for k, v in get("inputs.files_sha256", dict).items()},
            digest_sha256=get("inputs.digest_sha256", str),
            counts=get("counts", dict),
            timings_s=get("timings_s", dict),
        )


def read_record(path: str | Path) -> AnalysisRecord:
    """Read and check ``analysis.json``.

    Raises
    ------
    AnalysisError
        Missing, unreadable, not JSON, or not this version's record.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise AnalysisError(
            f"{path.parent}: expected an analysis results folder, found no such folder"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise AnalysisError(
            f"{path}: expected analysis.json (made by 'motorlab analyze'); it is missing"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise AnalysisError(f"{path}: cannot be read ({exc})") from None
    try:
        data = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise AnalysisError(f"{path}: not valid JSON ({exc})") from None
    return AnalysisRecord.from_dict(data, where=str(path))


@dataclass
class StudyResults:
    """Everything :func:`~motorlab.analysis.batch.analyze_study` computed.

    Attributes
    ----------
    trials, fits, anova, pairwise, learning, sessions, problems : pandas.DataFrame
        The tables, with the columns of :mod:`motorlab.analysis.tables` (``docs/analysis.md``).
    record : AnalysisRecord
        Options, settings, software version, input checksums, counts and timings.
    """

    trials: Any
    fits: Any
    anova: Any
    pairwise: Any
    learning: Any
    sessions: Any
    problems: Any
    record: AnalysisRecord

    TABLES = ("trials", "fits", "anova", "pairwise", "learning", "sessions", "problems")

    @property
    def info(self) -> dict:
        """The record as the JSON object written to ``analysis.json``."""
        return self.record.to_dict()


def write_results(results: StudyResults, out: str | Path) -> dict[str, Path]:
    """Write the tables as CSV and the record as ``analysis.json`` into ``out``.

    Parameters
    ----------
    results : StudyResults
    out : path-like
        Results folder (created; files of the same names are replaced).

    Returns
    -------
    dict of str to Path
        Table name -> file written (``trials.csv``, ``fits.csv``, ``anova.csv``,
        ``pairwise.csv``, ``learning.csv``, ``sessions.csv``, ``problems.csv``,
        ``analysis.json``).

    Raises
    ------
    AnalysisError
        ``out`` exists and is not a folder, or cannot be written (the message names ``out``).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"out {out}: expected a folder, found a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = {}
        for name in StudyResults.TABLES:
            path = out / f"{name}.csv"
            getattr(results, name).to_csv(path, index=False, lineterminator="\n")
            written[name] = path
        path = out / "analysis.json"
        path.write_text(json.dumps(results.record.to_dict(), indent=1) + "\n", encoding="utf-8")
        written["analysis"] = path
    except OSError as exc:
        raise AnalysisError(f"out {out}: cannot write results ({exc.strerror or exc})") from None
    return written


def _json_clean(value):
    if isinstance(value, dict):
        return {str(k): _json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _json_clean(value.item())
    return value
