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
import re
import uuid
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.errors import ExportError, MotorlabError
from motorlab.export.common import (
    ExportResult,
    LoadedTrial,
    Problem,
    Progress,
    TrialSource,
    load_trial,
    parallel_map,
    problem_text,
    scan_study,
    study_participants,
    unverified_of,
)
from motorlab.export.outdir import staged_out
from motorlab.export.tabular import _write_problems as write_problems
from motorlab.export.view import Views, describe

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

#: Event type -> what the NWB events table of that type says it holds.
EVENT_DESCRIPTIONS = {
    "start": "Trial start (the first haptic tick).",
    "switch": "Catch switch: the trial's second virtual system governs from this tick on; the "
    "virtual state carries across it and the force may jump.",
    "end": "Trial end (the last haptic tick).",
    "abort": "The trial was aborted; the force ramps to zero.",
    "safety": "A safety limit (force, workspace, watchdog) tripped; the force ramps to zero.",
    "pause": "The session was paused.",
    "resume": "The session resumed.",
    "stopped": "The loop stopped before the planned end.",
    "target": "The reaching target was shown.",
    "go": "The go cue: the participant may leave the start circle.",
    "reached": "The hand came to rest in the target.",
    "timeout": "The movement took longer than the protocol allows.",
    "hold_broken": "The hand left the start circle before the go cue.",
    "no_start": "The hand never came to the start circle.",
    "trial_dropped": "A trial stopped early (abort, safety trip, device error) and was not "
    "written; its force ramped to zero.",
    "feedback": "Feedback given after a learning trial: whether the excitation frequency was "
    "above, below or within the tolerance of the system's natural frequency. The file records "
    "no display time: the timestamp is the trial's end, after which the feedback was shown.",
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
    jobs_list = [
        {
            "sources": sources,
            "views": scan.views,
            "manifest": scan.manifests.get(key),
            "subject": rows.get(key[0], {}),
        }
        for key, sources in sessions.items()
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
    """Load a session's trials and write its NWB file (in a worker)."""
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
            _row_of(trial)  # its trials-table row: metadata of the wrong type is refused here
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
        image = nwb_bytes(build_nwbfile(loaded, manifest, start, job["subject"]))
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


def _utc(value: Any) -> datetime | None:
    """An ISO 8601 time with a zone (``...Z``), as the recorder writes, or None."""
    if not isinstance(value, str) or len(value) > 64:
        return None
    try:
        when = datetime.fromisoformat(value)
    except ValueError:
        return None
    if when.tzinfo is None:
        return None
    return when.astimezone(UTC)


def _trial_utc(trial: LoadedTrial) -> datetime | None:
    started = getattr(trial.info, "started_utc", "") or trial.record.metadata.get("started_utc")
    return _utc(started)


def session_start(manifest: dict, trials: list[LoadedTrial]) -> datetime:
    """The session's start: the manifest's ``created_utc``, else its first trial's start.

    Raises
    ------
    ExportError
        Neither holds a usable time (a reaching trial file carries no clock time).
    """
    created = _utc(manifest.get("created_utc"))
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
    trials: list[LoadedTrial], manifest: dict, start: datetime, subject: dict[str, str]
):
    """The ``pynwb.NWBFile`` of one session's trials (all of one task, in run order)."""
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
    _trials_table(nwbfile, trials, times)
    timestamps = np.concatenate([t for _, t, _, _ in times])
    _task_series(pynwb, nwbfile, trials, timestamps)
    _loop_timing(pynwb, nwbfile, trials, times)
    _events(nwbfile, trials, times)
    _session_events(nwbfile, manifest, start)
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
    return nwbfile.create_device(
        name="haptic_device",
        description=(
            f"The haptic device the session ran with, as motorlab names it: {name!r} (the "
            "session manifest's 'device'). It reads the hand's position and velocity and "
            "renders the commanded force; it has no force sensor."
        ),
        **({"manufacturer": manufacturer} if manufacturer else {}),
    )


# -------------------------------------------------------------------------------- trials


def metadata_number(meta: dict, *keys: Any) -> float:
    """A finite number at ``meta[keys[0]][keys[1]]...``, NaN when absent.

    Raises
    ------
    ExportError
        The value is there but is not a finite number.
    """
    value: Any = meta
    for key in keys:
        if isinstance(value, dict) and isinstance(key, str):
            value = value.get(key)
        elif isinstance(value, list) and isinstance(key, int) and key < len(value):
            value = value[key]
        else:
            value = None
        if value is None:
            return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        path = "".join(f"[{k!r}]" for k in keys)
        raise ExportError(f"metadata {path}: expected a finite number, found {value!r}")
    return float(value)


def metadata_text(meta: dict, *keys: str) -> str:
    """The text at ``meta[keys[0]][keys[1]]...``, empty when absent or not a text."""
    value: Any = meta
    for key in keys:
        value = value.get(key) if isinstance(value, dict) else None
    return value if isinstance(value, str) else ""


#: Per-trial columns every task shares, after the task's own: (name, description).
_COMMON_COLUMNS = (
    ("ticks", "Haptic ticks recorded."),
    ("rate_hz", "The protocol's haptic rate (Hz)."),
    (
        "tick_times",
        "Where the trial's tick times come from: 'measured loop periods' (a paced "
        "trial) or 'recorded t_s' (an unpaced, simulated trial).",
    ),
    (
        "start_time_source",
        "Where start_time comes from: 'started_utc' (the trial's recorded "
        "start), or 'after the previous trial' when the trial file records no usable clock time.",
    ),
    ("source_file", "The trial file in the study."),
    ("source_sha256", "SHA-256 of the trial file."),
    (
        "verified",
        "Whether the session manifest lists the file with this SHA-256 (false only "
        "with --allow-unverified).",
    ),
    ("verification", "Why the trial could not be verified (empty when verified)."),
)

def finite(value: float | None) -> float:
    """``value`` as a float, NaN when it is None or not finite."""
    return float(value) if value is not None and math.isfinite(value) else math.nan


def _row_of(trial: LoadedTrial) -> dict[str, Any]:
    """The trial's cells of the trials table (its task's columns).

    Raises
    ------
    ExportError
        A metadata value of the wrong type, naming it.
    """
    return trial.view.part("nwb").row(trial)


def _trials_table(nwbfile, trials, times) -> None:
    columns = trials[0].view.nwb.columns + _COMMON_COLUMNS
    rows = [_row_of(trial) for trial in trials]
    # A number no trial of the session has (the catch system of a learning session) is left
    # out rather than written as a column of NaN.
    empty = {
        name
        for name in rows[0]
        if all(isinstance(r[name], float) and math.isnan(r[name]) for r in rows)
    }
    for name, description in columns:
        if name not in empty:
            nwbfile.add_trial_column(name=name, description=description)
    for trial, row, (offset, ticks, clock, origin) in zip(trials, rows, times, strict=True):
        period = 1.0 / trial.info.rate_hz
        stop = float(ticks[-1]) + period if len(ticks) else offset
        nwbfile.add_trial(
            start_time=offset,
            stop_time=stop,
            **{k: v for k, v in row.items() if k not in empty},
            ticks=trial.record.n_ticks,
            rate_hz=trial.info.rate_hz,
            tick_times=clock,
            start_time_source=origin,
            source_file=trial.source.name,
            source_sha256=trial.sha256,
            verified=trial.verified,
            verification=trial.source.unverified or "",
        )


# --------------------------------------------------------------------------- time series


def _column(trials: list[LoadedTrial], *names: str) -> np.ndarray:
    """The sample fields ``names`` of every trial, concatenated: (n,) for one, (n, k) else."""
    parts = [np.column_stack([t.record.samples[n] for n in names]) for t in trials]
    data = np.concatenate(parts) if parts else np.zeros((0, len(names)))
    return data[:, 0].copy() if len(names) == 1 else np.ascontiguousarray(data)


def _compressed(data: np.ndarray):
    from hdmf.backends.hdf5 import H5DataIO

    return H5DataIO(data, compression="gzip", compression_opts=4, shuffle=True)


class _Series:
    """Builds the session's time series on one shared clock: the first series holds the
    tick times, the others link to them.  When the ticks are regular to the nanosecond (a
    simulated session laid end to end) the series hold ``starting_time`` and ``rate``
    instead, as NWB prefers."""

    def __init__(self, pynwb, timestamps: np.ndarray, rate_hz: float) -> None:
        self.pynwb = pynwb
        self.timestamps = timestamps
        diffs = np.round(np.diff(timestamps), 9)
        self.regular = len(timestamps) > 2 and np.unique(diffs).size == 1 and diffs[0] > 0
        # The protocol's rate when the ticks are at it (1 / diff would round it).
        step = float(timestamps[1] - timestamps[0]) if self.regular else 0.0
        self.rate_hz = rate_hz if abs(step - 1.0 / rate_hz) < 1e-9 or not step else 1.0 / step
        self.first = None

    def time(self) -> dict[str, Any]:
        if self.regular:
            return {"starting_time": float(self.timestamps[0]), "rate": self.rate_hz}
        if self.first is None:
            return {"timestamps": _compressed(self.timestamps)}
        return {"timestamps": self.first}

    def make(self, cls, **kwargs):
        series = cls(**kwargs, **self.time())
        if self.first is None and not self.regular:
            self.first = series
        return series


#: How every task's series of the force sent begins.
FORCE_SENT = (
    "Force commanded to the handle after the safety limits, rendered by the device 'haptic_device'"
)

def _task_series(pynwb, nwbfile, trials, timestamps) -> None:
    """Every time series the trials' task declares (``view.nwb.series``), on the session's
    clock."""
    from pynwb.behavior import Position, SpatialSeries

    s = _Series(pynwb, timestamps, trials[0].info.rate_hz)
    nwb = trials[0].view.nwb
    frame = nwb.frame
    module = nwbfile.create_processing_module(name="behavior", description=nwb.behavior)
    for where, name, fields, unit, description in nwb.series:
        spatial = where in ("position", "stimulus/spatial")
        series = s.make(
            SpatialSeries if spatial else pynwb.TimeSeries,
            name=name,
            description=describe(description, trials[0].record.layout.codes),
            data=_compressed(_column(trials, *fields)),
            unit=unit,
            comments=("Columns: " if len(fields) > 1 else "Column: ") + ", ".join(fields) + ".",
            **({"reference_frame": frame} if spatial else {}),
        )
        if where == "position":
            nwbfile.add_acquisition(Position(name="Position", spatial_series=series))
        elif where == "acquisition":
            nwbfile.add_acquisition(series)
        elif where.startswith("stimulus"):
            nwbfile.add_stimulus(series)
        else:
            module.add(series)


def _loop_timing(pynwb, nwbfile, trials, times) -> None:
    """``processing/misc``: the measured loop timing of the paced trials (none for a
    simulated session)."""
    paced = [(t, ticks) for t, (_, ticks, clock, _) in zip(trials, times, strict=True)
             if clock == "measured loop periods"]  # fmt: skip
    if not paced:
        return
    module = nwbfile.create_processing_module(
        name="misc",
        description="How each tick of the real-time haptic loop ran (paced trials only).",
    )
    s = _Series(pynwb, np.concatenate([ticks for _, ticks in paced]), paced[0][0].info.rate_hz)
    for field, unit, description in (
        ("period_s", "s", "Actual time since the previous tick."),
        ("busy_s", "s", "Time spent computing the tick."),
        ("overrun", "n/a", "1 when the tick missed its deadline, else 0."),
    ):
        data = np.concatenate([t.record.timing[field] for t, _ in paced])
        module.add(s.make(pynwb.TimeSeries, name=field.removesuffix("_s"),
                          description=description, data=_compressed(data), unit=unit))  # fmt: skip


# -------------------------------------------------------------------------------- events


def _flat(event: dict, prefix: str = "") -> dict[str, Any]:
    """An event's fields (but ``t_s`` and ``type``), nested objects flattened with ``_``."""
    out: dict[str, Any] = {}
    for key, value in event.items():
        if not prefix and key in ("t_s", "type"):
            continue
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, name + "_"))
        else:
            out[name] = value
    return out


