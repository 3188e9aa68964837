"""Export a study as a BIDS dataset with the ``motion`` datatype (BIDS 1.9).

::

    OUT/dataset_description.json   README.md   participants.tsv   participants.json
    OUT/task-<task>_events.json                                  (columns of every events file)
    OUT/code/protocol-<task>-<sha12>.yaml                        (the protocol, byte for byte)
    OUT/sourcedata/motorlab/checksums.tsv                        (source files and SHA-256)
    OUT/sourcedata/motorlab/sub-<id>_ses-<seating>_session.json  (the session manifests)
    OUT/sub-<id>/ses-<seating>/motion/
        sub-<id>_ses-<seating>_task-<task>_tracksys-haptic_acq-<kind>_run-<nnn>_motion.tsv
        ..._motion.json   ..._channels.tsv
        sub-<id>_ses-<seating>_task-<task>_acq-<kind>_run-<nnn>_events.tsv

One motorlab trial is one BIDS run.  The ``acq-`` entity carries the trial kind (learning,
catch, washout; ``reach`` for a reaching trial, whose phase is in the sidecar and the events);
the catch system is the ``system`` column of the ``switch`` row of the events
file, and ``CatchSystem`` / ``CatchSwitchTime`` in the ``_motion.json`` sidecar.  See
``docs/export.md``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from motorlab.errors import ExportError
from motorlab.export.common import (
    ExportResult,
    LoadedTrial,
    Problem,
    Progress,
    TrialSource,
    column_texts,
    export_trials,
    problem_rows,
    scan_study,
    staged_out,
    study_participants,
    tsv_cell,
    unverified_of,
)
from motorlab.export.view import Codes, Views, describe
from motorlab.recording import SAMPLE_DTYPE, read_trial
from motorlab.recording.layout import format_run
from motorlab.recording.trialmeta import SystemParams

#: The BIDS version the dataset declares (the motion datatype arrived in 1.9).
BIDS_VERSION = "1.9.0"
#: The ``tracksys-`` label: the haptic device is the one tracking system.
TRACKSYS = "haptic"
TRACKED_POINT = "handle"


def _code_channel(what: str, name: str) -> tuple[str, str, str, str, Codes]:
    """A MISC channel of integer codes, its description listing them (from the file)."""
    return ("n/a", "MISC", "n/a", "n/a", Codes(what, name))


#: Per sample field: component, type, tracked point, units, description.  Only the hand's
#: measured position and velocity are motion channels; the virtual system's state, forces and
#: codes are MISC, as BIDS asks of non-motion columns.
CHANNELS: dict[str, tuple[str, str, str, str, str]] = {
    "t_s": ("n/a", "LATENCY", "n/a", "s", "time since the trial start"),
    "x1_m": ("x", "POS", TRACKED_POINT, "m", "hand (block 1) position along the task axis"),
    "v1_m_s": ("x", "VEL", TRACKED_POINT, "m/s", "hand velocity along the task axis"),
    "x2_m": ("n/a", "MISC", "n/a", "m", "virtual block 2 position"),
    "v2_m_s": ("n/a", "MISC", "n/a", "m/s", "virtual block 2 velocity"),
    "a2_m_s2": ("n/a", "MISC", "n/a", "m/s^2", "virtual block 2 acceleration"),
    "force_n": ("n/a", "MISC", "n/a", "N", "force of the virtual system on the hand"),
    "force_cmd_n": ("n/a", "MISC", "n/a", "N", "x force commanded after the safety limits"),
    "y_m": ("y", "POS", TRACKED_POINT, "m", "hand position across the task axis"),
    "force_y_n": ("n/a", "MISC", "n/a", "N", "y-constraint force commanded"),
    "envelope": ("n/a", "MISC", "n/a", "n/a", "fade factor 0..1 of the task's force"),
    "system": ("n/a", "MISC", "n/a", "n/a", "active system: 0 first, 1 catch system"),
    "phase": _code_channel("safety state", "phase"),
}
if tuple(CHANNELS) != SAMPLE_DTYPE.names:  # pragma: no cover - a format change must add rows
    raise ImportError("motorlab.export.bids.CHANNELS must list every SAMPLE_DTYPE field in order")

#: The reaching task's channels, as :data:`CHANNELS`: the hand's planar position and velocity
#: are the motion channels; the cursor shown, the forces and the codes are MISC.
REACH_CHANNELS: dict[str, tuple[str, str, str, str, str]] = {
    "t_s": ("n/a", "LATENCY", "n/a", "s", "time since the trial start"),
    "x_m": ("x", "POS", TRACKED_POINT, "m", "hand position, x (rightward) in the plane"),
    "y_m": ("y", "POS", TRACKED_POINT, "m", "hand position, y (forward) in the plane"),
    "vx_m_s": ("x", "VEL", TRACKED_POINT, "m/s", "hand velocity, x"),
    "vy_m_s": ("y", "VEL", TRACKED_POINT, "m/s", "hand velocity, y"),
    "cursor_x_m": ("n/a", "MISC", "n/a", "m", "cursor shown to the participant, x"),
    "cursor_y_m": ("n/a", "MISC", "n/a", "m", "cursor shown to the participant, y"),
    "force_x_n": ("n/a", "MISC", "n/a", "N", "x force commanded after the safety limits"),
    "force_y_n": ("n/a", "MISC", "n/a", "N", "y force commanded after the safety limits"),
    "field_x_n": ("n/a", "MISC", "n/a", "N", "x force of the task's field or channel"),
    "field_y_n": ("n/a", "MISC", "n/a", "N", "y force of the task's field or channel"),
    "envelope": ("n/a", "MISC", "n/a", "n/a", "fade factor 0..1 of the field's force"),
    "phase": _code_channel("trial phase", "phase"),
    "state": _code_channel("reach state", "state"),
}

#: Task -> its channels.
TASK_CHANNELS = {"resonance": CHANNELS, "reaching": REACH_CHANNELS}

#: Columns of every ``_events.tsv``, described once in the root ``task-<task>_events.json``.
EVENT_COLUMNS = {
    "onset": {"Description": "Time of the event since the trial start.", "Units": "s"},
    "duration": {"Description": "Zero: motorlab events are instants.", "Units": "s"},
    "sample": {"Description": "Index of the haptic tick at the onset (0 = the trial start)."},
    "trial_type": {
        "Description": "The motorlab event type.",
        "Levels": {
            "start": "trial start, the first system becomes active",
            "switch": "catch switch: the catch system becomes active",
            "end": "trial end",
            "abort": "the trial was aborted; force ramps to zero",
            "safety": "a safety limit tripped; force ramps to zero",
            "pause": "the session was paused",
            "resume": "the session resumed",
            "step": "the force stepped at the catch switch, the one step a trial declares "
            "(details: its size, N)",
            "slew": "a force step above the safety bound was slewed (details: the step asked, N)",
        },
    },
    "system": {
        "Description": "The system that becomes active at this event (start: the first "
        "system; switch: the catch system); n/a for other events."
    },
    "trial_kind": {
        "Description": "The trial's kind, as in the acq- entity.",
        "Levels": {
            "learning": "learning trial with feedback",
            "catch": "catch trial: the system switches without warning",
            "washout": "wash-out learning trial between catch blocks",
        },
    },
    "details": {"Description": "Other fields of the motorlab event, as compact JSON."},
}

#: Columns of a reaching trial's ``_events.tsv``, described in its ``task-<task>_events.json``.
REACH_EVENT_COLUMNS = {
    "onset": EVENT_COLUMNS["onset"],
    "duration": EVENT_COLUMNS["duration"],
    "sample": EVENT_COLUMNS["sample"],
    "trial_type": {
        "Description": "The motorlab event type.",
        "Levels": {
            "start": "trial start: the hand is to come to the start circle",
            "target": "the target is shown",
            "go": "go cue: the hand is to move to the target",
            "hold_broken": "the hand left the start circle before the go cue",
            "no_start": "the hand did not reach the start circle in time",
            "reached": "the hand stopped in the target",
            "timeout": "the target was not reached in the time allowed",
            "end": "trial end",
            "abort": "the trial was aborted; force ramps to zero",
            "safety": "a safety limit tripped; force ramps to zero",
            "pause": "the session was paused",
            "resume": "the session resumed",
        },
    },
    "phase": {"Description": "The protocol phase of the trial (baseline, exposure, ...)."},
    "details": EVENT_COLUMNS["details"],
}
TASK_EVENT_COLUMNS = {"resonance": EVENT_COLUMNS, "reaching": REACH_EVENT_COLUMNS}

PARTICIPANT_COLUMNS = {
    "participant_id": {"Description": "Pseudonymous participant id."},
    "seating_order": {"Description": "The participant's seating order, space separated."},
    "order_mode": {
        "Description": "How the seating order was assigned.",
        "Levels": {
            "fixed": "the protocol's order",
            "latin_square": "counterbalanced (Latin square by participant)",
        },
    },
    "device": {"Description": "The device (or simulated participant) of the sessions."},
    "session": {"Description": "The reaching session's label (the ses- entity)."},
    "protocol": {"Description": "The protocol of the participant's sessions."},
}

INSTRUCTIONS = (
    "Shake the handle so that the virtual block hanging from it oscillates as much as possible, "
    "with smooth natural movements."
)
REACH_INSTRUCTIONS = (
    "Hold the handle in the start circle; at the go cue, move it to the target in one smooth "
    "movement and stop there."
)

_NON_ALNUM = re.compile(r"[^A-Za-z0-9]")


def bids_label(value: str) -> str:
    """A BIDS label (letters and digits only) from a motorlab id: dashes are dropped."""
    return _NON_ALNUM.sub("", value)


def motion_stem(participant: str, seating: str, task: str, kind: str, run: int) -> str:
    """The entities of one trial's motion files, without the suffix."""
    return f"sub-{participant}_ses-{seating}_task-{task}_tracksys-{TRACKSYS}_acq-{kind}_run-{format_run(run)}"


