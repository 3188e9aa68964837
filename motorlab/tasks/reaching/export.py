"""What the exports write for reaching trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from motorlab.errors import ExportError
from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import LoadedTrial, positive_rate, tsv_cell
from motorlab.export.nwb_tables import FORCE_SENT, finite, metadata_number, metadata_text
from motorlab.export.view import BidsView, Codes, CsvView, ExportView, NwbView
from motorlab.tasks.reaching.layout import REACH_SAMPLE_DTYPE


@dataclass(frozen=True)
class ReachMeta:
    """What an export reads from a reaching trial's metadata (positions in m, angles in
    degrees, the rate in Hz); the whole metadata record goes out as well."""

    participant: str
    session: str
    run: int
    rate_hz: float
    protocol: str
    protocol_sha256: str
    device: str
    paced: bool
    phase: str
    phase_kind: str
    index_in_phase: int | None
    direction_deg: float | None
    catch: str | None
    rendered: str | None
    start_m: tuple[float, float] | None
    target_m: tuple[float, float] | None


def reach_info(meta: dict) -> ReachMeta:
    """A reaching trial's metadata, checked for what an export needs: a positive rate, a
    protocol name, a phase; optional fields of the right type.

    Raises
    ------
    MotorlabError
        A field missing or of the wrong type, naming it.
    """

    def text(key: str, *, required: bool = False) -> str | None:
        value = meta.get(key)
        if value is None and not required:
            return None
        if not isinstance(value, str) or (required and not value):
            raise ExportError(f"metadata {key!r}: expected a text, found {value!r}")
        return value

    def number(key: str) -> float | None:
        value = meta.get(key)
        if value is None:
            return None
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ExportError(f"metadata {key!r}: expected a finite number, found {value!r}")
        return float(value)

    def point(key: str) -> tuple[float, float] | None:
        value = meta.get(key)
        if value is None:
            return None
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in value
            )
        ):
            raise ExportError(f"metadata {key!r}: expected [x, y] in m, found {value!r}")
        return (float(value[0]), float(value[1]))

    index = meta.get("index_in_phase")
    if index is not None and (isinstance(index, bool) or not isinstance(index, int)):
        raise ExportError(f"metadata 'index_in_phase': expected an integer, found {index!r}")
    paced = meta.get("paced", False)
    return ReachMeta(
        participant=text("participant", required=True),
        session=text("session", required=True),
        run=meta["run"],
        rate_hz=positive_rate(meta.get("rate_hz")),
        protocol=text("protocol", required=True),
        protocol_sha256=text("protocol_sha256") or "",
        device=text("device") or "",
        paced=paced is True,
        phase=text("phase", required=True),
        phase_kind=text("phase_kind") or "",
        index_in_phase=index,
        direction_deg=number("direction_deg"),
        catch=text("catch"),
        rendered=text("rendered"),
        start_m=point("start_m"),
        target_m=point("target_m"),
    )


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


#: Frame of every spatial series (and the text ending those of the forces).
NWB_FRAME = (
    "Origin at the device's workspace centre, in the horizontal plane: x to the right, y "
    "forward (away from the body)."
)

#: The task's columns of the NWB trials table, before the common ones: (name, description).
NWB_COLUMNS = (
    ("run", "Run number within the session."),
    ("kind", "Trial kind (reach)."),
    ("phase", "Protocol phase (baseline, exposure, washout, ...)."),
    ("phase_kind", "Kind of that phase."),
    ("index_in_phase", "Trial number within the phase (-1: not recorded)."),
    ("direction_deg", "Target direction (degrees; NaN: not recorded)."),
    ("start_x_m", "Start circle centre, x (m)."),
    ("start_y_m", "Start circle centre, y (m)."),
    ("target_x_m", "Target centre, x (m)."),
    ("target_y_m", "Target centre, y (m)."),
    ("perturbation", "The phase's perturbation: none, curl or rotation."),
    ("rendered", "What was rendered on this trial: none, curl, channel, ..."),
    ("catch", "Catch trial type (channel) or empty."),
    ("curl_b_xx_n_s_per_m", "Curl field matrix B, row x column x (N s/m; NaN: no field)."),
    ("curl_b_xy_n_s_per_m", "Curl field matrix B, xy (N s/m; NaN: no field)."),
    ("curl_b_yx_n_s_per_m", "Curl field matrix B, yx (N s/m; NaN: no field)."),
    ("curl_b_yy_n_s_per_m", "Curl field matrix B, yy (N s/m; NaN: no field)."),
    ("rotation_deg", "Visuomotor rotation of the cursor (degrees; NaN: none)."),
    ("channel_stiffness_n_per_m", "Error-clamp channel wall stiffness (N/m; NaN: no channel)."),
    ("channel_damping_n_s_per_m", "Error-clamp channel wall damping (N s/m; NaN: no channel)."),
)


def nwb_row(trial: LoadedTrial) -> dict[str, Any]:
    """The trial's cells of the NWB trials table: phase, target, perturbation, channel."""
    info, meta = trial.info, trial.record.metadata
    start = info.start_m or (math.nan, math.nan)
    target = info.target_m or (math.nan, math.nan)
    curl = "B_n_s_per_m"
    return {
        "run": meta["run"],
        "kind": trial.source.kind,
        "phase": info.phase,
        "phase_kind": info.phase_kind,
        "index_in_phase": info.index_in_phase if info.index_in_phase is not None else -1,
        "direction_deg": finite(info.direction_deg),
        "start_x_m": start[0],
        "start_y_m": start[1],
        "target_x_m": target[0],
        "target_y_m": target[1],
        "perturbation": metadata_text(meta, "perturbation", "kind"),
        "rendered": info.rendered or "",
        "catch": info.catch or "",
        "curl_b_xx_n_s_per_m": metadata_number(meta, "perturbation", curl, 0, 0),
        "curl_b_xy_n_s_per_m": metadata_number(meta, "perturbation", curl, 0, 1),
        "curl_b_yx_n_s_per_m": metadata_number(meta, "perturbation", curl, 1, 0),
        "curl_b_yy_n_s_per_m": metadata_number(meta, "perturbation", curl, 1, 1),
        "rotation_deg": metadata_number(meta, "perturbation", "angle_deg"),
        "channel_stiffness_n_per_m": metadata_number(meta, "channel", "stiffness_n_per_m"),
        "channel_damping_n_s_per_m": metadata_number(meta, "channel", "damping_n_s_per_m"),
    }