def _column_kind(values: list[Any]) -> str | int:
    """How a column of event values is stored: "bool" or "int" (every row has one), "text"
    (booleans with some rows absent), "float", "str", the length of a numeric vector, or
    "json" (text) for anything else."""
    present = [v for v in values if v is not None]
    complete = len(present) == len(values)
    if all(isinstance(v, bool) for v in present):
        return "bool" if complete and present else "text"
    if (
        complete
        and present
        and all(isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**62 for v in present)
    ):
        return "int"
    if all(isinstance(v, int | float) and not isinstance(v, bool) and abs(v) < 1e300
           for v in present):  # fmt: skip
        return "float"
    if all(isinstance(v, str) for v in present):
        return "str"
    lengths = {len(v) for v in present if isinstance(v, list)}
    if len(lengths) == 1 and all(
        isinstance(v, list)
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
        for v in present
    ):
        return lengths.pop()
    return "json"


def _cells(values: list[Any], kind: str | int) -> list[Any]:
    if kind in ("bool", "int"):
        return list(values)
    if kind == "text":
        return ["" if v is None else str(v).lower() for v in values]
    if kind == "float":
        return [math.nan if v is None else float(v) for v in values]
    if kind == "str":
        return ["" if v is None else v for v in values]
    if isinstance(kind, int):
        return [[math.nan] * kind if v is None else [float(x) for x in v] for v in values]
    return ["" if v is None else json.dumps(v, sort_keys=True, ensure_ascii=False)
            for v in values]  # fmt: skip