def events_stem(participant: str, seating: str, task: str, kind: str, run: int) -> str:
    """The entities of one trial's events file (no ``tracksys-``: events belong to the run)."""
    return f"sub-{participant}_ses-{seating}_task-{task}_acq-{kind}_run-{format_run(run)}"


def protocol_file(task: str, sha256: str) -> str:
    """Where the dataset keeps a protocol, relative to its root."""
    return f"code/protocol-{task}-{sha256[:12]}.yaml"


def export_bids(
    study: str | Path,
    out: str | Path,
    *,
    views: Views,
    jobs: int | None = None,
    force: bool = False,
    allow_unverified: bool = False,
    progress: Progress | None = None,
) -> ExportResult:
    """Write ``study`` as a BIDS motion dataset into ``out``.

    Parameters
    ----------
    study : path-like
        A motorlab study folder (resonance trials, reaching trials or both).
    out : path-like
        The dataset folder: created, or empty, or an earlier export replaced when ``force``.
        Written beside it and renamed into place when complete.
    jobs : int, optional
        Worker processes (default: one per core; 1 runs in this process).
    force : bool
        Replace an earlier motorlab export at ``out`` (never anything else).
    allow_unverified : bool
        Export the trials that cannot be verified against their session manifest, marked
        unverified (``SourceVerified`` false), instead of leaving them out.
    progress : callable, optional
        ``progress("trials", done, total)`` as trials finish.

    Returns
    -------
    ExportResult
        Counts, the files left out (damaged, changed, unverified, bad metadata) and the
        trials exported unverified.

    Raises
    ------
    ExportError
        No study, ``out`` in the way, two ids that become one BIDS label, or an export that
        cannot be written.
    """
    scan = scan_study(study, views=views, allow_unverified=allow_unverified)
    labels = _labels(scan.trials)
    with staged_out(out, study, force=force, to="bids-motion") as folder:
        write = functools.partial(_export_one, out=str(folder), labels=labels)
        done, problems = export_trials(scan, write, jobs=jobs, progress=progress)
        unverified = unverified_of(scan, problems)
        files = 3 * len(done) + sum(1 for r in done if r["events"])
        files += _write_dataset_files(Path(study), folder, scan, labels, done, problems,
                                      unverified)  # fmt: skip
    return ExportResult("bids-motion", Path(out), len(done), files, tuple(problems), unverified)


