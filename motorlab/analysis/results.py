"""The record of one analysis run: the tables, and ``analysis.json`` with one typed class.

Every task's results folder is written by :func:`write_results_folder`, with one rule: a
folder that exists and is not empty is refused unless ``force`` is given.  Its
``analysis.json`` carries the same stamp for every task (``format``, ``task``,
``software_version``, ``created_utc``, ``study``, ``options``, ``protocol``, ``counts``), which
:func:`results_header` reads and checks before the task's own reader takes over: the task a
results folder belongs to is what its record says, never a guess.

:class:`AnalysisRecord` owns both directions of the resonance record: :meth:`AnalysisRecord.to_dict`
stamps the file's ``format``, :meth:`AnalysisRecord.from_dict` checks it and every key it
reads, so the report never guesses what a results folder holds. :func:`write_results` writes
the CSV tables and the record; :func:`read_record` reads the record back.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.analysis.settings import SeatingSettings
from motorlab.errors import AnalysisError, DataExistsError

__all__ = [
    "ANALYSIS_FORMAT",
    "AnalysisRecord",
    "ResultsHeader",
    "StudyResults",
    "check_results_folder",
    "read_record",
    "results_header",
    "write_results",
    "write_results_folder",
]

#: The ``format`` stamp of analysis.json, the same for every task; a reader refuses any other.
ANALYSIS_FORMAT = "motorlab-analysis/2"
#: The keys every task's analysis.json holds next to ``format`` and ``task``, with their types.
HEADER_KEYS: dict[str, type] = {
    "software_version": str,
    "created_utc": str,
    "study": str,
    "options": dict,
    "protocol": dict,
    "counts": dict,
}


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
    return AnalysisRecord.from_dict(_load_json(path), where=str(path))


def _load_json(path: Path) -> Any:
    """The parsed ``analysis.json`` at ``path``; one-line errors naming what is wrong."""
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
    return data


@dataclass(frozen=True)
class ResultsHeader:
    """What a results folder's ``analysis.json`` says it is, before the task's reader reads it.

    Attributes
    ----------
    task : object
        The ``task`` the record names, as written (None: a record from before records named
        their task, the default task's); the caller resolves it through the task registry,
        which refuses a name it does not know.
    format : str or None
        :data:`ANALYSIS_FORMAT`, or None for a record written before every task stamped one
        (a task's own record that names its task).
    record : dict
        The whole object, for the task's own reader.
    """

    task: object
    format: str | None
    record: dict


def results_header(folder: str | Path) -> ResultsHeader:
    """Read the stamp of ``folder/analysis.json``: which task's record, of which format.

    A record stamped :data:`ANALYSIS_FORMAT` that names its task must hold the
    :data:`HEADER_KEYS` with their types (a resonance record written before records named
    their task has no ``task``; :class:`AnalysisRecord` checks its keys).  A
    record without ``format`` is accepted only when it names its task: the reaching analysis
    wrote such records before it stamped them, and those results folders still load.

    Raises
    ------
    AnalysisError
        No such folder, no ``analysis.json``, not JSON, not an object, another format (an
        older motorlab wrote it: analyse the study again), or a header key missing or of the
        wrong type; the message names the file and the key.
    """
    path = Path(folder) / "analysis.json"
    data = _load_json(path)
    if not isinstance(data, dict):
        raise AnalysisError(f"{path}: expected a JSON object, found {type(data).__name__}")
    found = data.get("format")
    if found is None and "task" in data:
        return ResultsHeader(data["task"], None, data)
    if found != ANALYSIS_FORMAT:
        raise AnalysisError(
            f"{path}: expected format {ANALYSIS_FORMAT!r}, found {found!r}; run "
            "'motorlab analyze' on the study again to write this version's results"
        )
    for key, kind in HEADER_KEYS.items() if "task" in data else ():
        if key not in data:
            raise AnalysisError(f"{path}: expected key {key!r}; it is missing")
        if not isinstance(data[key], kind):
            raise AnalysisError(
                f"{path}: {key!r} should be {kind.__name__}, found {type(data[key]).__name__}"
            )
    return ResultsHeader(data.get("task"), found, data)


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

    def summary(self) -> str:
        """One line saying what was analysed (``motorlab analyze`` prints it)."""
        counts = self.record.counts
        wall = self.record.timings_s.get("total_s", math.nan)
        return (
            f"analysed {counts['catch_trials_analysed']} of {counts['catch_trials']} catch "
            f"trials and {counts['learning_trials'] + counts['washout_trials']} learning/wash-out "
            f"trials of {counts['participants']} participants in {wall:.1f} s; "
            f"{counts['fits']} fits, {len(self.anova)} omnibus tests"
        )


def check_results_folder(out: str | Path, *, force: bool = False) -> Path:
    """The one overwrite rule of results folders: ``out`` is new, empty, or ``force`` is given.

    Called by :func:`write_results_folder`, and by a command before it analyses anything
    (so that a refused folder costs no analysis).

    Raises
    ------
    AnalysisError
        ``out`` exists and is not a folder.
    DataExistsError
        ``out`` is a folder that holds something and ``force`` is False.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AnalysisError(f"out {out}: expected a folder, found a file")
    if not force and out.is_dir() and any(out.iterdir()):
        raise DataExistsError(f"out {out}: exists and is not empty; force=True replaces its files")
    return out


def write_results_folder(
    out: str | Path,
    tables: Mapping[str, Any],
    record: Mapping[str, Any],
    *,
    task: str | None = None,
    force: bool = False,
) -> dict[str, Path]:
    """Write a results folder, for any task: each table as CSV, then ``analysis.json``.

    Parameters
    ----------
    out : path-like
        Results folder: created, or empty, or (``force``) its files of the same names replaced.
    tables : mapping of str to pandas.DataFrame
        Table name -> table, written as ``<name>.csv`` in this order.
    record : mapping
        The task's record; written with ``format`` (:data:`ANALYSIS_FORMAT`) and ``task``
        first (NaN written as null).
    task : str, optional
        The task's name (None writes no ``task``: read back as the default task's record).
    force : bool, keyword-only
        Replace the files of a non-empty folder (:func:`check_results_folder`).

    Returns
    -------
    dict of str to Path
        Table name -> file written, and ``analysis`` -> ``analysis.json``.

    Raises
    ------
    AnalysisError, DataExistsError
        As :func:`check_results_folder`; or the folder cannot be written (the message names
        ``out``).
    """
    out = check_results_folder(out, force=force)
    stamped = {"format": ANALYSIS_FORMAT, **({} if task is None else {"task": task})}
    stamped.update((k, v) for k, v in record.items() if k not in ("format", "task"))
    try:
        out.mkdir(parents=True, exist_ok=True)
        written = {}
        for name, table in tables.items():
            path = out / f"{name}.csv"
            table.to_csv(path, index=False, lineterminator="\n")
            written[name] = path
        path = out / "analysis.json"
        path.write_text(json.dumps(_json_clean(stamped), indent=1) + "\n", encoding="utf-8")
        written["analysis"] = path
    except OSError as exc:
        raise AnalysisError(f"out {out}: cannot write results ({exc.strerror or exc})") from None
    return written


def write_results(
    results: StudyResults, out: str | Path, *, task: str | None = None, force: bool = False
) -> dict[str, Path]:
    """Write the tables as CSV and the record as ``analysis.json`` into ``out``.

    Parameters
    ----------
    results : StudyResults
    out : path-like
        Results folder (created; a non-empty one is refused unless ``force``).
    task : str, optional
        The task's name written in the record (:func:`write_results_folder`).
    force : bool, keyword-only
        Replace the files of a non-empty folder.

    Returns
    -------
    dict of str to Path
        Table name -> file written (``trials.csv``, ``fits.csv``, ``anova.csv``,
        ``pairwise.csv``, ``learning.csv``, ``sessions.csv``, ``problems.csv``,
        ``analysis.json``).

    Raises
    ------
    AnalysisError, DataExistsError
        As :func:`write_results_folder`.
    """
    tables = {name: getattr(results, name) for name in StudyResults.TABLES}
    return write_results_folder(out, tables, results.record.to_dict(), task=task, force=force)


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
