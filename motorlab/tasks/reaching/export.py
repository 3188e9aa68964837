"""What the exports write for reaching trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

from typing import Any

from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import ReachMeta, reach_info, tsv_cell
from motorlab.export.view import BidsView, CsvView, ExportView
from motorlab.tasks.reaching.layout import REACH_SAMPLE_DTYPE

#: The reaching task's channels: the hand's planar position and velocity are the motion
#: channels; the cursor shown, the forces and the codes are MISC.
CHANNELS: dict[str, tuple] = {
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
    "phase": code_channel("trial phase", "phase"),
    "state": code_channel("reach state", "state"),
}
if tuple(CHANNELS) != REACH_SAMPLE_DTYPE.names:  # pragma: no cover - as resonance's
    raise ImportError("CHANNELS must list every REACH_SAMPLE_DTYPE field in order")

#: The columns of a reaching trial's ``_events.tsv`` from ``trial_type`` on.
EVENT_COLUMNS = {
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
}

INSTRUCTIONS = (
    "Hold the handle in the start circle; at the go cue, move it to the target in one smooth "
    "movement and stop there."
)


def bids_sidecar(info: ReachMeta) -> dict[str, Any]:
    """The reach's phase, target, start and catch trial (the entries the metadata has)."""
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
    return {k: v for k, v in optional.items() if v is not None}


def bids_event_cells(event: dict, rest: dict, info: ReachMeta, kind: str, where: str) -> list:
    """The trial's phase: the events of a reach name no system."""
    return [tsv_cell(info.phase, "metadata 'phase'")]


def csv_fields(info: ReachMeta) -> dict[str, Any]:
    """The index cells of a reach: its phase, direction, catch trial, rendering and target."""
    target = info.target_m or (None, None)
    return {
        "phase": info.phase,
        "phase_kind": info.phase_kind,
        "index_in_phase": info.index_in_phase,
        "direction_deg": info.direction_deg,
        "catch": info.catch,
        "rendered": info.rendered,
        "target_x_m": target[0],
        "target_y_m": target[1],
    }


VIEW = ExportView(
    task="reaching",
    session_key="session",
    read_info=reach_info,
    bids=BidsView(
        channels=CHANNELS,
        event_columns=EVENT_COLUMNS,
        instructions=INSTRUCTIONS,
        sidecar=bids_sidecar,
        event_cells=bids_event_cells,
        readme_title="planar reaching with force fields and channel trials",
        readme_lines=(
            "- Reaching: `acq-reach`; the protocol phase is the `phase` column of the events",
            "  file and `Phase` in the sidecar, with the target (`TargetPosition`, m) and the",
            "  catch trial. The hand's planar position and velocity are POS and VEL channels of",
            f"  the tracked point `{TRACKED_POINT}`; the cursor, the commanded and field forces",
            "  and the codes are MISC.",
        ),
    ),
    csv=CsvView(
        index_name="reaches.csv",
        columns=(
            "phase",
            "phase_kind",
            "index_in_phase",
            "direction_deg",
            "catch",
            "rendered",
            "target_x_m",
            "target_y_m",
        ),
        fields=csv_fields,
    ),
)