def _labels(trials: tuple[TrialSource, ...]) -> dict[str, dict[str, str]]:
    """motorlab id -> BIDS label for participants and seatings; refuse ids that collide."""
    out: dict[str, dict[str, str]] = {"participant": {}, "seating": {}}
    for what in out:
        for value in sorted({getattr(t, what) for t in trials}):
            out[what][value] = bids_label(value)
        seen: dict[str, str] = {}
        for value, label in out[what].items():
            if label in seen:
                raise ExportError(
                    f"{what} ids {seen[label]!r} and {value!r} both become the BIDS label "
                    f"{label!r} (BIDS labels have letters and digits only); rename one"
                )
            seen[label] = value
    return out


def _export_one(trial: LoadedTrial, *, out: str, labels: dict) -> dict[str, Any]:
    """Write one trial's motion, channels, sidecar and events files (in a worker)."""
    source, record, info = trial.source, trial.record, trial.info
    if not info.protocol or not bids_label(info.protocol):
        raise ExportError(f"metadata 'protocol': expected a protocol name, found {info.protocol!r}")
    task = bids_label(info.protocol)
    sub = labels["participant"][source.participant]
    ses = labels["seating"][source.seating]
    folder = Path(out) / f"sub-{sub}" / f"ses-{ses}" / "motion"
    folder.mkdir(parents=True, exist_ok=True)
    stem = motion_stem(sub, ses, task, source.kind, source.run)
    events = _events_table(record.events, trial)
    (folder / f"{stem}_motion.tsv").write_text(motion_tsv(record.samples), encoding="utf-8")
    (folder / f"{stem}_channels.tsv").write_text(
        channels_tsv(trial.task, record.layout.codes), encoding="utf-8"
    )
    sidecar = _sidecar(trial, task)
    (folder / f"{stem}_motion.json").write_text(
        json.dumps(sidecar, indent=2, ensure_ascii=False) + "\n", encoding="utf-8"
    )
    if events:
        name = events_stem(sub, ses, task, source.kind, source.run) + "_events.tsv"
        (folder / name).write_text(events, encoding="utf-8")
    return {
        "participant": source.participant,
        "source": source.name,
        "sha256": trial.sha256,
        "task": task,
        "path": source.path,
        "protocol_sha256": info.protocol_sha256,
        "events": bool(events),
        "kind": trial.task,
        "verified": trial.verified,
    }


