"""Export a study as Neurodata Without Borders (NWB 2.x) files, one per session, with pynwb.

::

    OUT/sub-<id>/sub-<id>_ses-<seating>_behavior.nwb     one file per session (DANDI's naming)
    OUT/problems.csv                                      the files left out, if any

No NWB extension covers haptic robots, so the mapping is onto core types only (NWB 2.10):

- the session: ``session_start_time`` is the session manifest's ``created_utc``; each trial is
  a row of the trials table, placed at its recorded start (``started_utc``) or, for a trial
  file that carries no clock time, right after the previous trial;
- what the device measured (``acquisition``): the hand position as a ``SpatialSeries`` in a
  ``Position`` container, the hand velocity;
- what was pushed to the participant (``stimulus``): the force commanded to the handle, and
  what the screen showed (the virtual block, or the reaching cursor);
- what the task computed (``processing/behavior``): the virtual system's state and force (or the
  reaching field's force), the per-tick phase and state codes; ``processing/misc`` the
  measured loop timing of paced trials;
- events (``/events``): one ``EventsTable`` per event type, each row linked to its trial; the
  session manifest's log (a dropped trial's safety trip among it) in ``session_<type>``;
- the attempts the session dropped (no trial file): ``processing/behavior/dropped_attempts``,
  one row each with status ``dropped``, its reason and the manifest's time;
- the protocol: its YAML text byte for byte in ``/general/protocol``, its SHA-256 in
  ``experiment_description``.

Every tick keeps its real time: a paced trial's ticks are placed by the loop periods the file
records, not by the nominal rate.  See ``docs/export.md`` for the whole mapping.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import uuid
from collections import defaultdict
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.errors import ExportError, MotorlabError
from motorlab.export.common import (
    DroppedAttempt,
    ExportResult,
    LoadedTrial,
    Problem,
    Progress,
    TrialSource,
    dropped_by_session,
    load_trial,
    parallel_map,
    problem_text,
    scan_study,
    study_participants,
    unverified_of,
)
from motorlab.export.nwb_tables import (  # noqa: F401  (some keep their old import path)
    EVENT_DESCRIPTIONS,
    FORCE_SENT,
    dropped_table,
    events_tables,
    finite,
    loop_timing,
    metadata_number,
    metadata_text,
    session_events,
    task_series,
    trial_row,
    trials_table,
    utc_time,
)
from motorlab.export.outdir import staged_out
from motorlab.export.tabular import _write_problems as write_problems
from motorlab.export.view import Views
from motorlab.recording.layout import StudyLayout

#: What ``motorlab export --to nwb`` says when pynwb is not installed.
INSTALL_HINT = 'NWB export needs pynwb: pip install "motorlab[nwb]"'

#: The device string's kind (before any ``:``) -> its manufacturer, where motorlab knows it.
MANUFACTURERS = {
    "forcedimension": "Force Dimension",
    "openhaptics": "3D Systems",
    "haply": "Haply Robotics",
    "sim": "none (a simulated participant in motorlab)",
    "mouse": "none (a computer mouse, no force)",
}


def session_nwb_name(participant: str, seating: str) -> str:
    """A session's NWB file, relative to the export folder (the naming ``dandi organize``
    gives a behaviour-only file)."""
    return f"sub-{participant}/sub-{participant}_ses-{seating}_behavior.nwb"


def _pynwb():
    try:
        import pynwb
    except ImportError:
        raise ExportError(INSTALL_HINT) from None
    return pynwb


def export_nwb(
    study: str | Path,
    out: str | Path,
    *,
    views: Views,
    jobs: int | None = None,
    force: bool = False,
    allow_unverified: bool = False,
    progress: Progress | None = None,
) -> ExportResult:
    """Write one NWB file per session of ``study``.

    Each file holds the session's verified trials (every task: resonance and reaching) as
    described in the module docstring and ``docs/export.md``.  Trials that cannot be verified
    or read are left out as for every export; a session whose every trial is left out has no
    file.  Parameters, return value and errors as :func:`motorlab.export.bids.export_bids`;
    ``progress("sessions", done, total)``.

    Raises
    ------
    ExportError
        pynwb is not installed (naming ``pip install "motorlab[nwb]"``), or as every export.
    """
    _pynwb()
    scan = scan_study(study, views=views, allow_unverified=allow_unverified)
    rows, participants_problem = study_participants(study, "the subjects have ids only")
    sessions: dict[tuple[str, str], list[TrialSource]] = defaultdict(list)
    for source in scan.trials:
        sessions[(source.participant, source.seating)].append(source)
    dropped = dropped_by_session(scan)
    layout = StudyLayout(Path(study))
    jobs_list = [
        {
            "sources": sessions.get(key, []),
            "dropped": dropped.get(key, []),
            "views": scan.views,
            "manifest": scan.manifests.get(key),
            "manifest_name": layout.manifest_path(*key).relative_to(Path(study)).as_posix(),
            "subject": rows.get(key[0], {}),
        }
        # a session with dropped attempts only has a job too: its problem line says so
        for key in [*sessions, *(k for k in dropped if k not in sessions)]
    ]
    with staged_out(out, study, force=force, to="nwb") as folder:
        results = parallel_map(
            functools.partial(_nwb_session, out=str(folder)),
            jobs_list,
            jobs=jobs,
            progress=progress,
            stage="sessions",
        )
        problems = list(scan.problems)
        if participants_problem is not None:
            problems.append(participants_problem)
        problems += [p for r in results for p in r["problems"]]
        unverified = unverified_of(scan, problems)
        trials = sum(r["trials"] for r in results)
        files = sum(1 for r in results if r["trials"])
        files += write_problems(folder, problems, unverified)
    return ExportResult("nwb", Path(out), trials, files, tuple(problems), unverified)


# ------------------------------------------------------------------------------ one session


def _nwb_session(job: dict, *, out: str) -> dict[str, Any]:
    """Load a session's trials and write its NWB file (in a worker).  When no file is
    written, its dropped attempts (which only the file would hold) are one problem line."""
    result = _write_session(job, out=out)
    if not result["trials"] and job.get("dropped"):
        n = len(job["dropped"])
        result["problems"].append(Problem(job["manifest_name"], (
            f"{n} dropped attempt{'s' if n > 1 else ''} in no NWB file: the session has no "
            "trial file it could be written with (the other exports list them)"
        )))  # fmt: skip
    return result


def _write_session(job: dict, *, out: str) -> dict[str, Any]:
    sources: list[TrialSource] = job["sources"]
    problems: list[Problem] = []
    loaded: list[LoadedTrial] = []
    for source in sources:
        try:
            trial = load_trial(source, job["views"])
            if loaded and trial.task != loaded[0].task:
                raise ExportError(f"a {trial.task} trial in a {loaded[0].task} session; left out")
            if loaded and trial.info.protocol_sha256 != loaded[0].info.protocol_sha256:
                raise ExportError(
                    "its protocol (SHA-256 "
                    f"{trial.info.protocol_sha256[:12]}) differs from the session's "
                    f"({loaded[0].info.protocol_sha256[:12]}); left out"
                )
            trial_row(trial)  # its trials-table row: metadata of the wrong type is refused here
        except MotorlabError as exc:
            problems.append(Problem(source.name, problem_text(exc, source)))
            continue
        loaded.append(trial)
    if not loaded:
        return {"trials": 0, "problems": problems}
    manifest = _manifest(job["manifest"])
    try:
        start = session_start(manifest, loaded)
    except ExportError as exc:
        problems += [Problem(t.source.name, str(exc)) for t in loaded]
        return {"trials": 0, "problems": problems}
    first = loaded[0].source
    path = Path(out) / session_nwb_name(first.participant, first.seating)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        image = nwb_bytes(
            build_nwbfile(loaded, manifest, start, job["subject"], job.get("dropped", ()))
        )
    except (TypeError, ValueError) as exc:
        # pynwb refuses a value (its docval checks): the session, not the export, is lost.
        if isinstance(exc, MotorlabError):
            raise
        why = f"its session cannot be written as NWB ({problem_text(exc, first)})"
        return {"trials": 0, "problems": problems + [Problem(t.source.name, why) for t in loaded]}
    with path.open("wb") as fh:
        fh.write(image)
        fh.flush()
        os.fsync(fh.fileno())
    return {"trials": len(loaded), "problems": problems}


def nwb_bytes(nwbfile) -> bytes:
    """The HDF5 file of ``nwbfile``, built in memory.

    The file goes to disk with one plain write: a full disk is then an ordinary ``OSError``
    (HDF5 writing to disk itself reports it from its object destructors, as a traceback on
    stderr, and may take the process down).
    """
    import io

    import h5py
    from pynwb import NWBHDF5IO

    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as h5, NWBHDF5IO(file=h5, mode="w") as nwb_io:
        nwb_io.write(nwbfile)
    return buffer.getvalue()


def _manifest(raw: bytes | None) -> dict:
    """The session manifest as a dict (the scan already parsed it once), or {}."""
    if raw is None:
        return {}
    data = json.loads(raw.decode("utf-8"))
    return data if isinstance(data, dict) else {}


def _trial_utc(trial: LoadedTrial) -> datetime | None:
    started = getattr(trial.info, "started_utc", "") or trial.record.metadata.get("started_utc")
    return utc_time(started)


def session_start(manifest: dict, trials: list[LoadedTrial]) -> datetime:
    """The session's start: the manifest's ``created_utc``, else its first trial's start.

    Raises
    ------
    ExportError
        Neither holds a usable time (a reaching trial file carries no clock time).
    """
    created = utc_time(manifest.get("created_utc"))
    if created is not None:
        return created
    starts = [t for t in (_trial_utc(trial) for trial in trials) if t is not None]
    if starts:
        return min(starts)
    raise ExportError(
        "no session start time: no usable session manifest 'created_utc' and no trial "
        "start time; an NWB file needs one"
    )


def tick_times(trial: LoadedTrial) -> tuple[np.ndarray, str]:
    """A trial's tick times (s since its first tick) and where they come from.

    A paced trial records each tick's actual period (``timing.period_s``): tick ``i`` started
    ``sum(period_s[1 : i + 1])`` after tick 0.  Unpaced (simulated) trials, and any whose
    timing is not one positive finite period per tick, keep the recorded ``t_s``.
    """
    record = trial.record
    timing = record.timing
    n = record.n_ticks
    if len(timing) == n and n:
        periods = timing["period_s"][1:]
        if np.all(np.isfinite(periods)) and np.all(periods > 0):
            return np.concatenate([[0.0], np.cumsum(periods)]), "measured loop periods"
    return record.samples["t_s"] - (record.samples["t_s"][0] if n else 0.0), "recorded t_s"


def _session_times(
    trials: list[LoadedTrial], start: datetime
) -> list[tuple[float, np.ndarray, str, str]]:
    """Per trial: (start time in session seconds, tick times in session seconds, where the
    tick times come from, where the start comes from).

    A trial starts at its recorded ``started_utc`` unless that is missing or would overlap
    the previous trial (a clock set back); it then starts one tick after the previous one's
    last tick.  So every time series is increasing.
    """
    out = []
    free = 0.0  # the earliest a trial may start: one period after the previous last tick
    for trial in trials:
        ticks, clock = tick_times(trial)
        began = _trial_utc(trial)
        offset = (began - start).total_seconds() if began is not None else math.nan
        if math.isfinite(offset) and offset >= free:
            origin = "started_utc"
        else:
            offset = free
            origin = "after the previous trial" + (
                "" if began is None else " (its started_utc overlaps it)"
            )
        times = offset + ticks
        period = 1.0 / trial.info.rate_hz
        free = float(times[-1]) + period if len(times) else offset
        out.append((offset, times, clock, origin))
    return out


def build_nwbfile(
    trials: list[LoadedTrial],
    manifest: dict,
    start: datetime,
    subject: dict[str, str],
    dropped: Sequence[DroppedAttempt] = (),
):
    """The ``pynwb.NWBFile`` of one session's trials (all of one task, in run order) and of
    the attempts it dropped (``processing/behavior/dropped_attempts``)."""
    pynwb = _pynwb()
    from pynwb.file import Subject

    from motorlab import __version__

    first = trials[0]
    info = first.info
    task = first.task
    participant, seating = first.source.participant, first.source.seating
    protocol_text = first.record.attachments.get("protocol.yaml", b"")
    try:
        protocol = protocol_text.decode("utf-8")
    except UnicodeDecodeError:
        protocol = ""
    checksum = hashlib.sha256(protocol_text).hexdigest() if protocol_text else ""
    sha = info.protocol_sha256
    described = (
        f"motorlab protocol '{info.protocol}' (SHA-256 of the protocol file: {sha or 'unknown'})"
    )
    if protocol:
        described += "; its YAML text is in /general/protocol" + (
            "" if checksum == sha else f" (that text's SHA-256: {checksum})"
        )
    identity = "\n".join([participant, seating, start.isoformat(), sha,
                          *(t.sha256 for t in trials)])  # fmt: skip
    nwbfile = pynwb.NWBFile(
        session_description=(
            f"motorlab {task} session '{seating}' of participant {participant}: "
            f"{len(trials)} trials of the protocol '{info.protocol}', recorded with the "
            f"device {info.device or 'unknown'}."
        ),
        identifier=str(uuid.uuid5(uuid.NAMESPACE_URL, "motorlab:" + identity)),
        session_start_time=start,
        session_id=seating,
        experiment_description=described,
        protocol=protocol or None,
        notes=(
            "Exported by motorlab export --to nwb from the study's trial files. Each trial "
            "row names its source file and SHA-256, and whether the session manifest verified "
            "it."
        ),
        was_generated_by=[["motorlab", __version__]],
        keywords=["motor learning", "haptics", task, info.protocol],
    )
    nwbfile.subject = Subject(**subject_fields(participant, subject))
    _device(nwbfile, manifest.get("device") or info.device)
    times = _session_times(trials, start)
    trials_table(nwbfile, trials, times)
    timestamps = np.concatenate([t for _, t, _, _ in times])
    task_series(pynwb, nwbfile, trials, timestamps)
    loop_timing(pynwb, nwbfile, trials, times)
    events_tables(nwbfile, trials, times)
    session_events(nwbfile, manifest, start)
    dropped_table(nwbfile, list(dropped), start, first.view)
    return nwbfile


# ------------------------------------------------------------------------ subject, device


def subject_fields(participant: str, row: dict[str, str]) -> dict[str, str]:
    """``pynwb.file.Subject`` arguments: the id, and species, sex and age only where the
    study's ``participants.tsv`` has them (BIDS columns: ``species``, ``sex``, ``age`` in
    years); nothing is made up.  ``n/a`` is left out, except that a ``sex`` of ``n/a`` is
    NWB's ``U`` (unknown)."""
    fields: dict[str, str] = {
        "subject_id": participant,
        "description": "A motorlab participant, by pseudonymous id.",
    }
    species = row.get("species", "n/a").strip()
    if species and species != "n/a":
        # BIDS writes "homo sapiens"; NWB asks for the Latin binomial's capital genus.
        fields["species"] = species[0].upper() + species[1:]
    sex = row.get("sex")
    if sex is not None:
        code = {"m": "M", "male": "M", "f": "F", "female": "F", "o": "O", "other": "O",
                "u": "U", "unknown": "U", "n/a": "U", "": "U"}  # fmt: skip
        fields["sex"] = code.get(sex.strip().lower(), sex.strip())
    age = row.get("age", "n/a").strip()
    if age and age != "n/a":
        fields["age"] = _iso_age(age)
    return fields


