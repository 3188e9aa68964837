"""Glue across rooms: study-side material for the report, and the simulate-analyse-report demo.

The report room does not read trial files; :func:`study_extras` does (example catch trials,
loop timing and safety events, seating orders) and hands the report plain arrays.
:func:`run_demo` chains :func:`motorlab.session.simulate.simulate_study`, the batch analysis
and :func:`write_report`.  Only :mod:`motorlab.cli` imports this module.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motorlab.errors import MotorlabError, ProtocolError, UsageError

REPORT_SUFFIXES = (".html", ".pdf")


def _read_json(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


def _session_dirs(study: Path):
    for sub in sorted(study.glob("sub-*")):
        for ses in sorted(sub.glob("ses-*")):
            if ses.is_dir():
                yield sub.name[4:], ses.name[4:], ses


def study_extras(study: str | Path, data):
    """Read what the report shows from the study folder itself.

    Parameters
    ----------
    study : path-like
        The study folder the results were computed from.
    data : motorlab.report.data.ResultsData
        The loaded results (chooses the example trials: per seating, the first non-excluded
        catch trial of the first participant, preferring a catch to a non-nominal system).
        Per-session loop timing and safety figures come from its ``sessions.csv``, which the
        analysis computed while it read every trial; only the example trials are read again.

    Returns
    -------
    motorlab.report.data.StudyExtras
        Never raises on damaged data: unreadable files are skipped (the analysis lists them).
    """
    from motorlab.recording import read_trial
    from motorlab.recording.layout import run_files
    from motorlab.recording.trialmeta import trial_meta_from_dict
    from motorlab.report.data import ExampleTrial, SessionQuality, StudyExtras

    study = Path(study)
    if not study.is_dir():
        return StudyExtras(study=str(study), note=f"Study folder {study} not found.")
    quality = _sessions_table(data)
    orders: dict[str, list[str]] = {}
    modes: set[str] = set()
    sessions = []
    examples: dict[str, ExampleTrial] = {}
    wanted = _example_choices(data)
    for pid, seating, folder in _session_dirs(study):
        manifest = _read_json(folder / "session.json") or {}
        schedule = manifest.get("schedule", {}) if isinstance(manifest, dict) else {}
        if schedule.get("seating_order") and pid not in orders:
            orders[pid] = [str(s) for s in schedule["seating_order"]]
        if schedule.get("order_mode"):
            modes.add(str(schedule["order_mode"]))
        q = quality.get((pid, seating), {})
        criterion = manifest.get("criterion") or {}
        outcome = criterion.get("outcome", "") if isinstance(criterion, dict) else ""
        sessions.append(
            SessionQuality(
                participant=pid,
                seating=seating,
                status=str(manifest.get("status", "no manifest")),
                trials=len(list(folder.glob("*.mcap"))),
                day=schedule.get("day"),
                device=str(manifest.get("device", "")),
                period_median_s=_finite(q.get("period_median_s")),
                period_p99_s=_finite(q.get("period_p99_s")),
                period_max_s=_finite(q.get("period_max_s")),
                overruns=int(q.get("overruns", 0) or 0),
                safety_events=int(q.get("safety_events", 0) or 0),
                aborts=int(q.get("aborts", 0) or 0),
                excluded=int(
                    (q.get("catch_trials", 0) or 0) - (q.get("catch_trials_analysed", 0) or 0)
                ),
                criterion=str(outcome),
            )
        )
    for seating, (pid, run) in wanted.items():
        folder = study / f"sub-{pid}" / f"ses-{seating}"
        found = run_files(folder, int(run)) if folder.is_dir() else []
        for path in (p for p in found if p.name.endswith("_catch.mcap")):
            try:
                record = read_trial(path)
                meta = trial_meta_from_dict(record.metadata, where=path.name)
            except (MotorlabError, OSError):
                continue
            if meta.switch_time_s is None:
                continue
            examples[seating] = ExampleTrial(
                participant=pid,
                seating=seating,
                system=meta.level or "",
                run=int(run),
                t_s=np.asarray(record.samples["t_s"], float),
                x1_m=np.asarray(record.samples["x1_m"], float),
                rate_hz=meta.rate_hz,
                switch_time_s=meta.switch_time_s,
            )
    return StudyExtras(
        study=str(study),
        examples=examples,
        sessions=tuple(sessions),
        seating_orders=orders,
        order_mode=", ".join(sorted(modes)),
    )


def _sessions_table(data) -> dict[tuple[str, str], dict]:
    """(participant, seating) -> the row of the results' sessions.csv (empty if absent)."""
    import pandas as pd

    path = Path(data.folder) / "sessions.csv"
    if not path.is_file():
        return {}
    frame = pd.read_csv(path)
    return {(str(r["participant"]), str(r["seating"])): r for r in frame.to_dict("records")}


def _finite(value) -> float | None:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def _example_choices(data) -> dict[str, tuple[str, int]]:
    """seating -> (participant, run) of the catch trial to show."""
    t = data.trials
    t = t[(t["kind"] == "catch") & ~t["excluded"]]
    out = {}
    for seating in data.seatings:
        rows = t[t["seating"] == seating].sort_values(["participant", "run"])
        if not len(rows):
            continue
        nominal = None
        if data.protocol is not None and seating in data.protocol.seating_ids:
            nominal = data.protocol.seating(seating).nominal
        first_pid = rows["participant"].iloc[0]
        mine = rows[rows["participant"] == first_pid]
        # A catch to a system other than the nominal shows the estimators disagreeing most.
        varied = mine[mine["system"] != nominal] if nominal else mine
        pick = varied if len(varied) else mine
        out[seating] = (str(first_pid), int(pick["run"].iloc[0]))
    return out