def motion_tsv(samples: np.ndarray) -> str:
    """The ``_motion.tsv`` text: no header, one row per tick, columns as :data:`CHANNELS`.

    Floats are written as Python's shortest round-trip text, so a reader gets every sample
    back exactly; ``t_s`` (a LATENCY channel, which BIDS limits to microseconds) with six
    decimals.
    """
    columns = column_texts(samples, microseconds=("t_s",))
    return "".join("\t".join(row) + "\n" for row in zip(*columns, strict=True))


def channels_tsv(task: str, codes) -> str:
    """The ``_channels.tsv`` text of a ``task`` trial: one row per ``_motion.tsv`` column, in
    the same order; code channels list ``codes`` (its layout's)."""
    lines = ["name\tcomponent\ttype\ttracked_point\tunits\tdescription"]
    lines += [
        "\t".join((name, *row[:4], describe(row[4], codes)))
        for name, row in TASK_CHANNELS[task].items()
    ]
    return "\n".join(lines) + "\n"


def _system_json(system: SystemParams) -> dict[str, Any]:
    return {"Name": system.name, "m": system.m, "b": system.b, "k": system.k, "G": system.G}


def _sidecar(trial: LoadedTrial, task: str) -> dict[str, Any]:
    """The ``_motion.json`` sidecar of one trial."""
    record, info = trial.record, trial.info
    meta = record.metadata
    reaching = trial.task == "reaching"
    types = [row[1] for row in TASK_CHANNELS[trial.task].values()]
    period = record.timing["period_s"][1:] if len(record.timing) > 1 else np.empty(0)
    # Unpaced (simulated) trials tick exactly at the nominal rate; paced ones at the mean of
    # the measured loop periods.
    effective = info.rate_hz
    if period.size and meta.get("paced") is True and float(np.mean(period)) > 0:
        effective = round(1.0 / float(np.mean(period)), 6)
    sidecar: dict[str, Any] = {
        "TaskName": task,
        "TaskDescription": _task_description(trial, task),
        "Instructions": REACH_INSTRUCTIONS if reaching else INSTRUCTIONS,
        "SamplingFrequency": info.rate_hz,
        "SamplingFrequencyEffective": effective,
        "RecordingDuration": round(record.n_ticks / info.rate_hz, 6),
        "RecordingType": "continuous",
        "TrackingSystemName": info.device or "n/a",
        "Manufacturer": "n/a",
        "ManufacturersModelName": info.device or "n/a",
        "DeviceSerialNumber": "n/a",
        "SoftwareVersions": f"motorlab {meta.get('software_version', 'n/a')}",
        "MotionChannelCount": sum(t in ("POS", "VEL") for t in types),
        "POSChannelCount": types.count("POS"),
        "VELChannelCount": types.count("VEL"),
        "ACCELChannelCount": 0,
        "ANGACCELChannelCount": 0,
        "GYROChannelCount": 0,
        "JNTANGChannelCount": 0,
        "MAGNChannelCount": 0,
        "ORNTChannelCount": 0,
        "LATENCYChannelCount": types.count("LATENCY"),
        "MISCChannelCount": types.count("MISC"),
        "TrackedPointsCount": 1,
        "MissingValues": "n/a",
        "SubjectArtefactDescription": "n/a",
        "TrialKind": trial.source.kind,
    }
    if reaching:
        optional = {
            "Phase": info.phase,
            "PhaseKind": info.phase_kind or None,
            "IndexInPhase": info.index_in_phase,
            "TargetDirection": info.direction_deg,
            "StartPosition": list(info.start_m) if info.start_m else None,
            "TargetPosition": list(info.target_m) if info.target_m else None,
            "CatchTrial": info.catch,
            "RenderedForce": info.rendered,
        }
        sidecar.update({k: v for k, v in optional.items() if v is not None})
    else:
        sidecar["InitialSystem"] = _system_json(info.systems[0])
        if info.catch_system is not None:
            sidecar["CatchSystem"] = _system_json(info.catch_system)
            sidecar["CatchSwitchTime"] = info.switch_time_s
        for key, value in (("Block", info.block), ("PositionInBlock", info.position)):
            if value is not None:
                sidecar[key] = value
    sidecar["SourceFile"] = trial.source.name
    sidecar["SourceSHA256"] = trial.sha256
    sidecar["SourceVerified"] = trial.verified
    sidecar["MotorlabMetadata"] = meta
    return sidecar