#: Columns an events table has of its own (EventsTable's, and those this export adds).
_RESERVED_COLUMNS = frozenset({"id", "timestamp", "duration", "annotation", "trial", "tick"})


def _events(nwbfile, trials, times) -> None:
    """One ``EventsTable`` per event type (NWB 2.10), each row linked to its trial row, the
    event's own fields as columns; a feedback event after each learning trial with feedback."""

    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for index, (trial, (offset, ticks, _, _)) in enumerate(zip(trials, times, strict=True)):
        rate = trial.info.rate_hz
        n = len(ticks)
        for event in trial.record.events:
            tick = min(max(round(float(event["t_s"]) * rate), 0), n - 1) if n else 0
            rows[event["type"]].append({
                "timestamp": float(ticks[tick]) if n else offset,
                "trial": index, "tick": tick, "fields": _flat(event),
            })  # fmt: skip
        feedback = trial.view.nwb.feedback(trial.info)
        if feedback is not None:
            stop = float(ticks[-1]) + 1.0 / rate if n else offset
            rows["feedback"].append({
                "timestamp": stop, "trial": index, "tick": max(n - 1, 0), "fields": feedback,
            })  # fmt: skip
    for kind in sorted(rows):
        source = ("The trial metadata (the feedback the session computed)" if kind == "feedback"
                  else "The motorlab trial files (the events the session recorded)")  # fmt: skip
        _add_events_table(nwbfile, kind, EVENT_DESCRIPTIONS.get(kind, f"motorlab '{kind}' "
                          "events."), source, rows[kind], 1.0 / trials[0].info.rate_hz)  # fmt: skip


