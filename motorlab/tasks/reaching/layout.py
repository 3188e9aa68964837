"""The reaching task's per-tick sample message, ``motorlab_msgs/msg/ReachSample``, as data.

:data:`LAYOUT` is what the reaching task records with (the writer writes its schema text into
every reaching file; the reader rebuilds the row from that text).  The row dtype and the phase
and state codes all come from :data:`REACH_SAMPLE_MSG`, so they cannot drift from what the file
declares.  :data:`RING_FIELDS` are the fields a reach streams to the display after the ring's
common head (:func:`motorlab.session.rtloop.ring_dtype`).
"""

from __future__ import annotations

import enum

import numpy as np

from motorlab.recording import SampleLayout, TrialRecord

SCHEMA_NAME = "motorlab_msgs/msg/ReachSample"
TOPIC = "/reach_sample"

REACH_SAMPLE_MSG = """\
# motorlab_msgs/msg/ReachSample: one haptic tick of a planar reaching trial, SI units.
# One message per tick at the haptic rate; the MCAP log time is t_s in nanoseconds and the
# MCAP sequence number is the tick index within the trial.  Plane: x to the right, y forward
# (away from the body), origin at the device's workspace centre.

# Values of `phase`: which part of the trial this tick belongs to.
uint8 PHASE_HOLD=0       # in the start circle, before and until the go cue
uint8 PHASE_MOVEMENT=1   # from the go cue until the hand stops in the target or times out
uint8 PHASE_RETURN=2     # back to the start circle (the field or channel is off)
uint8 PHASE_RAMP_DOWN=3  # force ramp-down after an abort or a safety trip

# Values of `state`: what the trial state machine is waiting for at this tick.
uint8 STATE_WAITING=0    # hand in the start circle, no go cue yet
uint8 STATE_GO=1         # go cue given, hand still in the start circle
uint8 STATE_MOVING=2     # hand has left the start circle
uint8 STATE_IN_TARGET=3  # hand inside the target
uint8 STATE_TIMEOUT=4    # the movement took longer than the protocol allows

float64 t_s          # time since the start of the trial (s)
float64 x_m          # hand position, x (m)
float64 y_m          # hand position, y (m)
float64 vx_m_s       # hand velocity, x (m/s)
float64 vy_m_s       # hand velocity, y (m/s)
float64 cursor_x_m   # cursor shown, x (m): the hand, rotated or clamped by the protocol
float64 cursor_y_m   # cursor shown, y (m)
float64 force_x_n    # x force commanded to the handle, after the safety limits (N)
float64 force_y_n    # y force commanded to the handle, after the safety limits (N)
float64 field_x_n    # x force of the curl field or channel formula, before the limits (N)
float64 field_y_n    # y force of the curl field or channel formula, before the limits (N)
float64 envelope     # fade factor 0..1 of the field (in from the go cue, out to the end)
uint8 phase          # PHASE_HOLD, PHASE_MOVEMENT, PHASE_RETURN or PHASE_RAMP_DOWN
uint8 state          # STATE_WAITING, STATE_GO, STATE_MOVING, STATE_IN_TARGET or STATE_TIMEOUT
"""

#: Hand and cursor in the plane, the y force sent, the reach's state code and whether the
#: target is shown (``ReachTickLoop.ring_tail``, in this order).
RING_FIELDS = (
    ("x_m", "<f8"),
    ("y_m", "<f8"),
    ("cursor_x_m", "<f8"),
    ("cursor_y_m", "<f8"),
    ("force_y_cmd_n", "<f8"),
    ("state", "<i8"),
    ("target_shown", "<i8"),
)

LAYOUT = SampleLayout(SCHEMA_NAME, TOPIC, REACH_SAMPLE_MSG, ring_fields=RING_FIELDS)

#: One row per haptic tick of a reaching trial (from :data:`REACH_SAMPLE_MSG`).
REACH_SAMPLE_DTYPE = LAYOUT.dtype
#: Reaching phase and state codes -> names, e.g. ``REACH_STATES[3] == "in_target"``.
REACH_PHASES: dict[int, str] = dict(LAYOUT.codes["phase"])
REACH_STATES: dict[int, str] = dict(LAYOUT.codes["state"])

#: Values of the ``phase`` field (``PHASE_*`` in ReachSample.msg): HOLD in the start circle
#: until the go cue, MOVEMENT until the hand stops in the target or times out, RETURN to the
#: start, RAMP_DOWN after an abort or a safety trip.
ReachPhase = enum.IntEnum("ReachPhase", {n.upper(): c for c, n in REACH_PHASES.items()})
#: Values of the ``state`` field (``STATE_*`` in ReachSample.msg).
ReachState = enum.IntEnum("ReachState", {n.upper(): c for c, n in REACH_STATES.items()})
ReachPhase.__module__ = ReachState.__module__ = __name__


def empty_reach_samples(n: int) -> np.ndarray:
    """Return ``n`` zeroed reaching sample rows (:data:`REACH_SAMPLE_DTYPE`) for a loop to fill."""
    return LAYOUT.empty(n)


def describe_trial(record: TrialRecord) -> list[str]:
    """The lines ``motorlab inspect`` prints for a reaching trial: states, hand, cursor, forces.

    Each span is the (min, max) of the field over the trial; the peak hand speed in m/s.
    """
    samples = record.samples

    def span(*names: str) -> str:
        if not samples.size:
            return "no ticks"
        parts = []
        for name in names:
            low, high = float(samples[name].min()), float(samples[name].max())
            parts.append(f"{name} [{low + 0.0:.4g}, {high + 0.0:.4g}]")  # no "-0"
        return ", ".join(parts)

    codes, counts = np.unique(samples["state"], return_counts=True)
    states = ", ".join(
        f"{REACH_STATES.get(int(c), f'code {int(c)}')} {int(n)}"
        for c, n in zip(codes, counts, strict=True)
    )
    speed = (
        f"{float(np.hypot(samples['vx_m_s'], samples['vy_m_s']).max()):.3f} m/s"
        if samples.size
        else "n/a"
    )
    return [
        "task:        reaching",
        "states:      " + (states or "none"),
        f"hand:        {span('x_m', 'y_m')}; peak speed {speed}",
        "cursor:      " + span("cursor_x_m", "cursor_y_m"),
        "force:       " + span("force_x_n", "force_y_n"),
        "field:       " + span("field_x_n", "field_y_n"),
    ]
