# An example protocol of the hold task (docs/tasks.md): hold the handle still in the target
# while the device pushes it with a constant bias force; the drift shrinks as the hand learns
# to compensate.
format_version: 1
task: hold
name: hold-bias
title: Hold still under a bias force
seed: 7
target:
  x_m: 0.0
  radius_m: 0.01
trial_duration_s: 3.0
phases:
  - {name: baseline, trials: 4, bias_force_n: 0.0}
  - {name: exposure, trials: 16, bias_force_n: 2.0}
  - {name: washout, trials: 6, bias_force_n: 0.0}
rates: {haptic_hz: 500, display_hz: 50}
safety: {force_limit_n: 5.0}
