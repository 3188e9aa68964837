# Continuous tracking under a visuomotor rotation (after Yang, Cowan & Haith 2021, eLife
# 10:e62578): the target moves as a sum of sinusoids on each axis, the x and y frequencies
# interleaved prime multiples of 1/20 s, so each frequency identifies one column of the
# target-to-hand gain matrix of its pair.  A mouse is enough: no force is rendered.
format_version: 1
task: tracking
name: tracking-rotation
title: Tracking a sum of sinusoids under a 45-degree rotation
seed: 25
trial_s: 30.0
target:
  period_s: 20.0
  lead_in_s: 10.0
  x_frequencies_hz: [0.25, 0.55, 0.85, 1.15, 1.55, 2.05]
  y_frequencies_hz: [0.35, 0.65, 0.95, 1.45, 1.85, 2.15]
  peak_speed_m_s: 0.25
phases:
  - {name: baseline, trials: 4, plant: {kind: direct}}
  - {name: exposure, trials: 12, plant: {kind: rotation, angle_deg: 45}}
  - {name: after-effect, trials: 4, plant: {kind: direct}}
rates: {haptic_hz: 500, display_hz: 60}
safety: {force_limit_n: 5.0, workspace_limit_m: 0.15}