def _task_description(trial: LoadedTrial, task: str) -> str:
    info = trial.info
    text = f"motorlab protocol '{info.protocol}'"
    if info.protocol_sha256:
        text += (
            f"; the protocol file, byte for byte, is {protocol_file(task, info.protocol_sha256)}"
            f" (SHA-256 {info.protocol_sha256})"
        )
    return text + "."


def _events_table(events: list[dict], trial: LoadedTrial) -> str:
    """The ``_events.tsv`` text of one trial (empty if it has no events)."""
    if not events:
        return ""
    info = trial.info
    reaching = trial.task == "reaching"
    rows = ["\t".join(TASK_EVENT_COLUMNS[trial.task])]
    for i, event in enumerate(events):
        where = f"events[{i}]"
        kind = event["type"]
        rest = {k: v for k, v in event.items() if k not in ("t_s", "type")}
        if reaching:
            # The phase is the trial's; the events of a reach name no system.
            middle = [tsv_cell(info.phase, "metadata 'phase'")]
        else:
            system = None
            if kind == "start":
                system = event.get("system", info.systems[0].name)
                rest.pop("system", None)
            elif kind == "switch":
                fallback = info.catch_system.name if info.catch_system else None
                system = event.get("to", fallback)
                rest.pop("to", None)
            middle = [tsv_cell(system, f"{where}.system"), trial.source.kind]
        onset = float(event["t_s"])
        details = json.dumps(rest, sort_keys=True, ensure_ascii=False) if rest else None
        cells = [repr(onset), "0", str(round(onset * info.rate_hz)), tsv_cell(kind, where)]
        rows.append("\t".join([*cells, *middle, tsv_cell(details, where)]))
    return "\n".join(rows) + "\n"


