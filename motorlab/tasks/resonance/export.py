"""What the exports write for resonance trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

from typing import Any

from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import trial_info, tsv_cell
from motorlab.export.view import BidsView, CsvView, ExportView
from motorlab.recording import SAMPLE_DTYPE
from motorlab.recording.trialmeta import SystemParams, TrialMeta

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
    csv=CsvView(
        index_name="trials.csv",
        columns=("system", "catch_system", "switch_time_s", "block", "position"),
        fields=csv_fields,
    ),
)
