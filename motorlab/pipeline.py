"""Glue across rooms: study-side material for the report, and the simulate-analyse-report demo.

The report room does not read trial files; :func:`study_extras` does (example catch trials,
loop timing and safety events, seating orders) and hands the report plain arrays.
:func:`run_demo` chains a simulated study (:func:`motorlab.session.simulate.simulate_study`, or
:func:`motorlab.tasks.reaching.simulate.simulate_reaching_study`), its batch analysis and
:func:`write_report`.  Only :mod:`motorlab.cli` imports this module.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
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


def study_extras(study: str | Path, data, *, example: tuple[str, str, int] | None = None):
    """Read what the report shows from the study folder itself.

    Parameters
    ----------
    study : path-like
        The study folder the results were computed from.
    data : motorlab.report.data.ResultsData
        The loaded results (they choose the example trials, see :func:`example_choices`).
    example : (participant, seating, run), optional
        The catch trial to show for that seating instead of the representative one.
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
    wanted = example_choices(data, example=example)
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


def parse_example(text: str) -> tuple[str, str, int]:
    """``PARTICIPANT:SEATING:RUN`` (e.g. ``P03:S1:45``) as (participant, seating, run).

    Raises
    ------
    UsageError
        Not three fields, or a run that is not a positive whole number.
    """
    parts = str(text).split(":")
    if len(parts) != 3 or not all(parts) or not parts[2].isdigit() or int(parts[2]) < 1:
        raise UsageError(
            f"example: expected PARTICIPANT:SEATING:RUN such as P03:S1:45, found {text!r}"
        )
    return parts[0], parts[1], int(parts[2])


def example_choices(data, *, example: tuple[str, str, int] | None = None):
    """seating -> (participant, run) of the catch trial to show.

    By default a representative trial: among the seating's analysed catch trials to a system
    other than the nominal (they show the estimators disagreeing most), the one whose single-
    trial tau (first estimator) is closest to the median of them all; ties go to the first
    participant and run.  ``example`` picks one seating's trial instead.

    Raises
    ------
    UsageError
        ``example`` names no analysed catch trial of the results.
    """
    t = data.trials
    t = t[(t["kind"] == "catch") & ~t["excluded"]]
    estimators = data.estimators
    if estimators and "estimator" in t:
        first = t[t["estimator"] == estimators[0]]
        t = first if len(first) else t
    out = {}
    for seating in data.seatings:
        rows = t[t["seating"] == seating].sort_values(["participant", "run"])
        if not len(rows):
            continue
        nominal = None
        if data.protocol is not None and seating in data.protocol.seating_ids:
            nominal = data.protocol.seating(seating).nominal
        varied = rows[rows["system"] != nominal] if nominal else rows
        pick = varied if len(varied) else rows
        tau = pick["tau_per_s"].astype(float)
        if tau.notna().any():
            distance = (tau - tau.median()).abs()
            pick = pick.assign(_d=distance).sort_values(["_d", "participant", "run"])
        out[seating] = (str(pick["participant"].iloc[0]), int(pick["run"].iloc[0]))
    if example is not None:
        pid, seating, run = example
        hit = t[(t["participant"].astype(str) == pid) & (t["seating"].astype(str) == seating)
                & (t["run"].astype(int) == int(run))]  # fmt: skip
        if not len(hit):
            raise UsageError(
                f"example {pid}:{seating}:{run}: no analysed catch trial of participant {pid} "
                f"in seating {seating} has run {run}"
            )
        out[seating] = (pid, int(run))
    return out


