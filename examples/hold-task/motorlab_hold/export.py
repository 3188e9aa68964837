"""What motorlab's exports write for hold trials (:data:`VIEW`): channels, events, sidecar."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from motorlab.errors import ExportError
from motorlab.export.bids import TRACKED_POINT, code_channel
from motorlab.export.common import LoadedTrial, positive_rate, tsv_cell
from motorlab.export.nwb import FORCE_SENT
from motorlab.export.view import BidsView, Codes, CsvView, ExportView, NwbView
from motorlab_hold.layout import LAYOUT


@dataclass(frozen=True)
class HoldMeta:
    """What an export reads from a hold trial's metadata."""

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
    bias_force_n: float
    target_x_m: float


def hold_info(meta: dict) -> HoldMeta:
    """A hold trial's metadata, checked (a missing or mistyped field is named)."""

    def text(key: str) -> str:
        value = meta.get(key)
        if not isinstance(value, str) or not value:
            raise ExportError(f"metadata {key!r}: expected a text, found {value!r:.60}")
        return value

    def number(key: str) -> float:
        value = meta.get(key)
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ExportError(f"metadata {key!r}: expected a finite number, found {value!r:.60}")
        return float(value)

    index = meta.get("index_in_phase")
    if isinstance(index, bool) or not isinstance(index, int):
        raise ExportError(f"metadata 'index_in_phase': expected an integer, found {index!r:.60}")
    return HoldMeta(
        participant=text("participant"),
        session=text("session"),
        run=meta["run"],
        rate_hz=positive_rate(meta.get("rate_hz")),
        protocol=text("protocol"),
        protocol_sha256=meta.get("protocol_sha256") or "",
        device=meta.get("device") or "",
        paced=meta.get("paced") is True,
        phase=text("phase"),
        index_in_phase=index,
        bias_force_n=number("bias_force_n"),
        target_x_m=number("target_x_m"),
    )


CHANNELS: dict[str, tuple] = {
    "t_s": ("n/a", "LATENCY", "n/a", "s", "time since the trial start"),
    "x_m": ("x", "POS", TRACKED_POINT, "m", "hand position along the axis"),
    "v_m_s": ("x", "VEL", TRACKED_POINT, "m/s", "hand velocity along the axis"),
    "bias_n": ("n/a", "MISC", "n/a", "N", "bias force the trial asks for"),
    "force_cmd_n": ("n/a", "MISC", "n/a", "N", "force commanded after the safety guard"),
    "force_y_n": ("n/a", "MISC", "n/a", "N", "force commanded across the axis (0)"),
    "envelope": ("n/a", "MISC", "n/a", "n/a", "fade factor 0..1 of the bias force"),
    "phase": code_channel("trial phase", "phase"),
}
if tuple(CHANNELS) != LAYOUT.dtype.names:  # pragma: no cover
    raise ImportError("CHANNELS must list every field of the hold layout in order")

EVENT_COLUMNS = {
    "trial_type": {
        "Description": "The motorlab event type.",
        "Levels": {"start": "trial start", "end": "trial end"},
    },
    "phase": {"Description": "The protocol phase of the trial."},
}


def nwb_row(trial: LoadedTrial) -> dict[str, Any]:
    info = trial.info
    return {"run": trial.record.metadata["run"], "kind": trial.source.kind, "phase": info.phase,
            "bias_force_n": info.bias_force_n, "target_x_m": info.target_x_m}  # fmt: skip


def bids_sidecar(info: HoldMeta) -> dict:
    return {"Phase": info.phase, "BiasForce": info.bias_force_n}


def bids_event_cells(event: dict, rest: dict, info: HoldMeta, kind: str, where: str) -> list:
    return [tsv_cell(info.phase, "metadata 'phase'")]


def csv_fields(info: HoldMeta) -> dict:
    return {"phase": info.phase, "index_in_phase": info.index_in_phase,
            "bias_force_n": info.bias_force_n}  # fmt: skip


# The views go to the export's worker processes: module-level functions, not lambdas.
FRAME = "Along the device's x axis, origin at its workspace centre, positive to the right."

VIEW = ExportView(
    task="hold",
    session_key="session",
    read_info=hold_info,
    bids=BidsView(
        channels=CHANNELS,
        event_columns=EVENT_COLUMNS,
        instructions="Hold the handle still in the target while the handle pushes you.",
        sidecar=bids_sidecar,
        event_cells=bids_event_cells,
        readme_title="holding still under a bias force (the hold task)",
        readme_lines=(
            "- Hold: `acq-hold`; the bias force of each trial is `BiasForce` (N) in the",
            f"  sidecar. The hand's position and velocity are POS and VEL of `{TRACKED_POINT}`.",
        ),
    ),
    nwb=NwbView(
        columns=(
            ("run", "Run number within the session."),
            ("kind", "Trial kind (hold)."),
            ("phase", "Protocol phase."),
            ("bias_force_n", "Bias force of the trial (N)."),
            ("target_x_m", "Target position (m)."),
        ),
        row=nwb_row,
        frame=FRAME,
        series=(
            ("position", "hand_position", ("x_m",), "meters", "Hand position along the axis."),
            ("acquisition", "hand_velocity", ("v_m_s",), "m/s", f"Hand velocity. {FRAME}"),
            (
                "stimulus",
                "commanded_force",
                ("force_cmd_n", "force_y_n"),
                "N",
                f"{FORCE_SENT}. {FRAME}",
            ),
            ("behavior", "envelope", ("envelope",), "n/a", "Fade factor 0..1 of the bias."),
            ("behavior", "phase", ("phase",), "n/a", Codes("Trial phase code", "phase", ".")),
        ),
        behavior="The fade of the bias force and the trial phase.",
    ),
    csv=CsvView(
        index_name="holds.csv",
        columns=("phase", "index_in_phase", "bias_force_n"),
        fields=csv_fields,
    ),
)