# ------------------------------------------------------------------------- dataset files


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")


def _write_dataset_files(
    study: Path,
    out: Path,
    scan,
    labels: dict,
    done: list[dict],
    problems: list[Problem],
    unverified: tuple[Problem, ...],
) -> int:
    """dataset_description, README, participants, events columns, provenance; returns count."""
    from motorlab import __version__

    written = 0
    task_kinds: dict[str, str] = {}
    for r in done:
        task_kinds.setdefault(r["task"], r["kind"])
    tasks = sorted(task_kinds)
    protocols: dict[str, tuple[str, str]] = {}  # sha -> (task, a trial that carries it)
    for r in done:
        if r["protocol_sha256"]:
            protocols.setdefault(r["protocol_sha256"], (r["task"], r["path"]))
    checksums = [("path", "sha256", "role")]
    for sha, (task, path) in sorted(protocols.items()):
        data = read_trial(path).attachments.get("protocol.yaml")
        if data is None:
            problems.append(Problem(path, "no protocol.yaml attached to copy into code/"))
            continue
        target = out / protocol_file(task, sha)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        checksums.append((protocol_file(task, sha), sha, "protocol"))
        written += 1
    for (participant, seating), data in sorted(scan.manifests.items()):
        sub = labels["participant"].get(participant, participant)
        ses = labels["seating"].get(seating, seating)
        target = out / "sourcedata" / "motorlab" / f"sub-{sub}_ses-{ses}_session.json"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data)
        checksums.append(
            (
                f"sub-{participant}/ses-{seating}/session.json",
                hashlib.sha256(data).hexdigest(),
                "session manifest",
            )
        )
        written += 1
    checksums += [
        (r["source"], r["sha256"], "trial" if r["verified"] else "trial, unverified") for r in done
    ]
    provenance = out / "sourcedata" / "motorlab" / "checksums.tsv"
    provenance.parent.mkdir(parents=True, exist_ok=True)
    provenance.write_text("".join("\t".join(row) + "\n" for row in checksums), encoding="utf-8")
    written += 1
    if problems or unverified:
        rows = [("file", "problem", "exported"), *problem_rows(problems, unverified)]
        (out / "sourcedata" / "motorlab" / "problems.tsv").write_text(
            "".join("\t".join(row) + "\n" for row in rows), encoding="utf-8"
        )
        written += 1

    _write_json(
        out / "dataset_description.json",
        {
            "Name": f"motorlab study ({', '.join(tasks) or 'no trials'})",
            "BIDSVersion": BIDS_VERSION,
            "DatasetType": "raw",
            "GeneratedBy": [
                {
                    "Name": "motorlab",
                    "Version": __version__,
                    "Description": "motorlab export --to bids-motion. The protocols that ran "
                    "the sessions are in code/; the session manifests and the SHA-256 of every "
                    "source file (protocol, manifests, trial files) in sourcedata/motorlab/.",
                }
            ],
        },
    )
    for task in tasks:
        _write_json(
            out / f"task-{task}_events.json",
            {
                **TASK_EVENT_COLUMNS[task_kinds[task]],
                "StimulusPresentation": {
                    "SoftwareName": "motorlab",
                    "SoftwareVersion": __version__,
                },
            },
        )
    written += 1 + len(tasks)
    exported = {r["participant"] for r in done}
    written += _write_participants(study, out, labels, exported, problems)
    (out / "README.md").write_text(_readme(tasks, set(task_kinds.values())), encoding="utf-8")
    return written + 1


