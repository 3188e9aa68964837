"""What motorlab's exports write for tracking trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from motorlab.errors import ExportError
from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import LoadedTrial, positive_rate, tsv_cell
from motorlab.export.nwb_tables import FORCE_SENT
from motorlab.export.view import BidsView, Codes, CsvView, ExportView, NwbView
from motorlab.tasks.tracking.layout import LAYOUT
from motorlab.tasks.tracking.validity import trial_status


@dataclass(frozen=True)
class TrackingMeta:
    """What an export reads from a tracking trial's metadata."""

    participant: str
    session: str
    run: int
    rate_hz: float
    protocol: str
    protocol_sha256: str
    device: str
    paced: bool
    phase: str
    index_in_phase: int
    plant: str
    lead_in_s: float
    period_s: float


def _text(meta: dict, key: str) -> str:
    value = meta.get(key)
    if not isinstance(value, str) or not value:
        raise ExportError(f"metadata {key!r}: expected a text, found {value!r:.60}")
    return value


def _integer(meta: dict, key: str) -> int:
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ExportError(f"metadata {key!r}: expected an integer, found {value!r:.60}")
    return value


def _seconds(meta: dict, key: str) -> float:
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value < 1e6:
        raise ExportError(f"metadata {key!r}: expected a duration in s, found {value!r:.60}")
    return float(value)


def tracking_info(meta: dict) -> TrackingMeta:
    """A tracking trial's metadata, checked (a missing or mistyped field is named)."""
    plant = meta.get("plant")
    if not isinstance(plant, dict) or not isinstance(plant.get("kind"), str):
        raise ExportError(f"metadata 'plant': expected a mapping with a kind, found {plant!r:.60}")
    return TrackingMeta(
        participant=_text(meta, "participant"),
        session=_text(meta, "session"),
        run=_integer(meta, "run"),
        rate_hz=positive_rate(meta.get("rate_hz")),
        protocol=_text(meta, "protocol"),
        protocol_sha256=meta.get("protocol_sha256") or "",
        device=meta.get("device") or "",
        paced=meta.get("paced") is True,
        phase=_text(meta, "phase"),
        index_in_phase=_integer(meta, "index_in_phase"),
        plant=plant["kind"],
        lead_in_s=_seconds(meta, "lead_in_s"),
        period_s=_seconds(meta, "period_s"),
    )


CHANNELS: dict[str, tuple] = {
    "t_s": ("n/a", "LATENCY", "n/a", "s", "time since the trial start"),
    "target_x_m": ("n/a", "MISC", "n/a", "m", "target position, x (rightward)"),
    "target_y_m": ("n/a", "MISC", "n/a", "m", "target position, y (forward)"),
    "hand_x_m": ("x", "POS", TRACKED_POINT, "m", "hand position, x (rightward) in the plane"),
    "hand_y_m": ("y", "POS", TRACKED_POINT, "m", "hand position, y (forward) in the plane"),
    "hand_vx_m_s": ("x", "VEL", TRACKED_POINT, "m/s", "hand velocity, x"),
    "hand_vy_m_s": ("y", "VEL", TRACKED_POINT, "m/s", "hand velocity, y"),
    "cursor_x_m": ("n/a", "MISC", "n/a", "m", "cursor shown to the participant, x"),
    "cursor_y_m": ("n/a", "MISC", "n/a", "m", "cursor shown to the participant, y"),
    "render_x_n": ("n/a", "MISC", "n/a", "N", "x force the plant asks for"),
    "render_y_n": ("n/a", "MISC", "n/a", "N", "y force the plant asks for"),
    "force_x_n": ("n/a", "MISC", "n/a", "N", "x force commanded after the safety guard"),
    "force_y_n": ("n/a", "MISC", "n/a", "N", "y force commanded after the safety guard"),
    "envelope": ("n/a", "MISC", "n/a", "n/a", "fade factor 0..1 of the plant's force"),
    "phase": code_channel("trial phase", "phase"),
}
if tuple(CHANNELS) != LAYOUT.dtype.names:  # pragma: no cover
    raise ImportError("CHANNELS must list every field of the tracking layout in order")

EVENT_COLUMNS = {
    "trial_type": {
        "Description": "The motorlab event type.",
        "Levels": {
            "start": "trial start: the target fades in (the lead-in, not analysed)",
            "analysed": "the analysed whole periods of the target begin",
            "end": "trial end",
            "abort": "the trial was aborted; force ramps to zero",
            "safety": "a safety limit tripped; force ramps to zero",
        },
    },
    "phase": {"Description": "The protocol phase of the trial (baseline, exposure, ...)."},
}


def nwb_row(trial: LoadedTrial) -> dict[str, Any]:
    info = trial.info
    return {"run": info.run, "kind": trial.source.kind, "phase": info.phase,
            "plant": info.plant, "lead_in_s": info.lead_in_s}  # fmt: skip


def bids_sidecar(info: TrackingMeta) -> dict:
    return {"Phase": info.phase, "Plant": info.plant, "LeadIn": info.lead_in_s,
            "TargetPeriod": info.period_s}  # fmt: skip


def bids_event_cells(event: dict, rest: dict, info: TrackingMeta, kind: str, where: str) -> list:
    return [tsv_cell(info.phase, "metadata 'phase'")]


def csv_fields(info: TrackingMeta) -> dict:
    return {"phase": info.phase, "index_in_phase": info.index_in_phase, "plant": info.plant}


FRAME = "In the workspace's plane, origin at its centre, x to the right, y away from the body."

VIEW = ExportView(
    task="tracking",
    session_key="session",
    read_info=tracking_info,
    bids=BidsView(
        channels=CHANNELS,
        event_columns=EVENT_COLUMNS,
        instructions="Keep the cursor on the moving target.",
        sidecar=bids_sidecar,
        event_cells=bids_event_cells,
        readme_title="continuous tracking of a sum of sinusoids (the tracking task)",
        readme_lines=(
            "- Tracking: `acq-track`; the plant from hand to cursor of each trial is `Plant` in",
            "  the sidecar and the protocol phase the `phase` column of the events. The hand is",
            f"  POS of `{TRACKED_POINT}`; the target, cursor, forces and codes are MISC.",
        ),
    ),
    nwb=NwbView(
        columns=(
            ("run", "Run number within the session."),
            ("kind", "Trial kind (track)."),
            ("phase", "Protocol phase."),
            ("plant", "Plant from hand to cursor (direct, rotation, mirror, system)."),
            ("lead_in_s", "Lead-in before the analysed periods (s)."),
        ),
        row=nwb_row,
        frame=FRAME,
        series=(
            ("position", "hand_position", ("hand_x_m", "hand_y_m"), "meters", "Hand position."),
            (
                "stimulus",
                "target_position",
                ("target_x_m", "target_y_m"),
                "meters",
                f"Target position. {FRAME}",
            ),
            (
                "behavior",
                "cursor_position",
                ("cursor_x_m", "cursor_y_m"),
                "meters",
                f"Cursor position. {FRAME}",
            ),
            (
                "stimulus",
                "commanded_force",
                ("force_x_n", "force_y_n"),
                "N",
                f"{FORCE_SENT}. {FRAME}",
            ),
            ("behavior", "envelope", ("envelope",), "n/a", "Fade factor 0..1 of the force."),
            ("behavior", "phase", ("phase",), "n/a", Codes("Trial phase code", "phase", ".")),
        ),
        behavior="The cursor, the fade of the force and the trial phase.",
    ),
    csv=CsvView(
        index_name="tracking.csv",
        columns=("phase", "index_in_phase", "plant"),
        fields=csv_fields,
    ),
    status=trial_status,
)
