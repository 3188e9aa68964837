"""What the exports write for resonance trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

import functools
import math
from typing import Any

from motorlab.analysis.settings import seating_settings
from motorlab.analysis.trial_status import catch_trial_status
from motorlab.analysis.validity import TrialStatus
from motorlab.errors import ExportError, MotorlabError
from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import LoadedTrial, positive_rate, tsv_cell
from motorlab.export.nwb_tables import FORCE_SENT, finite
from motorlab.export.view import BidsView, Codes, CsvView, ExportView, NwbView
from motorlab.protocol.models import ResonanceValidity
from motorlab.recording import SAMPLE_DTYPE
from motorlab.recording.trialmeta import SystemParams, TrialMeta, trial_meta_from_dict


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
    positive_rate(info.rate_hz)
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


#: Per sample field: component, type, tracked point, units, description.  Only the hand's
#: measured position and velocity are motion channels; the virtual system's state, forces and
#: codes are MISC, as BIDS asks of non-motion columns.
CHANNELS: dict[str, tuple] = {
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
    "phase": code_channel("safety state", "phase"),
}
if tuple(CHANNELS) != SAMPLE_DTYPE.names:  # pragma: no cover - a format change must add rows
    raise ImportError("CHANNELS must list every SAMPLE_DTYPE field in order")

#: The columns of a resonance trial's ``_events.tsv`` from ``trial_type`` on.
EVENT_COLUMNS = {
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
}

INSTRUCTIONS = (
    "Shake the handle so that the virtual block hanging from it oscillates as much as possible, "
    "with smooth natural movements."
)


def _system_json(system: SystemParams) -> dict[str, Any]:
    return {"Name": system.name, "m": system.m, "b": system.b, "k": system.k, "G": system.G}


def bids_sidecar(info: TrialMeta) -> dict[str, Any]:
    """The systems of the trial (the catch system and its switch time), its block, position."""
    sidecar: dict[str, Any] = {"InitialSystem": _system_json(info.systems[0])}
    if info.catch_system is not None:
        sidecar["CatchSystem"] = _system_json(info.catch_system)
        sidecar["CatchSwitchTime"] = info.switch_time_s
    for key, value in (("Block", info.block), ("PositionInBlock", info.position)):
        if value is not None:
            sidecar[key] = value
    return sidecar


def bids_event_cells(event: dict, rest: dict, info: TrialMeta, kind: str, where: str) -> list:
    """The ``system`` an event makes active (start: the first, switch: the catch system) and
    the trial kind."""
    system = None
    if event["type"] == "start":
        system = event.get("system", info.systems[0].name)
        rest.pop("system", None)
    elif event["type"] == "switch":
        fallback = info.catch_system.name if info.catch_system else None
        system = event.get("to", fallback)
        rest.pop("to", None)
    return [tsv_cell(system, f"{where}.system"), kind]


def csv_fields(info: TrialMeta) -> dict[str, Any]:
    """The index cells of a resonance trial: its systems, switch time, block and position."""
    return {
        "system": info.systems[0].name,
        "catch_system": info.catch_system.name if info.catch_system else None,
        "switch_time_s": info.switch_time_s,
        "block": info.block,
        "position": info.position,
    }


#: Frame of every spatial series (and the text ending those of the forces).
NWB_FRAME = (
    "Origin at the device's workspace centre; x along the task axis (the resonance task's one "
    "axis, block 1 is the hand), y across it (held by the protocol's constraint field)."
)

#: The task's columns of the NWB trials table, before the common ones: (name, description).
NWB_COLUMNS = (
    ("run", "Run number within the session."),
    ("kind", "Trial kind: learning, catch or washout."),
    ("block", "Catch block (-1: not a catch trial)."),
    ("position", "Position within the catch block (-1: not a catch trial)."),
    ("system", "Name of the virtual system from the trial start."),
    ("system_m_kg", "Its mass m of block 2 (kg)."),
    ("system_b_n_s_per_m", "Its damping b (N s/m)."),
    ("system_k_n_per_m", "Its stiffness k (N/m)."),
    ("system_G", "Its gain G (dimensionless)."),
    ("catch_system", "Name of the catch system, from switch_time_s on (empty: none)."),
    ("catch_m_kg", "Catch system's m (kg; NaN: none)."),
    ("catch_b_n_s_per_m", "Catch system's b (N s/m; NaN: none)."),
    ("catch_k_n_per_m", "Catch system's k (N/m; NaN: none)."),
    ("catch_G", "Catch system's G (NaN: none)."),
    ("switch_time_s", "Catch switch, seconds after the trial start (NaN: single-system trial)."),
    ("feedback", "Whether the participant was told the verdict after the trial."),
    ("frequency_hz", "Excitation frequency the session computed for the feedback (Hz; NaN)."),
    ("verdict", "The feedback verdict: above, below or within (empty: none)."),
)


def nwb_row(trial: LoadedTrial) -> dict[str, Any]:
    """The trial's cells of the NWB trials table: its kind, block, systems, feedback."""
    info = trial.info
    first, catch = info.systems[0], info.catch_system
    nan = math.nan
    return {
        "run": info.run,
        "kind": info.kind,
        "block": info.block if info.block is not None else -1,
        "position": info.position if info.position is not None else -1,
        "system": first.name,
        "system_m_kg": first.m,
        "system_b_n_s_per_m": first.b,
        "system_k_n_per_m": first.k,
        "system_G": first.G,
        "catch_system": catch.name if catch else "",
        "catch_m_kg": catch.m if catch else nan,
        "catch_b_n_s_per_m": catch.b if catch else nan,
        "catch_k_n_per_m": catch.k if catch else nan,
        "catch_G": catch.G if catch else nan,
        "switch_time_s": info.switch_time_s if info.switch_time_s is not None else nan,
        "feedback": bool(info.feedback),
        "frequency_hz": finite(info.frequency_hz),
        "verdict": info.verdict or "",
    }


