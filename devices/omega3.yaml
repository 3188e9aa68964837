# Force Dimension omega.3, the task's shaking axis along the device's y (left-right in front of
# the participant), the y field along z (up).  Check every field with
# `motorlab device check --device forcedimension --config devices/omega3.yaml` before a session.
format_version: 1
kind: forcedimension
description: omega.3, task x on device +y, task y on device +z
axes: {x: "+y", y: "+z"}
centre_m: [0.0, 0.0, 0.0]
force_sign: 1
# The omega.3 renders 12 N continuously (vendor data sheet).
max_continuous_force_n: 12.0
gravity_compensation: true
position_scale: 1.0
# The device's own physical damping, N s/m, for the passivity check of a reaching protocol's
# force channels (b > K T / 2 + |B|); measure it on this device and set it before running one:
# damping_n_s_per_m: 0.0