def resolve_protocol(results: str | Path, study: str | Path | None, protocol: str | Path | None):
    """The protocol the study ran: the file given, else the one attached to a trial file.

    Falls back to the shipped protocol of the same name when its SHA-256 matches the
    analysis's; returns None when none can be found (the report then leaves the systems out).
    """
    from motorlab.protocol import load_protocol, loads_protocol
    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.recording import read_trial

    if protocol is not None:
        return load_protocol(protocol)
    from motorlab.analysis.results import read_record

    record = read_record(Path(results) / "analysis.json")
    if study is not None and Path(study).is_dir():
        for path in sorted(Path(study).glob("sub-*/ses-*/*.mcap"))[:20]:
            try:
                record = read_trial(path)
            except (MotorlabError, OSError):
                continue
            text = record.attachments.get("protocol.yaml")
            if text:
                return loads_protocol(text, filename=f"{path.name}:protocol.yaml")
    try:
        shipped = load_protocol(shipped_protocol_path(record.protocol_name))
    except ProtocolError:
        return None
    return shipped if shipped.sha256 == record.protocol_sha256 else None


def study_folder(results: str | Path, study: str | Path | None) -> Path | None:
    """The study folder: the one given, else the one ``analysis.json`` names (if it exists)."""
    if study is not None:
        return Path(study)
    from motorlab.analysis.results import read_record

    named = Path(read_record(Path(results) / "analysis.json").study)
    return named if named.is_dir() else None


def check_outputs(outputs: Sequence[str | Path]) -> list[Path]:
    """Validate report output names (.html or .pdf) before any work is done."""
    if not outputs:
        raise UsageError("outputs: expected at least one report file (.html or .pdf)")
    paths = [Path(p) for p in outputs]
    for p in paths:
        if p.suffix.lower() not in REPORT_SUFFIXES:
            raise UsageError(
                f"{p}: expected a report file name ending in .html or .pdf, found "
                f"'{p.suffix or 'no suffix'}'"
            )
    return paths


def write_report(
    results: str | Path,
    outputs: Sequence[str | Path],
    *,
    study: str | Path | None = None,
    protocol: str | Path | None = None,
) -> list[Path]:
    """Load a results folder, gather the study extras, and write each output (.html/.pdf).

    Parameters
    ----------
    results : path-like
        Folder written by ``motorlab analyze``.
    outputs : sequence of path-like
        Report files; the suffix picks the format (``.html`` or ``.pdf``).
    study : path-like, optional
        The study folder (default: the one ``analysis.json`` names, when it exists).
    protocol : path-like, optional
        The protocol file (default: attached to the trial files, else the shipped one).

    Returns
    -------
    list of Path
        The files written, in the order given.
    """
    from motorlab.report import build_report, load_results, write_html, write_pdf
    from motorlab.report.data import StudyExtras

    paths = check_outputs(outputs)
    folder = study_folder(results, study)
    proto = resolve_protocol(results, folder, protocol)
    data = load_results(results, protocol=proto)
    extras = study_extras(folder, data) if folder is not None else StudyExtras()
    report = build_report(data, extras)
    for p in paths:
        (write_pdf if p.suffix.lower() == ".pdf" else write_html)(report, p)
    return paths


@dataclass(frozen=True)
class DemoResult:
    """Where :func:`run_demo` wrote things, and how long each stage took (s)."""

    study: Path
    results: Path
    html: Path
    pdf: Path
    simulate_s: float
    analyze_s: float
    report_s: float


def run_demo(
    out: str | Path,
    *,
    participants: int = 4,
    seatings: Sequence[str] = ("S1", "S5"),
    blocks: int = 3,
    seed: int = 0,
    force: bool = False,
    jobs: int | None = None,
) -> DemoResult:
    """Simulate a small study with the shipped protocol, analyse it, write both reports.

    Parameters
    ----------
    out : path-like
        Demo folder; gets ``study/``, ``results/``, ``report.html`` and ``report.pdf``.
    participants, seatings, blocks, seed
        Size of the simulated study (phenomenological participants).
    force : bool
        Replace an existing non-empty ``out`` (otherwise a :class:`UsageError`).
    jobs : int, optional
        Worker processes for simulation and analysis.
    """
    import shutil

    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.session.simulate import simulate_study

    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not force:
            raise UsageError(
                f"{out}: expected a new or empty folder, found existing content; "
                "pass --force to replace it or choose another --out"
            )
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    protocol_path = shipped_protocol_path()
    study, results = out / "study", out / "results"
    t0 = time.perf_counter()
    simulate_study(
        protocol_path,
        study,
        participants=participants,
        seatings=list(seatings),
        blocks=blocks,
        seed=seed,
        jobs=jobs,
    )
    t1 = time.perf_counter()
    _analyze(study, results, jobs=jobs)
    t2 = time.perf_counter()
    html, pdf = out / "report.html", out / "report.pdf"
    write_report(results, [html, pdf], study=study, protocol=protocol_path)
    t3 = time.perf_counter()
    return DemoResult(study, results, html, pdf, t1 - t0, t2 - t1, t3 - t2)


def _analyze(study: Path, results: Path, *, jobs: int | None) -> None:
    from motorlab.analysis.batch import analyze_study, write_results

    write_results(analyze_study(study, jobs=jobs), results)