#: Every time series: (where, name, sample fields, unit, description).
NWB_SERIES = (
        ("position", "hand_position", ("x1_m", "y_m"), "meters",
         "Hand (block 1) position: x1 along the task axis, y across it, as the device "
         "measured it."),
        ("acquisition", "hand_velocity", ("v1_m_s",), "m/s",
         "Hand velocity along the task axis (x1')."),
        ("stimulus", "commanded_force", ("force_cmd_n", "force_y_n"), "N",
         f"{FORCE_SENT}: x (the virtual system's reaction force, limited) and y (the "
         f"constraint field holding the hand on the axis). {NWB_FRAME}"),
        ("stimulus", "block_position", ("x2_m",), "m",
         "Position of the virtual block 2 (x2), shown on screen beside the hand's block."),
        ("behavior", "block_velocity", ("v2_m_s",), "m/s",
         "Velocity of the virtual block 2 (x2')."),
        ("behavior", "block_acceleration", ("a2_m_s2",), "m/s^2",
         "Acceleration of the virtual block 2."),
        ("behavior", "virtual_force", ("force_n",), "N",
         "Force F of the virtual system on the hand, before the safety limits "
         "(commanded_force holds what was sent)."),
        ("behavior", "system", ("system",), "n/a",
         "Which of the trial's systems governs the tick: 0 the first, 1 the catch system "
         "(see the trials table)."),
        ("behavior", "envelope", ("envelope",), "n/a",
         "Fade factor 0..1 of the task's force (in at a trial's start, out at its end); NaN "
         "in files recorded before the envelope was."),
        ("behavior", "phase", ("phase",), "n/a", Codes("Trial phase code", "phase", ".")),
)  # fmt: skip

#: What processing/behavior holds.
NWB_BEHAVIOR = (
    "What the resonance task computed each tick: the virtual system "
    "m x2'' + b x2' + k x2 = G (b x1' + k x1), its force F = -m x2'' on the hand (before the "
    "safety limits), the active system and the trial phase."
)


def nwb_feedback(info: TrialMeta) -> dict[str, Any] | None:
    """The feedback a learning trial gave (verdict, frequency, within), None without any."""
    if not (info.feedback and info.verdict):
        return None
    return {
        "verdict": info.verdict,
        "frequency_hz": finite(info.frequency_hz),
        "within": info.within,
    }


@functools.lru_cache(maxsize=4)
def _protocol(text: bytes | None):
    """The protocol a trial file carries (None: none attached, or not a readable protocol)."""
    from motorlab.protocol import loads_protocol

    if text is None:
        return None
    try:
        return loads_protocol(text, filename="protocol.yaml")
    except MotorlabError:
        return None


def trial_status(record) -> TrialStatus:
    """The trial's validity status, by the rule the analysis applies
    (:func:`motorlab.analysis.trial_status.catch_trial_status`), with the thresholds and the
    seating's switch time of the protocol the file carries (the defaults and the file's own
    switch time when it carries none)."""
    meta = trial_meta_from_dict(record.metadata, where="metadata")
    protocol = _protocol(record.attachments.get("protocol.yaml"))
    settings = None
    if protocol is not None and meta.seating in protocol.seating_ids:
        settings = seating_settings(protocol, meta.seating)
    validity = protocol.validity if protocol is not None else ResonanceValidity()
    return catch_trial_status(
        meta, record.samples, record.events, settings=settings, validity=validity
    )


VIEW = ExportView(
    task="resonance",
    session_key="seating",
    read_info=trial_info,
    bids=BidsView(
        channels=CHANNELS,
        event_columns=EVENT_COLUMNS,
        instructions=INSTRUCTIONS,
        sidecar=bids_sidecar,
        event_cells=bids_event_cells,
        readme_title="the resonance task with catch trials",
        readme_lines=(
            "- Resonance: the `acq-` entity is the trial kind: `learning`, `catch` or `washout`.",
            "  The catch system is the `system` column of the `switch` row of the events file, and",
            "  `CatchSystem` / `CatchSwitchTime` (s) in the `_motion.json` sidecar.",
            "  The hand's position and velocity are POS and VEL channels of the tracked point "
            f"`{TRACKED_POINT}`;",
            "  the virtual system's state, the forces, the active system and the safety state "
            "are MISC.",
        ),
    ),
    nwb=NwbView(
        columns=NWB_COLUMNS,
        row=nwb_row,
        frame=NWB_FRAME,
        series=NWB_SERIES,
        behavior=NWB_BEHAVIOR,
        feedback=nwb_feedback,
    ),
    csv=CsvView(
        index_name="trials.csv",
        columns=("system", "catch_system", "switch_time_s", "block", "position"),
        fields=csv_fields,
    ),
    status=trial_status,
)
