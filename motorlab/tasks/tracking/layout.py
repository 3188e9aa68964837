"""The tracking task's trial file: its per-tick sample message (a motorlab SampleLayout)."""

from __future__ import annotations

from motorlab.recording.samples import SampleLayout

TRACKING_SAMPLE_MSG = """\
# motorlab_msgs/msg/TrackingSample: one tick of a continuous-tracking trial, SI units.
# One message per tick at the loop's rate; the MCAP log time is t_s in nanoseconds.
# Positions are in the workspace's plane, origin at its centre, x to the right, y away.

# Values of `phase`.
uint8 PHASE_LEAD_IN=0    # the lead-in: the target fades in, not analysed
uint8 PHASE_ANALYSED=1   # whole periods of the target, analysed

float64 t_s          # time since the start of the trial (s)
float64 target_x_m   # target position (m)
float64 target_y_m
float64 hand_x_m     # hand position (m)
float64 hand_y_m
float64 hand_vx_m_s  # hand velocity (m/s): the device's, or the backward difference
float64 hand_vy_m_s
float64 cursor_x_m   # cursor position: the plant's output from the hand (m)
float64 cursor_y_m
float64 render_x_n   # force the plant asks for (a system plant's -m x2''; else 0) (N)
float64 render_y_n
float64 force_x_n    # force commanded, after the safety guard (N)
float64 force_y_n
float64 envelope     # fade factor 0..1 the guard applied (0: no force rendered)
uint8 phase          # PHASE_LEAD_IN or PHASE_ANALYSED
"""

#: Target, cursor and hand in the plane (``TrackTickLoop.ring_tail``, in this order): what a
#: trial run in the loop process streams to the window.
RING_FIELDS = (
    ("target_x_m", "<f8"),
    ("target_y_m", "<f8"),
    ("cursor_x_m", "<f8"),
    ("cursor_y_m", "<f8"),
    ("hand_x_m", "<f8"),
    ("hand_y_m", "<f8"),
)

LAYOUT = SampleLayout(
    "motorlab_msgs/msg/TrackingSample", "/tracking_sample", TRACKING_SAMPLE_MSG, ring_fields=RING_FIELDS
)
PHASE_LEAD_IN, PHASE_ANALYSED = 0, 1