def _write_participants(
    study: Path, out: Path, labels: dict, exported: set[str], problems: list[Problem]
) -> int:
    """participants.tsv (the study's columns, BIDS labels as ids) and participants.json, with
    a row for every participant with a trial in the dataset (BIDS asks for exactly those).

    A study table that cannot be read (not a regular file, too large, malformed) is reported
    in ``problems`` and the dataset's table has the ids only.
    """
    rows, problem = study_participants(study, "the dataset has ids only")
    if problem is not None:
        problems.append(problem)
    columns: list[str] = []
    for cells in rows.values():
        columns += [c for c in cells if c not in columns]
    lines = ["\t".join(["participant_id", *columns])]
    for participant, label in sorted(labels["participant"].items(), key=lambda kv: kv[1]):
        if participant not in exported:
            continue
        cells = rows.get(participant, {})
        lines.append(
            "\t".join(
                [f"sub-{label}"]
                + [tsv_cell(cells.get(c), f"participants.tsv {participant}.{c}") for c in columns]
            )
        )
    (out / "participants.tsv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    described = {
        c: PARTICIPANT_COLUMNS.get(c, {"Description": f"{c}, as motorlab recorded it."})
        for c in ["participant_id", *columns]
    }
    _write_json(out / "participants.json", described)
    return 2


def _readme(tasks: list[str], kinds: set[str]) -> str:
    what = {
        "resonance": "the resonance task with catch trials",
        "reaching": "planar reaching with force fields and channel trials",
    }
    tasks_text = " and ".join(what[k] for k in sorted(kinds, reverse=True)) or "no trials"
    lines = [
        "# motorlab study exported as BIDS motion data",
        "",
        f"{tasks_text[0].upper()}{tasks_text[1:]}, on a haptic device, exported by `motorlab "
        f"export --to bids-motion` (BIDS {BIDS_VERSION}, motion datatype). Tasks: "
        f"{', '.join(tasks) or 'none'}.",
        "",
        "- One motorlab trial is one run: `sub-<id>_ses-<seating>_task-<task>_tracksys-"
        f"{TRACKSYS}_acq-<kind>_run-<nnn>_motion.tsv`",
        "  with its `_channels.tsv` and `_motion.json`, and `..._acq-<kind>_run-<nnn>_events.tsv`.",
    ]
    if "resonance" in kinds or not kinds:
        lines += [
            "- Resonance: the `acq-` entity is the trial kind: `learning`, `catch` or `washout`.",
            "  The catch system is the `system` column of the `switch` row of the events file, and",
            "  `CatchSystem` / `CatchSwitchTime` (s) in the `_motion.json` sidecar.",
            "  The hand's position and velocity are POS and VEL channels of the tracked point "
            f"`{TRACKED_POINT}`;",
            "  the virtual system's state, the forces, the active system and the safety state "
            "are MISC.",
        ]
    if "reaching" in kinds:
        lines += [
            "- Reaching: `acq-reach`; the protocol phase is the `phase` column of the events",
            "  file and `Phase` in the sidecar, with the target (`TargetPosition`, m) and the",
            "  catch trial. The hand's planar position and velocity are POS and VEL channels of",
            f"  the tracked point `{TRACKED_POINT}`; the cursor, the commanded and field forces",
            "  and the codes are MISC.",
        ]
    lines += [
        "- `code/` holds the protocols that ran the sessions, byte for byte;",
        "  `sourcedata/motorlab/` the session manifests and `checksums.tsv` (the SHA-256 of",
        "  every source file).",
        "- Every run's sidecar says whether its source file was verified against its session",
        "  manifest (`SourceVerified`); `sourcedata/motorlab/problems.tsv` lists what was",
        "  left out.",
    ]
    return "\n".join(lines) + "\n"
