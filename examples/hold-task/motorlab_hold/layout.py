"""The hold task's trial file: its per-tick sample message, declared as a motorlab SampleLayout."""

from __future__ import annotations

from motorlab.recording.samples import SampleLayout

HOLD_SAMPLE_MSG = """\
# motorlab_hold/msg/HoldSample: one haptic tick of a hold trial, SI units.
# One message per tick at the haptic rate; the MCAP log time is t_s in nanoseconds.

# Values of `phase`.
uint8 PHASE_HOLD=0       # holding in the target, the bias force on
uint8 PHASE_RAMP_DOWN=1  # the bias force fading out at the trial's end

float64 t_s          # time since the start of the trial (s)
float64 x_m          # hand position along the axis (m)
float64 v_m_s        # hand velocity (m/s)
float64 bias_n       # the bias force the trial asks for (N)
float64 force_cmd_n  # x force commanded, after the safety guard (N)
float64 force_y_n    # y force commanded (N; always 0: the task has one axis)
float64 envelope     # fade factor 0..1 the guard applied
uint8 phase          # PHASE_HOLD or PHASE_RAMP_DOWN
"""

LAYOUT = SampleLayout("motorlab_hold/msg/HoldSample", "/hold_sample", HOLD_SAMPLE_MSG)
PHASE_HOLD, PHASE_RAMP_DOWN = 0, 1