def resolve_protocol(results: str | Path, study: str | Path | None, protocol: str | Path | None):
    """The protocol the study ran: the file given, else the one attached to a trial file.

    Falls back to the shipped protocol of the same name when its SHA-256 matches the
    analysis's; returns None when none can be found (the report then leaves the systems out).
    """
    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.recording import read_trial
    from motorlab.tasks import load_protocol, loads_protocol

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
    example: tuple[str, str, int] | None = None,
) -> ReportWritten:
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
    example : (participant, seating, run), optional
        The example catch trial of that seating (default: a representative one).

    Returns
    -------
    ReportWritten
        The files written in the order given, those that replaced an existing file, and what
        the report had to leave out.
    """
    from motorlab.report import build_report, load_results, write_html, write_pdf
    from motorlab.report.data import StudyExtras
    from motorlab.tasks.reaching.report import read_task

    paths = check_outputs(outputs)
    if read_task(results) == "reaching":
        return write_reaching_report(results, paths, study=study, protocol=protocol)
    folder = study_folder(results, study)
    proto = resolve_protocol(results, folder, protocol)
    data = load_results(results, protocol=proto)
    if folder is not None:
        extras = study_extras(folder, data, example=example)
    else:
        if example is not None:
            example_choices(data, example=example)  # still refuse a trial that does not exist
        named = data.record.study
        extras = StudyExtras(
            note=f"The study folder {named} was not found." if named else "No study folder given."
        )
    report = build_report(data, extras)
    replaced = tuple(p for p in paths if p.exists())
    for p in paths:
        (write_pdf if p.suffix.lower() == ".pdf" else write_html)(report, p)
    return ReportWritten(tuple(paths), replaced, report.missing)


def reaching_extras(study: str | Path, data, *, protocol: str | Path | None = None):
    """Hand paths of a reaching study for the report (:class:`ReachingExtras`).

    The trials :func:`~motorlab.tasks.reaching.report.choose_paths` picks from ``data.trials`` are
    read from ``study`` (their ``file`` column, relative to the study folder): ``x_m``/``y_m``
    from the samples, ``start_m``/``target_m`` from the metadata, the circles' radii from the
    protocol (given, else the one attached to the first file read).  A file that cannot be
    read is named in ``notes``; it never stops the report.
    """
    from motorlab.recording import read_trial
    from motorlab.tasks import load_protocol, loads_protocol
    from motorlab.tasks.reaching.report import ReachingExtras, ReachPath, choose_paths

    study = Path(study)
    proto = load_protocol(protocol, task="reaching") if protocol is not None else None
    paths, failed = [], []
    for row in choose_paths(data.trials):
        path = study / str(row["file"])
        if not path.exists() and "/" not in str(row["file"]):  # a bare name: the layout's folder
            path = study / f"sub-{row['participant']}" / "ses-reach" / str(row["file"])
        try:
            record = read_trial(path)
        except (MotorlabError, OSError) as exc:
            failed.append(f"{row['file']}: {str(exc).splitlines()[0]}")
            continue
        if proto is None and record.attachments.get("protocol.yaml"):
            try:
                proto = loads_protocol(
                    record.attachments["protocol.yaml"],
                    filename=f"{path.name}:protocol.yaml",
                    task="reaching",
                )
            except ProtocolError:
                pass
        meta = record.metadata
        paths.append(
            ReachPath(
                participant=row["participant"],
                run=row["run"],
                group=row["group"],
                x_m=np.asarray(record.samples["x_m"], float),
                y_m=np.asarray(record.samples["y_m"], float),
                start_m=tuple(float(v) for v in meta["start_m"]),
                target_m=tuple(float(v) for v in meta["target_m"]),
                start_radius_m=proto.targets.start_radius_m if proto is not None else None,
                target_radius_m=proto.targets.target_radius_m if proto is not None else None,
            )
        )
    notes = []
    if failed:
        notes.append(
            f"{len(failed)} trial file(s) for the hand paths could not be read: "
            + "; ".join(failed[:3])
            + ("; ..." if len(failed) > 3 else "")
        )
    if data.trials is not None and not paths and not failed:
        notes.append("No trials to draw hand paths of (trials.csv has none).")
    return ReachingExtras(study=str(study), paths=tuple(paths), notes=tuple(notes))


def write_reaching_report(
    results: str | Path,
    outputs: Sequence[str | Path],
    *,
    study: str | Path | None = None,
    protocol: str | Path | None = None,
) -> ReportWritten:
    """:func:`write_report` for a results folder whose ``analysis.json`` has task reaching."""
    from motorlab.report import write_html, write_pdf
    from motorlab.tasks.reaching.report import (
        ReachingExtras,
        build_reaching_report,
        load_reaching_results,
    )

    paths = check_outputs(outputs)
    data = load_reaching_results(results)
    folder = Path(study) if study is not None else None
    if folder is None and data.record.study and Path(data.record.study).is_dir():
        folder = Path(data.record.study)
    if folder is not None and folder.is_dir():
        extras = reaching_extras(folder, data, protocol=protocol)
    else:
        named = str(folder) if folder is not None else data.record.study
        extras = ReachingExtras(
            notes=(
                f"The study folder {named} was not found, so the hand paths are left out."
                if named
                else "No study folder given (--study), so the hand paths are left out.",
            )
        )
    report = build_reaching_report(data, extras)
    replaced = tuple(p for p in paths if p.exists())
    for p in paths:
        (write_pdf if p.suffix.lower() == ".pdf" else write_html)(report, p)
    return ReportWritten(tuple(paths), replaced, report.missing)


@dataclass(frozen=True)
class ReportWritten:
    """What :func:`write_report` did: ``paths`` written, those of them that ``replaced`` an
    existing file, and the parts the report had to leave out (``missing``, one line each)."""

    paths: tuple[Path, ...]
    replaced: tuple[Path, ...]
    missing: tuple[str, ...]


#: The tasks ``motorlab demo`` can show.
DEMO_TASKS = ("resonance", "reaching")
#: The reaching demo's protocol: the smallest shipped one (280 reaches at 500 Hz: baseline, a
#: 30 deg rotation, clamp trials, wash-out).  The spontaneous-recovery design (740 reaches at
#: 1 kHz a participant) takes over 2 minutes for 3 participants on two cores, too long for a
#: demo; ``motorlab simulate`` runs it.
REACHING_DEMO_PROTOCOL = "reaching-rotation"
#: Participants of the reaching demo (at least 2, for the group fit).
REACHING_DEMO_PARTICIPANTS = 3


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
    task: str = "resonance",
    participants: int | None = None,
    seatings: Sequence[str] | None = None,
    blocks: int | None = None,
    protocol: str | Path | None = None,
    seed: int = 0,
    bootstrap: int | None = None,
    force: bool = False,
    jobs: int | None = None,
    on_start: Callable[[], None] | None = None,
) -> DemoResult:
    """Simulate a small study with a shipped protocol, analyse it, write both reports.

    Parameters
    ----------
    out : path-like
        Demo folder; gets ``study/``, ``results/``, ``report.html`` and ``report.pdf``.
    task : str
        ``"resonance"``: phenomenological participants (default 4) in seatings S1 and S5
        (default) of the shipped resonance protocol, 3 catch blocks (default).
        ``"reaching"``: reaching learners (default :data:`REACHING_DEMO_PARTICIPANTS`) through
        the shipped :data:`REACHING_DEMO_PROTOCOL`, analysed and reported as ``motorlab
        analyze`` and ``motorlab report`` do; ``seatings`` and ``blocks`` are refused.
    participants, seatings, blocks, seed
        Size of the simulated study, and the seed of schedules and participants.
    protocol : path-like, optional
        Another protocol file of the task (default: the shipped one).
    bootstrap : int, optional
        Bootstrap resamples per fit (default: the analysis's own, as ``motorlab analyze``).
    force : bool
        Replace an existing non-empty ``out`` (otherwise a :class:`UsageError`).
    jobs : int, optional
        Worker processes for simulation and analysis.
    on_start : callable, optional
        Called once the arguments are checked, before anything is written.

    Raises
    ------
    UsageError
        An unknown ``task``, options the task does not have, or a non-empty ``out`` without
        ``force``.
    """
    import shutil

    from motorlab.errors import did_you_mean
    from motorlab.protocol.describe import shipped_protocol_path
    from motorlab.tasks import load_protocol

    if task not in DEMO_TASKS:
        raise UsageError(
            f"task: expected one of {', '.join(DEMO_TASKS)}, found {task!r}"
            + did_you_mean(task, DEMO_TASKS)
        )
    if participants is not None and (isinstance(participants, bool) or participants < 1):
        raise UsageError(f"participants: expected at least 1, found {participants!r}")
    if task == "reaching" and seatings:
        raise UsageError("seatings: a reaching study has no seatings")
    if task == "reaching" and blocks is not None:
        raise UsageError("blocks: a reaching study has no catch blocks")
    if protocol is not None:
        protocol_path = Path(protocol)
    elif task == "reaching":
        protocol_path = shipped_protocol_path(REACHING_DEMO_PROTOCOL)
    else:
        protocol_path = shipped_protocol_path()
    # a wrong protocol or option is refused before anything is replaced
    load_protocol(protocol_path, task=task)
    if task == "reaching":
        from motorlab.tasks.reaching.batch import ReachingOptions as Options
    else:
        from motorlab.analysis.batch import AnalysisOptions as Options
    # None: the defaults of `motorlab analyze` for the task
    options = Options() if bootstrap is None else Options(bootstrap=bootstrap)
    out = Path(out)
    occupied = out.exists() and (not out.is_dir() or any(out.iterdir()))
    if occupied and not force:
        raise UsageError(
            f"{out}: expected a new or empty folder, found existing content; "
            "pass --force to replace it or choose another --out"
        )
    if on_start is not None:
        on_start()
    if occupied:
        if out.is_dir():
            shutil.rmtree(out)
        else:
            out.unlink()
    out.mkdir(parents=True, exist_ok=True)
    study, results = out / "study", out / "results"
    t0 = time.perf_counter()
    if task == "reaching":
        from motorlab.tasks.reaching.batch import analyze_reaching_study, write_reaching_results
        from motorlab.tasks.reaching.simulate import simulate_reaching_study

        n = REACHING_DEMO_PARTICIPANTS if participants is None else participants
        simulate_reaching_study(protocol_path, study, participants=n, seed=seed, jobs=jobs)
        t1 = time.perf_counter()
        write_reaching_results(analyze_reaching_study(study, options=options, jobs=jobs), results)
    else:
        from motorlab.analysis.batch import analyze_study, write_results
        from motorlab.session.simulate import simulate_study

        simulate_study(
            protocol_path,
            study,
            participants=4 if participants is None else participants,
            seatings=list(seatings or ("S1", "S5")),
            blocks=3 if blocks is None else blocks,
            seed=seed,
            jobs=jobs,
        )
        t1 = time.perf_counter()
        write_results(analyze_study(study, options=options, jobs=jobs), results)
    t2 = time.perf_counter()
    html, pdf = out / "report.html", out / "report.pdf"
    write_report(results, [html, pdf], study=study, protocol=protocol_path)  # either task's report
    t3 = time.perf_counter()
    return DemoResult(study, results, html, pdf, t1 - t0, t2 - t1, t3 - t2)