#: Every time series: (where, name, sample fields, unit, description).
NWB_SERIES = (
        ("position", "hand_position", ("x_m", "y_m"), "meters",
         "Hand position in the plane, as the device measured it."),
        ("acquisition", "hand_velocity", ("vx_m_s", "vy_m_s"), "m/s",
         f"Hand velocity in the plane. {NWB_FRAME}"),
        ("stimulus", "commanded_force", ("force_x_n", "force_y_n"), "N",
         f"{FORCE_SENT}. {NWB_FRAME}"),
        ("stimulus/spatial", "cursor_position", ("cursor_x_m", "cursor_y_m"), "meters",
         "The cursor shown: the hand, rotated or clamped by the protocol."),
        ("behavior", "field_force", ("field_x_n", "field_y_n"), "N",
         f"Force of the curl field or channel formula, before the limits. {NWB_FRAME}"),
        ("behavior", "envelope", ("envelope",), "n/a",
         "Fade factor 0..1 of the field's force (in from its onset, out at the trial's end); "
         "NaN where no guard acts on it (simulated learners) and in files recorded before the "
         "envelope was."),
        ("behavior", "phase", ("phase",), "n/a", Codes("Trial phase code", "phase", ".")),
        ("behavior", "state", ("state",), "n/a", Codes("Trial state code", "state", ".")),
)  # fmt: skip

#: What processing/behavior holds.
NWB_BEHAVIOR = (
    "What the reaching task computed each tick: the force of the curl field or "
    "channel (before the safety limits), the trial phase and state."
)


def nwb_feedback(info: ReachMeta) -> None:
    """A reach gives no feedback the trial metadata records."""
    return None


def reach_status(record):
    """A reaching trial's validity, for every export
    (:func:`~motorlab.tasks.reaching.validity.record_status`)."""
    from motorlab.tasks.reaching.validity import record_status

    return record_status(record)


VIEW = ExportView(
    task="reaching",
    session_key="session",
    read_info=reach_info,
    status=reach_status,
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
    nwb=NwbView(
        columns=NWB_COLUMNS,
        row=nwb_row,
        frame=NWB_FRAME,
        series=NWB_SERIES,
        behavior=NWB_BEHAVIOR,
        feedback=nwb_feedback,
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
