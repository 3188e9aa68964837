"""What every export format shares: the study scan, one checked trial read, the output folder
guard and the parallel map with progress.

A trial that cannot be exported (damaged, changed since it was recorded, metadata that does not
match its name, values that cannot go into a table cell) never stops an export: it becomes a
:class:`Problem` and the export goes on with the other trials.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motorlab._util import exit_with_parent
from motorlab.errors import ExportError, MotorlabError, RecordingError
from motorlab.recording import (
    StudyLayout,
    TrialRecord,
    read_manifest,
    read_trial,
)
from motorlab.recording.trialmeta import TrialMeta, trial_meta_from_dict

#: ``progress(stage, done, total)``, as the CLI's progress bar takes it.
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True, order=True)
class TrialSource:
    """One trial file of the study, with the checksum its session manifest lists (if any)."""

    participant: str
    seating: str
    run: int
    kind: str
    path: str
    #: Path relative to the study folder, as problems and index tables name it.
    name: str
    expected_sha256: str | None = None


@dataclass(frozen=True)
class Problem:
    """A file left out of an export, and why."""

    file: str
    problem: str


@dataclass(frozen=True)
class LoadedTrial:
    """A trial read and checked: the record, its metadata (the recording room's
    :class:`~motorlab.recording.trialmeta.TrialMeta`, checked by :func:`trial_info`), its
    SHA-256."""

    source: TrialSource
    record: TrialRecord
    info: TrialMeta
    sha256: str


@dataclass(frozen=True)
class ExportResult:
    """What an export wrote.

    ``trials`` counts the trials exported, ``files`` the files written (every format's own
    index files included), ``problems`` lists every trial left out and why.
    """

    format: str
    out: Path
    trials: int
    files: int
    problems: tuple[Problem, ...]


# ------------------------------------------------------------------------------ the study


@dataclass(frozen=True)
class StudyScan:
    """The trials of a study, its session manifests (raw bytes) and what could not be used."""

    trials: tuple[TrialSource, ...]
    manifests: dict[tuple[str, str], bytes]
    problems: tuple[Problem, ...]


def scan_study(study: str | Path) -> StudyScan:
    """Find every trial file of ``study`` and the checksum its session manifest gives it.

    Raises
    ------
    ExportError
        ``study`` is not a folder, or holds no trial file at all.
    """
    root = Path(study)
    if not root.is_dir():
        raise ExportError(f"{root}: expected a study folder, found no folder there")
    layout = StudyLayout(root)
    manifests: dict[tuple[str, str], bytes] = {}
    expected: dict[str, str] = {}
    problems: list[Problem] = []
    for session in layout.find_sessions():
        path = session.manifest_path
        if not path.is_file():
            continue
        name = path.relative_to(root).as_posix()
        try:
            data = read_manifest(path)
            manifests[(session.participant, session.seating)] = path.read_bytes()
        except (RecordingError, OSError) as exc:
            problems.append(Problem(name, f"session manifest not usable ({_first_line(exc)})"))
            continue
        for entry in data.get("trials", []) if isinstance(data, dict) else []:
            if isinstance(entry, dict) and isinstance(entry.get("file"), str):
                sha = entry.get("sha256")
                if isinstance(sha, str):
                    expected[(session.path / entry["file"]).as_posix()] = sha
    trials = tuple(
        TrialSource(
            f.participant,
            f.seating,
            f.run,
            f.kind,
            str(f.path),
            f.path.relative_to(root).as_posix(),
            expected.get(f.path.as_posix()),
        )
        for f in layout.iter_trial_files()
    )
    if not trials:
        raise ExportError(f"{root}: expected a study folder with trial files, found none")
    return StudyScan(trials, manifests, tuple(problems))


def load_trial(source: TrialSource) -> LoadedTrial:
    """Read one trial and check it against its manifest entry and its file name.

    Raises
    ------
    MotorlabError
        Damaged file, checksum differing from the manifest's, metadata that does not match
        the file name or lacks what an export needs.
    """
    try:
        data = Path(source.path).read_bytes()
    except OSError as exc:
        raise RecordingError(f"cannot read ({exc.strerror or exc})") from None
    sha256 = hashlib.sha256(data).hexdigest()
    del data
    # Read first: a damaged file is reported as damaged, which says more than its checksum.
    record = read_trial(source.path)
    if source.expected_sha256 is not None and sha256 != source.expected_sha256:
        raise RecordingError(
            f"SHA-256 {sha256[:12]} differs from the session manifest's "
            f"{source.expected_sha256[:12]} (the file was changed after recording)"
        )
    meta = record.metadata
    found = (meta.get("participant"), meta.get("seating"), meta.get("run"), meta.get("kind"))
    if found != (source.participant, source.seating, source.run, source.kind):
        raise ExportError(
            "the file's metadata (participant, seating, run, kind) "
            f"{found!r} does not match its name (moved or renamed?)"
        )
    return LoadedTrial(source, record, trial_info(meta), sha256)


def trial_info(meta: dict) -> TrialMeta:
    """The trial's metadata as the recording room reads it (:func:`trial_meta_from_dict`),
    checked for what an export needs: a positive rate, one or two named systems with finite
    parameters, and a switch time for a two-system trial.

    Raises
    ------
    MotorlabError
        A field missing or of the wrong type, naming it.
    """
    info = trial_meta_from_dict(meta, where="metadata")
    if not (math.isfinite(info.rate_hz) and info.rate_hz > 0):
        raise ExportError(f"metadata 'rate_hz': expected a positive number, found {info.rate_hz!r}")
    if not 1 <= len(info.systems) <= 2:
        raise ExportError(
            f"metadata 'systems': expected a list of 1 or 2 systems, found {meta.get('systems')!r}"
        )
    for i, system in enumerate(info.systems):
        if not system.name:
            raise ExportError(f"metadata 'systems[{i}]': expected a named system")
        for key in ("m", "b", "k", "G"):
            if not math.isfinite(getattr(system, key)):
                raise ExportError(
                    f"metadata 'systems[{i}].{key}': expected a finite number, found "
                    f"{getattr(system, key)!r}"
                )
    if len(info.systems) == 2 and info.switch_time_s is None:
        raise ExportError("metadata 'switch_time_s': a two-system trial needs its switch time")
    if info.switch_time_s is not None and not math.isfinite(info.switch_time_s):
        raise ExportError(f"metadata 'switch_time_s': expected a number of seconds, found "
                          f"{info.switch_time_s!r}")  # fmt: skip
    return info


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def problem_text(exc: BaseException, source: TrialSource) -> str:
    """One line for a problem listing, without the file's full path (the listing names it)."""
    return _first_line(exc).replace(f"{source.path}: ", "").replace(source.path, "the file")


