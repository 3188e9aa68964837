# 3D Systems Touch: task x along HDAPI's x (left-right), the y field along HDAPI's z (towards
# the participant); HDAPI's y points up.  Positions are converted from HDAPI's mm.
format_version: 1
kind: openhaptics
description: Touch, task x on device +x, task y on device +z
axes: {x: "+x", y: "+z"}
centre_m: [0.0, 0.0, 0.0]
force_sign: 1
# HD_NOMINAL_MAX_CONTINUOUS_FORCE of a Touch: 0.88 N.  The resonance task asks for about 1.5 N:
# the force saturates, and the trials where it does are flagged (force_saturated_ticks).
max_continuous_force_n: 0.88
gravity_compensation: false
position_scale: 1.0
# The device's own physical damping, N s/m, for the passivity check of a reaching protocol's
# force channels (b > K T / 2 + |B|); measure it on this device and set it before running one:
# damping_n_s_per_m: 0.0