def _iso_age(age: str) -> str:
    """A BIDS age (years, ``89+`` for 89 or older) as an ISO 8601 duration (``P23Y``);
    anything else as it is."""
    if age.upper().startswith("P"):
        return age
    open_ended = age.endswith("+")
    number = age[:-1] if open_ended else age
    try:
        years = float(number)
    except ValueError:
        return age
    if not math.isfinite(years) or years < 0:
        return age
    text = f"P{int(years)}Y" if years.is_integer() else f"P{years:g}Y"
    return text + ("/" if open_ended else "")


def _device(nwbfile, name: Any):
    """The haptic device, from the device string the session manifest records."""
    name = name if isinstance(name, str) and name else "unknown"
    kind = name.split(":", 1)[0]
    manufacturer = MANUFACTURERS.get(kind)
    # The manufacturer belongs to the device's model (NWB 2.9: Device.manufacturer is
    # deprecated); an unknown kind has no model rather than a guessed one.
    model = None
    if manufacturer:
        model = nwbfile.create_device_model(
            name=kind,
            manufacturer=manufacturer,
            description=f"The kind of haptic device motorlab calls {kind!r}.",
        )
    return nwbfile.create_device(
        name="haptic_device",
        description=(
            f"The haptic device the session ran with, as motorlab names it: {name!r} (the "
            "session manifest's 'device'). It reads the hand's position and velocity and "
            "renders the commanded force; it has no force sensor."
        ),
        **({"model": model} if model is not None else {}),
    )
