# Continuous tracking through a resonance-engine plant: the cursor is block 2 (x2) of the
# resonance task's virtual system, hanging off the hand through a spring and a damper, and the
# hand feels the system's force on a device with motors.  The baseline tracks with the cursor
# on the hand; the exposure through the low nominal system of the resonance protocol (its
# natural frequency 1.42 Hz, inside the target's band); the after-effect on the hand again.
format_version: 1
task: tracking
name: tracking-system
title: Tracking through a resonance-engine system
seed: 26
trial_s: 30.0
target:
  period_s: 20.0
  lead_in_s: 10.0
  x_frequencies_hz: [0.25, 0.55, 0.85, 1.15, 1.55, 2.05]
  peak_speed_m_s: 0.2
phases:
  - {name: baseline, trials: 4, plant: {kind: direct}}
  - {name: exposure, trials: 8, plant: {kind: system, m: 0.8, b: 7.2, k: 64.0, G: 1.0}}
  - {name: after-effect, trials: 4, plant: {kind: direct}}
rates: {haptic_hz: 500, display_hz: 60}
safety: {force_limit_n: 8.0, workspace_limit_m: 0.15, max_force_rate_n_per_s: 200.0}