# --------------------------------------------------------------------- output and workers


def prepare_out(out: str | Path, study: str | Path, *, force: bool) -> Path:
    """Create ``out`` (or accept it empty, or non-empty with ``force``) and return it.

    Raises
    ------
    ExportError
        ``out`` is inside the study or the study inside ``out`` (even with ``force``: an
        export never writes among a participant's recordings), ``out`` is a file, or a
        non-empty folder without ``force``.
    """
    out = Path(out)
    study_root = Path(study).resolve()
    target = out.resolve()
    if target == study_root or study_root in target.parents or target in study_root.parents:
        raise ExportError(
            f"{out}: the export folder must lie outside the study {study}, found them nested"
        )
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: expected a folder for the export, found a file")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ExportError(
            f"{out}: the export folder is not empty; choose another one or pass force=True "
            "to write over it"
        )
    out.mkdir(parents=True, exist_ok=True)
    return out


def parallel_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    jobs: int | None,
    progress: Progress | None,
    stage: str,
) -> list[Any]:
    """``[fn(item) for item in items]`` on ``jobs`` worker processes, in input order.

    ``fn`` must be a module-level function; ``jobs`` 1 runs in this process.  ``progress``
    is called as items finish.
    """
    n = jobs or os.cpu_count() or 1
    if n < 1:
        raise ExportError(f"jobs: expected at least 1, found {jobs}")
    total = len(items)
    if progress is not None:
        progress(stage, 0, total)
    if n == 1 or total <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(fn(item))
            if progress is not None:
                progress(stage, i + 1, total)
        return out
    results: list[Any] = [None] * total
    pool = ProcessPoolExecutor(
        max_workers=min(n, total), initializer=exit_with_parent, initargs=(os.getpid(),)
    )
    with pool:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        for done, future in enumerate(as_completed(futures), start=1):
            results[futures[future]] = future.result()
            if progress is not None:
                progress(stage, done, total)
    return results


def guarded(fn: Callable[[LoadedTrial], Any], source: TrialSource) -> Any:
    """``fn(load_trial(source))``, or a :class:`Problem` if the trial cannot be exported."""
    try:
        return fn(load_trial(source))
    except MotorlabError as exc:
        return Problem(source.name, problem_text(exc, source))


def export_trials(
    study: str | Path,
    out: str | Path,
    write: Callable[[LoadedTrial], Any],
    *,
    jobs: int | None,
    force: bool,
    progress: Progress | None,
) -> tuple[StudyScan, Path, list[Any], list[Problem]]:
    """Scan ``study``, prepare ``out`` and run ``write`` on every trial in parallel.

    Returns the scan, the output folder, ``write``'s results of the trials exported (in study
    order) and the problems (the scan's, then each trial left out).
    """
    scan = scan_study(study)
    out = prepare_out(out, study, force=force)
    results = parallel_map(
        functools.partial(guarded, write), scan.trials, jobs=jobs, progress=progress,
        stage="trials",
    )  # fmt: skip
    problems = list(scan.problems) + [r for r in results if isinstance(r, Problem)]
    return scan, out, [r for r in results if not isinstance(r, Problem)], problems


def column_texts(samples: np.ndarray, *, microseconds: tuple[str, ...] = ()) -> list[list[str]]:
    """Each field of ``samples`` as text: floats as the shortest text that reads back as the
    same float64 (so a reader gets every sample exactly), integers as they are, the fields in
    ``microseconds`` with six decimals."""
    columns = []
    for name in samples.dtype.names:
        values = samples[name].tolist()
        if name in microseconds:
            columns.append([f"{v:.6f}" for v in values])
        elif samples[name].dtype.kind == "f":
            columns.append([repr(v) for v in values])
        else:
            columns.append([str(v) for v in values])
    return columns


def tsv_cell(value: Any, where: str) -> str:
    """Text of one TSV cell (None -> ``n/a``); tabs and line breaks are refused."""
    text = "n/a" if value is None else str(value)
    if any(c in text for c in "\t\r\n"):
        raise ExportError(f"{where}: tabs and line breaks cannot go in a TSV cell, found {text!r}")
    return text