def _add_events_table(nwbfile, name, description, source, events, resolution) -> None:
    """An ``EventsTable`` of ``events`` (dicts of ``timestamp``, ``fields`` and, for events
    of a trial, ``trial`` and ``tick``), sorted by time, each field a column."""
    from hdmf.common import DynamicTableRegion, VectorData
    from pynwb.event import EventsTable, TimestampVectorData

    events = sorted(events, key=lambda e: e["timestamp"])
    columns = [
        TimestampVectorData(
            name="timestamp", description="Time of the event (s since the session start)"
            + (", at the haptic tick it happened on." if "tick" in events[0] else "."),
            data=[e["timestamp"] for e in events], resolution=resolution,
        ),
    ]  # fmt: skip
    if "trial" in events[0]:
        columns += [
            DynamicTableRegion(
                name="trial", description="The trial the event belongs to (a row of the trials "
                "table).", data=[e["trial"] for e in events], table=nwbfile.trials,
            ),
            VectorData(name="tick", description="Index of the haptic tick within its trial.",
                       data=[e["tick"] for e in events]),
        ]  # fmt: skip
    for key in sorted({k for e in events for k in e["fields"]}):
        # An event field named like a column of the table itself gets a prefix.
        column = f"event_{key}" if key in _RESERVED_COLUMNS else key
        values = [e["fields"].get(key) for e in events]
        kind_of = _column_kind(values)
        columns.append(VectorData(
            name=column, data=_cells(values, kind_of),
            description=f"The event's '{key}' field, as motorlab recorded it"
            + (" (JSON text)" if kind_of == "json" else "")
            + (" ('true' / 'false'; empty: absent)" if kind_of == "text" else "")
            + ".",
        ))  # fmt: skip
    nwbfile.add_events_table(EventsTable(
        name=name, description=description, source_description=source, columns=columns,
    ))  # fmt: skip


