"""What the resonance report reads from the study folder, and the task's report writer.

The report's builder does not read trial files; :func:`study_extras` does (example catch
trials, loop timing and safety events, seating orders) and hands it plain arrays.
:func:`write_resonance_report` is the task's ``write_report`` hook: it finds the study folder
and the protocol of a results folder, loads the tables, gathers the extras and writes each file.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from motorlab.errors import MotorlabError, ProtocolError, UsageError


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
    data : motorlab.tasks.resonance.report_data.ResultsData
        The loaded results (they choose the example trials, see :func:`example_choices`).
    example : (participant, seating, run), optional
        The catch trial to show for that seating instead of the representative one.
        Per-session loop timing and safety figures come from its ``sessions.csv``, which the
        analysis computed while it read every trial; only the example trials are read again.

    Returns
    -------
    motorlab.tasks.resonance.report_data.StudyExtras
        Never raises on damaged data: unreadable files are skipped (the analysis lists them).
    """
    from motorlab.recording import read_trial
    from motorlab.recording.layout import run_files
    from motorlab.recording.trialmeta import trial_meta_from_dict
    from motorlab.tasks.resonance.report_data import ExampleTrial, SessionQuality, StudyExtras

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
                trial = read_trial(path)  # not `record`: the analysis's is needed below
            except (MotorlabError, OSError):
                continue
            text = trial.attachments.get("protocol.yaml")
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


def write_resonance_report(
    results: str | Path,
    outputs: Sequence[str | Path],
    *,
    study: str | Path | None = None,
    protocol: str | Path | None = None,
    example: str | tuple[str, str, int] | None = None,
):
    """Load a resonance results folder, gather the study extras, and write each output.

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
    example : str or (participant, seating, run), optional
        The example catch trial of that seating, as ``PARTICIPANT:SEATING:RUN`` text
        (:func:`parse_example`) or parsed (default: a representative one).

    Returns
    -------
    motorlab.report.output.ReportWritten
        The files written in the order given, those that replaced an existing file, and what
        the report had to leave out.
    """
    from motorlab.report.output import check_outputs, write_documents
    from motorlab.tasks.resonance.report import build_report
    from motorlab.tasks.resonance.report_data import StudyExtras, load_results

    paths = check_outputs(outputs)
    if isinstance(example, str):
        example = parse_example(example)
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
    return write_documents(build_report(data, extras), paths)