_EVENT_TYPE = re.compile(r"[a-z][a-z0-9_]{0,63}")


def _session_events(nwbfile, manifest: dict, start: datetime) -> None:
    """The session manifest's own log (created, resume, pause, trial_dropped, ...) as
    ``EventsTable`` ``session_<type>``: what happened outside the recorded trials, a trial
    dropped by a safety trip or an abort above all.

    A dropped trial was never written: the events it had (the safety trip, the abort) become
    rows of ``session_dropped_<type>``, at the time the drop was noted, with their ``t_s``
    since that trial's start.  Entries without a type and a time at or after the session's
    start are not the recorder's and are left out.
    """
    log = manifest.get("events")
    if not isinstance(log, list):
        return
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for entry in log:
        if not isinstance(entry, dict) or not isinstance(entry.get("type"), str):
            continue
        when = _utc(entry.get("utc"))
        kind = entry["type"]
        if when is None or when < start or not _EVENT_TYPE.fullmatch(kind):
            continue
        at = (when - start).total_seconds()
        inner = entry.get("events")
        nested = isinstance(inner, list) and all(isinstance(e, dict) for e in inner)
        fields = _flat({k: v for k, v in entry.items() if k != "utc" and not (
            nested and k == "events")})  # fmt: skip
        fields["utc"] = entry["utc"]
        rows[f"session_{kind}"].append({"timestamp": at, "fields": fields})
        for event in inner if nested else ():
            sub = event.get("type")
            if isinstance(sub, str) and _EVENT_TYPE.fullmatch(sub):
                flat = _flat(event)
                flat.update(run=entry.get("run"), t_s=event.get("t_s"))
                rows[f"session_dropped_{sub}"].append({"timestamp": at, "fields": flat})
    for name in sorted(rows):
        plain = name.removeprefix("session_dropped_").removeprefix("session_")
        what = EVENT_DESCRIPTIONS.get(plain, f"'{plain}'")
        description = (
            f"In a trial that was dropped (never written): {what} The timestamp is when the drop "
            "was noted; t_s is seconds after that trial's start."
            if name.startswith("session_dropped_")
            else f"The session manifest's '{plain}' entries (times from their utc)."
        )
        _add_events_table(nwbfile, name, description, "The session manifest (session.json)",
                          rows[name], 1e-6)  # fmt: skip
